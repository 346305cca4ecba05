#pragma once
/// \file Reference curbstone retrieval (paper §III-B, "Reference Curbstone Retrieval"): around the
/// prior position, the closest base-map vertex that carries curbs (is the source vertex of a
/// curb spline or raw point set), subject to a maximum yaw difference to the prior (modulo
/// 180 deg by default: either driving direction); and the map
/// cloud of that reference: its neighbourhood's splines sampled uniformly in arc length plus the
/// raw fallback points, clipped to a disc around the reference vertex.

#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/curbstones/bspline.h"
#include "mozard/map_elements.h"
#include "mozard/plugin.h"
#include "mozard/pose.h"

namespace mozard {
namespace config {
class Section;
}

namespace curbstones {

struct ReferenceRetrievalOptions {
  /// Search radius around the prior position for curb-bearing vertices [m]. The paper gives no
  /// value; 15 m covers the spacing of source vertices (one per <= 20 m curb segment) and a
  /// GNSS-grade prior.
  double r_lookup_m = 15.0;
  /// Maximum yaw difference prior vs. vertex [rad]; 45 deg keeps vertices of crossing streets out.
  double max_yaw_difference_rad = 0.7853981633974483;
  /// Also accept vertices driven the other way (yaw difference near 180 deg): the same street's
  /// curbs. Curbs are geometry: the map cloud is the disc around the vertex, whatever way the
  /// vertex was driven, so the reference is chosen by position and by the street's axis (the yaw
  /// limit modulo 180 deg keeps crossing streets out), not by the driving direction. Ours, on by
  /// default (issue 20: a session driven against the mapping drive found no reference with the
  /// paper's limit); false restores the paper's limit.
  bool either_direction = true;
  /// Radius of the map cloud around the reference vertex [m]: the 30 m curb detection range plus
  /// r_lookup, so the cloud covers what the vehicle sees from anywhere the reference is chosen.
  double map_radius_m = 45.0;
  SplineSamplerOptions sampler;  ///< spacing of the spline samples (0.30 m, the voxel leaf)
  /// Curb samples the host's occupancy layer says are hidden from the reference vertex's sensor
  /// (behind a parked truck, a wall: plugin::MapAccess::Visible) are left out of the map cloud.
  /// Off by default (docs/evaluation.md, "Visibility"); a host without the service hides nothing.
  bool drop_hidden = false;
  /// The sensor's height above the reference vertex (the body frame) for that visibility [m].
  double sensor_height_m = 1.8;

  bool IsValid(std::string* error) const;
};

/// Reads r_lookup, max_yaw_difference_deg, either_direction, map_radius, sample_spacing,
/// drop_hidden and sensor_height.
void ReadOptions(config::Section& section, ReferenceRetrievalOptions* options);

/// The chosen reference vertex, or why there is none.
struct Reference {
  bool found = false;
  MapVertex vertex;
  double distance_m = 0.0;           ///< prior position to vertex (xy)
  double yaw_difference_rad = 0.0;   ///< |prior yaw - vertex yaw|
  int vertices_in_radius = 0;        ///< all vertices within r_lookup
  int curb_vertices_in_radius = 0;   ///< those carrying curbs
  int rejected_by_yaw = 0;           ///< curb-bearing vertices dropped by the yaw limit
  std::string reason;                ///< why not found
};

/// The map cloud of a reference (points in M).
struct ReferenceCloud {
  std::vector<Eigen::Vector3f> points_M;
  int splines = 0;          ///< splines that contributed samples
  int spline_points = 0;
  int raw_points = 0;       ///< fallback points
  int invalid_splines = 0;  ///< skipped (broken in the map)
  int hidden_points = 0;    ///< left out: hidden from the reference vertex (drop_hidden)
};

class ReferenceRetrieval {
 public:
  explicit ReferenceRetrieval(const ReferenceRetrievalOptions& options = {});
  const ReferenceRetrievalOptions& options() const { return options_; }

  /// The closest curb-bearing vertex within r_lookup of the prior that passes the yaw limit.
  Reference Find(const Pose& T_MB_prior, const plugin::MapAccess& map) const;

  /// The map cloud of `reference`: spline samples and raw points in the map_radius disc around it.
  ReferenceCloud Cloud(const Reference& reference, const plugin::MapAccess& map) const;

 private:
  ReferenceRetrievalOptions options_;
  SplineSampler sampler_;
};

}  // namespace curbstones
}  // namespace mozard
