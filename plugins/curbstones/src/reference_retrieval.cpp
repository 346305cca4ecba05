#include "mozard/curbstones/reference_retrieval.h"

#include <algorithm>
#include <cmath>
#include <unordered_set>

#include "mozard/core/config.h"

namespace mozard::curbstones {

bool ReferenceRetrievalOptions::IsValid(std::string* error) const {
  auto fail = [&](const char* message) { return (*error = message, false); };
  if (!(r_lookup_m > 0.0)) return fail("r_lookup: must be > 0 m");
  if (!(max_yaw_difference_rad > 0.0 && max_yaw_difference_rad <= M_PI)) {
    return fail("max_yaw_difference_deg: must be in (0, 180]");
  }
  if (!(map_radius_m > 0.0)) return fail("map_radius: must be > 0 m");
  if (!(sensor_height_m >= -5.0 && sensor_height_m <= 10.0)) return fail("sensor_height: must be in [-5, 10] m");
  std::string sampler_error;
  if (!sampler.IsValid(&sampler_error)) {
    *error = "sample_spacing: " + sampler_error;
    return false;
  }
  return true;
}

void ReadOptions(config::Section& section, ReferenceRetrievalOptions* options) {
  section.Get("r_lookup", &options->r_lookup_m);
  section.GetDegrees("max_yaw_difference_deg", &options->max_yaw_difference_rad);
  section.Get("either_direction", &options->either_direction);
  section.Get("map_radius", &options->map_radius_m);
  section.Get("sample_spacing", &options->sampler.spacing_m);
  section.Get("drop_hidden", &options->drop_hidden);
  section.Get("sensor_height", &options->sensor_height_m);
  section.Validate([&](std::string* e) { return options->IsValid(e); });
}

ReferenceRetrieval::ReferenceRetrieval(const ReferenceRetrievalOptions& options)
    : options_(options), sampler_(options.sampler) {}

Reference ReferenceRetrieval::Find(const Pose& T_MB_prior, const plugin::MapAccess& map) const {
  Reference ref;
  const Eigen::Vector3d p = T_MB_prior.translation();
  const double prior_yaw = T_MB_prior.yaw();
  const std::vector<MapVertex> vertices = map.Vertices({p.x(), p.y(), options_.r_lookup_m});
  ref.vertices_in_radius = static_cast<int>(vertices.size());
  if (vertices.empty()) {
    ref.reason = "no map vertex within r_lookup of the prior";
    return ref;
  }
  // Curb-bearing vertices: sources of curb elements. An element observed from a vertex lies
  // within the detection range of it, so elements near the lookup disc suffice.
  const Disc elements_disc{p.x(), p.y(), options_.r_lookup_m + options_.map_radius_m};
  std::unordered_set<VertexId> sources;
  for (const CurbSpline& s : map.CurbSplines(elements_disc)) sources.insert(s.source_vertex);
  for (const CurbPoints& s : map.CurbPointSets(elements_disc)) sources.insert(s.source_vertex);

  double best = std::numeric_limits<double>::infinity();
  for (const MapVertex& v : vertices) {
    if (!sources.count(v.id)) continue;
    const double d = (v.T_MB.translation() - p).head<2>().norm();
    if (d > options_.r_lookup_m) continue;
    ++ref.curb_vertices_in_radius;
    double dyaw = std::abs(WrapAngle(v.T_MB.yaw() - prior_yaw));
    if (options_.either_direction) dyaw = std::min(dyaw, M_PI - dyaw);
    if (dyaw > options_.max_yaw_difference_rad) {
      ++ref.rejected_by_yaw;
      continue;
    }
    if (d < best) {
      best = d;
      ref.found = true;
      ref.vertex = v;
      ref.distance_m = d;
      ref.yaw_difference_rad = dyaw;
    }
  }
  if (!ref.found) {
    if (ref.curb_vertices_in_radius == 0) {
      ref.reason = "no curb-bearing vertex within r_lookup of the prior (" +
                   std::to_string(ref.vertices_in_radius) + " vertices without curbs)";
    } else {
      ref.reason = "all " + std::to_string(ref.rejected_by_yaw) +
                   " curb-bearing vertices within r_lookup exceed the yaw limit";
    }
  }
  return ref;
}

ReferenceCloud ReferenceRetrieval::Cloud(const Reference& reference,
                                         const plugin::MapAccess& map) const {
  ReferenceCloud cloud;
  if (!reference.found) return cloud;
  const Eigen::Vector3d c = reference.vertex.T_MB.translation();
  const Disc disc{c.x(), c.y(), options_.map_radius_m};
  const std::vector<CurbSpline> splines = map.CurbSplines(disc);
  for (const CurbSpline& s : splines) {
    if (!IsValidSpline(s, nullptr)) {
      ++cloud.invalid_splines;
      continue;
    }
    const int n = sampler_.Sample(s, disc, &cloud.points_M);
    cloud.spline_points += n;
    if (n > 0) ++cloud.splines;
  }
  cloud.raw_points = ClipPoints(map.CurbPointSets(disc), disc, &cloud.points_M);
  if (options_.drop_hidden && !cloud.points_M.empty()) {
    const Eigen::Vector3d sensor = reference.vertex.T_MB * Eigen::Vector3d(0, 0, options_.sensor_height_m);
    std::vector<Eigen::Vector3d> points(cloud.points_M.size());
    for (std::size_t i = 0; i < points.size(); ++i) points[i] = cloud.points_M[i].cast<double>();
    std::vector<std::uint8_t> visible;
    map.Visible(sensor, points, &visible);
    std::size_t kept = 0;
    for (std::size_t i = 0; i < cloud.points_M.size(); ++i)
      if (i >= visible.size() || visible[i]) cloud.points_M[kept++] = cloud.points_M[i];
    cloud.hidden_points = static_cast<int>(cloud.points_M.size() - kept);
    cloud.points_M.resize(kept);
  }
  return cloud;
}

}  // namespace mozard::curbstones
