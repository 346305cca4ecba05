#pragma once
/// \file Height alignment of curb detections: the z, roll and pitch part of the curb constraint.
///
/// The planar NDT (ndt.h) fixes x, y and yaw. The paper registers with a 3-D NDT, so its
/// constraint T_est = T̂ * T_align also carries height, roll and pitch; without them a vehicle
/// that only curbs localize (parks, fields) dead-reckons its height and attitude, which drifts
/// by metres within a minute and then breaks every modality that projects 3-D map points (the
/// visual tracker). Curb tops are a height field of the road edge: after the planar alignment,
/// each input point is paired with the mean height of the map curb points in its grid cell, and
/// a robust linear least-squares fit gives the body-frame correction (dz, roll, pitch) with its
/// information (one independent measurement per matched cell, as for the NDT). Directions the
/// points do not span (one straight curb: roll) get no information.
#include <string>
#include <unordered_map>
#include <vector>

#include <Eigen/Core>

#include "mozard/pose.h"

namespace mozard {
namespace config {
class Section;
}
namespace curbstones {

struct HeightAlignmentOptions {
  bool enabled = true;
  double cell_m = 0.5;           ///< grid cell of the map height field [m]
  /// A pair whose residual differs from the median residual by more than this is an outlier
  /// (a detection on a parked car, a map point of another level) [m].
  double max_deviation_m = 0.15;
  /// Standard deviation of one matched cell's height difference [m]: detection noise of both
  /// sessions plus curb-height variation within a cell.
  double sigma_m = 0.10;
  /// Fewer distinct map cells among the inlier pairs: no height information at all. Counted in
  /// cells (curb length / cell), not points, so that the rule means the same for a sparse and a
  /// dense sensor: the default, 8 cells of 0.5 m, is 4 m of curb.
  int min_cells = 8;
  /// Eigen-directions of the (dz, roll*L, pitch*L) information weaker than this fraction of
  /// the strongest get no information (L = degeneracy_length_m).
  double degeneracy_ratio = 0.01;
  double degeneracy_length_m = 10.0;
  bool IsValid(std::string* error) const;
};

/// Reads the `height:` block of config/curbstones.yaml (tracking): enabled, cell, max_deviation,
/// sigma, min_cells, degeneracy_ratio, degeneracy_length.
void ReadOptions(config::Section& section, HeightAlignmentOptions* options);

/// Mean curb point per square cell of a map cloud (M frame), built once per map cloud.
class HeightField {
 public:
  HeightField() = default;
  HeightField(const std::vector<Eigen::Vector3f>& points_M, double cell_m);
  /// Mean z of the map cell whose mean (x, y) is nearest to (x, y), among the cell of (x, y)
  /// and its 8 neighbours, and at most one cell size away (a curb that runs along a cell border
  /// still pairs with its detections); false when there is none.
  bool Lookup(double x, double y, double* z, std::int64_t* cell = nullptr) const;
  bool empty() const { return cells_.empty(); }

 private:
  /// Shifts as unsigned: a left shift of a negative cell index is undefined behaviour in C++17.
  std::int64_t Key(std::int64_t ix, std::int64_t iy) const {
    return static_cast<std::int64_t>((static_cast<std::uint64_t>(ix) << 32) ^
                                     (static_cast<std::uint64_t>(iy) & 0xffffffffULL));
  }
  double cell_m_ = 0.5;
  std::unordered_map<std::int64_t, Eigen::Vector3f> cells_;  ///< mean point per cell
};

struct HeightAlignment {
  bool observed = false;     ///< some direction got information
  Eigen::Vector3d delta = Eigen::Vector3d::Zero();  ///< body-frame (dz [m], roll, pitch [rad])
  /// Information of (rho_z, phi_x, phi_y) in the pose.h convention; zero rows where unobserved.
  Eigen::Matrix3d information = Eigen::Matrix3d::Zero();
  int pairs = 0;             ///< input points with a map cell
  int inliers = 0;           ///< pairs within max_deviation of the median
  int pair_cells = 0;        ///< distinct map cells of the pairs
  int cells = 0;             ///< distinct map cells of the inliers
  double rms_m = 0.0;        ///< inlier residual RMS after the fit
  int degenerate_directions = 0;
  std::string reason;        ///< why nothing was observed
  /// The body-frame perturbation [rho; phi] of pose.h (dz, roll, pitch set; others zero).
  Vector6d Perturbation() const;
};

/// Fits the body-frame (dz, roll, pitch) that brings `points_B`, placed at `T_MB`, onto the
/// height field. Pure function; never fails hard (the result says what it observed).
HeightAlignment AlignHeights(const HeightField& field, const std::vector<Eigen::Vector3f>& points_B,
                             const Pose& T_MB, const HeightAlignmentOptions& options);

}  // namespace curbstones
}  // namespace mozard
