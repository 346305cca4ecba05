#pragma once
/// \file Map tracking with road markings (docs/road_markings.md, "Tracking").
///
/// The map's markings near the prior are a painted mask in the plane, blurred by a Gaussian of
/// `blur_m` (coarse to fine). The frame's marking points (body frame) are aligned to it by
/// maximizing sum_i log(outlier_weight + mask(T * p_i)) over the planar correction (x, y, yaw in
/// B). The information is the Hessian of that negative log-likelihood at the solution (observed
/// information): a point on a long line only sees the mask fall off across it, so a continuous line
/// informs lateral position and yaw and nothing along it; the closed ends of dashes, stop lines and crossing bars
/// inform along the road. Directions weaker than `degeneracy_ratio` of the strongest get no
/// information and are named in the report.

#include <cstdint>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "mozard/plugin.h"
#include "mozard/pose.h"
#include "mozard/road_markings/extractor.h"
#include "mozard/road_markings/marking_map.h"

namespace mozard {
namespace config {
class Section;
}
namespace road_markings {

struct MarkingTrackerOptions {
  double map_radius_m = 40.0;    ///< [m] map elements queried around the prior
  double downsample_m = 0.3;     ///< [m] input points: the mean of each cell of this size
  std::vector<double> blur_m = {0.6, 0.12};  ///< [m] mask blur per level, coarse to fine
  int max_iterations = 8;        ///< Newton iterations per level
  double outlier_weight = 0.1;   ///< likelihood of a point off every marking (relative to on one)
  double information_scale = 0.2;  ///< neighbouring points are not independent: information x this
  double degeneracy_ratio = 0.002;  ///< directions weaker than this (relative) get no information
  double degeneracy_length_m = 10.0;  ///< lever arm that makes yaw comparable to metres
  // sanity check
  double length_cell_m = 0.5;        ///< [m] cells that measure metres of marking
  double min_input_marking_m = 4.0;  ///< [m] marking observed in the frame, at least
  double min_map_marking_m = 6.0;    ///< [m] map markings around the prior, at least
  double min_explained = 0.5;        ///< mean mask value of the aligned points (share on paint)
  double max_correction_m = 1.5;     ///< [m]
  double max_correction_yaw_deg = 5.0;
  bool innovation_gate = true;       ///< the correction must agree with the prior (99.9 %)
  double gate_floor_sigma_m = 0.15;  ///< [m] floor of the prior's x/y sigma in the gate
  double gate_floor_sigma_yaw_deg = 1.0;
  // along-track ambiguity: dashes repeat
  std::vector<double> rival_offsets_m = {3.0, 6.0, 9.0};  ///< [m] rival starts along body x, both signs
  double rival_ratio = 0.9;      ///< a distinct rival explaining this share of the best: ambiguous
  double same_solution_m = 0.5;  ///< [m] rivals closer than this are the solution itself

  bool IsValid(std::string* error) const;
};
void ReadOptions(config::Section& section, MarkingTrackerOptions* options);

/// One straight piece of painted strip in M: centre a -> b, half width, and whether each end is
/// a real end of the paint (open ends continue in the next piece).
struct MaskSegment {
  Eigen::Vector2d a = Eigen::Vector2d::Zero(), b = Eigen::Vector2d::Zero();
  Eigen::Vector2d u = Eigen::Vector2d::UnitX();  ///< unit direction a -> b
  double length = 0, half_width = 0.075;
  bool cap_a = true, cap_b = true;
};

/// The blurred painted mask of a set of segments, with a grid index (values in [0, 1]).
class MarkingMask {
 public:
  /// Segments of `elements`; the index covers their surroundings up to `reach_m`.
  void Build(const std::vector<const MarkingElement*>& elements, double reach_m);
  /// Mask value at p for blur sigma, its gradient and its Hessian (each may be null; the
  /// Hessian is used only with the gradient).
  double Value(const Eigen::Vector2d& p, double sigma, Eigen::Vector2d* gradient,
               Eigen::Matrix2d* hessian = nullptr) const;
  const std::vector<MaskSegment>& segments() const { return segments_; }

 private:
  std::vector<MaskSegment> segments_;
  double cell_ = 2.0;
  Eigen::Vector2d origin_ = Eigen::Vector2d::Zero();
  int nx_ = 0, ny_ = 0;
  std::vector<int> start_, items_;  // CSR: cell -> segment indices
};

class MarkingTracker {
 public:
  explicit MarkingTracker(const MarkingTrackerOptions& options = {});
  const MarkingTrackerOptions& options() const { return options_; }

  /// One frame: marking points in B, the prior T_MB with its covariance (body frame, may be
  /// null: no gate, no rivals) and the map. Accepted: one PoseConstraint (x, y, yaw).
  plugin::FrameResult Track(const std::vector<MarkingPoint>& points_B, Stamp stamp, const Pose& prior,
                            const Matrix6d* prior_covariance, const plugin::MapAccess& map);
  void ClearCache() { cache_.clear(); }

 private:
  struct Alignment;
  Alignment Align(const std::vector<Eigen::Vector3d>& points, const Pose& start,
                  const std::vector<double>& levels) const;

  MarkingTrackerOptions options_;
  MarkingMask mask_;
  std::unordered_map<std::int64_t, MarkingElement> cache_;  ///< decoded elements by id
};

}  // namespace road_markings
}  // namespace mozard
