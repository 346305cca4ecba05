// The city generator: trunk road (serpentine rows joined by U-turns), zones, roundabout, side
// streets, curbs with gaps and construction changes, buildings with facade landmarks, trees,
// poles and markings. See docs/simulation.md for the layout rules.
#include <algorithm>
#include <cassert>
#include <cmath>

#include "geometry.h"
#include "internal.h"
#include "mozard/sim/world.h"
#include "random.h"

namespace mozard::sim {

const char* ToString(ZoneType type) {
  switch (type) {
    case ZoneType::kCity: return "city";
    case ZoneType::kCityOneSide: return "city_one_side";
    case ZoneType::kPark: return "park";
    case ZoneType::kField: return "field";
    case ZoneType::kBare: return "bare";
  }
  return "?";
}

const char* ToString(LandmarkKind kind) {
  switch (kind) {
    case LandmarkKind::kStructural: return "structural";
    case LandmarkKind::kIllumination: return "illumination";
    case LandmarkKind::kSeasonal: return "seasonal";
  }
  return "?";
}

double Terrain::Height(double x, double y) const {
  return a * std::sin(x / lx + px) + b * std::sin(y / ly + py);
}

Eigen::Vector2d Terrain::Gradient(double x, double y) const {
  return {a / lx * std::cos(x / lx + px), b / ly * std::cos(y / ly + py)};
}

void Trunk::At(double at, Eigen::Vector2d* position, Eigen::Vector2d* tangent) const {
  assert(points.size() >= 2);
  at = std::clamp(at, 0.0, length());
  auto it = std::upper_bound(s.begin(), s.end(), at);
  std::size_t i = it == s.begin() ? 0 : static_cast<std::size_t>(it - s.begin()) - 1;
  i = std::min(i, points.size() - 2);
  const double f = (at - s[i]) / std::max(1e-12, s[i + 1] - s[i]);
  if (position) *position = points[i] + f * (points[i + 1] - points[i]);
  if (tangent) {
    // Central difference over +-1.5 m gives a smooth tangent.
    const std::size_t a = i >= 3 ? i - 3 : 0;
    const std::size_t b = std::min(points.size() - 1, i + 4);
    *tangent = (points[b] - points[a]).normalized();
  }
}

ZoneType World::ZoneAt(double s) const {
  for (const Zone& z : zones)
    if (s >= z.s_begin && s < z.s_end) return z.type;
  return zones.empty() ? ZoneType::kField : zones.back().type;
}

namespace internal {
namespace {

Eigen::Vector2d LeftNormal(const Eigen::Vector2d& t) { return {-t.y(), t.x()}; }

/// Resamples a polyline at a fixed arc-length spacing.
std::vector<Eigen::Vector2d> Resample(const std::vector<Eigen::Vector2d>& in, double step) {
  std::vector<Eigen::Vector2d> out;
  if (in.empty()) return out;
  out.push_back(in.front());
  double carry = 0;
  for (std::size_t i = 0; i + 1 < in.size(); ++i) {
    const Eigen::Vector2d d = in[i + 1] - in[i];
    const double len = d.norm();
    double at = step - carry;
    while (at <= len) {
      out.push_back(in[i] + d * (at / len));
      at += step;
    }
    carry = len - (at - step);
  }
  if ((out.back() - in.back()).norm() > 1e-6) out.push_back(in.back());
  return out;
}

struct Interval {
  double s0, s1;
};

/// Removes [g0, g1] from a set of intervals.
void Subtract(std::vector<Interval>* set, double g0, double g1) {
  std::vector<Interval> out;
  for (const Interval& iv : *set) {
    if (g1 <= iv.s0 || g0 >= iv.s1) {
      out.push_back(iv);
      continue;
    }
    if (g0 > iv.s0) out.push_back({iv.s0, g0});
    if (g1 < iv.s1) out.push_back({g1, iv.s1});
  }
  *set = out;
}

class WorldBuilder {
 public:
  WorldBuilder(std::uint64_t seed, double km, int sessions)
      : km_(km), sessions_(sessions), rng_(seed, kWorldStream), lm_rng_(seed, kLandmarkStream),
        furniture_rng_(seed, kFurnitureStream), site_rng_(seed, kSiteStream) {
    world_.seed = seed;
  }

  World Build() {
    world_.geo_reference = {52.4227, 10.7865, 60.0};  // Wolfsburg, home of UP-Drive
    world_.terrain.px = rng_.Uniform(0, 2 * M_PI);
    world_.terrain.py = rng_.Uniform(0, 2 * M_PI);
    BuildTrunk();
    BuildZones();
    BuildIntersections();
    BuildTrunkCurbs();
    BuildSideStreetsAndRoundabout();
    BuildRoadIndex();
    BuildBuildings();
    BuildTrees();
    BuildPolesAndMarkings();
    BuildStreetFurniture();
    BuildSites();
    return std::move(world_);
  }

 private:
  // ---- trunk ---------------------------------------------------------------------------------
  void BuildTrunk() {
    const double target = km_ * 1000.0;
    const double turn_radius = kRowSpacing / 2;
    const double turn_length = M_PI * turn_radius;
    const int rows = std::max(1, static_cast<int>(std::lround((target + turn_length) /
                                                              (600.0 + turn_length))));
    rows_ = rows;
    roundabout_row_ = (rows - 1) / 2;
    std::vector<double> amplitude(rows), waves(rows);
    for (int r = 0; r < rows; ++r) {
      amplitude[r] = rng_.Uniform(4, 10);
      waves[r] = 1 + rng_.Index(3);
    }
    if (rows == 1) waves[0] = 2;  // the roundabout at mid-row sits on a zero crossing
    double row_length = std::max(200.0, (target - (rows - 1) * turn_length) / rows);
    for (int iteration = 0; iteration < 3; ++iteration) {
      std::vector<Eigen::Vector2d> pts;
      std::vector<std::pair<std::size_t, std::size_t>> row_points;
      for (int r = 0; r < rows; ++r) {
        const bool forward = r % 2 == 0;
        row_points.push_back({pts.size(), 0});
        const int n = static_cast<int>(row_length / 0.25);
        const bool straight = rows > 1 && r == roundabout_row_;
        for (int i = 0; i <= n; ++i) {
          const double x = forward ? row_length * i / n : row_length * (n - i) / n;
          const double y = r * kRowSpacing +
                           (straight ? 0.0 : amplitude[r] * std::sin(waves[r] * M_PI * x / row_length));
          pts.emplace_back(x, y);
        }
        row_points.back().second = pts.size() - 1;
        if (r + 1 < rows) {
          const Eigen::Vector2d c(forward ? row_length : 0.0, r * kRowSpacing + turn_radius);
          const int m = static_cast<int>(turn_length / 0.25);
          for (int i = 1; i < m; ++i) {
            const double f = static_cast<double>(i) / m;
            const double ang = forward ? -M_PI / 2 + M_PI * f : 3 * M_PI / 2 - M_PI * f;
            pts.push_back(c + turn_radius * Eigen::Vector2d(std::cos(ang), std::sin(ang)));
          }
        }
      }
      std::vector<double> cumulative(pts.size(), 0.0);
      for (std::size_t i = 1; i < pts.size(); ++i)
        cumulative[i] = cumulative[i - 1] + (pts[i] - pts[i - 1]).norm();
      row_ranges_.clear();
      for (const auto& [first, last] : row_points)
        row_ranges_.push_back({cumulative[first], cumulative[last]});
      world_.trunk.points = Resample(pts, 0.5);
      world_.trunk.s.resize(world_.trunk.points.size());
      world_.trunk.s[0] = 0;
      for (std::size_t i = 1; i < world_.trunk.points.size(); ++i)
        world_.trunk.s[i] = world_.trunk.s[i - 1] +
                            (world_.trunk.points[i] - world_.trunk.points[i - 1]).norm();
      const double excess = world_.trunk.length() - target;
      if (std::abs(excess) < 1.0 || row_length <= 200.0) break;
      row_length = std::max(200.0, row_length - excess / rows);
    }
    row_length_ = row_length;
    Road trunk;
    trunk.id = 0;
    trunk.kind = "trunk";
    trunk.centerline = world_.trunk.points;
    trunk.half_width = kTrunkHalfWidth;
    world_.roads.push_back(trunk);

    // Roundabout: on the straight middle row, as close to half the trunk as possible.
    const auto [row_start, row_end] = row_ranges_[roundabout_row_];
    double s_rb = std::clamp(world_.trunk.length() / 2, row_start + 80, row_end - 80);
    if (rows == 1) s_rb = (row_start + row_end) / 2;
    Roundabout& rb = world_.roundabout;
    rb.s = s_rb;
    world_.trunk.At(s_rb, &rb.center, &rb.axis);
  }

  // ---- zones -----------------------------------------------------------------------------------
  void BuildZones() {
    const double length = world_.trunk.length();
    double s = 0;
    ZoneType previous = ZoneType::kCity;
    world_.zones.push_back({0, std::min(length, 200.0), ZoneType::kCity, 0});
    s = world_.zones.back().s_end;
    // Zone types come from a shuffled bag, so every ~1.8 km of trunk has each kind: five city
    // zones, one city-one-side, one park, one field, one bare stretch.
    std::vector<ZoneType> bag;
    while (s < length) {
      if (bag.empty()) {
        bag = {ZoneType::kCity, ZoneType::kCity, ZoneType::kCity, ZoneType::kCity, ZoneType::kCity,
               ZoneType::kCityOneSide, ZoneType::kPark, ZoneType::kField, ZoneType::kBare};
        for (int i = static_cast<int>(bag.size()) - 1; i > 0; --i) std::swap(bag[i], bag[rng_.Index(i + 1)]);
        if (bag.back() == ZoneType::kBare && previous == ZoneType::kBare) std::swap(bag.back(), bag.front());
      }
      const ZoneType type = bag.back();
      bag.pop_back();
      const double len = type == ZoneType::kBare ? 35.0 : rng_.Uniform(120, 320);
      Zone z{s, std::min(length, s + len), type, rng_.Chance(0.5) ? 1 : -1};
      world_.zones.push_back(z);
      previous = type;
      s = z.s_end;
    }
    // Both routes start in the city (initialization with buildings around); the roundabout is in
    // the city; no bare stretch at the roundabout.
    ForceZone(0, 200, ZoneType::kCity);
    ForceZone(length - 150, length, ZoneType::kCity);
    ForceZone(world_.roundabout.s - 70, world_.roundabout.s + 70, ZoneType::kCity);
  }

  void ForceZone(double s0, double s1, ZoneType type) {
    std::vector<Zone> out;
    for (const Zone& z : world_.zones) {
      if (z.s_end <= s0 || z.s_begin >= s1) {
        out.push_back(z);
        continue;
      }
      if (z.s_begin < s0) out.push_back({z.s_begin, s0, z.type, z.building_side});
      if (z.s_end > s1) out.push_back({s1, z.s_end, z.type, z.building_side});
    }
    out.push_back({std::max(0.0, s0), std::min(world_.trunk.length(), s1), type, 1});
    std::sort(out.begin(), out.end(), [](const Zone& a, const Zone& b) { return a.s_begin < b.s_begin; });
    // Drop slivers by merging them into the previous zone.
    std::vector<Zone> merged;
    for (const Zone& z : out) {
      if (!merged.empty() && z.s_end - z.s_begin < 20 && z.type != ZoneType::kBare) {
        merged.back().s_end = z.s_end;
      } else {
        merged.push_back(z);
      }
    }
    world_.zones = merged;
  }

  bool OnRow(double s, double margin) const {
    for (const auto& [start, end] : row_ranges_)
      if (s > start + margin && s < end - margin) return true;
    return false;
  }

  // ---- intersections -------------------------------------------------------------------------
  void BuildIntersections() {
    const double length = world_.trunk.length();
    double s = 90;
    while (s < length - 90) {
      if (OnRow(s, 40) && std::abs(s - world_.roundabout.s) > 80 &&
          world_.ZoneAt(s) != ZoneType::kBare) {
        const bool both = rng_.Chance(0.3);
        const int side = rng_.Chance(0.5) ? 1 : -1;
        world_.intersections.push_back({s, side, -1});
        if (both) world_.intersections.push_back({s, -side, -1});
        s += rng_.Uniform(150, 260);
      } else {
        s += 20;
      }
    }
  }

  // ---- curbs ---------------------------------------------------------------------------------
  Curb MakeTrunkCurb(int side, double s0, double s1, double offset) {
    Curb c;
    c.id = static_cast<int>(world_.curbs.size());
    c.road = 0;
    c.height = rng_.Uniform(0.10, 0.15);
    c.trunk_side = side;
    c.s_begin = s0;
    c.s_end = s1;
    const int n = std::max(1, static_cast<int>(std::ceil((s1 - s0) / 0.5)));
    for (int i = 0; i <= n; ++i) {
      const double s = s0 + (s1 - s0) * i / n;
      Eigen::Vector2d p, t;
      world_.trunk.At(s, &p, &t);
      const Eigen::Vector2d q = p + side * offset * LeftNormal(t);
      c.points.emplace_back(q.x(), q.y(), world_.terrain.Height(q.x(), q.y()));
    }
    return c;
  }

  void BuildTrunkCurbs() {
    const double length = world_.trunk.length();
    for (int side : {1, -1}) {
      std::vector<Interval> set{{0, length}};
      for (const Zone& z : world_.zones)
        if (z.type == ZoneType::kBare) Subtract(&set, z.s_begin, z.s_end);
      for (const Intersection& in : world_.intersections)
        if (in.side == side)
          Subtract(&set, in.s - kSideHalfWidth - kCornerRadius, in.s + kSideHalfWidth + kCornerRadius);
      const double cut = std::sqrt(std::pow(world_.roundabout.outer_radius, 2) -
                                   kTrunkHalfWidth * kTrunkHalfWidth);
      Subtract(&set, world_.roundabout.s - cut, world_.roundabout.s + cut);
      // Driveways: 3.5 m gaps.
      double s = rng_.Uniform(10, 40);
      while (s < length) {
        const ZoneType zt = world_.ZoneAt(s);
        const bool city = zt == ZoneType::kCity || zt == ZoneType::kCityOneSide;
        if (city || zt == ZoneType::kPark) {
          Subtract(&set, s, s + 3.5);
          s += city ? rng_.Uniform(25, 70) : rng_.Uniform(80, 200);
        } else {
          s += 20;
        }
      }
      for (const Interval& iv : set) {
        if (iv.s1 - iv.s0 < 1.0) continue;
        pieces_.push_back({side, iv.s0, iv.s1});
      }
    }
    std::sort(pieces_.begin(), pieces_.end(), [](const Piece& a, const Piece& b) {
      return a.s0 != b.s0 ? a.s0 < b.s0 : a.side > b.side;
    });

    // Construction changes: a stretch of curb removed, or moved outwards (road widening).
    std::vector<std::pair<Piece, Interval>> changes;  // piece split at the interval
    const int n_changes = sessions_ >= 2 ? std::max(1, static_cast<int>(std::lround(km_ / 1.5))) : 0;
    std::vector<int> changed;
    for (int k = 0, attempts = 0; k < n_changes && attempts < 200; ++attempts) {
      const int i = rng_.Index(static_cast<int>(pieces_.size()));
      if (std::find(changed.begin(), changed.end(), i) != changed.end()) continue;
      const Piece& p = pieces_[i];
      const double len = rng_.Uniform(30, 50);
      if (p.s1 - p.s0 < len + 30) continue;
      const double c0 = rng_.Uniform(p.s0 + 15, p.s1 - 15 - len);
      changed.push_back(i);
      change_at_.push_back({i, c0, c0 + len, 2 + rng_.Index(sessions_ - 1),
                            k % 2 == 0 ? std::string("removed") : std::string("moved"),
                            rng_.Uniform(1.0, 2.0)});
      ++k;
    }
    for (int i = 0; i < static_cast<int>(pieces_.size()); ++i) {
      const Piece& p = pieces_[i];
      auto it = std::find_if(change_at_.begin(), change_at_.end(),
                             [i](const Change& c) { return c.piece == i; });
      if (it == change_at_.end()) {
        world_.curbs.push_back(MakeTrunkCurb(p.side, p.s0, p.s1, kTrunkHalfWidth));
        continue;
      }
      world_.curbs.push_back(MakeTrunkCurb(p.side, p.s0, it->c0, kTrunkHalfWidth));
      Curb old = MakeTrunkCurb(p.side, it->c0, it->c1, kTrunkHalfWidth);
      old.last_session = it->session - 1;
      world_.curbs.push_back(old);
      ConstructionChange change;
      change.session = it->session;
      change.kind = it->kind;
      change.removed_curb = old.id;
      Eigen::Vector2d where;
      world_.trunk.At((it->c0 + it->c1) / 2, &where, nullptr);
      change.location = where;
      if (it->kind == "moved") {
        Curb moved = MakeTrunkCurb(p.side, it->c0, it->c1, kTrunkHalfWidth + it->shift);
        moved.first_session = it->session;
        world_.curbs.push_back(moved);
        change.added_curb = moved.id;
      }
      world_.changes.push_back(change);
      world_.curbs.push_back(MakeTrunkCurb(p.side, it->c1, p.s1, kTrunkHalfWidth));
    }
  }

  Curb NewCurb(int road) {
    Curb c;
    c.id = static_cast<int>(world_.curbs.size());
    c.road = road;
    c.height = rng_.Uniform(0.10, 0.15);
    return c;
  }

  void AddPoint(Curb* c, const Eigen::Vector2d& q) {
    c->points.emplace_back(q.x(), q.y(), world_.terrain.Height(q.x(), q.y()));
  }

  void BuildSideStreetsAndRoundabout() {
    const double stub = 45;
    for (Intersection& in : world_.intersections) {
      Eigen::Vector2d p, t;
      world_.trunk.At(in.s, &p, &t);
      const Eigen::Vector2d a = in.side * LeftNormal(t);
      Road road;
      road.id = static_cast<int>(world_.roads.size());
      road.kind = "side_street";
      road.half_width = kSideHalfWidth;
      for (double d = kTrunkHalfWidth; d <= stub + 1e-9; d += 0.5) road.centerline.push_back(p + d * a);
      in.road = road.id;
      world_.roads.push_back(road);
      for (int sign : {1, -1}) {
        Curb c = NewCurb(road.id);
        const Eigen::Vector2d center =
            p + a * (kTrunkHalfWidth + kCornerRadius) + sign * t * (kSideHalfWidth + kCornerRadius);
        for (int k = 0; k <= 16; ++k) {
          const double phi = M_PI / 2 * k / 16;
          AddPoint(&c, center + kCornerRadius * (-a * std::cos(phi) - sign * t * std::sin(phi)));
        }
        const Eigen::Vector2d start = p + a * (kTrunkHalfWidth + kCornerRadius) + sign * t * kSideHalfWidth;
        const double len = stub - kTrunkHalfWidth - kCornerRadius;
        for (double d = 0.5; d <= len + 1e-9; d += 0.5) AddPoint(&c, start + a * d);
        world_.curbs.push_back(c);
      }
    }
    // Roundabout: island, outer ring with four arm gaps, north/south stubs.
    Roundabout& rb = world_.roundabout;
    const Eigen::Vector2d ax = rb.axis, ay = LeftNormal(rb.axis);
    auto local = [&](double x, double y) -> Eigen::Vector2d { return rb.center + x * ax + y * ay; };
    {
      Curb island = NewCurb(-1);
      island.closed = true;
      const int n = static_cast<int>(2 * M_PI * rb.island_radius / 0.5);
      for (int k = 0; k < n; ++k) {
        const double phi = 2 * M_PI * k / n;
        AddPoint(&island, local(rb.island_radius * std::cos(phi), rb.island_radius * std::sin(phi)));
      }
      world_.curbs.push_back(island);
    }
    Road ring;
    ring.id = static_cast<int>(world_.roads.size());
    ring.kind = "roundabout_ring";
    ring.half_width = (rb.outer_radius - rb.island_radius) / 2;
    for (int k = 0; k <= 200; ++k) {
      const double phi = 2 * M_PI * k / 200;
      ring.centerline.push_back(local(rb.lane_radius * std::cos(phi), rb.lane_radius * std::sin(phi)));
    }
    world_.roads.push_back(ring);
    const double trunk_gap = std::asin(kTrunkHalfWidth / rb.outer_radius);
    const double side_gap = std::asin(kSideHalfWidth / rb.outer_radius);
    for (int q = 0; q < 4; ++q) {
      // Arc from arm q to arm q+1 (arms at 0, 90, 180, 270 degrees; even arms are the trunk).
      const double from = q * M_PI / 2 + (q % 2 == 0 ? trunk_gap : side_gap);
      const double to = (q + 1) * M_PI / 2 - (q % 2 == 0 ? side_gap : trunk_gap);
      Curb c = NewCurb(ring.id);
      const int n = std::max(2, static_cast<int>((to - from) * rb.outer_radius / 0.5));
      for (int k = 0; k <= n; ++k) {
        const double phi = from + (to - from) * k / n;
        AddPoint(&c, local(rb.outer_radius * std::cos(phi), rb.outer_radius * std::sin(phi)));
      }
      world_.curbs.push_back(c);
    }
    const double r0 = std::sqrt(rb.outer_radius * rb.outer_radius - kSideHalfWidth * kSideHalfWidth);
    for (int arm : {1, -1}) {
      Road road;
      road.id = static_cast<int>(world_.roads.size());
      road.kind = "side_street";
      road.half_width = kSideHalfWidth;
      for (double d = rb.outer_radius; d <= 45; d += 0.5) road.centerline.push_back(local(0, arm * d));
      world_.roads.push_back(road);
      for (int sign : {1, -1}) {
        Curb c = NewCurb(road.id);
        for (double d = r0; d <= 45 + 1e-9; d += 0.5) AddPoint(&c, local(sign * kSideHalfWidth, arm * d));
        world_.curbs.push_back(c);
      }
    }
  }

  // ---- spatial index of road centrelines (for placing buildings and trees) ----------------------
  void BuildRoadIndex() {
    for (const Road& road : world_.roads)
      for (const Eigen::Vector2d& p : road.centerline) {
        road_index_.Insert(static_cast<int>(road_points_.size()), p);
        road_points_.push_back({p, road.half_width});
      }
    // The roundabout disc.
    road_points_.push_back({world_.roundabout.center, world_.roundabout.outer_radius});
    road_index_.Insert(static_cast<int>(road_points_.size()) - 1,
                       world_.roundabout.center - Eigen::Vector2d(20, 20),
                       world_.roundabout.center + Eigen::Vector2d(20, 20));
  }

  /// True when p is farther than half width + clearance from every road.
  bool ClearOfRoads(const Eigen::Vector2d& p, double clearance) const {
    std::vector<int> near;
    const Eigen::Vector2d r(clearance + 20, clearance + 20);
    road_index_.Query(p - r, p + r, &near);
    for (int i : near) {
      const auto& [q, hw] = road_points_[i];
      if ((p - q).norm() < hw + clearance) return false;
    }
    return true;
  }

  bool QuadClearOfRoads(const std::array<Eigen::Vector2d, 4>& quad, double clearance) const {
    for (int i = 0; i < 4; ++i) {
      const Eigen::Vector2d a = quad[i], b = quad[(i + 1) % 4];
      const int n = std::max(1, static_cast<int>((b - a).norm() / 1.0));
      for (int k = 0; k <= n; ++k)
        if (!ClearOfRoads(a + (b - a) * k / n, clearance)) return false;
    }
    return true;
  }

  // ---- buildings and landmarks ---------------------------------------------------------------
  void BuildBuildings() {
    for (const Zone& z : world_.zones) {
      if (z.type != ZoneType::kCity && z.type != ZoneType::kCityOneSide) continue;
      for (int side : {1, -1}) {
        if (z.type == ZoneType::kCityOneSide && side != z.building_side) continue;
        double s = z.s_begin + rng_.Uniform(0, 4);
        while (s < z.s_end - 8) {
          const double width = std::min(rng_.Uniform(10, 30), z.s_end - s);
          TryBuilding(side, s + width / 2, width);
          s += width + (rng_.Chance(0.15) ? rng_.Uniform(8, 16) : rng_.Uniform(0.5, 6));
        }
      }
    }
  }

  void TryBuilding(int side, double s_center, double width) {
    Eigen::Vector2d p, t;
    world_.trunk.At(s_center, &p, &t);
    const Eigen::Vector2d n = side * LeftNormal(t);
    const double facade = kTrunkHalfWidth + 3.0 + rng_.Uniform(0, 2);
    const double depth = rng_.Uniform(10, 20);
    const double height = rng_.Uniform(8, 25);
    const Eigen::Vector2d f0 = p + n * facade - t * width / 2, f1 = p + n * facade + t * width / 2;
    const Eigen::Vector2d b0 = f0 + n * depth, b1 = f1 + n * depth;
    Building b;
    b.id = static_cast<int>(world_.buildings.size());
    b.footprint = side > 0 ? std::array<Eigen::Vector2d, 4>{f0, f1, b1, b0}
                           : std::array<Eigen::Vector2d, 4>{f1, f0, b0, b1};
    const Eigen::Vector2d center = (f0 + b1) / 2;
    b.ground_z = world_.terrain.Height(center.x(), center.y());
    b.height = height;
    if (!QuadClearOfRoads(b.footprint, 2.5)) return;
    std::vector<int> near;
    building_index_.Query(center - Eigen::Vector2d(60, 60), center + Eigen::Vector2d(60, 60), &near);
    for (int i : near)
      if (internal::QuadsOverlap(b.footprint, world_.buildings[i].footprint, 0.5)) return;
    Eigen::Vector2d lo = b.footprint[0], hi = b.footprint[0];
    for (const auto& c : b.footprint) {
      lo = lo.cwiseMin(c);
      hi = hi.cwiseMax(c);
    }
    building_index_.Insert(b.id, lo, hi);
    world_.buildings.push_back(b);
    AddLandmarks(world_.buildings.back());
  }

  void AddLandmarks(const Building& b) {
    const Eigen::Vector2d a = b.footprint[0], c = b.footprint[1];
    const Eigen::Vector2d e = (c - a).normalized();
    const Eigen::Vector2d out(e.y(), -e.x());  // right of a CCW edge is outside
    const double width = (c - a).norm();
    const int count = lm_rng_.Poisson(1.2 * width);
    for (int k = 0; k < count; ++k) {
      Landmark lm;
      lm.id = LandmarkId(static_cast<std::int64_t>(world_.landmarks.size()));
      const Eigen::Vector2d q = a + e * lm_rng_.Uniform(0.3, width - 0.3) + out * 0.05;
      const double h = lm_rng_.Uniform(0.6, std::min(b.height - 0.5, 14.0));
      lm.position = {q.x(), q.y(), world_.terrain.Height(q.x(), q.y()) + h};
      lm.normal = {out.x(), out.y(), 0};
      for (auto& byte : lm.descriptor) byte = static_cast<std::uint8_t>(lm_rng_.Bits() & 0xff);
      const double u = lm_rng_.Uniform();
      lm.kind = u < 0.35 ? LandmarkKind::kStructural
                : u < 0.75 ? LandmarkKind::kIllumination
                           : LandmarkKind::kSeasonal;
      lm.preferred_weather = lm_rng_.Index(3);
      lm.preferred_season = lm_rng_.Index(4);
      lm.angle_deg = static_cast<float>(lm_rng_.Uniform(0, 360));
      lm.building = b.id;
      world_.landmarks.push_back(lm);
    }
  }

  // ---- trees -----------------------------------------------------------------------------------
  bool InsideBuilding(const Eigen::Vector2d& p, double margin) const {
    std::vector<int> near;
    building_index_.Query(p - Eigen::Vector2d(margin, margin), p + Eigen::Vector2d(margin, margin), &near);
    for (int i : near) {
      const auto& fp = world_.buildings[i].footprint;
      bool inside = true;
      for (int k = 0; k < 4 && inside; ++k) {
        const Eigen::Vector2d e = fp[(k + 1) % 4] - fp[k];
        const Eigen::Vector2d d = p - fp[k];
        inside = e.x() * d.y() - e.y() * d.x() > -margin * e.norm();
      }
      if (inside) return true;
    }
    return false;
  }

  void AddTree(const Eigen::Vector2d& p, double canopy_radius, double bottom, double top) {
    Tree tree;
    tree.position = p;
    tree.ground_z = world_.terrain.Height(p.x(), p.y());
    tree.canopy_radius = canopy_radius;
    tree.canopy_bottom = bottom;
    tree.canopy_top = top;
    tree.trunk_radius = rng_.Uniform(0.15, 0.3);
    world_.trees.push_back(tree);
  }

  void BuildTrees() {
    for (const Zone& z : world_.zones) {
      const bool park = z.type == ZoneType::kPark;
      const bool city = z.type == ZoneType::kCity || z.type == ZoneType::kCityOneSide;
      if (!park && !city) continue;
      for (int side : {1, -1}) {
        for (double s = z.s_begin + rng_.Uniform(0, 5); s < z.s_end; s += park ? rng_.Uniform(6, 12) : rng_.Uniform(12, 25)) {
          Eigen::Vector2d p, t;
          world_.trunk.At(s, &p, &t);
          const Eigen::Vector2d n = side * LeftNormal(t);
          if (park) {
            for (int row = 0; row < 3; ++row) {
              const Eigen::Vector2d q = p + n * (kTrunkHalfWidth + 3.5 + 7 * row + rng_.Uniform(-2, 2)) +
                                        t * rng_.Uniform(-2, 2);
              if (ClearOfRoads(q, 1.5)) AddTree(q, rng_.Uniform(2, 3.5), rng_.Uniform(2, 3), rng_.Uniform(6, 12));
            }
          } else if (rng_.Chance(0.5)) {
            const Eigen::Vector2d q = p + n * (kTrunkHalfWidth + 1.5);
            if (ClearOfRoads(q, 1.0) && !InsideBuilding(q, 1.0))
              AddTree(q, rng_.Uniform(1.5, 2.5), rng_.Uniform(2.5, 3.5), rng_.Uniform(6, 10));
          }
        }
      }
    }
  }

  // ---- poles and markings --------------------------------------------------------------------
  void BuildPolesAndMarkings() {
    const double length = world_.trunk.length();
    int side = 1;
    for (double s = 15; s < length; s += 35) {
      const ZoneType zt = world_.ZoneAt(s);
      if (zt == ZoneType::kField || zt == ZoneType::kBare) continue;
      if (std::abs(s - world_.roundabout.s) < 25) continue;
      Eigen::Vector2d p, t;
      world_.trunk.At(s, &p, &t);
      const Eigen::Vector2d q = p + side * (kTrunkHalfWidth + 0.6) * LeftNormal(t);
      if (!ClearOfRoads(q, 0.3)) continue;
      Pole pole;
      pole.id = static_cast<int>(world_.poles.size());
      pole.kind = "street_light";
      pole.base = {q.x(), q.y(), world_.terrain.Height(q.x(), q.y())};
      pole.height = 7;
      pole.radius = 0.1;
      world_.poles.push_back(pole);
      side = -side;
    }
    for (const Intersection& in : world_.intersections) {
      Eigen::Vector2d p, t;
      world_.trunk.At(in.s, &p, &t);
      const Eigen::Vector2d a = in.side * LeftNormal(t);
      const Eigen::Vector2d q = p + a * (kTrunkHalfWidth + 1.0) - t * (kSideHalfWidth + 1.0);
      Pole pole;
      pole.id = static_cast<int>(world_.poles.size());
      pole.kind = "sign";
      pole.base = {q.x(), q.y(), world_.terrain.Height(q.x(), q.y())};
      pole.height = 2.5;
      pole.radius = 0.04;
      world_.poles.push_back(pole);
      // Stop line across the side street's lane towards the trunk.
      RoadMarking stop;
      stop.id = static_cast<int>(world_.markings.size());
      stop.kind = "stop_line";
      stop.width = 0.3;
      for (double d : {-kSideHalfWidth, kSideHalfWidth}) {
        const Eigen::Vector2d m = p + a * (kTrunkHalfWidth + 1.0) + t * d;
        stop.polyline.emplace_back(m.x(), m.y(), world_.terrain.Height(m.x(), m.y()));
      }
      world_.markings.push_back(stop);
    }
    // Dashed centre line: 3 m dashes, 9 m period, not through intersections or the roundabout.
    for (double s = 2; s + 3 < length; s += 9) {
      bool skip = std::abs(s - world_.roundabout.s) < 30;
      for (const Intersection& in : world_.intersections) skip |= std::abs(s - in.s) < 12;
      if (skip) continue;
      RoadMarking dash;
      dash.id = static_cast<int>(world_.markings.size());
      dash.kind = "dash";
      for (double d : {0.0, 3.0}) {
        Eigen::Vector2d p;
        world_.trunk.At(s + d, &p, nullptr);
        dash.polyline.emplace_back(p.x(), p.y(), world_.terrain.Height(p.x(), p.y()));
      }
      world_.markings.push_back(dash);
    }
  }


  // ---- street furniture and the other markings (issue 14) --------------------------------------
  // Added after the objects above, from their own random stream, so the streams (and the
  // sessions' curbs and keypoints) of a seed stay as they were; appended with new ids.
  Eigen::Vector3d OnTerrain(const Eigen::Vector2d& q) const {
    return {q.x(), q.y(), world_.terrain.Height(q.x(), q.y())};
  }
  /// The point at trunk arc length s, `lateral` metres left of the centre line.
  Eigen::Vector2d TrunkPoint(double s, double lateral) const {
    Eigen::Vector2d p, t;
    world_.trunk.At(s, &p, &t);
    return p + lateral * LeftNormal(t);
  }
  /// True when no pole or tree trunk stands within `clearance` of q.
  bool FreeSpot(const Eigen::Vector2d& q, double clearance) const {
    for (const Pole& p : world_.poles)
      if ((p.base.head<2>() - q).norm() < clearance + p.radius) return false;
    for (const Tree& t : world_.trees)
      if ((t.position - q).norm() < clearance + t.trunk_radius) return false;
    return !InsideBuilding(q, 0.5);
  }
  void AddPole(const char* kind, const Eigen::Vector2d& q, double height, double radius) {
    Pole pole;
    pole.id = static_cast<int>(world_.poles.size());
    pole.kind = kind;
    pole.base = OnTerrain(q);
    pole.height = height;
    pole.radius = radius;
    world_.poles.push_back(pole);
  }
  /// A strip marking from a to b (on the terrain).
  void AddStrip(const char* kind, const std::vector<Eigen::Vector2d>& points, double width) {
    RoadMarking m;
    m.id = static_cast<int>(world_.markings.size());
    m.kind = kind;
    m.width = width;
    for (const Eigen::Vector2d& q : points) m.polyline.push_back(OnTerrain(q));
    world_.markings.push_back(m);
  }
  /// Zebra crossing: bars along `along` (unit), `length` long, 0.5 m wide every 1 m across
  /// `half_width` either side of `center`.
  void AddCrossing(const Eigen::Vector2d& center, const Eigen::Vector2d& along, double half_width,
                   double length) {
    const Eigen::Vector2d across = LeftNormal(along);
    for (double c = -half_width + 0.5; c <= half_width - 0.5 + 1e-9; c += 1.0) {
      const Eigen::Vector2d m = center + c * across;
      AddStrip("crosswalk_bar", {m - along * length / 2, m + along * length / 2}, 0.5);
    }
  }
  /// A straight-ahead lane arrow, 5 m from tail to tip, pointing along `dir` (unit).
  void AddArrow(const Eigen::Vector2d& tail, const Eigen::Vector2d& dir) {
    const Eigen::Vector2d v = LeftNormal(dir);
    const double uv[7][2] = {{0, -0.08}, {3.5, -0.08}, {3.5, -0.35}, {5.0, 0.0},
                             {3.5, 0.35}, {3.5, 0.08}, {0, 0.08}};
    RoadMarking m;
    m.id = static_cast<int>(world_.markings.size());
    m.kind = "arrow";
    m.width = 0.7;
    for (const auto& c : uv) m.polygon.push_back(OnTerrain(tail + c[0] * dir + c[1] * v));
    m.polyline = {OnTerrain(tail), OnTerrain(tail + 5.0 * dir)};
    world_.markings.push_back(m);
  }

  void BuildStreetFurniture() {
    Random& rng = furniture_rng_;
    const double length = world_.trunk.length();
    const Roundabout& rb = world_.roundabout;
    auto city = [&](double s) {
      const ZoneType z = world_.ZoneAt(s);
      return z == ZoneType::kCity || z == ZoneType::kCityOneSide;
    };
    // Tree trunks are pole-like: listed as poles (the same cylinder as the tree's trunk).
    for (const Tree& t : world_.trees)
      AddPole("tree_trunk", t.position, t.canopy_bottom + 0.5 * (t.canopy_top - t.canopy_bottom),
              t.trunk_radius);
    // Traffic lights where side streets cross (X) and at 30 % of the T junctions: one on the
    // right-hand pavement before the junction in each direction of the trunk, with a stop line
    // across the lane; a lane arrow 25 m before every junction in both directions.
    std::vector<double> junctions;
    for (const Intersection& in : world_.intersections)
      if (junctions.empty() || std::abs(junctions.back() - in.s) > 1) junctions.push_back(in.s);
    for (double s : junctions) {
      int sides = 0;
      for (const Intersection& in : world_.intersections) sides += std::abs(in.s - s) < 1;
      const bool lights = sides > 1 || rng.Chance(0.3);
      for (int dir : {1, -1}) {
        const double at = s - dir * 12.0;  // before the junction, driving in direction dir
        const int side = -dir;             // the right-hand side of that direction
        if (lights && internal::TrunkCurbCovers(world_, side, at - 0.5, at + 0.5, 1)) {
          const Eigen::Vector2d q = TrunkPoint(at, side * (kTrunkHalfWidth + 0.7));
          if (FreeSpot(q, 0.8)) AddPole("traffic_light", q, rng.Uniform(3.6, 4.2), 0.1);
        }
        if (lights)
          AddStrip("stop_line", {TrunkPoint(s - dir * 11.0, 0.0),
                                 TrunkPoint(s - dir * 11.0, side * (kTrunkHalfWidth - 2.0))}, 0.3);
        Eigen::Vector2d t;
        world_.trunk.At(s - dir * 25.0, nullptr, &t);
        AddArrow(TrunkPoint(s - dir * 27.5, side * kLaneOffset), dir * t);
      }
    }
    // Zebra crossings: across each side street 12-15 m from the trunk, and across the trunk
    // at its two roundabout arms, with two bollards on the pavement at each end of those.
    for (const Intersection& in : world_.intersections) {
      Eigen::Vector2d p, t;
      world_.trunk.At(in.s, &p, &t);
      const Eigen::Vector2d a = in.side * LeftNormal(t);
      AddCrossing(p + a * 13.5, a, kSideHalfWidth, 3.0);
    }
    for (int dir : {1, -1}) {
      const double s = rb.s + dir * (rb.outer_radius + 4.0);
      Eigen::Vector2d p, t;
      world_.trunk.At(s, &p, &t);
      AddCrossing(p, t, kTrunkHalfWidth, 3.0);
      for (int side : {1, -1})
        for (double along : {-2.0, 2.0}) {
          const Eigen::Vector2d q = p + t * along + side * (kTrunkHalfWidth + 0.4) * LeftNormal(t);
          if (FreeSpot(q, 0.5)) AddPole("bollard", q, 0.9, 0.08);
        }
    }
    // Solid edge lines between the lane and the parking strip (3.5 m from the centre line),
    // broken at junctions on their side, through the roundabout and at its crossings.
    for (int side : {1, -1}) {
      std::vector<Interval> set{{0, length}};
      for (const Intersection& in : world_.intersections)
        if (in.side == side) Subtract(&set, in.s - 12, in.s + 12);
      Subtract(&set, rb.s - rb.outer_radius - 8, rb.s + rb.outer_radius + 8);
      for (const Interval& iv : set) {
        if (iv.s1 - iv.s0 < 4) continue;
        std::vector<Eigen::Vector2d> points;
        const int n = std::max(1, static_cast<int>(std::ceil((iv.s1 - iv.s0) / 2.0)));
        for (int i = 0; i <= n; ++i) points.push_back(TrunkPoint(iv.s0 + (iv.s1 - iv.s0) * i / n, side * 3.5));
        AddStrip("edge_line", points, 0.12);
      }
    }
    // Sign posts along the trunk in the city and in parks (every 60-140 m per side), bollard
    // rows (3-5, 1.5 m apart) in the city every 150-300 m per side; on the pavement behind a
    // curb, clear of the other poles and trees.
    for (int side : {1, -1}) {
      for (double s = rng.Uniform(20, 80); s < length - 10; s += rng.Uniform(60, 140)) {
        if (!city(s) && world_.ZoneAt(s) != ZoneType::kPark) continue;
        if (!internal::TrunkCurbCovers(world_, side, s - 0.5, s + 0.5, 1)) continue;
        const Eigen::Vector2d q = TrunkPoint(s, side * (kTrunkHalfWidth + 0.45));
        const double height = rng.Uniform(2.4, 3.2), radius = rng.Uniform(0.03, 0.05);
        if (FreeSpot(q, 1.0)) AddPole("sign", q, height, radius);
      }
      for (double s = rng.Uniform(30, 150); s < length - 10; s += rng.Uniform(150, 300)) {
        const int count = 3 + rng.Index(3);
        if (!city(s) || !internal::TrunkCurbCovers(world_, side, s - 0.5, s + 1.5 * count, 1)) continue;
        for (int k = 0; k < count; ++k) {
          const Eigen::Vector2d q = TrunkPoint(s + 1.5 * k, side * (kTrunkHalfWidth + 0.35));
          if (FreeSpot(q, 0.6)) AddPole("bollard", q, 0.9, 0.08);
        }
      }
    }
  }


  // ---- construction sites and demolitions (issue 15) -----------------------------------------
  // Added last, from their own random stream: the objects above (and session 1, which no change
  // reaches) stay as they were. A curb change is a site: it is fenced off with a hoarding and
  // may have a site cabin; a demolished building leaves a fenced gap.
  static constexpr double kPanelLength = 3.5;     // a hoarding panel [m]
  static constexpr double kPanelThickness = 0.1;  // [m]

  /// A hoarding along the trunk from s0 to s1, `lateral` metres from the centre line on `side`.
  void AddTrunkHoarding(int side, double s0, double s1, double lateral, double height, int session,
                        int change, int building) {
    const int panels = std::max(1, static_cast<int>(std::ceil((s1 - s0) / kPanelLength)));
    for (int k = 0; k < panels; ++k) {
      const double a = s0 + (s1 - s0) * k / panels, b = s0 + (s1 - s0) * (k + 1) / panels;
      AddPanel(TrunkPoint(a, side * lateral), TrunkPoint(b, side * lateral), height, session, change,
               building);
    }
  }
  /// One panel from p to q (its centre line), kPanelThickness thick.
  void AddPanel(const Eigen::Vector2d& p, const Eigen::Vector2d& q, double height, int session,
                int change, int building) {
    const Eigen::Vector2d e = (q - p).normalized();
    const Eigen::Vector2d n = LeftNormal(e) * (kPanelThickness / 2);
    AddStructure("hoarding", {p - n, q - n, q + n, p + n}, height, session, change, building);
  }
  void AddStructure(const char* kind, const std::array<Eigen::Vector2d, 4>& ccw, double height,
                    int session, int change, int building) {
    SiteStructure st;
    st.id = static_cast<int>(world_.structures.size());
    st.kind = kind;
    st.footprint = ccw;
    const Eigen::Vector2d c = (ccw[0] + ccw[2]) / 2;
    st.ground_z = world_.terrain.Height(c.x(), c.y());
    st.height = height;
    st.first_session = session;
    st.change = change;
    st.building = building;
    world_.structures.push_back(st);
  }
  /// True when the quad is clear of every building, pole and tree trunk by `clearance`.
  bool QuadClearOfObjects(const std::array<Eigen::Vector2d, 4>& quad, double clearance) const {
    const Eigen::Vector2d c = (quad[0] + quad[2]) / 2;
    std::vector<int> near;
    building_index_.Query(c - Eigen::Vector2d(60, 60), c + Eigen::Vector2d(60, 60), &near);
    for (int i : near)
      if (internal::QuadsOverlap(quad, world_.buildings[i].footprint, clearance)) return false;
    const double reach = (quad[0] - c).norm() + clearance;
    for (const Pole& p : world_.poles)
      if ((p.base.head<2>() - c).norm() < reach + p.radius) return false;
    return true;
  }

  void BuildSites() {
    Random& rng = site_rng_;
    // Hoardings: 2-2.5 m high panels fencing the site behind the curb's stretch, 0.5-1 m behind
    // the curb of the session the change begins (the moved curb, or the removed one's line),
    // never reaching the facades (8.5 m from the centre line at the nearest).
    for (int ci = 0; ci < static_cast<int>(world_.changes.size()); ++ci) {
      const ConstructionChange& change = world_.changes[ci];
      const Curb& old = world_.curbs[change.removed_curb];
      double curb_lateral = kTrunkHalfWidth;
      if (change.added_curb >= 0) {
        const Curb& moved = world_.curbs[change.added_curb];
        const Eigen::Vector3d& mid = moved.points[moved.points.size() / 2];
        Eigen::Vector2d p, t;
        world_.trunk.At((moved.s_begin + moved.s_end) / 2, &p, &t);
        curb_lateral = std::abs((mid.head<2>() - p).dot(LeftNormal(t)));
      }
      const double lateral =
          std::min(curb_lateral + rng.Uniform(0.5, 1.0), kTrunkHalfWidth + 2.9 - kPanelThickness);
      const double height = rng.Uniform(2.0, 2.5);
      AddTrunkHoarding(old.trunk_side, old.s_begin, old.s_end, lateral, height, change.session, ci, -1);
      // A site cabin (a 20-foot container, 6.06 x 2.44 x 2.59 m) behind the hoarding, where it
      // fits (clear of buildings, poles and tree trunks): at the middle of the site, else a quarter in.
      const bool cabin = rng.Chance(0.5);
      for (double f : {0.5, 0.25, 0.75}) {
        if (!cabin) break;
        const double s = old.s_begin + f * (old.s_end - old.s_begin);
        const double l0 = lateral + 0.3, l1 = l0 + 2.44;
        const int side = old.trunk_side;
        std::array<Eigen::Vector2d, 4> quad = {TrunkPoint(s - 3.03, side * l0), TrunkPoint(s + 3.03, side * l0),
                                               TrunkPoint(s + 3.03, side * l1), TrunkPoint(s - 3.03, side * l1)};
        if (side < 0) std::swap(quad[1], quad[3]);  // counter-clockwise
        if (!QuadClearOfObjects(quad, 0.3)) continue;  // (tree trunks are poles)
        AddStructure("site_cabin", quad, 2.59, change.session, ci, -1);
        break;
      }
    }
    // Demolitions: as many as curb changes (round(km / 1.5), at least 1 with 2+ sessions), each
    // a building gone from a session 2..N on; its former street front is fenced with a hoarding
    // 0.5 m in front of where the facade stood.
    const int n_demolitions =
        sessions_ >= 2 && !world_.buildings.empty() ? std::max(1, static_cast<int>(std::lround(km_ / 1.5))) : 0;
    for (int k = 0, attempts = 0; k < n_demolitions && attempts < 100; ++attempts) {
      Building& b = world_.buildings[rng.Index(static_cast<int>(world_.buildings.size()))];
      if (b.last_session >= 0) continue;
      const int session = 2 + rng.Index(sessions_ - 1);
      b.last_session = session - 1;
      const Eigen::Vector2d a = b.footprint[0], c = b.footprint[1];
      const Eigen::Vector2d e = (c - a).normalized();
      const Eigen::Vector2d out(e.y(), -e.x());  // right of a CCW edge: towards the road
      const double height = rng.Uniform(2.0, 2.5);
      const double width = (c - a).norm();
      const int panels = std::max(1, static_cast<int>(std::ceil(width / kPanelLength)));
      for (int i = 0; i < panels; ++i)
        AddPanel(a + e * (width * i / panels) + out * 0.5, a + e * (width * (i + 1) / panels) + out * 0.5,
                 height, session, -1, b.id);
      ++k;
    }
  }

  struct Piece {
    int side;
    double s0, s1;
  };
  struct Change {
    int piece;
    double c0, c1;
    int session;
    std::string kind;
    double shift;
  };

  double km_;
  int sessions_;
  Random rng_, lm_rng_;
  Random furniture_rng_;  // street furniture added for the LiDAR: its own stream (issue 14)
  Random site_rng_;       // hoardings, site cabins, demolitions: their own stream (issue 15)
  World world_;
  int rows_ = 1, roundabout_row_ = 0;
  double row_length_ = 0;
  std::vector<std::pair<double, double>> row_ranges_;  // trunk arc length of each row
  std::vector<Piece> pieces_;
  std::vector<Change> change_at_;
  std::vector<std::pair<Eigen::Vector2d, double>> road_points_;
  Grid road_index_{25};
  Grid building_index_{40};
};

}  // namespace

World BuildWorld(std::uint64_t seed, double km, int sessions) {
  return WorldBuilder(seed, km, sessions).Build();
}

bool TrunkCurbCovers(const World& world, int side, double s0, double s1, int session) {
  for (const Curb& c : world.curbs)
    if (c.trunk_side == side && c.ExistsIn(session) && c.s_begin <= s0 && c.s_end >= s1) return true;
  return false;
}

}  // namespace internal
}  // namespace mozard::sim
