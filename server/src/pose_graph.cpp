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
namespace {

bool LinearSolverFromName(const std::string& name, ceres::LinearSolverType* type) {
  static const std::pair<const char*, ceres::LinearSolverType> kNames[] = {
      {"sparse_normal_cholesky", ceres::SPARSE_NORMAL_CHOLESKY},
      {"dense_normal_cholesky", ceres::DENSE_NORMAL_CHOLESKY},
      {"dense_qr", ceres::DENSE_QR},
      {"dense_schur", ceres::DENSE_SCHUR},
      {"sparse_schur", ceres::SPARSE_SCHUR},
  };
  for (const auto& [n, t] : kNames) {
    if (name == n) {
      *type = t;
      return true;
    }
  }
  return false;
}

}  // namespace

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
  ceres::LinearSolverType type;
  if (!LinearSolverFromName(linear_solver, &type)) {
    return fail("linear_solver: must be one of sparse_normal_cholesky, dense_normal_cholesky, "
                "dense_qr, dense_schur, sparse_schur (got '" + linear_solver + "')");
  }
  if (covariance_method != "chain" && covariance_method != "sparse") {
    return fail("covariance_method: must be chain or sparse (got '" + covariance_method + "')");
  }
  return true;
}

void ReadOptions(config::Section& section, PoseGraphOptions* o) {
  section.Get("window_size", &o->window_size);
  section.Get("max_iterations", &o->max_iterations);
  section.Get("pose_loss_scale", &o->pose_loss_scale);
  section.Get("position_loss_scale", &o->position_loss_scale);
  section.Get("compute_covariance", &o->compute_covariance);
  section.Get("linear_solver", &o->linear_solver);
  section.Get("analytic_jacobians", &o->analytic_jacobians);
  section.Get("covariance_method", &o->covariance_method);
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

/// Buffers for evaluating residual blocks one by one (marginalization, covariance).
struct PoseGraph::Workspace {
  std::vector<double> residuals, j0, j1, j2, j3;
  std::vector<Matrix6d> diagonal, upper;  ///< the Hessian's blocks: (k, k) and (k-1, k)

  /// Evaluates `f` (robust loss applied) with the tangent Jacobian of each of its parameter
  /// blocks in j0.. (row-major, num_residuals x 3). False when the cost function fails.
  bool Evaluate(const ceres::Problem& problem, ceres::ResidualBlockId id, int num_residuals,
                int num_blocks) {
    const size_t m = static_cast<size_t>(num_residuals);
    if (residuals.size() < m) residuals.resize(m);
    std::vector<double>* js[4] = {&j0, &j1, &j2, &j3};
    double* jacobians[4] = {nullptr, nullptr, nullptr, nullptr};
    for (int b = 0; b < num_blocks; ++b) {
      if (js[b]->size() < 3 * m) js[b]->resize(3 * m);
      jacobians[b] = js[b]->data();
    }
    double cost = 0;
    return problem.EvaluateResidualBlock(id, true, &cost, residuals.data(), jacobians);
  }
  using RowMajorX3 = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
  Eigen::Map<const RowMajorX3> J(int block, int num_residuals) const {
    const std::vector<double>* js[4] = {&j0, &j1, &j2, &j3};
    return Eigen::Map<const RowMajorX3>(js[block]->data(), num_residuals, 3);
  }
  Eigen::Map<const Eigen::VectorXd> r(int num_residuals) const {
    return Eigen::Map<const Eigen::VectorXd>(residuals.data(), num_residuals);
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

/// H += [Jp Jq]^T [Jp Jq] for a factor on one pose (Jq null: a position-only factor).
template <typename M>
void AddNormalEquations(const M& Jp, const M* Jq, Matrix6d* H) {
  H->topLeftCorner<3, 3>() += Jp.transpose() * Jp;
  if (!Jq) return;
  const Eigen::Matrix3d pq = Jp.transpose() * *Jq;
  H->topRightCorner<3, 3>() += pq;
  H->bottomLeftCorner<3, 3>() += pq.transpose();
  H->bottomRightCorner<3, 3>() += Jq->transpose() * *Jq;
}

std::shared_ptr<ceres::LossFunction> Huber(double scale) {
  if (scale <= 0) return nullptr;
  return std::make_shared<ceres::HuberLoss>(scale);
}

std::shared_ptr<ceres::CostFunction> MakePose(bool analytic, const Pose& measured,
                                              const Matrix6d& information) {
  if (analytic) return PoseFactor::Create(measured, information);
  return PoseFactor::CreateAutoDiff(measured, information);
}

double Ms(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - since).count();
}

}  // namespace

PoseGraph::PoseGraph(const PoseGraphOptions& options)
    : options_(options),
      problem_(std::make_unique<ceres::Problem>(ProblemOptions())),
      workspace_(std::make_unique<Workspace>()) {}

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
  AddFactor(raw, "prior", MakePose(options_.analytic_jacobians, prior.pose, linalg::Inverse(prior.covariance)), nullptr, false);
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
  node->odometry.cost = options_.analytic_jacobians
                            ? RelativePoseFactor::Create(T_ij, covariance)
                            : RelativePoseFactor::CreateAutoDiff(T_ij, covariance);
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
  AddFactor(node, "pose", MakePose(options_.analytic_jacobians, c.T_MB, c.information), Huber(options_.pose_loss_scale),
            false);
  return true;
}

bool PoseGraph::AddPositionConstraint(const plugin::PositionConstraint& c) {
  Node* node = Find(c.stamp);
  if (!node) return false;
  auto cost = options_.analytic_jacobians
                  ? PositionFactor::Create(c.position_M, c.information)
                  : PositionFactor::CreateAutoDiff(c.position_M, c.information);
  AddFactor(node, "position", std::move(cost), Huber(options_.position_loss_scale), true);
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

  // 1. The Gaussian the oldest node's unary factors put on it, linearized at the estimate
  //    (robust losses applied): information J^T J and gradient J^T r in Ceres' tangent space.
  Workspace& w = *workspace_;
  Matrix6d information = Matrix6d::Zero();
  Vector6d gradient = Vector6d::Zero();
  for (const Factor& f : old->unary) {
    const int m = f.cost->num_residuals();
    if (!w.Evaluate(*problem_, f.id, m, f.position_only ? 1 : 2)) continue;
    const auto Jp = w.J(0, m);
    const auto Jq = w.J(1, m);  // not read for a position-only factor
    AddNormalEquations(Jp, f.position_only ? nullptr : &Jq, &information);
    gradient.head<3>() += Jp.transpose() * w.r(m);
    if (!f.position_only) gradient.tail<3>() += Jq.transpose() * w.r(m);
  }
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
  AddFactor(next, "prior",
            MakePose(options_.analytic_jacobians, prior.pose, linalg::Inverse(prior.covariance)), nullptr,
            false);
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
  LinearSolverFromName(options_.linear_solver, &options.linear_solver_type);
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
    const bool ok = options_.covariance_method == "sparse" ? NewestTangentCovarianceSparse(&tangent)
                                                           : NewestTangentCovariance(&tangent);
    if (ok) {
      newest_covariance_ = CeresTangentToBodyCovariance(nodes_.back()->pose().rotation(), tangent);
      s.covariance_ok = true;
    }
    s.covariance_ms = Ms(t1);
  }
  return s;
}

bool PoseGraph::NewestTangentCovariance(Matrix6d* tangent) const {
  // The marginal covariance of the newest pose from the Gauss-Newton Hessian H = J^T J of the
  // window at the solution (robust losses applied), in Ceres' tangent space. Unary factors touch
  // one pose and odometry two consecutive ones, so H is block tridiagonal (6x6 blocks D_k on the
  // diagonal, U_k between poses k-1 and k) and eliminating the poses oldest first,
  //   S_0 = D_0,  S_k = D_k - U_k^T S_{k-1}^-1 U_k,
  // leaves S_{n-1} = the inverse of the newest pose's marginal covariance (exactly H^-1's last
  // block, in O(n) 6x6 operations).
  Workspace& w = *workspace_;
  const size_t n = nodes_.size();
  w.diagonal.assign(n, Matrix6d::Zero());
  w.upper.assign(n, Matrix6d::Zero());
  for (size_t k = 0; k < n; ++k) {
    const Node& node = *nodes_[k];
    for (const Factor& f : node.unary) {
      const int m = f.cost->num_residuals();
      if (!w.Evaluate(*problem_, f.id, m, f.position_only ? 1 : 2)) return false;
      const auto Jp = w.J(0, m);
      const auto Jq = w.J(1, m);  // not read for a position-only factor
      AddNormalEquations(Jp, f.position_only ? nullptr : &Jq, &w.diagonal[k]);
    }
    if (k == 0 || !node.odometry.cost) continue;
    if (!w.Evaluate(*problem_, node.odometry.id, 6, 4)) return false;
    Eigen::Matrix<double, 6, 6> Ai, Aj;
    Ai << w.J(0, 6), w.J(1, 6);
    Aj << w.J(2, 6), w.J(3, 6);
    w.diagonal[k - 1] += Ai.transpose() * Ai;
    w.diagonal[k] += Aj.transpose() * Aj;
    w.upper[k] = Ai.transpose() * Aj;
  }
  Matrix6d S = w.diagonal[0];
  for (size_t k = 1; k < n; ++k) {
    const Eigen::LLT<Matrix6d> llt(S);
    if (llt.info() != Eigen::Success) return false;
    S = w.diagonal[k] - w.upper[k].transpose() * llt.solve(w.upper[k]);
  }
  const Eigen::LLT<Matrix6d> llt(S);
  if (llt.info() != Eigen::Success) return false;
  const Matrix6d c = llt.solve(Matrix6d::Identity());
  if (!c.allFinite()) return false;
  *tangent = 0.5 * (c + c.transpose());
  return true;
}

bool PoseGraph::NewestTangentCovarianceSparse(Matrix6d* tangent) const {
  // The same from the whole window's Jacobian: the last 6 columns of H^-1 by a sparse LDLT of H.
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
