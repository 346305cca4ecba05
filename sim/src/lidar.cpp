// The simulated LiDAR: its settings and the ray caster (docs/simulation.md, "LiDAR scans").
#include "mozard/sim/lidar.h"

#include <algorithm>
#include <cmath>
#include <filesystem>

#include <fmt/format.h>

#include "geometry.h"
#include "internal.h"
#include "lidar_scene.h"
#include "mozard/core/config.h"
#include "random.h"

namespace mozard::sim {

// ---- settings ------------------------------------------------------------------------------------

bool LidarOptions::IsValid(std::string* error) const {
  auto fail = [error](const std::string& m) {
    if (error) *error = m;
    return false;
  };
  if (beams < 1 || beams > 256) return fail(fmt::format("beams: {} is outside [1, 256]", beams));
  if (!(elevation_max_deg < 90 && elevation_max_deg > -90))
    return fail("elevation_max_deg: must be in (-90, 90)");
  if (!(elevation_min_deg > -90 && elevation_min_deg <= elevation_max_deg))
    return fail("elevation_min_deg: must be in (-90, elevation_max_deg]");
  if (beams > 1 && !(elevation_min_deg < elevation_max_deg))
    return fail("elevation_min_deg: must be below elevation_max_deg when there are several beams");
  if (!(azimuth_resolution_deg >= 0.01 && azimuth_resolution_deg <= 10))
    return fail("azimuth_resolution_deg: must be in [0.01, 10]");
  if (!(min_range_m >= 0 && min_range_m < 100)) return fail("min_range_m: must be in [0, 100)");
  if (!(max_range_m > min_range_m && max_range_m <= 1000))
    return fail("max_range_m: must be above min_range_m and at most 1000");
  if (!(range_sigma_m >= 0 && range_sigma_m < 1)) return fail("range_sigma_m: must be in [0, 1)");
  if (!(intensity_sigma >= 0 && intensity_sigma < 1)) return fail("intensity_sigma: must be in [0, 1)");
  if (!(dropout_probability >= 0 && dropout_probability < 1))
    return fail("dropout_probability: must be in [0, 1)");
  const double every = 10.0 / scan_rate_hz;
  if (!(scan_rate_hz > 0 && scan_rate_hz <= 10) || std::abs(every - std::round(every)) > 1e-6)
    return fail(fmt::format("scan_rate_hz: {} must be 10 / n for an integer n (10, 5, 2, 1, 0.5, ...): "
                            "scans are taken on the 10 Hz LiDAR ticks", scan_rate_hz));
  if (RaysPerScan() > 4'000'000)
    return fail(fmt::format("azimuth_resolution_deg: {} beams x {} azimuth steps is over 4 million rays per scan",
                            beams, RaysPerScan() / beams));
  return true;
}

int LidarOptions::EveryLidarTicks() const {
  return std::max(1, static_cast<int>(std::lround(10.0 / scan_rate_hz)));
}

int LidarOptions::RaysPerScan() const {
  return beams * std::max(1, static_cast<int>(std::lround(360.0 / azimuth_resolution_deg)));
}

bool LidarPreset(const std::string& name, LidarOptions* o) {
  LidarOptions p;
  if (name == "hdl64") {
    // Velodyne HDL-64E: 64 beams +2 to -24.8 deg, 0.1728 deg at 10 Hz, 120 m, < 2 cm.
  } else if (name == "vlp32") {
    // Velodyne VLP-32C: 32 beams +15 to -25 deg, 0.2 deg at 10 Hz, 200 m, 3 cm.
    p.beams = 32;
    p.elevation_max_deg = 15;
    p.elevation_min_deg = -25;
    p.azimuth_resolution_deg = 0.2;
    p.max_range_m = 200;
    p.min_range_m = 1.0;
    p.range_sigma_m = 0.03;
  } else {
    return false;
  }
  p.preset = name;
  p.scan_rate_hz = o->scan_rate_hz;  // how often scans are written is not the sensor's
  *o = p;
  return true;
}

namespace internal {
std::vector<std::pair<const char*, double*>> LidarFields(LidarOptions* o) {
  return {{"elevation_max_deg", &o->elevation_max_deg},
          {"elevation_min_deg", &o->elevation_min_deg},
          {"azimuth_resolution_deg", &o->azimuth_resolution_deg},
          {"max_range_m", &o->max_range_m},
          {"min_range_m", &o->min_range_m},
          {"range_sigma_m", &o->range_sigma_m},
          {"intensity_sigma", &o->intensity_sigma},
          {"dropout_probability", &o->dropout_probability},
          {"scan_rate_hz", &o->scan_rate_hz}};
}
}  // namespace internal

void ReadOptions(config::Section& section, LidarOptions* o) {
  if (section.Has("preset")) {
    std::string name;
    section.Get("preset", &name);
    section.Validate([&](std::string* e) {
      if (LidarPreset(name, o)) return true;
      *e = "preset: '" + name + "' is not a LiDAR preset (hdl64, vlp32)";
      return false;
    });
  }
  section.Get("beams", &o->beams);
  for (auto [key, value] : internal::LidarFields(o)) section.Get(key, value);
  section.Validate([&](std::string* e) { return o->IsValid(e); });
}

bool LoadLidarOptions(const std::string& arg, LidarOptions* options, std::string* error) {
  LidarOptions read = *options;
  if (LidarPreset(arg, &read)) {
    *options = read;
    return true;
  }
  std::error_code ec;
  if (!std::filesystem::is_regular_file(arg, ec)) {
    if (error) *error = fmt::format("--lidar {}: neither a preset (hdl64, vlp32) nor a readable file", arg);
    return false;
  }
  config::Section root;
  if (!config::Section::LoadFile(arg, &root, error)) return false;
  if (root.Has("lidar")) {
    config::Section block = root.Child("lidar");
    ReadOptions(block, &read);
  } else {
    ReadOptions(root, &read);
  }
  if (!root.Finish(error)) return false;
  *options = read;
  return true;
}

std::string LidarOptionsYaml(const LidarOptions& options, int indent) {
  LidarOptions copy = options;
  const std::string pad(static_cast<std::size_t>(indent), ' ');
  std::string out = fmt::format("{}preset: {}\n{}beams: {}\n", pad, copy.preset, pad, copy.beams);
  for (auto [key, value] : internal::LidarFields(&copy)) out += fmt::format("{}{}: {}\n", pad, key, *value);
  return out;
}

namespace internal {

// ---- geometry --------------------------------------------------------------------------------------
namespace {

double Cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b) { return a.x() * b.y() - a.y() * b.x(); }
Eigen::Vector2d Left(const Eigen::Vector2d& t) { return {-t.y(), t.x()}; }

/// Wraps an angle to [-pi, pi).
double Wrap(double a) {
  a = std::fmod(a + M_PI, 2 * M_PI);
  return a < 0 ? a + M_PI : a - M_PI;
}

}  // namespace

Prism Prism::Polygon(const std::vector<Eigen::Vector2d>& ccw, double bottom, double top) {
  Prism p;
  p.vertex_count = static_cast<int>(ccw.size());
  p.lo = p.hi = ccw.front();
  for (int i = 0; i < p.vertex_count; ++i) {
    p.v[static_cast<std::size_t>(i)] = ccw[static_cast<std::size_t>(i)];
    p.lo = p.lo.cwiseMin(ccw[static_cast<std::size_t>(i)]);
    p.hi = p.hi.cwiseMax(ccw[static_cast<std::size_t>(i)]);
  }
  p.anchor = ccw.front();
  p.bottom = bottom;
  p.top = top;
  return p;
}

Prism Prism::Disc(const Eigen::Vector2d& center, double radius, double bottom, double top) {
  Prism p;
  p.vertex_count = 0;
  p.center = p.anchor = center;
  p.radius = radius;
  p.lo = center - Eigen::Vector2d(radius, radius);
  p.hi = center + Eigen::Vector2d(radius, radius);
  p.bottom = bottom;
  p.top = top;
  return p;
}

bool IntersectPrism(const Prism& p, const Ray& ray, double r_max, double* r_in, double* r_out,
                    Eigen::Vector3d* normal) {
  const Eigen::Vector2d o = ray.origin.head<2>();
  double lo = 0, hi = r_max;
  int entry = -1;  // -1: the ray starts inside; >= 0: side (edge index; 0 for a disc); -2 top, -3 bottom
  if (p.vertex_count == 0) {
    const Eigen::Vector2d f = o - p.center;
    const double b = f.dot(ray.d), c = f.squaredNorm() - p.radius * p.radius;
    const double disc = b * b - c;
    if (disc <= 0) return false;
    const double s = std::sqrt(disc);
    if (-b - s > lo) lo = -b - s, entry = 0;
    hi = std::min(hi, -b + s);
  } else {
    for (int i = 0; i < p.vertex_count; ++i) {
      const Eigen::Vector2d& a = p.v[static_cast<std::size_t>(i)];
      const Eigen::Vector2d e = p.v[static_cast<std::size_t>((i + 1) % p.vertex_count)] - a;
      const double num = Cross(e, o - a), den = Cross(e, ray.d);
      if (std::abs(den) < 1e-15) {
        if (num < 0) return false;
        continue;
      }
      const double t = -num / den;
      if (den > 0) {
        if (t > lo) lo = t, entry = i;
      } else {
        hi = std::min(hi, t);
      }
      if (lo >= hi) return false;
    }
  }
  if (lo >= hi) return false;
  // Height: bottom(r) <= z(r) <= top(r), each side linear in r: a r <= b.
  const double z0 = ray.origin.z();
  const double top0 = p.top + p.top_gradient.dot(o - p.anchor), top1 = p.top_gradient.dot(ray.d);
  const double bot0 = p.bottom + p.bottom_gradient.dot(o - p.anchor), bot1 = p.bottom_gradient.dot(ray.d);
  auto limit = [&](double a, double b, int face) {
    if (a > 1e-12) {
      hi = std::min(hi, b / a);
    } else if (a < -1e-12) {
      if (b / a > lo) lo = b / a, entry = face;
    } else if (b < 0) {
      hi = -1;  // never within
    }
  };
  limit(ray.k - top1, top0 - z0, -2);
  limit(bot1 - ray.k, z0 - bot0, -3);
  if (lo >= hi) return false;
  *r_in = lo;
  *r_out = hi;
  if (normal) {
    if (entry == -2) {
      *normal = Eigen::Vector3d(-p.top_gradient.x(), -p.top_gradient.y(), 1).normalized();
    } else if (entry == -3) {
      *normal = Eigen::Vector3d(p.bottom_gradient.x(), p.bottom_gradient.y(), -1).normalized();
    } else if (entry >= 0 && p.vertex_count == 0) {
      const Eigen::Vector2d n = (o + lo * ray.d - p.center) / p.radius;
      *normal = {n.x(), n.y(), 0};
    } else if (entry >= 0) {
      const Eigen::Vector2d e = p.v[static_cast<std::size_t>((entry + 1) % p.vertex_count)] -
                                p.v[static_cast<std::size_t>(entry)];
      *normal = Eigen::Vector3d(e.y(), -e.x(), 0).normalized();
    } else {
      *normal = -Eigen::Vector3d(ray.d.x(), ray.d.y(), ray.k).normalized();
    }
  }
  return true;
}

// ---- the scene ----------------------------------------------------------------------------------------
namespace {
constexpr double kCell = 16.0;         // prism grid [m]
constexpr double kMarkingCell = 4.0;   // marking grid [m]
constexpr int kBins = 1440;            // azimuth bins of a scan's candidate lists (0.25 deg)
constexpr double kChordTolerance = 0.005;  // pavement pieces follow the curb polyline within this [m]
constexpr double kChordMaxLength = 6.0;
constexpr double kTerrainModelRange = 20.0;  // ground hits closer than this use the local model [m]

bool InsidePolygon(const std::vector<Eigen::Vector2d>& poly, const Eigen::Vector2d& p) {
  bool inside = false;
  for (std::size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++) {
    const Eigen::Vector2d& a = poly[i];
    const Eigen::Vector2d& b = poly[j];
    if ((a.y() > p.y()) != (b.y() > p.y()) &&
        p.x() < (b.x() - a.x()) * (p.y() - a.y()) / (b.y() - a.y()) + a.x())
      inside = !inside;
  }
  return inside;
}

/// Makes a polygon counter-clockwise.
std::vector<Eigen::Vector2d> Ccw(std::vector<Eigen::Vector2d> poly) {
  double area = 0;
  for (std::size_t i = 0; i < poly.size(); ++i) area += Cross(poly[i], poly[(i + 1) % poly.size()]);
  if (area < 0) std::reverse(poly.begin(), poly.end());
  return poly;
}
}  // namespace

struct LidarScene::Candidates {
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  // Terrain around the sensor, to second order: h0 + g.(p - o) + (p - o)^T diag(hxx, hyy) (p - o) / 2.
  double h0 = 0, hxx = 0, hyy = 0;
  Eigen::Vector2d g = Eigen::Vector2d::Zero();
  struct Item {
    float distance;    // from the sensor to the prism's bounding box
    float zmin, zmax;  // the prism's height range
    int prism;
    bool operator<(const Item& o) const { return distance < o.distance || (distance == o.distance && prism < o.prism); }
  };
  std::vector<int> start;   // kBins + 1 offsets into items
  std::vector<Item> items;  // per bin, nearest first
};

LidarScene::LidarScene(const World& world, const std::vector<ParkedCar>& cars, int session,
                       const LidarOptions& options)
    : world_(world), options_(options) {
  for (const Building& b : world.buildings) {
    if (!b.ExistsIn(session)) continue;  // demolished
    Prism p = Prism::Polygon({b.footprint.begin(), b.footprint.end()}, b.ground_z - 5, b.ground_z + b.height);
    p.reflectivity = kFacade;
    prisms_.push_back(p);
  }
  for (const SiteStructure& st : world.structures) {  // hoardings and site cabins
    if (!st.ExistsIn(session)) continue;
    Prism p = Prism::Polygon({st.footprint.begin(), st.footprint.end()}, st.ground_z - 0.5, st.ground_z + st.height);
    p.reflectivity = kFacade;
    prisms_.push_back(p);
  }
  for (const ParkedCar& c : cars) {
    const auto box = BoxCorners(c.center, c.yaw, c.length, c.width);
    Prism p = Prism::Polygon({box.begin(), box.end()}, c.ground_z - 0.5, c.ground_z + c.height);
    p.reflectivity = kCarPaint;
    prisms_.push_back(p);
  }
  for (const Pole& pole : world.poles) {
    Prism p = Prism::Disc(pole.base.head<2>(), pole.radius, pole.base.z() - 0.5, pole.base.z() + pole.height);
    p.reflectivity = pole.kind == "tree_trunk" ? kBark : kMetal;
    prisms_.push_back(p);
  }
  for (const Tree& t : world.trees) {
    Prism p = Prism::Disc(t.position, t.canopy_radius, t.ground_z + t.canopy_bottom, t.ground_z + t.canopy_top);
    p.reflectivity = kFoliage;
    p.porous = true;
    prisms_.push_back(p);
  }
  for (const Curb& c : world.curbs) {
    if (!c.ExistsIn(session) || c.points.size() < 2) continue;
    int side = c.trunk_side;  // trunk curbs: the pavement is on the curb's side of the trunk
    if (c.closed) {
      double area = 0;
      for (std::size_t i = 0; i < c.points.size(); ++i)
        area += Cross(c.points[i].head<2>(), c.points[(i + 1) % c.points.size()].head<2>());
      side = area > 0 ? 1 : -1;  // inside
    } else if (side == 0) {
      // Away from the nearest point of its road's centre line.
      const std::size_t m = c.points.size() / 2;
      const Eigen::Vector2d a = c.points[m - 1].head<2>(), b = c.points[m].head<2>();
      const Eigen::Vector2d mid = (a + b) / 2;
      Eigen::Vector2d nearest = mid;
      double best = 1e300;
      for (const Road& r : world.roads) {
        if (r.id != c.road) continue;
        for (const Eigen::Vector2d& q : r.centerline)
          if ((q - mid).squaredNorm() < best) best = (q - mid).squaredNorm(), nearest = q;
      }
      side = Cross(b - a, nearest - mid) > 0 ? -1 : 1;
    }
    AddPavement(c, side);
  }
  AddDriveways(session);
  for (const RoadMarking& m : world.markings) AddMarking(m);
  Index();
}

LidarScene::LidarScene(const World& world, std::vector<Prism> prisms, const LidarOptions& options)
    : world_(world), options_(options), prisms_(std::move(prisms)) {
  for (const RoadMarking& m : world.markings) AddMarking(m);
  Index();
}

void LidarScene::AddPavement(const Curb& curb, int side) {
  const Terrain& terrain = world_.terrain;
  std::vector<Eigen::Vector3d> pts = curb.points;
  if (curb.closed) pts.push_back(pts.front());
  // Chords that follow the polyline within kChordTolerance.
  std::vector<std::size_t> knots{0};
  for (std::size_t i = 0; i + 1 < pts.size();) {
    std::size_t j = i + 1;
    while (j + 1 < pts.size()) {
      const std::size_t next = j + 1;
      const Eigen::Vector2d a = pts[i].head<2>(), e = pts[next].head<2>() - a;
      if (e.norm() > kChordMaxLength) break;
      bool ok = true;
      for (std::size_t k = i + 1; k < next && ok; ++k)
        ok = std::abs(Cross(e.normalized(), pts[k].head<2>() - a)) <= kChordTolerance;
      if (!ok) break;
      j = next;
    }
    knots.push_back(j);
    i = j;
  }
  double flat = kBandFlat, ramp = kBandRamp;
  if (curb.closed) {
    // An island: paved (planted) to its centre.
    Eigen::Vector2d c = Eigen::Vector2d::Zero();
    for (const auto& p : curb.points) c += p.head<2>();
    c /= static_cast<double>(curb.points.size());
    flat = (curb.points.front().head<2>() - c).norm();
    ramp = 0;
    // Planted, ~1 m high (it hides the far side of its own curb, as in the curb detections).
    const double z = terrain.Height(c.x(), c.y());
    Prism p = Prism::Disc(c, flat - 0.3, z - 0.5, z + 1.0);
    p.reflectivity = kFoliage;
    p.porous = true;
    prisms_.push_back(p);
  }
  const double h = curb.height;
  auto band = [&](const std::vector<Eigen::Vector2d>& poly, const Eigen::Vector2d& anchor, double top,
                  const Eigen::Vector2d& gradient, float reflectivity) {
    AddBand(poly, anchor, top, gradient, reflectivity);
  };
  struct Piece {
    Eigen::Vector2d a, b, n;  // n: into the pavement
  };
  std::vector<Piece> pieces;
  for (std::size_t k = 0; k + 1 < knots.size(); ++k) {
    const Eigen::Vector2d a = pts[knots[k]].head<2>(), b = pts[knots[k + 1]].head<2>();
    if ((b - a).norm() < 1e-6) continue;
    const Eigen::Vector2d n = side * Left((b - a).normalized());
    const Eigen::Vector2d g = terrain.Gradient((a.x() + b.x()) / 2, (a.y() + b.y()) / 2);
    band({a, b, b + flat * n, a + flat * n}, a, h, g, kPavement);
    if (ramp > 0)
      band({a + flat * n, b + flat * n, b + (flat + ramp) * n, a + (flat + ramp) * n}, a + flat * n, h,
           g - (h / ramp) * n, kVerge);
    pieces.push_back({a, b, n});
  }
  // The wedges at the joints where the curb turns away from its pavement (elsewhere the pieces
  // overlap).
  const std::size_t joints = pieces.empty() ? 0 : pieces.size() - (curb.closed ? 0 : 1);
  for (std::size_t k = 0; k < joints; ++k) {
    const Eigen::Vector2d n1 = pieces[k].n, n2 = pieces[(k + 1) % pieces.size()].n;
    if (Cross(n1, n2) * side >= -1e-9) continue;
    const Eigen::Vector2d v = pieces[k].b;
    const Eigen::Vector2d g = terrain.Gradient(v.x(), v.y());
    band({v, v + flat * n1, v + flat * n2}, v, h, g, kPavement);
    if (ramp > 0) {
      const Eigen::Vector2d na = (n1 + n2).normalized();
      band({v + flat * n1, v + (flat + ramp) * n1, v + (flat + ramp) * n2, v + flat * n2}, v + flat * na, h,
           g - (h / ramp) * na, kVerge);
    }
  }
}

void LidarScene::AddBand(const std::vector<Eigen::Vector2d>& poly, const Eigen::Vector2d& anchor, double top,
                         const Eigen::Vector2d& gradient, float reflectivity) {
  const Terrain& terrain = world_.terrain;
  Prism p = Prism::Polygon(Ccw(poly), 0, 0);
  const double z = terrain.Height(anchor.x(), anchor.y());
  p.anchor = anchor;
  p.bottom = z - 1.0;
  p.bottom_gradient = terrain.Gradient(anchor.x(), anchor.y());
  p.top = z + top;
  p.top_gradient = gradient;
  p.reflectivity = reflectivity;
  prisms_.push_back(p);
}

void LidarScene::AddDriveways(int session) {
  // Trunk curbs of the session on each side in order along the trunk; a gap of at most 5 m
  // between two is a driveway (3.5 m): the pavement goes on behind it, its curb lowered to
  // kDrivewayLip and ramping up to the pavement over the first metre.
  const Terrain& terrain = world_.terrain;
  std::vector<const Curb*> trunk;
  for (const Curb& c : world_.curbs)
    if (c.trunk_side != 0 && c.ExistsIn(session) && c.points.size() >= 2) trunk.push_back(&c);
  std::sort(trunk.begin(), trunk.end(), [](const Curb* a, const Curb* b) {
    return a->trunk_side != b->trunk_side ? a->trunk_side > b->trunk_side : a->s_begin < b->s_begin;
  });
  for (std::size_t i = 0; i + 1 < trunk.size(); ++i) {
    const Curb& a = *trunk[i];
    const Curb& b = *trunk[i + 1];
    const double gap = b.s_begin - a.s_end;
    if (a.trunk_side != b.trunk_side || gap < 0.5 || gap > 5.0) continue;
    const Eigen::Vector2d p = a.points.back().head<2>(), q = b.points.front().head<2>();
    if ((q - p).norm() < 0.5 || (q - p).norm() > 6.0) continue;
    const Eigen::Vector2d n = a.trunk_side * Left((q - p).normalized());
    const Eigen::Vector2d g = terrain.Gradient((p.x() + q.x()) / 2, (p.y() + q.y()) / 2);
    const double h = std::min(a.height, b.height);
    AddBand({p, q, q + kDrivewayRamp * n, p + kDrivewayRamp * n}, p, kDrivewayLip,
            g + ((h - kDrivewayLip) / kDrivewayRamp) * n, kPavement);
    AddBand({p + kDrivewayRamp * n, q + kDrivewayRamp * n, q + kBandFlat * n, p + kBandFlat * n}, p, h, g,
            kPavement);
    AddBand({p + kBandFlat * n, q + kBandFlat * n, q + (kBandFlat + kBandRamp) * n, p + (kBandFlat + kBandRamp) * n},
            p + kBandFlat * n, h, g - (h / kBandRamp) * n, kVerge);
  }
}

void LidarScene::AddMarking(const RoadMarking& m) {
  auto add = [&](std::vector<Eigen::Vector2d> poly) {
    MarkingPiece piece;
    piece.lo = piece.hi = poly.front();
    for (const auto& q : poly) {
      piece.lo = piece.lo.cwiseMin(q);
      piece.hi = piece.hi.cwiseMax(q);
    }
    piece.polygon = std::move(poly);
    markings_.push_back(std::move(piece));
  };
  if (!m.polygon.empty()) {
    std::vector<Eigen::Vector2d> poly;
    for (const auto& q : m.polygon) poly.push_back(q.head<2>());
    add(poly);
    return;
  }
  for (std::size_t i = 0; i + 1 < m.polyline.size(); ++i) {
    const Eigen::Vector2d a = m.polyline[i].head<2>(), b = m.polyline[i + 1].head<2>();
    if ((b - a).norm() < 1e-9) continue;
    const Eigen::Vector2d n = Left((b - a).normalized()) * (m.width / 2);
    add({a - n, b - n, b + n, a + n});
  }
}

void LidarScene::Index() {
  Eigen::Vector2d lo(1e300, 1e300), hi(-1e300, -1e300);
  for (const Prism& p : prisms_) lo = lo.cwiseMin(p.lo), hi = hi.cwiseMax(p.hi);
  for (const MarkingPiece& m : markings_) lo = lo.cwiseMin(m.lo), hi = hi.cwiseMax(m.hi);
  if (lo.x() > hi.x()) lo = hi = Eigen::Vector2d::Zero();
  grid_origin_ = lo - Eigen::Vector2d(1, 1);
  grid_nx_ = static_cast<int>((hi.x() - grid_origin_.x()) / kCell) + 2;
  grid_ny_ = static_cast<int>((hi.y() - grid_origin_.y()) / kCell) + 2;
  grid_.assign(static_cast<std::size_t>(grid_nx_) * grid_ny_, {});
  auto cells = [&](const Eigen::Vector2d& a, const Eigen::Vector2d& b, double cell, int nx, int ny, auto f) {
    const int x0 = std::clamp(static_cast<int>((a.x() - grid_origin_.x()) / cell), 0, nx - 1);
    const int x1 = std::clamp(static_cast<int>((b.x() - grid_origin_.x()) / cell), 0, nx - 1);
    const int y0 = std::clamp(static_cast<int>((a.y() - grid_origin_.y()) / cell), 0, ny - 1);
    const int y1 = std::clamp(static_cast<int>((b.y() - grid_origin_.y()) / cell), 0, ny - 1);
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) f(static_cast<std::size_t>(y) * nx + x);
  };
  for (int i = 0; i < static_cast<int>(prisms_.size()); ++i)
    cells(prisms_[i].lo, prisms_[i].hi, kCell, grid_nx_, grid_ny_, [&](std::size_t c) { grid_[c].push_back(i); });
  const int mx = static_cast<int>(grid_nx_ * kCell / kMarkingCell) + 1;
  const int my = static_cast<int>(grid_ny_ * kCell / kMarkingCell) + 1;
  marking_grid_.assign(static_cast<std::size_t>(mx) * my, {});
  for (int i = 0; i < static_cast<int>(markings_.size()); ++i)
    cells(markings_[i].lo, markings_[i].hi, kMarkingCell, mx, my,
          [&](std::size_t c) { marking_grid_[c].push_back(i); });
}

float LidarScene::MarkingIntensity(const Eigen::Vector2d& p) const {
  const int mx = static_cast<int>(grid_nx_ * kCell / kMarkingCell) + 1;
  const int my = static_cast<int>(grid_ny_ * kCell / kMarkingCell) + 1;
  const int x = static_cast<int>((p.x() - grid_origin_.x()) / kMarkingCell);
  const int y = static_cast<int>((p.y() - grid_origin_.y()) / kMarkingCell);
  if (x < 0 || y < 0 || x >= mx || y >= my) return kAsphalt;
  for (int i : marking_grid_[static_cast<std::size_t>(y) * mx + x]) {
    const MarkingPiece& m = markings_[static_cast<std::size_t>(i)];
    if (p.x() < m.lo.x() || p.y() < m.lo.y() || p.x() > m.hi.x() || p.y() > m.hi.y()) continue;
    if (InsidePolygon(m.polygon, p)) return kPaint;
  }
  return kAsphalt;
}

void LidarScene::Gather(const Eigen::Vector3d& origin, Candidates* c) const {
  const Terrain& t = world_.terrain;
  c->origin = origin;
  const double x = origin.x(), y = origin.y();
  c->h0 = t.Height(x, y);
  c->g = t.Gradient(x, y);
  c->hxx = -t.a / (t.lx * t.lx) * std::sin(x / t.lx + t.px);
  c->hyy = -t.b / (t.ly * t.ly) * std::sin(y / t.ly + t.py);
  const double range = options_.max_range_m;
  const Eigen::Vector2d o = origin.head<2>();
  std::vector<int> near;
  {
    const int x0 = std::max(0, static_cast<int>((x - range - grid_origin_.x()) / kCell));
    const int x1 = std::min(grid_nx_ - 1, static_cast<int>((x + range - grid_origin_.x()) / kCell));
    const int y0 = std::max(0, static_cast<int>((y - range - grid_origin_.y()) / kCell));
    const int y1 = std::min(grid_ny_ - 1, static_cast<int>((y + range - grid_origin_.y()) / kCell));
    for (int gy = y0; gy <= y1; ++gy)
      for (int gx = x0; gx <= x1; ++gx) {
        const auto& cell = grid_[static_cast<std::size_t>(gy) * grid_nx_ + gx];
        near.insert(near.end(), cell.begin(), cell.end());
      }
    std::sort(near.begin(), near.end());
    near.erase(std::unique(near.begin(), near.end()), near.end());
  }
  // Each prism's azimuth interval as seen from the sensor, and its distance.
  struct Entry {
    Candidates::Item item;
    int first_bin, bins;
  };
  std::vector<Entry> entries;
  entries.reserve(near.size());
  const double bin_width = 2 * M_PI / kBins;
  for (int i : near) {
    const Prism& p = prisms_[static_cast<std::size_t>(i)];
    const Eigen::Vector2d d = (p.lo - o).cwiseMax(o - p.hi).cwiseMax(0.0);
    const double distance = d.norm();
    if (distance > range) continue;
    double a0 = -M_PI, a1 = M_PI;
    bool full = false;
    if (p.vertex_count == 0) {
      const double dist = (p.center - o).norm();
      if (dist <= p.radius + 1e-6) {
        full = true;
      } else {
        const double center = std::atan2(p.center.y() - o.y(), p.center.x() - o.x());
        const double half = std::asin(std::min(1.0, p.radius / dist));
        a0 = center - half, a1 = center + half;
      }
    } else {
      bool inside = true;
      for (int k = 0; k < p.vertex_count && inside; ++k)
        inside = Cross(p.v[static_cast<std::size_t>((k + 1) % p.vertex_count)] - p.v[static_cast<std::size_t>(k)],
                       o - p.v[static_cast<std::size_t>(k)]) >= -1e-9;
      if (inside) {
        full = true;
      } else {
        const double base = std::atan2(p.v[0].y() - o.y(), p.v[0].x() - o.x());
        double mn = 0, mx = 0;
        for (int k = 1; k < p.vertex_count; ++k) {
          const Eigen::Vector2d& q = p.v[static_cast<std::size_t>(k)];
          const double a = Wrap(std::atan2(q.y() - o.y(), q.x() - o.x()) - base);
          mn = std::min(mn, a), mx = std::max(mx, a);
        }
        a0 = base + mn, a1 = base + mx;
      }
    }
    int first = 0, bins = kBins;
    if (!full) {
      first = static_cast<int>(std::floor((a0 + M_PI) / bin_width));
      bins = std::min(kBins, static_cast<int>(std::floor((a1 + M_PI) / bin_width)) - first + 1);
    }
    // Height range: the planes' extremes over the footprint (at its vertices, or the disc's rim).
    double zmin = 1e300, zmax = -1e300;
    auto extend = [&](const Eigen::Vector2d& q) {
      zmin = std::min(zmin, p.bottom + p.bottom_gradient.dot(q - p.anchor));
      zmax = std::max(zmax, p.top + p.top_gradient.dot(q - p.anchor));
    };
    if (p.vertex_count == 0) {
      for (const Eigen::Vector2d& g : {p.bottom_gradient, p.top_gradient}) {
        const Eigen::Vector2d u = g.norm() > 0 ? Eigen::Vector2d(g.normalized()) : Eigen::Vector2d::UnitX();
        extend(p.center + p.radius * u);
        extend(p.center - p.radius * u);
      }
    } else {
      for (int k = 0; k < p.vertex_count; ++k) extend(p.v[static_cast<std::size_t>(k)]);
    }
    entries.push_back({{static_cast<float>(distance), static_cast<float>(zmin - 1e-3),
                        static_cast<float>(zmax + 1e-3), i},
                       first, bins});
  }
  // Candidate lists per bin (counting sort), each ordered by distance.
  c->start.assign(kBins + 1, 0);
  auto bin_of = [](int b) { return ((b % kBins) + kBins) % kBins; };
  for (const Entry& e : entries)
    for (int b = 0; b < e.bins; ++b) ++c->start[static_cast<std::size_t>(bin_of(e.first_bin + b)) + 1];
  for (int b = 0; b < kBins; ++b) c->start[static_cast<std::size_t>(b) + 1] += c->start[static_cast<std::size_t>(b)];
  c->items.resize(static_cast<std::size_t>(c->start[kBins]));
  std::vector<int> fill(c->start.begin(), c->start.end() - 1);
  for (const Entry& e : entries)
    for (int b = 0; b < e.bins; ++b)
      c->items[static_cast<std::size_t>(fill[static_cast<std::size_t>(bin_of(e.first_bin + b))]++)] = e.item;
  for (int b = 0; b < kBins; ++b)
    std::sort(c->items.begin() + c->start[static_cast<std::size_t>(b)],
              c->items.begin() + c->start[static_cast<std::size_t>(b) + 1]);
}

bool LidarScene::CastWith(const Candidates& c, const Ray& ray, Random* rng, double* r_hit,
                          float* intensity) const {
  const double slope = std::sqrt(1 + ray.k * ray.k);  // 3D length per horizontal metre
  double best = options_.max_range_m / slope;
  int hit = -2;  // -2 nothing, -1 terrain, else prism
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
  // 1. The terrain: the second-order model around the sensor, then Newton on the terrain.
  {
    const Terrain& t = world_.terrain;
    const double A = 0.5 * (c.hxx * ray.d.x() * ray.d.x() + c.hyy * ray.d.y() * ray.d.y());
    const Eigen::Vector2d o = ray.origin.head<2>();
    const double B = c.g.dot(ray.d) + (c.hxx * ray.d.x() * (o.x() - c.origin.x()) +
                                       c.hyy * ray.d.y() * (o.y() - c.origin.y())) - ray.k;
    const double C = c.h0 + c.g.dot(o - c.origin.head<2>()) - ray.origin.z();
    double r = -1;
    if (std::abs(A) < 1e-14) {
      if (B > 0) r = -C / B;
    } else {
      const double disc = B * B - 4 * A * C;
      if (disc >= 0) {
        const double q = -0.5 * (B + (B >= 0 ? 1 : -1) * std::sqrt(disc));
        const double r1 = q / A, r2 = std::abs(q) > 1e-300 ? C / q : -1;
        r = r1 > 0 && r2 > 0 ? std::min(r1, r2) : std::max(r1, r2);
      }
    }
    if (r > kTerrainModelRange && r < 1.2 * best + 1) {
      // Beyond kTerrainModelRange one Newton step on the exact terrain (the model is within
      // millimetres out to ~50 m, so this leaves micrometres).
      const Eigen::Vector2d p = o + r * ray.d;
      const double ux = p.x() / t.lx + t.px, uy = p.y() / t.ly + t.py;
      const double sx = std::sin(ux), cx = std::cos(ux), sy = std::sin(uy), cy = std::cos(uy);
      const Eigen::Vector2d slope_xy(t.a / t.lx * cx, t.b / t.ly * cy);
      const double g = ray.origin.z() + ray.k * r - (t.a * sx + t.b * sy);
      const double dg = ray.k - slope_xy.dot(ray.d);
      if (std::abs(dg) > 1e-12) r -= g / dg;
      if (r > 0 && r < best) {
        best = r, hit = -1;
        normal = Eigen::Vector3d(-slope_xy.x(), -slope_xy.y(), 1).normalized();
      }
    } else if (r > 0 && r < best) {
      // Closer, the second-order model itself (within 0.3 mm of the terrain at 20 m).
      best = r, hit = -1;
      const Eigen::Vector2d s = c.g + Eigen::Vector2d(c.hxx * r * ray.d.x(), c.hyy * r * ray.d.y());
      normal = Eigen::Vector3d(-s.x(), -s.y(), 1).normalized();
    }
  }
  // 2. The prisms of the ray's azimuth bin, nearest first.
  const double az = std::atan2(ray.d.y(), ray.d.x());
  const int bin = std::clamp(static_cast<int>((az + M_PI) / (2 * M_PI) * kBins), 0, kBins - 1);
  for (int k = c.start[static_cast<std::size_t>(bin)]; k < c.start[static_cast<std::size_t>(bin) + 1]; ++k) {
    const Candidates::Item& item = c.items[static_cast<std::size_t>(k)];
    if (item.distance >= best) break;
    // The ray's height between the prism's box and the best hit so far must meet its range.
    const double z_near = ray.origin.z() + ray.k * item.distance, z_far = ray.origin.z() + ray.k * best;
    if (std::min(z_near, z_far) > item.zmax || std::max(z_near, z_far) < item.zmin) continue;
    const int i = item.prism;
    const Prism& p = prisms_[static_cast<std::size_t>(i)];
    double r_in = 0, r_out = 0;
    Eigen::Vector3d n;
    if (!IntersectPrism(p, ray, best, &r_in, &r_out, &n)) continue;
    if (p.porous) {
      // Foliage: exponential depth into the canopy.
      const double u = rng ? rng->Uniform() : 0.0;
      const double r = r_in - kFoliageFreePath * std::log1p(-u) / slope;
      if (r >= r_out || r >= best) continue;
      best = r, hit = i;
      normal = -Eigen::Vector3d(ray.d.x(), ray.d.y(), ray.k) / slope;
    } else if (r_in < best) {
      best = r_in, hit = i, normal = n;
    }
  }
  if (hit == -2) return false;
  *r_hit = best;
  if (intensity) {
    const float rho = hit == -1 ? MarkingIntensity(ray.origin.head<2>() + best * ray.d)
                                : prisms_[static_cast<std::size_t>(hit)].reflectivity;
    const double cos_incidence = std::abs(normal.dot(Eigen::Vector3d(ray.d.x(), ray.d.y(), ray.k))) / slope;
    *intensity = static_cast<float>(rho * (0.75 + 0.25 * cos_incidence));
  }
  return true;
}

bool LidarScene::Cast(const Ray& ray, Random* rng, double* r, float* intensity) const {
  Candidates c;
  Gather(ray.origin, &c);
  return CastWith(c, ray, rng, r, intensity);
}

std::vector<LidarPoint> LidarScene::Scan(const Pose& T_ML, Random* rng) const {
  Candidates c;
  Gather(T_ML.translation(), &c);
  const Eigen::Matrix3d R = T_ML.rotation().toRotationMatrix();
  const int beams = options_.beams;
  const int steps = std::max(1, static_cast<int>(std::lround(360.0 / options_.azimuth_resolution_deg)));
  std::vector<double> cos_az(static_cast<std::size_t>(steps)), sin_az(static_cast<std::size_t>(steps));
  for (int j = 0; j < steps; ++j) {
    cos_az[static_cast<std::size_t>(j)] = std::cos(2 * M_PI * j / steps);
    sin_az[static_cast<std::size_t>(j)] = std::sin(2 * M_PI * j / steps);
  }
  std::vector<LidarPoint> out;
  out.reserve(static_cast<std::size_t>(beams) * steps);
  Ray ray;
  ray.origin = T_ML.translation();
  for (int b = 0; b < beams; ++b) {
    const double e = (options_.elevation_max_deg -
                      (beams > 1 ? (options_.elevation_max_deg - options_.elevation_min_deg) * b / (beams - 1) : 0.0)) *
                     M_PI / 180.0;
    const double ce = std::cos(e), se = std::sin(e);
    for (int j = 0; j < steps; ++j) {
      const Eigen::Vector3d dir_L(ce * cos_az[static_cast<std::size_t>(j)], ce * sin_az[static_cast<std::size_t>(j)], se);
      const Eigen::Vector3d dir_M = R * dir_L;
      const double horizontal = std::sqrt(dir_M.x() * dir_M.x() + dir_M.y() * dir_M.y());
      if (horizontal < 1e-9) continue;
      ray.d = dir_M.head<2>() / horizontal;
      ray.k = dir_M.z() / horizontal;
      double r = 0;
      float intensity = 0;
      if (!CastWith(c, ray, rng, &r, &intensity)) continue;
      double range = r / horizontal;
      if (range < options_.min_range_m) continue;
      if (options_.dropout_probability > 0 && rng->Chance(options_.dropout_probability)) continue;
      range += rng->Normal(options_.range_sigma_m);
      intensity = static_cast<float>(std::clamp(intensity + rng->Normal(options_.intensity_sigma), 0.0, 1.0));
      const Eigen::Vector3d p = range * dir_L;
      out.push_back({static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()), intensity});
    }
  }
  return out;
}

}  // namespace internal
}  // namespace mozard::sim
