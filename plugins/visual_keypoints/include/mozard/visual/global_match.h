#pragma once
/// \file Visual localization without a pose (issue 20: the fallback where GNSS cannot initialize
/// the estimator): the frame's keypoints are matched by descriptor alone against every map
/// landmark around a rough position (the host's position hint: the latest GNSS fix with its
/// sigma), a pose is found by the tracker's multi-camera RANSAC (P3P in one camera, scored on
/// all; no search window, no heading needed), and it seeds the windowed multi-camera map
/// tracking (MapTracker::Track with a tight prior), whose inliers decide. A global match is a
/// riskier claim than a tracked one: it needs `min_inliers` (20, twice the tracker's) and its
/// RANSAC inliers must clearly outnumber those of a second, different pose found among the
/// matches the first does not explain.

#include <string>
#include <vector>

#include "mozard/map_elements.h"
#include "mozard/measurements.h"
#include "mozard/pose.h"
#include "mozard/visual/map_tracker.h"

namespace mozard::config {
class Section;
}

namespace mozard::visual {

struct GlobalMatchOptions {
  bool enabled = true;
  /// Landmarks within landmark_radius_m (the tracker's query) + 3 x the hint's sigma of the
  /// hint, clamped to [min_radius_m, max_radius_m].
  double min_radius_m = 30.0;
  double max_radius_m = 150.0;
  int max_hamming = 50;         ///< largest descriptor distance of a global match [bits]
  double ratio = 0.8;           ///< best / second best distance over all landmarks
  int ransac_iterations = 2000;  ///< multi-camera RANSAC iterations at most
  double ransac_threshold_px = 4.0;
  int min_inliers = 20;         ///< final inliers (after the windowed tracking) to accept
  /// A second pose from the remaining matches, when different (> 2 m or > 10 deg away), must have
  /// at most this fraction of the best one's RANSAC inliers.
  double max_rival_ratio = 0.6;
  /// [s] at most one attempt per this interval (a global match costs 0.1-0.3 s of CPU; the
  /// frames between wait for the next attempt or for the host's pose).
  double min_interval_s = 1.0;

  bool IsValid(std::string* error) const;
};
/// Reads enabled, min_radius_m, max_radius_m, max_hamming, ratio, ransac_iterations,
/// ransac_threshold_px, min_inliers, max_rival_ratio, min_interval_s.
void ReadOptions(config::Section& section, GlobalMatchOptions* options);

struct GlobalMatchResult {
  bool success = false;
  std::string reason;            ///< why not, or what was found
  int landmarks = 0;             ///< landmarks around the hint
  int matches = 0;               ///< descriptor matches over all cameras
  int ransac_inliers = 0;        ///< of the RANSAC pose
  int rival_inliers = 0;         ///< of a different pose of the remaining matches (0: none)
  TrackingSummary tracking;      ///< the windowed tracking from the global pose
  Pose T_MB;
  /// Information of the pose (pose.h [rho; phi] convention) from the final inliers' reprojection
  /// Jacobians at TrackerOptions::pixel_sigma; full rank on success.
  Matrix6d information = Matrix6d::Zero();
};

/// Localizes `frames` (camera_of_frame as for MapTracker::Track) against `landmarks` (already
/// selected around the hint) without a pose prior.
GlobalMatchResult MatchWithoutPose(const GlobalMatchOptions& options, const MapTracker& tracker,
                                   const std::vector<const CameraFrame*>& frames,
                                   const std::vector<int>& camera_of_frame,
                                   const std::vector<VisualLandmark>& landmarks);

}  // namespace mozard::visual
