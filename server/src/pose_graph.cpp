#include "mozard/server/pose_graph.h"

#include <algorithm>
#include <chrono>
#include <cstdio>

#include <ceres/ceres.h>
#include <Eigen/Cholesky>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>

#include "mozard/core/config.h"
#include "mozard/server/factors.h"
#include "mozard/server/odometry.h"

namespace mozard::server {

bool PoseGraphOptions::IsValid(std::string* error) const {
  auto fail = [error](const std::string& message) {
    if (error) *error = message;
    return false;
  };
  if (window_size < 2) return fail("window_size: must be >= 2");
  if (window_size > 1000) return fail("window_size: must be <= 1000");
  if (max_iterations < 1) return fail("max_iterations: must be >= 1");
  if (!(pose_loss_scale >= 0)) return fail("pose_loss_scale: must be >= 0 (0: no robust loss)");
  if (!(position_loss_scale >= 0)) return fail("position_loss_scale: must be >= 0 (0: no robust loss)");
  return true;
}

void ReadOptions(config::Section& section, PoseGraphOptions* o) {
  section.Get("window_size", &o->window_size);
  section.Get("max_iterations", &o->max_iterations);
  section.Get("pose_loss_scale", &o->pose_loss_scale);
  section.Get("position_loss_scale", &o->position_loss_scale);
  section.Get("compute_covariance", &o->compute_covariance);
  section.Validate([o](std::string* e) { return o->IsValid(e); });
}

std::string GraphUpdateSummary::BriefReport() const {
  char buf[200];
  std::snprintf(buf, sizeof(buf),
                "graph: %d poses, %d factors, %d iterations, cost %.4g -> %.4g, %s, %.2f ms solve, "
                "%.2f ms covariance%s",
                nodes, residual_blocks, iterations, initial_cost, final_cost,
                converged ? "converged" : "not converged", solve_ms, covariance_ms,
                covariance_ok ? "" : " (covariance failed)");
  return buf;
}

struct PoseGraph::Factor {
  std::string kind;
  std::shared_ptr<ceres::CostFunction> cost;
  std::shared_ptr<ceres::LossFunction> loss;
  bool position_only = false;
  ceres::ResidualBlockId id = nullptr;
};

struct PoseGraph::Node {
  Stamp stamp;
  double p[3] = {0, 0, 0};
  double q[4] = {0, 0, 0, 1};
  std::vector<Factor> unary;  ///< prior, map constraints
  Factor odometry;            ///< from the previous node (cost null for the oldest)
  Pose T_ij;                  ///< the odometry measurement from the previous node
  Covariance6d odometry_covariance = Covariance6d::Identity();

  Pose pose() const {
    return Pose(Eigen::Quaterniond(q[3], q[0], q[1], q[2]), Eigen::Vector3d(p[0], p[1], p[2]));
  }
  void set(const Pose& T) {
    p[0] = T.translation().x(), p[1] = T.translation().y(), p[2] = T.translation().z();
    const Eigen::Quaterniond r = T.rotation().normalized();
    q[0] = r.x(), q[1] = r.y(), q[2] = r.z(), q[3] = r.w();
  }
};

namespace {

ceres::Problem::Options ProblemOptions() {
  ceres::Problem::Options o;
  o.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  o.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  o.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  // Not enable_fast_removal: with it, RemoveParameterBlock removes the dependent residual blocks
  // in the iteration order of an unordered_set of pointers, and each removal moves the last
  // block into the gap, so the order of the residuals (and every sum over them) depended on
  // heap addresses: the daemon's estimate differed from replay's with the threads' timing.
  // The scan over the window's few dozen residual blocks costs nothing measurable.
  o.enable_fast_removal = false;
  return o;
}

ceres::Manifold* QuaternionManifold() {
  static ceres::EigenQuaternionManifold manifold;
  return &manifold;
}

std::shared_ptr<ceres::LossFunction> Huber(double scale) {
  if (scale <= 0) return nullptr;
  return std::make_shared<ceres::HuberLoss>(scale);
}

double Ms(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - since).count();
}

}  // namespace

PoseGraph::PoseGraph(const PoseGraphOptions& options)
    : options_(options), problem_(std::make_unique<ceres::Problem>(ProblemOptions())) {}

PoseGraph::~PoseGraph() = default;

void PoseGraph::Reset() {
  problem_ = std::make_unique<ceres::Problem>(ProblemOptions());
  nodes_.clear();
  newest_covariance_ = Covariance6d::Identity();
}

PoseGraph::Node* PoseGraph::Find(Stamp stamp) const {
  auto it = std::lower_bound(nodes_.begin(), nodes_.end(), stamp,
                             [](const std::unique_ptr<Node>& n, Stamp s) { return n->stamp < s; });
  return it != nodes_.end() && (*it)->stamp == stamp ? it->get() : nullptr;
}

Stamp PoseGraph::newest_stamp() const { return nodes_.empty() ? Stamp() : nodes_.back()->stamp; }
Stamp PoseGraph::oldest_stamp() const { return nodes_.empty() ? Stamp() : nodes_.front()->stamp; }
bool PoseGraph::HasNode(Stamp stamp) const { return Find(stamp) != nullptr; }
Pose PoseGraph::PoseAt(Stamp stamp) const {
  const Node* n = Find(stamp);
  return n ? n->pose() : Pose();
}

PoseWithCovariance PoseGraph::Newest() const {
  PoseWithCovariance out;
  if (nodes_.empty()) return out;
  out.pose = nodes_.back()->pose();
  out.covariance = newest_covariance_;
  return out;
}

void PoseGraph::AddFactor(Node* node, const std::string& kind,
                          std::shared_ptr<ceres::CostFunction> cost,
                          std::shared_ptr<ceres::LossFunction> loss, bool position_only) {
  Factor f;
  f.kind = kind;
  f.cost = std::move(cost);
  f.loss = std::move(loss);
  f.position_only = position_only;
  f.id = position_only ? problem_->AddResidualBlock(f.cost.get(), f.loss.get(), node->p)
                       : problem_->AddResidualBlock(f.cost.get(), f.loss.get(), node->p, node->q);
  node->unary.push_back(std::move(f));
}

void PoseGraph::Initialize(Stamp stamp, const PoseWithCovariance& prior) {
  Reset();
  auto node = std::make_unique<Node>();
  node->stamp = stamp;
  node->set(prior.pose);
  problem_->AddParameterBlock(node->p, 3);
  problem_->AddParameterBlock(node->q, 4, QuaternionManifold());
  Node* raw = node.get();
  nodes_.push_back(std::move(node));
  AddFactor(raw, "prior", PoseFactor::Create(prior.pose, prior.covariance.inverse()), nullptr, false);
  newest_covariance_ = prior.covariance;
}

bool PoseGraph::AddNode(Stamp stamp, const Pose& T_ij, const Covariance6d& covariance) {
  if (nodes_.empty() || stamp <= nodes_.back()->stamp) return false;
  Node* prev = nodes_.back().get();
  auto node = std::make_unique<Node>();
  node->stamp = stamp;
  node->set(prev->pose() * T_ij);
  node->T_ij = T_ij;
  node->odometry_covariance = covariance;
  problem_->AddParameterBlock(node->p, 3);
  problem_->AddParameterBlock(node->q, 4, QuaternionManifold());
  node->odometry.kind = "odometry";
  node->odometry.cost = RelativePoseFactor::Create(T_ij, covariance);
  node->odometry.id = problem_->AddResidualBlock(node->odometry.cost.get(), nullptr, prev->p,
                                                 prev->q, node->p, node->q);
  const Matrix6d ad = Adjoint(T_ij.inverse());
  newest_covariance_ = ad * newest_covariance_ * ad.transpose() + covariance;
  nodes_.push_back(std::move(node));
  while (static_cast<int>(nodes_.size()) > options_.window_size) MarginalizeOldest();
  return true;
}

bool PoseGraph::AddPoseConstraint(const plugin::PoseConstraint& c) {
  Node* node = Find(c.stamp);
  if (!node) return false;
  AddFactor(node, "pose", PoseFactor::Create(c.T_MB, c.information), Huber(options_.pose_loss_scale),
            false);
  return true;
}

bool PoseGraph::AddPositionConstraint(const plugin::PositionConstraint& c) {
  Node* node = Find(c.stamp);
  if (!node) return false;
  AddFactor(node, "position", PositionFactor::Create(c.position_M, c.information),
            Huber(options_.position_loss_scale), true);
  return true;
}

bool PoseGraph::AddCostConstraint(const plugin::CostConstraint& c) {
  Node* node = Find(c.stamp);
  if (!node || !c.cost) return false;
  const auto& sizes = c.cost->parameter_block_sizes();
  if (sizes.size() != 2 || sizes[0] != 3 || sizes[1] != 4 || c.cost->num_residuals() < 1) return false;
  AddFactor(node, c.kind.empty() ? "cost" : c.kind, c.cost, c.loss, false);
  return true;
}

void PoseGraph::MarginalizeOldest() {
  Node* old = nodes_[0].get();
  Node* next = nodes_[1].get();

  // 1. The Gaussian the oldest node's unary factors put on it, linearized at the estimate.
  ceres::Problem local(ProblemOptions());
  local.AddParameterBlock(old->p, 3);
  local.AddParameterBlock(old->q, 4, QuaternionManifold());
  for (const Factor& f : old->unary) {
    if (f.position_only) {
      local.AddResidualBlock(f.cost.get(), f.loss.get(), old->p);
    } else {
      local.AddResidualBlock(f.cost.get(), f.loss.get(), old->p, old->q);
    }
  }
  ceres::Problem::EvaluateOptions eval;
  eval.parameter_blocks = {old->p, old->q};
  std::vector<double> residuals;
  ceres::CRSMatrix jacobian;
  local.Evaluate(eval, nullptr, &residuals, nullptr, &jacobian);
  Eigen::MatrixXd J = Eigen::MatrixXd::Zero(jacobian.num_rows, jacobian.num_cols);
  for (int r = 0; r < jacobian.num_rows; ++r) {
    for (int k = jacobian.rows[r]; k < jacobian.rows[r + 1]; ++k) J(r, jacobian.cols[k]) = jacobian.values[k];
  }
  const Eigen::Map<const Eigen::VectorXd> res(residuals.data(), static_cast<int>(residuals.size()));
  const Matrix6d information = J.transpose() * J;
  const Vector6d gradient = J.transpose() * res;
  const Eigen::LDLT<Matrix6d> ldlt(information);
  const Vector6d delta = -ldlt.solve(gradient);
  Node mean;
  {
    const Eigen::Vector3d p = Eigen::Vector3d(old->p[0], old->p[1], old->p[2]) + delta.head<3>();
    mean.p[0] = p.x(), mean.p[1] = p.y(), mean.p[2] = p.z();
    QuaternionManifold()->Plus(old->q, delta.data() + 3, mean.q);
  }
  const Matrix6d tangent_covariance = ldlt.solve(Matrix6d::Identity());
  const Pose T_old = mean.pose();
  const Matrix6d covariance_old = CeresTangentToBodyCovariance(T_old.rotation(), tangent_covariance);

  // 2. Carried through the odometry edge: a prior on the next node.
  const Matrix6d ad = Adjoint(next->T_ij.inverse());
  PoseWithCovariance prior;
  prior.pose = T_old * next->T_ij;
  prior.covariance = ad * covariance_old * ad.transpose() + next->odometry_covariance;
  prior.covariance = 0.5 * (prior.covariance + prior.covariance.transpose());

  // 3. Replace the oldest node by the prior.
  problem_->RemoveParameterBlock(old->p);  // also removes its factors and the edge to `next`
  problem_->RemoveParameterBlock(old->q);
  next->odometry = Factor();
  for (auto it = next->unary.begin(); it != next->unary.end();) {
    if (it->kind == "prior") {
      problem_->RemoveResidualBlock(it->id);
      it = next->unary.erase(it);
    } else {
      ++it;
    }
  }
  AddFactor(next, "prior", PoseFactor::Create(prior.pose, prior.covariance.inverse()), nullptr, false);
  nodes_.erase(nodes_.begin());
  ++marginalized_;
}

GraphUpdateSummary PoseGraph::Optimize() {
  GraphUpdateSummary s;
  s.nodes = size();
  s.residual_blocks = problem_->NumResidualBlocks();
  if (nodes_.empty()) return s;
  const auto t0 = std::chrono::steady_clock::now();
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  options.max_num_iterations = options_.max_iterations;
  options.num_threads = 1;
  options.minimizer_progress_to_stdout = false;
  options.logging_type = ceres::SILENT;
  options.function_tolerance = 1e-8;
  options.gradient_tolerance = 1e-10;
  options.parameter_tolerance = 1e-8;
  ceres::Solver::Summary summary;
  ceres::Solve(options, problem_.get(), &summary);
  for (auto& n : nodes_) {  // keep quaternions exactly unit (the manifold keeps them close)
    Eigen::Map<Eigen::Quaterniond> q(n->q);
    q.normalize();
  }
  s.solve_ms = Ms(t0);
  s.iterations = static_cast<int>(summary.iterations.size());
  s.initial_cost = summary.initial_cost;
  s.final_cost = summary.final_cost;
  s.converged = summary.termination_type == ceres::CONVERGENCE;

  if (options_.compute_covariance) {
    const auto t1 = std::chrono::steady_clock::now();
    Matrix6d tangent;
    if (NewestTangentCovariance(&tangent)) {
      newest_covariance_ = CeresTangentToBodyCovariance(nodes_.back()->pose().rotation(), tangent);
      s.covariance_ok = true;
    }
    s.covariance_ms = Ms(t1);
  }
  return s;
}

bool PoseGraph::NewestTangentCovariance(Matrix6d* tangent) const {
  // The marginal covariance of the newest pose from the Gauss-Newton Hessian H = J^T J of the
  // whole window at the solution (robust losses applied), in Ceres' tangent space: the last 6
  // columns of H^-1, by a sparse LDLT of H (banded for the odometry chain).
  ceres::Problem::EvaluateOptions eval;
  for (const auto& n : nodes_) {
    eval.parameter_blocks.push_back(n->p);
    eval.parameter_blocks.push_back(n->q);
  }
  eval.apply_loss_function = true;
  eval.num_threads = 1;
  ceres::CRSMatrix crs;
  if (!problem_->Evaluate(eval, nullptr, nullptr, nullptr, &crs)) return false;
  std::vector<Eigen::Triplet<double>> triplets;
  triplets.reserve(crs.values.size());
  for (int r = 0; r < crs.num_rows; ++r) {
    for (int k = crs.rows[r]; k < crs.rows[r + 1]; ++k) triplets.emplace_back(r, crs.cols[k], crs.values[k]);
  }
  Eigen::SparseMatrix<double> J(crs.num_rows, crs.num_cols);
  J.setFromTriplets(triplets.begin(), triplets.end());
  const Eigen::SparseMatrix<double> H = J.transpose() * J;
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(H);
  if (ldlt.info() != Eigen::Success) return false;
  Eigen::MatrixXd E = Eigen::MatrixXd::Zero(crs.num_cols, 6);
  E.bottomRows<6>().setIdentity();
  const Eigen::MatrixXd X = ldlt.solve(E);
  if (ldlt.info() != Eigen::Success || !X.allFinite()) return false;
  const Matrix6d c = X.bottomRows<6>();
  *tangent = 0.5 * (c + c.transpose());
  return true;
}

ConstraintCounts PoseGraph::ConstraintsAt(Stamp stamp) const {
  ConstraintCounts counts;
  const Node* n = Find(stamp);
  if (!n) return counts;
  if (n->odometry.cost) ++counts["odometry"];
  for (const Factor& f : n->unary) ++counts[f.kind];
  return counts;
}

}  // namespace mozard::server
