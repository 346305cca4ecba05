#pragma once
/// \file Our Normal Distributions Transform (Magnusson 2009, point-to-distribution) for curb
/// alignment, planar form: the map cloud's distributions live on a 2D grid in the map's xy plane,
/// and the registration estimates a planar correction (x, y, yaw) applied in the source (body)
/// frame: p_M = T_MS * A(x, y, yaw) * p_S.
///
/// Why planar: curb points lie on the road surface. Their z spread (curb height, ~0.15 m) carries
/// no pose information a LiDAR-curb pair could trust, and 3D cells of line-like curbs are doubly
/// degenerate. z, roll and pitch are taken from the prior and are reported as unobserved.
///
/// Speed: map cells are built once per map region (`NdtMap`, cached by the tracker), neighbour
/// cells are found by index (each grid cell holds the list of occupied cells of its 3x3 block,
/// gated at one cell size from the cell mean — the same set PCL finds by radius search over cell
/// centroids), and each iteration is one Newton step on the analytic gradient and Hessian; the
/// derivatives are evaluated at the trial point, so an accepted step costs one pass over the
/// points (a backtracking line search only when the full step does not decrease the cost).

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/pose.h"

namespace mozard {
namespace config {
class Section;
}

namespace curbstones {

/// Options of our NDT. Defaults follow pcl::NormalDistributionsTransform where it has one.
struct NdtOptions {
  double resolution_m = 1.0;           ///< grid cell size [m]
  int min_points_per_cell = 3;         ///< cells with fewer map points get no distribution
  double eigen_ratio = 0.01;           ///< min/max covariance eigenvalue clamp (Magnusson, PCL)
  /// Floor of a cell's standard deviation [m]. Thin curb cells (2-3 cm) make the cost a narrow
  /// well; 0.1 m keeps a useful basin and still centres on the curb.
  double min_sigma_m = 0.10;
  /// A cell whose min/max eigenvalue ratio (before the clamp) is below this is line-like: its
  /// along-line direction gives no information (NdtMap::Cell::normal_information).
  double line_ratio = 0.1;
  double outlier_ratio = 0.55;         ///< mixture weight of the uniform outlier part (PCL: 0.55)
  int max_iterations = 35;             ///< Newton iterations per alignment (PCL default 35)
  double transformation_epsilon = 1e-3;  ///< stop when |step| (m, and rad x 1 m) is below this
  double max_step_m = 1.0;             ///< translation step clamp per iteration [m]
  double max_step_yaw_rad = 0.15;      ///< yaw step clamp per iteration [rad]
  int max_grid_cells = 4000000;        ///< refuse map regions whose grid would exceed this

  bool IsValid(std::string* error) const;
};

/// Reads the keys of NdtOptions from `section` (key names as the fields, without unit suffixes:
/// resolution, min_points_per_cell, eigen_ratio, min_sigma, line_ratio, outlier_ratio, max_iterations,
/// transformation_epsilon, max_step, max_step_yaw, max_grid_cells) and validates them.
void ReadOptions(config::Section& section, NdtOptions* options);

/// A planar correction in the source frame: rotation yaw about the source z axis, then the
/// translation (x, y, 0).
struct PlanarCorrection {
  double x = 0.0, y = 0.0, yaw = 0.0;
  Pose ToPose() const;
  Eigen::Vector3d vector() const { return {x, y, yaw}; }
};

/// The map side of NDT: normal distributions of the map cloud on a dense 2D grid.
class NdtMap {
 public:
  struct Cell {
    Eigen::Vector2d mean = Eigen::Vector2d::Zero();
    Eigen::Matrix2d information = Eigen::Matrix2d::Zero();  ///< inverse regularized covariance
    /// What the cell says about the pose: its information without the direction along a
    /// line-like cell (a curb piece fixes nothing along itself; the regularized extent along it
    /// is an artifact of the clamp). Equal to `information` for blob-like cells (corners).
    Eigen::Matrix2d normal_information = Eigen::Matrix2d::Zero();
    int count = 0;
  };

  NdtMap() = default;
  /// Builds the grid from map points (xy used). False with a message when the points are empty
  /// or their extent needs more than options.max_grid_cells cells.
  bool Build(const std::vector<Eigen::Vector3f>& points_M, const NdtOptions& options,
             std::string* error);

  bool empty() const { return cells_.empty(); }
  double resolution() const { return resolution_; }
  int num_cells() const { return static_cast<int>(cells_.size()); }
  int num_points() const { return num_points_; }
  const std::vector<Cell>& cells() const { return cells_; }

  /// Calls f(cell_index, cell) for every cell whose mean is within one resolution of q.
  template <typename F>
  void ForEachNeighbour(const Eigen::Vector2d& q, F&& f) const;

 private:
  double resolution_ = 1.0;
  double inv_resolution_ = 1.0;
  Eigen::Vector2d origin_ = Eigen::Vector2d::Zero();  ///< corner of grid cell (0, 0)
  int nx_ = 0, ny_ = 0;
  /// Candidates by index: for each cell of the grid padded by one cell on every side
  /// ((nx + 2) x (ny + 2), row-major), the occupied cells of its 3x3 block whose mean can pass
  /// the gate from somewhere in the cell, as a CSR list
  /// (`candidates_[begin_[g] .. begin_[g + 1])`). A point's candidates are one lookup away.
  std::vector<std::int32_t> begin_;
  std::vector<std::int32_t> candidates_;
  std::vector<Cell> cells_;
  int num_points_ = 0;
};

/// What one alignment did.
struct NdtSummary {
  PlanarCorrection correction;   ///< the estimate A
  bool converged = false;        ///< the step fell below transformation_epsilon
  int iterations = 0;
  double score = 0.0;            ///< Magnusson's mean likelihood of the aligned points (as PCL's
                                 ///< getTransformationProbability)
  double initial_score = 0.0;    ///< the same at the initial guess
  int points = 0;                ///< source points used
  int points_with_cells = 0;     ///< source points with at least one neighbour cell at the end
  int cells_matched = 0;         ///< distinct map cells that matched at the end
  /// Hessian of the NDT cost (negative score sum) w.r.t. (x, y, yaw) at the estimate.
  Eigen::Matrix3d hessian = Eigen::Matrix3d::Zero();
  /// Its Gauss-Newton part divided by -d1*d2 (sum of exp-weighted J^T Sigma^-1 J), with each
  /// cell's normal_information for Sigma^-1: positive semidefinite, in 1/m^2 (x, y) and 1/rad^2
  /// (yaw), the information the points give; nothing along straight curbs.
  Eigen::Matrix3d information = Eigen::Matrix3d::Zero();
  std::string BriefReport() const;
};

/// Our NDT registration (stateless besides its options; thread-safe).
class Ndt {
 public:
  explicit Ndt(const NdtOptions& options = NdtOptions());
  const NdtOptions& options() const { return options_; }

  /// Aligns `points_S` to `map`, starting from `initial`: minimizes the NDT cost of
  /// T_MS * A * p over A. `T_MS` carries z, roll and pitch (kept fixed). With `evaluate_at_end`
  /// the summary's score, Hessian, information and cell counts are evaluated at the estimate
  /// (one more pass over the points); without, score, Hessian and points_with_cells are those
  /// of the last pass (at the estimate, or one step below transformation_epsilon before it),
  /// information and cells_matched stay zero: for a pass whose correction alone is used.
  NdtSummary Align(const NdtMap& map, const std::vector<Eigen::Vector3f>& points_S,
                   const Pose& T_MS, const PlanarCorrection& initial = PlanarCorrection(),
                   bool evaluate_at_end = true) const;

  /// The summary of `correction` without optimizing (iterations 0): score, Hessian, information.
  NdtSummary Evaluate(const NdtMap& map, const std::vector<Eigen::Vector3f>& points_S,
                      const Pose& T_MS, const PlanarCorrection& correction) const;

  /// Per-point likelihood score (sum over neighbour cells of -d1 exp(-d2/2 m)) at `correction`.
  std::vector<double> PointScores(const NdtMap& map, const std::vector<Eigen::Vector3f>& points_S,
                                  const Pose& T_MS, const PlanarCorrection& correction) const;

  /// The NDT cost (sum over points and neighbour cells of d1 exp(-d2/2 m); negative, lower is
  /// better) at `correction`, with its analytic gradient and Hessian w.r.t. (x, y, yaw) when
  /// asked (diagnostics and derivative tests).
  double Cost(const NdtMap& map, const std::vector<Eigen::Vector3f>& points_S, const Pose& T_MS,
              const PlanarCorrection& correction, Eigen::Vector3d* gradient = nullptr,
              Eigen::Matrix3d* hessian = nullptr) const;

  /// The Gaussian mixture constants d1 (< 0) and d2 (> 0) of Magnusson's eq. 6.8 for 2D cells.
  double d1() const { return d1_; }
  double d2() const { return d2_; }

 private:
  NdtOptions options_;
  double d1_ = 0.0, d2_ = 0.0;
};

// ---- inline ---------------------------------------------------------------------------------------

template <typename F>
void NdtMap::ForEachNeighbour(const Eigen::Vector2d& q, F&& f) const {
  const double gx = (q.x() - origin_.x()) * inv_resolution_ + 1.0;  // padded grid coordinates
  const double gy = (q.y() - origin_.y()) * inv_resolution_ + 1.0;
  if (!(gx >= 0.0 && gy >= 0.0 && gx < nx_ + 2.0 && gy < ny_ + 2.0)) return;
  const std::size_t g = static_cast<std::size_t>(static_cast<int>(gy)) * (nx_ + 2) +
                        static_cast<std::size_t>(static_cast<int>(gx));
  const double gate2 = resolution_ * resolution_;
  const std::int32_t* it = candidates_.data() + begin_[g];
  const std::int32_t* end = candidates_.data() + begin_[g + 1];
  for (; it != end; ++it) {
    const Cell& cell = cells_[*it];
    if ((q - cell.mean).squaredNorm() > gate2) continue;
    f(*it, cell);
  }
}

}  // namespace curbstones
}  // namespace mozard
