#include "mozard/road_markings/geometry.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Geometry>

#include "mozard/road_markings/marking_map.h"

namespace mozard::road_markings {

double PointSegmentDistance(const Eigen::Vector2d& p, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  const Eigen::Vector2d ab = b - a;
  const double l2 = ab.squaredNorm();
  const double t = l2 > 0 ? std::clamp((p - a).dot(ab) / l2, 0.0, 1.0) : 0.0;
  return (a + t * ab - p).norm();
}

double DistanceToMarking(const Eigen::Vector2d& p, const MarkingElement& e) {
  double best = std::numeric_limits<double>::infinity();
  for (std::size_t i = 1; i < e.vertices.size(); ++i)
    best = std::min(best, PointSegmentDistance(p, e.vertices[i - 1].head<2>(), e.vertices[i].head<2>()));
  return std::max(0.0, best - 0.5 * e.width_m);
}

bool InterpolateVertexPose(const std::vector<MapVertex>& vertices, Stamp stamp, double max_offset_s,
                           double max_gap_s, Pose* T_MB) {
  if (vertices.empty()) return false;
  const auto after = std::lower_bound(vertices.begin(), vertices.end(), stamp,
                                      [](const MapVertex& v, Stamp s) { return v.stamp < s; });
  if (after != vertices.end() && after->stamp == stamp) return *T_MB = after->T_MB, true;
  if (after != vertices.end() && after != vertices.begin()) {
    const MapVertex& a = *(after - 1);
    const MapVertex& b = *after;
    const double gap = (b.stamp - a.stamp).ToSeconds();
    if (gap <= max_gap_s && gap > 0) {
      const double f = (stamp - a.stamp).ToSeconds() / gap;
      *T_MB = Pose(a.T_MB.rotation().slerp(f, b.T_MB.rotation()),
                   (1 - f) * a.T_MB.translation() + f * b.T_MB.translation());
      return true;
    }
  }
  const MapVertex* nearest = nullptr;
  double best = std::numeric_limits<double>::infinity();
  for (auto it : {after, after == vertices.begin() ? vertices.end() : after - 1}) {
    if (it == vertices.end()) continue;
    const double d = std::abs((it->stamp - stamp).ToSeconds());
    if (d < best) best = d, nearest = &*it;
  }
  if (!nearest || best > max_offset_s) return false;
  *T_MB = nearest->T_MB;
  return true;
}

}  // namespace mozard::road_markings
