#pragma once
/// \file Pole map-tracking (docs/poles.md, "Tracking"): the detected poles of a scan associated
/// with the map's pole landmarks near the prior, a robust planar pose from two or more of them,
/// a sanity check, and a pose constraint whose information comes from the poles' geometry.
///
/// Per frame:
///   1. map poles within `map_radius_m` of the prior;
///   2. association: a detection may pair with each map pole inside the gate of the prior's
///      planar covariance (x, y, yaw) propagated to the detection, plus `detection_sigma_m`
///      (`gate_chi2`, chi-square with 2 dof);
///   3. every two pairs of different detections and map poles give a planar rigid correction
///      (closed form); the one that explains the most pairs within `inlier_m` wins (ties: the
///      smaller squared error), then a least-squares refit on its inliers;
///   4. sanity check: at least `min_inliers` poles, RMS below `max_rms_m`, the correction inside
///      the prior's gate (`innovation_chi2`, 3 dof), and no rival: another
///      correction more than `rival_distance_m` away explaining >= `rival_ratio` as many poles;
///   5. information: sum over inliers of J^T J / sigma^2, J the 2x3 Jacobian of a pole's position
///      in M with respect to (x, y, yaw) in the body frame. One pole observes two directions
///      (the yaw is then free); directions whose sigma exceeds `max_sigma_m` (yaw scaled by
///      `degeneracy_length_m`) get no information and are named in the report.

#include <string>
#include <vector>

#include "mozard/plugin.h"
#include "mozard/poles/pole_extractor.h"
#include "mozard/poles/pole_map.h"

namespace mozard {
namespace config {
class Section;
}

namespace poles {

struct PoleTrackerOptions {
  double map_radius_m = 50.0;        ///< map poles queried around the prior [m]
  double min_confidence = 0.3;       ///< detections used (PoleDetection::confidence)
  double detection_sigma_m = 0.1;    ///< 1-sigma of a detection against its map pole, per axis [m]
  double gate_chi2 = 13.82;          ///< association gate (chi-square, 2 dof: 99.9 %)
  double prior_min_sigma_m = 0.1;    ///< floors on the prior's sigma in the gates [m]
  double prior_min_yaw_sigma_rad = 0.0174533;  ///< ... [rad] (1 deg)
  double prior_max_sigma_m = 5.0;    ///< a prior looser than this is not tracked [m]
  double inlier_m = 0.4;             ///< a pair within this after the correction is an inlier [m]
  int max_pairs = 60;                ///< candidate pairs kept (closest in gate distance)
  int min_inliers = 2;               ///< poles that must agree (>= 2: a pose needs two)
  double max_rms_m = 0.25;           ///< RMS of the inliers after the refit [m]
  double innovation_chi2 = 16.27;    ///< the correction's gate against the prior (3 dof: 99.9 %)
  double rival_distance_m = 1.0;     ///< a correction this different (or rival_yaw_rad) is a rival
  double rival_yaw_rad = 0.0349066;  ///< (2 deg)
  double rival_ratio = 0.8;          ///< a rival with this share of the inliers makes it ambiguous
  double max_sigma_m = 1.0;          ///< directions less certain get no information [m]
  double degeneracy_length_m = 10.0; ///< yaw scaled by this to compare it with metres [m]
  double information_scale = 1.0;    ///< scales the constraint's information

  bool IsValid(std::string* error) const;
};

void ReadOptions(config::Section& section, PoleTrackerOptions* options);

/// Tracks scans against the pole map. Stateless between frames except for its buffers.
class PoleTracker {
 public:
  explicit PoleTracker(const PoleTrackerOptions& options = {}) : options_(options) {}
  const PoleTrackerOptions& options() const { return options_; }

  /// One frame: detections in B, the prior, the merged map poles near it. The result's stats:
  /// detections, map_poles, pairs, inliers, rms_m, correction_m, correction_yaw_deg,
  /// innovation_chi2, rival_inliers, sigma_x_m, sigma_y_m, sigma_yaw_deg (0 when unobserved).
  plugin::FrameResult Track(Stamp stamp, const std::vector<PoleDetection>& detections,
                            const PoseWithCovariance& prior, const std::vector<PoleLandmark>& map) const;

 private:
  PoleTrackerOptions options_;
};

}  // namespace poles
}  // namespace mozard
