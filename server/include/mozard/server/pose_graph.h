#pragma once
/// \file The shared pose graph: a sliding window of vehicle poses T_MB on Ceres.
///
/// Nodes are poses at the stamps of frames; consecutive nodes are joined by wheel-odometry
/// relative factors. Absolute pose factors (curbs), position factors (GNSS) and plugin cost
/// functions (visual reprojection) attach to the node at their stamp. When the window is full
/// the oldest node is marginalized: its unary factors (prior and map constraints), linearized at
/// the current estimate, give a Gaussian on it that is carried through the odometry edge into a
/// prior on the next node (exact for the chain up to linearization; the robust losses are
/// evaluated at the current estimate). See docs/plugins.md for what plugins may add.
///
/// The Ceres problem lives as long as the window: an update adds one pose and its factors and
/// removes the marginalized one (enable_fast_removal), and the solver starts from the previous
/// solution (warm start).

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "mozard/plugin.h"
#include "mozard/pose.h"
#include "mozard/stamp.h"

namespace ceres {
class Problem;
}
namespace mozard::config {
class Section;
}

namespace mozard::server {

struct PoseGraphOptions {
  int window_size = 20;                ///< poses kept in the window, >= 2
  int max_iterations = 10;             ///< Levenberg-Marquardt iterations per update
  double pose_loss_scale = 3.0;        ///< Huber threshold on whitened pose residuals [sigma]; 0: none
  double position_loss_scale = 3.0;    ///< Huber threshold on whitened position residuals; 0: none
  bool compute_covariance = true;      ///< covariance of the newest pose after each update
                                       ///< (from the window's Gauss-Newton Hessian)
  /// Ceres' linear solver: sparse_normal_cholesky, dense_normal_cholesky, dense_qr, dense_schur
  /// or sparse_schur (bench/host compares them; docs/benchmarks.md).
  std::string linear_solver = "sparse_normal_cholesky";
  /// Analytic Jacobians for the graph's own factors (odometry, pose, position); false: Ceres'
  /// automatic differentiation of the same residuals (the reference; slower).
  bool analytic_jacobians = true;
  /// How the newest pose's covariance is computed: "chain" eliminates the window's block-
  /// tridiagonal Hessian node by node (every factor touches one pose or two consecutive ones);
  /// "sparse" factors the whole Hessian with a sparse LDLT (the reference; slower).
  std::string covariance_method = "chain";

  bool IsValid(std::string* error) const;
};
void ReadOptions(config::Section& section, PoseGraphOptions* options);

/// What one Optimize() did.
struct GraphUpdateSummary {
  int nodes = 0;
  int residual_blocks = 0;
  int iterations = 0;
  double initial_cost = 0.0;
  double final_cost = 0.0;
  bool converged = false;
  bool covariance_ok = false;
  double solve_ms = 0.0;       ///< the Ceres solve
  double covariance_ms = 0.0;  ///< the covariance of the newest pose
  std::string BriefReport() const;
};

/// Counts of factors by kind ("odometry", "pose", "position", "prior", or a CostConstraint kind).
using ConstraintCounts = std::map<std::string, int>;

class PoseGraph {
 public:
  explicit PoseGraph(const PoseGraphOptions& options = {});
  ~PoseGraph();
  PoseGraph(const PoseGraph&) = delete;
  PoseGraph& operator=(const PoseGraph&) = delete;

  /// Drops everything; the next call must be Initialize().
  void Reset();
  /// Starts the window with one pose and a prior on it (full-rank covariance, pose.h convention).
  void Initialize(Stamp stamp, const PoseWithCovariance& prior);
  bool initialized() const { return !nodes_.empty(); }

  /// Appends a pose at `stamp` (> newest stamp), joined to the newest one by the relative motion
  /// T_ij with its covariance. Its initial value is newest * T_ij. Marginalizes the oldest pose when
  /// the window is full. False (and nothing added) when `stamp` is not after the newest node.
  bool AddNode(Stamp stamp, const Pose& T_ij, const Covariance6d& covariance);

  /// Attach to the node with exactly the constraint's stamp; false when there is none.
  bool AddPoseConstraint(const plugin::PoseConstraint& constraint);
  bool AddPositionConstraint(const plugin::PositionConstraint& constraint);
  /// The plugin's cost and loss are used as they are (not owned: the shared_ptrs are kept).
  bool AddCostConstraint(const plugin::CostConstraint& constraint);

  /// Solves the window and (optionally) the covariance of the newest pose.
  GraphUpdateSummary Optimize();

  int size() const { return static_cast<int>(nodes_.size()); }
  Stamp newest_stamp() const;
  Stamp oldest_stamp() const;
  bool HasNode(Stamp stamp) const;
  /// The estimate of the node at `stamp` (Identity when absent).
  Pose PoseAt(Stamp stamp) const;
  /// The newest pose with the covariance of the last Optimize(); before any Optimize() (or when
  /// the covariance failed) the covariance is the prior propagated by odometry.
  PoseWithCovariance Newest() const;
  /// Factors attached to the node at `stamp`, by kind (including its incoming odometry edge).
  ConstraintCounts ConstraintsAt(Stamp stamp) const;
  /// Number of poses marginalized so far.
  std::int64_t marginalized() const { return marginalized_; }

 private:
  struct Factor;
  struct Node;
  struct Workspace;
  void MarginalizeOldest();
  bool NewestTangentCovariance(Matrix6d* tangent) const;
  bool NewestTangentCovarianceSparse(Matrix6d* tangent) const;
  void AddFactor(Node* node, const std::string& kind, std::shared_ptr<ceres::CostFunction> cost,
                 std::shared_ptr<ceres::LossFunction> loss, bool position_only);
  Node* Find(Stamp stamp) const;

  PoseGraphOptions options_;
  std::unique_ptr<ceres::Problem> problem_;
  std::unique_ptr<Workspace> workspace_;  ///< buffers reused across updates (no allocation)
  std::vector<std::unique_ptr<Node>> nodes_;  ///< oldest first; Node addresses are stable
  Covariance6d newest_covariance_ = Covariance6d::Identity();
  std::int64_t marginalized_ = 0;
};

}  // namespace mozard::server
