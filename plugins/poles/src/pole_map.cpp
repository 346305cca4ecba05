// The pole map layer: payload encoding, the merged view over sessions, and map building.
#include "mozard/poles/pole_map.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>
#include <unordered_map>

#include "mozard/core/config.h"
#include "mozard/core/session.h"

namespace mozard::poles {
namespace {

// Payload (little endian, 48 bytes; docs/formats.md "Pole landmarks"):
//   u8 version (1), u8 flags (bit 0: re-observation), u16 reserved (0), i32 observations,
//   i64 root element id (-1 for a root), f64 x y z (axis at the ground, M), f32 radius, f32 height.
constexpr std::uint8_t kVersion = 1;
constexpr std::size_t kPayloadBytes = 48;
constexpr double kBoxMarginM = 0.01;  // beyond the float rounding of the store's R*Tree

bool Fail(std::string* error, const std::string& text) {
  if (error) *error = text;
  return false;
}

template <typename T>
void Put(std::vector<std::uint8_t>* out, std::size_t at, T v) {
  std::memcpy(out->data() + at, &v, sizeof(T));
}
template <typename T>
T Get(const std::vector<std::uint8_t>& in, std::size_t at) {
  T v;
  std::memcpy(&v, in.data() + at, sizeof(T));
  return v;
}

// A session's pole while clustering detections.
struct Cluster {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  double radius_sum = 0, height_sum = 0;
  int observations = 0;
  int scans_in_range = 0;
  Eigen::Vector3d mean() const { return sum / observations; }
};

}  // namespace

GenericElement ToElement(const PoleLandmark& pole) {
  GenericElement e;
  e.id = pole.id;
  e.session = pole.session;
  e.layer = kPoleLayer;
  const double r = std::max(pole.radius_m, 0.0) + kBoxMarginM;
  e.box_min = pole.position_M - Eigen::Vector3d(r, r, kBoxMarginM);
  e.box_max = pole.position_M + Eigen::Vector3d(r, r, std::max(pole.height_m, 0.0) + kBoxMarginM);
  e.data.assign(kPayloadBytes, 0);
  Put<std::uint8_t>(&e.data, 0, kVersion);
  Put<std::uint8_t>(&e.data, 1, pole.root.valid() ? 1 : 0);
  Put<std::int32_t>(&e.data, 4, pole.observations);
  Put<std::int64_t>(&e.data, 8, pole.root.valid() ? pole.root.value : -1);
  Put<double>(&e.data, 16, pole.position_M.x());
  Put<double>(&e.data, 24, pole.position_M.y());
  Put<double>(&e.data, 32, pole.position_M.z());
  Put<float>(&e.data, 40, static_cast<float>(pole.radius_m));
  Put<float>(&e.data, 44, static_cast<float>(pole.height_m));
  return e;
}

bool FromElement(const GenericElement& element, PoleLandmark* pole, std::string* error) {
  const std::string where = "pole element " + std::to_string(element.id.value);
  if (element.data.size() != kPayloadBytes)
    return Fail(error, where + ": payload of " + std::to_string(element.data.size()) + " bytes, expected " +
                           std::to_string(kPayloadBytes));
  if (Get<std::uint8_t>(element.data, 0) != kVersion)
    return Fail(error, where + ": payload version " + std::to_string(Get<std::uint8_t>(element.data, 0)) +
                           ", this build reads " + std::to_string(kVersion));
  PoleLandmark p;
  p.id = element.id;
  p.session = element.session;
  const bool reobservation = (Get<std::uint8_t>(element.data, 1) & 1) != 0;
  p.observations = Get<std::int32_t>(element.data, 4);
  const std::int64_t root = Get<std::int64_t>(element.data, 8);
  p.position_M = Eigen::Vector3d(Get<double>(element.data, 16), Get<double>(element.data, 24),
                                 Get<double>(element.data, 32));
  p.radius_m = Get<float>(element.data, 40);
  p.height_m = Get<float>(element.data, 44);
  if (reobservation != (root >= 0)) return Fail(error, where + ": re-observation flag and root disagree");
  if (root >= 0) p.root = ElementId(root);
  if (!p.position_M.allFinite() || !std::isfinite(p.radius_m) || !std::isfinite(p.height_m))
    return Fail(error, where + ": value not finite");
  if (p.observations < 1 || p.radius_m < 0 || p.height_m < 0)
    return Fail(error, where + ": observations < 1 or negative radius / height");
  *pole = p;
  return true;
}

std::vector<PoleLandmark> MergeLandmarks(const std::vector<GenericElement>& elements, std::size_t* malformed) {
  std::size_t bad = 0;
  std::vector<PoleLandmark> decoded;
  decoded.reserve(elements.size());
  for (const GenericElement& e : elements) {
    PoleLandmark p;
    if (FromElement(e, &p, nullptr)) {
      decoded.push_back(p);
    } else {
      ++bad;
    }
  }
  // Elements can come twice (a query over tiles); keep each id once.
  std::sort(decoded.begin(), decoded.end(), [](const PoleLandmark& a, const PoleLandmark& b) { return a.id < b.id; });
  decoded.erase(std::unique(decoded.begin(), decoded.end(),
                            [](const PoleLandmark& a, const PoleLandmark& b) { return a.id == b.id; }),
                decoded.end());
  std::unordered_map<std::int64_t, std::size_t> root_index;
  std::vector<PoleLandmark> out;
  for (const PoleLandmark& p : decoded)
    if (!p.root.valid()) root_index[p.id.value] = out.size(), out.push_back(p);
  // Positions weighted by observations; radius and height likewise.
  std::vector<double> weight(out.size());
  for (std::size_t i = 0; i < out.size(); ++i) {
    weight[i] = out[i].observations;
    out[i].position_M *= weight[i];
    out[i].radius_m *= weight[i];
    out[i].height_m *= weight[i];
  }
  for (const PoleLandmark& p : decoded) {
    if (!p.root.valid()) continue;
    const auto it = root_index.find(p.root.value);
    if (it == root_index.end()) {  // its root is outside the query or gone: stands alone
      PoleLandmark alone = p;
      root_index[p.id.value] = out.size();
      weight.push_back(p.observations);
      alone.position_M *= p.observations, alone.radius_m *= p.observations, alone.height_m *= p.observations;
      out.push_back(alone);
      continue;
    }
    PoleLandmark& r = out[it->second];
    r.position_M += p.observations * p.position_M;
    r.radius_m += p.observations * p.radius_m;
    r.height_m += p.observations * p.height_m;
    r.observations += p.observations;
    r.sessions += 1;
    weight[it->second] += p.observations;
  }
  for (std::size_t i = 0; i < out.size(); ++i) {
    out[i].position_M /= weight[i];
    out[i].radius_m /= weight[i];
    out[i].height_m /= weight[i];
    out[i].root = ElementId();
  }
  if (malformed) *malformed = bad;
  return out;
}

bool PoleMapOptions::IsValid(std::string* error) const {
  std::string why;
  if (!extractor.IsValid(&why)) return Fail(error, "extractor." + why);
  if (!(cluster_radius_m > 0 && cluster_radius_m <= 5)) return Fail(error, "cluster_radius_m: must be in (0, 5]");
  if (!(min_detection_ratio >= 0 && min_detection_ratio <= 1))
    return Fail(error, "min_detection_ratio: must be in [0, 1]");
  if (!(merge_radius_m > 0 && merge_radius_m <= 5)) return Fail(error, "merge_radius_m: must be in (0, 5]");
  if (!(max_time_offset_s > 0 && max_time_offset_s <= 10)) return Fail(error, "max_time_offset_s: must be in (0, 10]");
  return true;
}

void ReadOptions(config::Section& section, PoleMapOptions* o) {
  section.Get("cluster_radius_m", &o->cluster_radius_m);
  section.Get("min_detection_ratio", &o->min_detection_ratio);
  section.Get("merge_radius_m", &o->merge_radius_m);
  section.Get("max_time_offset_s", &o->max_time_offset_s);
  section.Validate([o](std::string* e) {
    PoleMapOptions own = *o;
    own.extractor = PoleExtractorOptions();  // validated in its block
    return own.IsValid(e);
  });
}

std::string PoleMapSummary::BriefReport() const {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(2);
  s << scans_used << " of " << scans << " scans, " << detections << " pole detections -> " << clusters
    << " poles, " << kept << " kept (seen often enough): " << added << " new, " << reobserved
    << " re-observed map poles; " << seconds << " s";
  return s.str();
}

bool PoseAt(const std::vector<MapVertex>& vertices, Stamp stamp, double max_offset_s, Pose* T_MB,
            VertexId* nearest_id) {
  const std::int64_t max_dt = static_cast<std::int64_t>(std::llround(max_offset_s * 1e9));
  const auto it = std::lower_bound(vertices.begin(), vertices.end(), stamp,
                                   [](const MapVertex& v, Stamp st) { return v.stamp < st; });
  const MapVertex* nearest = nullptr;
  std::int64_t best = std::numeric_limits<std::int64_t>::max();
  if (it != vertices.end()) best = std::llabs((it->stamp - stamp).ns), nearest = &*it;
  if (it != vertices.begin() && std::llabs(((it - 1)->stamp - stamp).ns) < best)
    best = std::llabs(((it - 1)->stamp - stamp).ns), nearest = &*(it - 1);
  if (!nearest || best > max_dt) return false;
  *T_MB = nearest->T_MB;
  if (nearest_id) *nearest_id = nearest->id;
  if (it != vertices.begin() && it != vertices.end() && it->stamp != stamp) {
    const MapVertex& a = *(it - 1);
    const MapVertex& b = *it;
    const std::int64_t gap = (b.stamp - a.stamp).ns;
    if (gap > 0 && gap <= 2 * max_dt) {
      const double f = static_cast<double>((stamp - a.stamp).ns) / static_cast<double>(gap);
      *T_MB = Pose(a.T_MB.rotation().slerp(f, b.T_MB.rotation()).normalized(),
                   (1 - f) * a.T_MB.translation() + f * b.T_MB.translation());
    }
  }
  return true;
}

bool BuildPoleLayer(const plugin::MapBuildInput& input, const SensorRig& rig, const PoleMapOptions& options,
                    plugin::MapLayerSink* sink, PoleMapSummary* summary, std::string* error) {
  const auto start = std::chrono::steady_clock::now();
  std::string why;
  if (!options.IsValid(&why)) return Fail(error, "poles map options: " + why);
  if (!input.session) return Fail(error, "poles map building: no session given");
  if (!sink) return Fail(error, "poles map building: no map layer sink given");
  PoleMapSummary s;
  const auto& stamps = input.session->lidar_stamps();
  s.scans = stamps.size();
  if (stamps.empty() || input.vertices.empty()) {
    if (summary) *summary = s;
    return true;  // a session without scans adds no poles
  }
  if (!rig.has_lidar) return Fail(error, input.session->directory() + ": has LiDAR scans but its rig has no lidar (T_BL)");

  // 1. Detections of every scan in M, clustered on a grid of cluster_radius cells.
  PoleExtractor extractor(options.extractor);
  std::vector<Cluster> clusters;
  std::vector<VertexId> cluster_vertex;
  std::unordered_map<std::int64_t, std::vector<std::size_t>> grid;
  const double cell = options.cluster_radius_m;
  auto key = [](std::int64_t ix, std::int64_t iy) { return ix * 73856093LL ^ iy * 19349663LL; };
  std::vector<Eigen::Vector2d> sensors;
  for (Stamp stamp : stamps) {
    Pose T_MB;
    VertexId vertex;
    if (!PoseAt(input.vertices, stamp, options.max_time_offset_s, &T_MB, &vertex)) continue;
    LidarScan scan;
    if (!input.session->ReadLidar(stamp, &scan, error)) return false;
    ++s.scans_used;
    sensors.push_back((T_MB * rig.T_BL).translation().head<2>());
    for (const PoleDetection& d : extractor.Extract(scan.points_L, rig.T_BL)) {
      ++s.detections;
      const Eigen::Vector3d p = T_MB * d.position_B;
      const std::int64_t ix = static_cast<std::int64_t>(std::floor(p.x() / cell));
      const std::int64_t iy = static_cast<std::int64_t>(std::floor(p.y() / cell));
      std::size_t best = clusters.size();
      double best_d = options.cluster_radius_m;
      for (std::int64_t dy = -1; dy <= 1; ++dy)
        for (std::int64_t dx = -1; dx <= 1; ++dx) {
          const auto it = grid.find(key(ix + dx, iy + dy));
          if (it == grid.end()) continue;
          for (std::size_t c : it->second) {
            const double dist = (clusters[c].mean().head<2>() - p.head<2>()).norm();
            if (dist < best_d) best_d = dist, best = c;
          }
        }
      if (best == clusters.size()) {
        clusters.emplace_back();
        cluster_vertex.push_back(vertex);
        grid[key(ix, iy)].push_back(best);
      }
      Cluster& c = clusters[best];
      c.sum += p, c.radius_sum += d.radius_m, c.height_sum += d.height_m, ++c.observations;
    }
  }
  s.clusters = clusters.size();

  // 2. Keep the poles seen often enough when in range.
  const double range2 = options.extractor.max_range_m * options.extractor.max_range_m;
  std::vector<PoleLandmark> kept;
  std::vector<VertexId> kept_vertex;  // the vertex of the pole's first detection
  for (std::size_t i = 0; i < clusters.size(); ++i) {
    Cluster& c = clusters[i];
    const Eigen::Vector2d p = c.mean().head<2>();
    for (const auto& sensor : sensors)
      if ((sensor - p).squaredNorm() <= range2) ++c.scans_in_range;
    if (c.observations < 2 || c.observations < options.min_detection_ratio * c.scans_in_range) continue;
    PoleLandmark l;
    l.session = input.session_id;
    l.position_M = c.mean();
    l.radius_m = c.radius_sum / c.observations;
    l.height_m = c.height_sum / c.observations;
    l.observations = c.observations;
    kept.push_back(l);
    kept_vertex.push_back(cluster_vertex[i]);
  }
  s.kept = kept.size();

  // 3. Re-observations of the map's poles, new roots for the others.
  for (std::size_t i = 0; i < kept.size(); ++i) {
    PoleLandmark& l = kept[i];
    if (input.existing) {
      const Disc disc{l.position_M.x(), l.position_M.y(), options.merge_radius_m + 1.0};
      const std::vector<PoleLandmark> near = MergeLandmarks(input.existing->Generic(kPoleLayer, disc));
      double best = options.merge_radius_m;
      for (const PoleLandmark& m : near) {
        const double dist = (m.position_M.head<2>() - l.position_M.head<2>()).norm();
        if (dist < best) best = dist, l.root = m.id;
      }
    }
    if (l.root.valid()) {
      ++s.reobserved;
    } else {
      ++s.added;
    }
    GenericElement e = ToElement(l);
    e.source_vertex = kept_vertex[i];
    sink->AddGeneric(e);
  }
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (summary) *summary = s;
  return true;
}

}  // namespace mozard::poles
