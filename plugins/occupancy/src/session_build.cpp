// The occupancy plugin's map building: a session's scans, posed by the map's vertices, into the
// layer's builder (mozard/occupancy/occupancy_layer.h in mapdb/occupancy).
#include "mozard/occupancy/session_build.h"

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <limits>

#include "mozard/core/session.h"

namespace mozard::occupancy {
namespace {

bool Fail(std::string* error, const std::string& text) {
  if (error) *error = text;
  return false;
}

}  // namespace

namespace {

bool PoseAt(const std::vector<MapVertex>& vertices, Stamp stamp, double max_offset_s, Pose* T_MB, VertexId* id) {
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
  *id = nearest->id;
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

}  // namespace

bool BuildOccupancyLayer(const plugin::MapBuildInput& input, const SensorRig& rig, const OccupancyOptions& options,
                         plugin::MapLayerSink* sink, OccupancyBuildSummary* summary, std::string* error) {
  const auto start = std::chrono::steady_clock::now();
  std::string why;
  if (!options.IsValid(&why)) return Fail(error, "occupancy map options: " + why);
  if (!input.session) return Fail(error, "occupancy map building: no session given");
  if (!sink) return Fail(error, "occupancy map building: no map layer sink given");
  OccupancyBuildSummary s;
  const auto& stamps = input.session->lidar_stamps();
  s.scans = stamps.size();
  if (stamps.empty() || input.vertices.empty()) {
    if (summary) *summary = s;
    return true;  // a session without scans adds no occupancy
  }
  if (!rig.has_lidar)
    return Fail(error, input.session->directory() + ": has LiDAR scans but its rig has no lidar (T_BL)");
  OccupancyBlobBuilder integrator(options);
  std::vector<GenericElement> blobs;
  Eigen::Vector3d last = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  VertexId first_vertex;
  for (Stamp stamp : stamps) {
    Pose T_MB;
    VertexId vertex;
    if (!PoseAt(input.vertices, stamp, options.max_time_offset_s, &T_MB, &vertex)) continue;
    const Pose T_ML = T_MB * rig.T_BL;
    const Eigen::Vector3d origin = T_ML.translation();
    if (last.allFinite() && (origin - last).norm() < options.min_scan_spacing_m) continue;
    LidarScan scan;
    if (!input.session->ReadLidar(stamp, &scan, error)) return false;
    last = origin;
    if (!first_vertex.valid()) first_vertex = vertex;
    ScanInMap m;
    m.origin_M = origin;
    m.points_M.reserve(scan.points_L.size());
    for (const LidarPoint& p : scan.points_L)
      m.points_M.push_back((T_ML * Eigen::Vector3d(p.x, p.y, p.z)).cast<float>());
    integrator.Add(m, &s);
  }
  if (!integrator.Finish(input.session_id, first_vertex, &blobs, &s, error)) return false;
  for (const GenericElement& e : blobs) sink->AddGeneric(e);
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (summary) *summary = s;
  return true;
}

}  // namespace mozard::occupancy
