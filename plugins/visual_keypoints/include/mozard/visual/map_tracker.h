#pragma once
/// \file 2D-3D map tracking (VIZARD): map landmarks are projected into every camera of the rig with
/// the pose prior, matched to the frame's keypoints locally in image space (a search window from
/// the prior's covariance), then the body pose is found by a multi-camera PnP RANSAC and refined
/// jointly over all cameras. Success = at least `min_inliers` inlier landmark observations after
/// the optimization (the paper's criterion).

#include <string>
#include <vector>

#include "mozard/map_elements.h"
#include "mozard/measurements.h"
#include "mozard/pose.h"
#include "mozard/visual/camera.h"

namespace mozard::config {
class Section;
}

namespace mozard::visual {

struct TrackerOptions {
  double max_landmark_range_m = 80.0;  ///< landmarks farther from the camera are not projected
  double window_sigmas = 3.0;     ///< search window = this many std devs of the projected prior
  double min_window_px = 10.0;    ///< window radius bounds [px]
  double max_window_px = 120.0;
  int max_hamming = 64;           ///< largest descriptor distance of a match [bits]
  double ratio = 0.9;             ///< best / second best distance must be below this
  double ransac_threshold_px = 4.0;  ///< inlier reprojection error in RANSAC and at the end [px]
  int ransac_max_iterations = 100;
  double ransac_confidence = 0.999;
  double pixel_sigma = 1.0;       ///< measurement std dev of a keypoint [px] (constraint weight)
  double huber_px = 2.0;          ///< robust loss scale [px]
  int refine_iterations = 10;     ///< Gauss-Newton iterations per refinement round
  int max_refine_points = 400;    ///< refinement runs on at most this many (spread) inliers
  int seed_landmarks = 400;       ///< landmarks matched with the prior's windows for a first pose
  double refined_window_px = 6.0;   ///< window radius around projections with the seed pose [px]
  int min_inliers = 10;           ///< success criterion (the paper: 10)
  /// Sanity check against the prior: the tracked pose is refused when its squared Mahalanobis
  /// distance from the prior, under the prior's covariance plus the pose's own (the inverse of
  /// its information, inflated by `information_scale`), exceeds this (6 dof; 22.46 = chi2 at
  /// 0.999). A pose a few consistent matches around a wrong seed support, drifting away from
  /// the odometry, is refused instead of confirming itself; 0 turns the check off.
  double max_prior_chi2 = 22.46;
  /// The tracked pose's covariance in the check = (information / this)^-1: the information from
  /// pixel_sigma is optimistic (correlated errors, landmark positions taken as exact).
  double information_scale = 10.0;

  bool IsValid(std::string* error) const;
};
void ReadOptions(config::Section& section, TrackerOptions* options);

/// One 2D-3D correspondence: keypoint `keypoint` of camera `camera` observes landmark `landmark`.
struct LandmarkMatch {
  int camera = 0;         ///< index into the tracker's cameras
  int keypoint = 0;       ///< index into that camera frame's keypoints
  int landmark = 0;       ///< index into the landmark list given to Track()
  int distance = 0;       ///< Hamming distance
};

struct TrackingSummary {
  bool success = false;
  std::string reason;    ///< why it failed (empty on success)
  Pose T_MB;             ///< the estimated pose (the prior when no pose was found)
  int landmarks = 0;     ///< landmarks given (the radius query)
  int candidates = 0;    ///< landmark projections that fell into an image
  int matched = 0;       ///< descriptor matches in the search windows
  int inliers = 0;       ///< matches consistent with the optimized pose
  int ransac_iterations = 0;
  bool seeded = false;   ///< the seed stage found a pose (small windows for all landmarks)
  double final_rms_px = 0.0;  ///< RMS reprojection error of the inliers [px]
  double prior_chi2 = 0.0;    ///< squared Mahalanobis distance of the tracked pose from the prior
  /// Information of T_MB (pose.h's [rho phi] convention) from all inliers at the estimate: the
  /// Huber-weighted Gauss-Newton Hessian of their reprojection errors / pixel_sigma^2, i.e. the
  /// landmarks marginalized (they are fixed map points). Zero when not successful.
  Matrix6d information = Matrix6d::Zero();
  double match_cpu_ms = 0.0;  ///< thread CPU time of projection + descriptor matching [ms]
  double pose_cpu_ms = 0.0;   ///< thread CPU time of RANSAC + refinement + information [ms]
  std::vector<LandmarkMatch> matches;         ///< all matches
  std::vector<LandmarkMatch> inlier_matches;  ///< the inliers
  std::string BriefReport() const;
};

/// The tracker's sanity check: squared Mahalanobis distance of `tracked` from `prior` (pose.h's
/// body-frame convention) under the prior's covariance plus (information / information_scale)^-1
/// (left out when the information is not positive definite); 0 when the sum is not positive
/// definite.
double PriorChi2(const Pose& tracked, const Matrix6d& information, const PoseWithCovariance& prior,
                 double information_scale);

/// Tracks one rig frame against map landmarks. Stateless between frames; thread-compatible.
class MapTracker {
 public:
  MapTracker(const TrackerOptions& options, std::vector<Camera> cameras);

  const std::vector<Camera>& cameras() const { return cameras_; }
  const TrackerOptions& options() const { return options_; }
  /// Index of a camera by name, -1 when unknown.
  int CameraIndex(const std::string& name) const;

  /// `frames[i]` belongs to camera `camera_of_frame[i]` (an index into cameras()); frames need
  /// keypoints and descriptors. `prior` is T_MB with its covariance (pose.h convention).
  TrackingSummary Track(const std::vector<const CameraFrame*>& frames,
                        const std::vector<int>& camera_of_frame, const PoseWithCovariance& prior,
                        const std::vector<VisualLandmark>& landmarks) const;

  /// The multi-camera RANSAC and refinement of Track on given matches, without a prior (the
  /// first hypothesis is `initial`, usually far off): for global matches (global_match.h).
  /// `ransac_iterations` replaces ransac_max_iterations. Writes the pose and the indices into
  /// `matches` of the inliers; false when degenerate or with fewer than 4 matches.
  bool EstimateFromMatches(const std::vector<const CameraFrame*>& frames,
                           const std::vector<VisualLandmark>& landmarks,
                           const std::vector<LandmarkMatch>& matches, const Pose& initial,
                           int ransac_iterations, Pose* T_MB, std::vector<int>* inliers) const;

 private:
  TrackerOptions options_;
  std::vector<Camera> cameras_;
};

}  // namespace mozard::visual
