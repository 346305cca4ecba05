#pragma once
/// \file Curbstone map-tracking per LiDAR frame (paper §III-B):
///   1. prior T̂_MB;
///   2. reference retrieval and its map cloud (cached: the NDT map of a reference vertex is built
///      once and reused by every frame that picks the same reference);
///   3. sanity check, part 1: both clouds above their minimum point counts;
///   4. NDT of the input curbs (body frame, placed with the prior) to the map cloud;
///   5. fixed-ratio outlier removal (worst-fitting input points) and refinement;
///   6. sanity check, part 2: Magnusson's mean likelihood >= P_min, plausible correction, and
///      no rival alignment from a mirrored or laterally shifted start scores nearly as well
///      (ambiguity.h);
///   7. the constraint T_est = T̂_MB * T_align with its information from the NDT Hessian in the
///      body-frame [rho; phi] convention of pose.h, with no information along directions the
///      curbs do not observe (eigenvalues below degeneracy_ratio are zeroed);
///   8. the height alignment (height_alignment.h): z, roll and pitch of T_align from the curb
///      tops' heights, so the constraint is 6-DoF as the paper's 3-D NDT gives (where the points
///      span those directions).

#include <cstdint>
#include <list>
#include <memory>
#include <string>

#include "mozard/curbstones/ambiguity.h"
#include "mozard/curbstones/height_alignment.h"
#include "mozard/curbstones/ndt.h"
#include "mozard/curbstones/reference_retrieval.h"
#include "mozard/curbstones/sanity_check.h"
#include "mozard/measurements.h"
#include "mozard/plugin.h"
#include "mozard/pose.h"

namespace mozard {
namespace config {
class Section;
}

namespace curbstones {

/// Registration backend: ours (ndt.h) or pcl::NormalDistributionsTransform (the paper's choice,
/// kept as the reference). Scores, outlier ranking and information are always evaluated with our
/// NDT model, so the sanity check means the same for both.
enum class NdtImplementation { kOurs, kPcl };

struct CurbTrackerOptions {
  NdtImplementation implementation = NdtImplementation::kOurs;
  NdtOptions ndt;
  /// The first (coarse) alignment uses cells with this standard-deviation floor [m]: a wide
  /// basin of convergence (a 0.5 m / 3 deg prior error); the refinement then uses ndt.min_sigma.
  double coarse_min_sigma_m = 0.20;
  /// The coarse alignment stops when its step is below this (ndt.transformation_epsilon for the
  /// refinement): its result only starts the refinement, which converges to the fine tolerance
  /// anyway (ours; bench_curb_tracking: 15 % less time, equal errors).
  double coarse_epsilon = 0.01;
  ReferenceRetrievalOptions retrieval;
  SanityCheckOptions sanity;
  /// Fraction of the worst-fitting input points removed before the refinement (occlusion,
  /// parked cars, detections in only one cloud). The paper's "fixed ratio"; value ours.
  double outlier_ratio = 0.10;
  /// Information scaling: the NDT information counts one independent measurement per matched
  /// map cell (not per point: points of one cell are strongly correlated), times this factor,
  /// which inflates the cell's variance for map and detection biases (0.1: ~3x the std. dev.).
  double information_scale = 0.1;
  /// Eigen-directions of the planar information (yaw scaled by degeneracy_length) weaker than
  /// this fraction of the strongest get no information. With line-like cells giving nothing
  /// along themselves (NdtOptions::line_ratio) a straight curb's along-road eigenvalue is 0; a
  /// 20 m bend seen from inside it gives ~0.013, intersections and roundabouts >= 0.1.
  double degeneracy_ratio = 0.002;
  double degeneracy_length_m = 10.0;  ///< lever arm that makes yaw comparable to metres
  int cache_size = 8;                 ///< reference map clouds kept (LRU)
  /// z, roll and pitch from the curb heights (the `height:` sub-block).
  HeightAlignmentOptions height;
  /// Rival alignments (mirrored, a lane or a street away) that score nearly as well: the frame
  /// is not accepted (the `ambiguity:` sub-block, ambiguity.h).
  AmbiguityOptions ambiguity;

  bool IsValid(std::string* error) const;
};

/// Reads the `tracking:` block of config/curbstones.yaml: outlier_ratio, coarse_min_sigma,
/// coarse_epsilon, information_scale,
/// degeneracy_ratio, degeneracy_length, cache_size, and the sub-blocks `ndt:` (with
/// `implementation: ours|pcl` and the NdtOptions keys), `retrieval:`, `sanity:` and `height:`.
void ReadOptions(config::Section& section, CurbTrackerOptions* options);

/// The planar information of an alignment as a constraint: `information` in the body-frame
/// [rho; phi] convention (6x6, rank <= 3), and what is (not) observed.
struct ConstraintInformation {
  Matrix6d information = Matrix6d::Zero();
  int degenerate_directions = 0;       ///< planar directions given no information (0..3)
  double weakest_eigen_ratio = 0.0;    ///< smallest / largest normalized eigenvalue
  std::string weakest_direction;       ///< "body x", "body y", "yaw", or a mix ("body x + yaw")
  /// Per planar axis (x, y, yaw): true when it lies mostly (> 50 %) in the zeroed directions.
  bool unobserved[3] = {false, false, false};
};

/// Turns the planar NDT information at correction `c` (w.r.t. (x, y, yaw) of A) into the
/// constraint's 6x6 information at T_est = T̂ * A.
ConstraintInformation PlanarInformationToConstraint(const Eigen::Matrix3d& planar_information,
                                                    const PlanarCorrection& c,
                                                    double degeneracy_ratio,
                                                    double degeneracy_length_m);

class CurbTracker {
 public:
  explicit CurbTracker(const CurbTrackerOptions& options = {});
  ~CurbTracker();
  CurbTracker(const CurbTracker&) = delete;
  CurbTracker& operator=(const CurbTracker&) = delete;

  const CurbTrackerOptions& options() const { return options_; }

  /// Tracks one frame of curb detections against the map. The result carries the constraint
  /// when accepted, and always stats (input_points, map_points, score, iterations,
  /// inlier_ratio, weakest_eigen, ...) and a reason.
  /// With `prior_covariance` (pose.h convention) the correction must also agree with the prior:
  /// the innovation gate of SanityCheck::CheckConsistency.
  plugin::FrameResult Track(const CurbObservation& curbs, const Pose& T_MB_prior,
                            const plugin::MapAccess& map,
                            const Covariance6d* prior_covariance = nullptr);

  int cache_hits() const { return cache_hits_; }
  int cache_misses() const { return cache_misses_; }
  /// Drops all cached reference maps (after the map changed).
  void ClearCache();

 private:
  struct CacheEntry;
  const CacheEntry* Lookup(const Reference& reference, const plugin::MapAccess& map, bool* hit,
                           std::string* error);

  CurbTrackerOptions options_;
  ReferenceRetrieval retrieval_;
  SanityCheck sanity_;
  Ndt ndt_;
  Ndt coarse_ndt_;  ///< ndt_ with transformation_epsilon = coarse_epsilon
  std::list<std::unique_ptr<CacheEntry>> cache_;  ///< most recently used first
  int cache_hits_ = 0, cache_misses_ = 0;
};

}  // namespace curbstones
}  // namespace mozard
