#include "mozard/server/pose_graph.h"

#include <cmath>
#include <random>

#include <ceres/ceres.h>
#include <gtest/gtest.h>

#include "mozard/server/odometry.h"

namespace mozard::server {
namespace {

Covariance6d Diagonal(double sp, double sr) {
  Vector6d d;
  d << sp, sp, sp, sr, sr, sr;
  return d.cwiseAbs2().asDiagonal();
}

TEST(PoseGraph, CovarianceOfASinglePriorIsThePrior) {
  PoseGraph graph;
  PoseWithCovariance prior;
  prior.pose = Pose::FromXYZRPY(5, 3, 1, 0.1, -0.05, 0.8);
  Vector6d s;
  s << 0.5, 0.2, 0.3, 0.01, 0.02, 0.05;
  prior.covariance = s.cwiseAbs2().asDiagonal();
  prior.covariance(0, 5) = prior.covariance(5, 0) = 0.3 * 0.5 * 0.05;  // correlated
  graph.Initialize(Stamp(0), prior);
  const auto summary = graph.Optimize();
  ASSERT_TRUE(summary.covariance_ok);
  const auto out = graph.Newest();
  EXPECT_TRUE(out.pose.isApprox(prior.pose, 1e-9));
  EXPECT_TRUE(out.covariance.isApprox(prior.covariance, 1e-6)) << out.covariance;
}

TEST(PoseGraph, OdometryChainPropagatesCovarianceLikeTheIntegrator) {
  PoseGraph graph;
  PoseWithCovariance prior;
  prior.covariance = Diagonal(0.1, 0.01);
  graph.Initialize(Stamp(0), prior);
  const Pose step = Pose::FromXYZYaw(1.0, 0.0, 0.0, 0.1);
  const Covariance6d q = Diagonal(0.05, 0.005);
  Covariance6d expected = prior.covariance;
  for (int i = 1; i <= 5; ++i) {
    ASSERT_TRUE(graph.AddNode(Stamp(i), step, q));
    const Matrix6d ad = Adjoint(step.inverse());
    expected = ad * expected * ad.transpose() + q;
  }
  const auto before = graph.Newest().covariance;
  EXPECT_TRUE(before.isApprox(expected, 1e-9));
  const auto summary = graph.Optimize();
  ASSERT_TRUE(summary.covariance_ok);
  EXPECT_TRUE(graph.Newest().covariance.isApprox(expected, 1e-5));
  Pose chain;
  for (int i = 0; i < 5; ++i) chain = chain * step;
  EXPECT_TRUE(graph.Newest().pose.isApprox(chain, 1e-6));
}

TEST(PoseGraph, PoseConstraintPullsAndShrinksLateralOnly) {
  PoseGraph graph;
  PoseWithCovariance prior;
  prior.pose = Pose::FromXYZYaw(0, 0, 0, 0);
  prior.covariance = Diagonal(1.0, 0.05);
  graph.Initialize(Stamp(0), prior);
  graph.AddNode(Stamp(1), Pose::FromXYZYaw(1, 0, 0, 0), Diagonal(0.1, 0.01));
  plugin::PoseConstraint c;
  c.stamp = Stamp(1);
  c.T_MB = Pose::FromXYZYaw(1.0, 0.5, 0, 0);  // the curb says: 0.5 m to the left
  c.information = Matrix6d::Zero();
  c.information(1, 1) = 1.0 / (0.05 * 0.05);  // lateral only
  ASSERT_TRUE(graph.AddPoseConstraint(c));
  EXPECT_FALSE(graph.AddPoseConstraint([&] { auto x = c; x.stamp = Stamp(7); return x; }()));
  const auto summary = graph.Optimize();
  ASSERT_TRUE(summary.covariance_ok);
  const auto out = graph.Newest();
  EXPECT_NEAR(out.pose.translation().y(), 0.5, 0.01);
  EXPECT_NEAR(out.pose.translation().x(), 1.0, 1e-3);
  EXPECT_LT(std::sqrt(out.covariance(1, 1)), 0.06);
  EXPECT_GT(std::sqrt(out.covariance(0, 0)), 0.9);
  const auto counts = graph.ConstraintsAt(Stamp(1));
  EXPECT_EQ(counts.at("pose"), 1);
  EXPECT_EQ(counts.at("odometry"), 1);
}

TEST(PoseGraph, RobustLossLimitsAnOutlier) {
  auto run = [](double loss_scale) {
    PoseGraphOptions o;
    o.position_loss_scale = loss_scale;
    PoseGraph graph(o);
    PoseWithCovariance prior;
    prior.covariance = Diagonal(0.1, 0.01);
    graph.Initialize(Stamp(0), prior);
    plugin::PositionConstraint c;
    c.stamp = Stamp(0);
    c.position_M = Eigen::Vector3d(10, 0, 0);  // 100 sigma away
    c.information = Eigen::Matrix3d::Identity() / (0.1 * 0.1);
    graph.AddPositionConstraint(c);
    graph.Optimize();
    return graph.Newest().pose.translation().x();
  };
  EXPECT_NEAR(run(0.0), 5.0, 0.01);  // plain least squares: halfway
  EXPECT_LT(run(3.0), 0.5);          // Huber: the outlier hardly moves the pose
}

struct Pull {
  template <typename T>
  bool operator()(const T* p, const T* q, T* r) const {
    (void)q;
    r[0] = p[0] - T(2.0), r[1] = p[1] - T(3.0), r[2] = p[2];
    return true;
  }
};

TEST(PoseGraph, PluginCostFunctionsAreUsedAsGiven) {
  // A plugin-style cost on (p, q): pulls p towards (2, 3, 0). Not owned by the graph.
  PoseGraph graph;
  PoseWithCovariance prior;
  prior.covariance = Diagonal(10.0, 0.01);
  graph.Initialize(Stamp(5), prior);
  plugin::CostConstraint c;
  c.stamp = Stamp(5);
  c.kind = "reprojection";
  c.cost = std::make_shared<ceres::AutoDiffCostFunction<Pull, 3, 3, 4>>(new Pull);
  ASSERT_TRUE(graph.AddCostConstraint(c));
  plugin::CostConstraint wrong = c;
  wrong.cost = std::make_shared<ceres::AutoDiffCostFunction<Pull, 3, 3, 3>>(new Pull);
  EXPECT_FALSE(graph.AddCostConstraint(wrong));  // blocks must be (3, 4)
  graph.Optimize();
  EXPECT_NEAR(graph.Newest().pose.translation().x(), 2.0 / 1.01, 1e-4);  // prior sigma 10 m
  EXPECT_EQ(graph.ConstraintsAt(Stamp(5)).at("reprojection"), 1);
}

TEST(PoseGraph, SlidingWindowMarginalizationKeepsTheEstimate) {
  // A window of 5 over 30 steps with a GNSS-like position every step must agree with the full
  // batch solution of the same problem (window 100) on the newest pose, up to linearization.
  std::mt19937 rng(4);
  std::normal_distribution<double> noise(0.0, 0.3);
  auto run = [&](int window, std::vector<Eigen::Vector3d> gnss) {
    PoseGraphOptions o;
    o.window_size = window;
    o.position_loss_scale = 0;
    PoseGraph graph(o);
    PoseWithCovariance prior;
    prior.covariance = Diagonal(1.0, 0.05);
    graph.Initialize(Stamp(0), prior);
    const Pose step = Pose::FromXYZYaw(2.0, 0.0, 0.0, 0.05);
    for (int i = 1; i < static_cast<int>(gnss.size()); ++i) {
      graph.AddNode(Stamp(i), step, Diagonal(0.05, 0.005));
      plugin::PositionConstraint c;
      c.stamp = Stamp(i);
      c.position_M = gnss[i];
      c.information = Eigen::Matrix3d::Identity() / (0.3 * 0.3);
      graph.AddPositionConstraint(c);
      graph.Optimize();
    }
    EXPECT_LE(graph.size(), window);
    return graph.Newest();
  };
  std::vector<Eigen::Vector3d> gnss;
  Pose truth;
  const Pose step = Pose::FromXYZYaw(2.0, 0.0, 0.0, 0.05);
  for (int i = 0; i < 30; ++i) {
    gnss.push_back(truth.translation() + Eigen::Vector3d(noise(rng), noise(rng), noise(rng)));
    truth = truth * step;
  }
  const auto windowed = run(5, gnss);
  const auto batch = run(100, gnss);
  EXPECT_LT((windowed.pose.translation() - batch.pose.translation()).norm(), 0.02);
  EXPECT_NEAR(std::sqrt(windowed.covariance(1, 1)), std::sqrt(batch.covariance(1, 1)), 0.01);
}

/// A window with everything a frame brings: odometry, curb-like rank-deficient pose constraints,
/// GNSS positions and plugin costs with robust losses, some of them outliers.
std::vector<PoseWithCovariance> RunMixedWindow(const PoseGraphOptions& o, int steps) {
  std::mt19937 rng(11);
  std::normal_distribution<double> n(0.0, 1.0);
  PoseGraph graph(o);
  PoseWithCovariance prior;
  prior.pose = Pose::FromXYZYaw(1, 2, 0, 0.3);
  prior.covariance = Diagonal(1.0, 0.05);
  graph.Initialize(Stamp(0), prior);
  const Pose step = Pose::FromXYZYaw(1.0, 0.0, 0.0, 0.02);
  Pose truth = prior.pose;
  std::vector<PoseWithCovariance> out;
  for (int k = 1; k <= steps; ++k) {
    truth = truth * step;
    EXPECT_TRUE(graph.AddNode(Stamp(k), step, Diagonal(0.03, 0.003)));
    plugin::PoseConstraint c;
    c.stamp = Stamp(k);
    c.T_MB = truth * Pose::FromXYZYaw(0, 0.05 * n(rng) + (k % 7 == 0 ? 2.0 : 0.0), 0, 0.01 * n(rng));
    c.information = Matrix6d::Zero();
    c.information(1, 1) = 1 / (0.05 * 0.05);
    c.information(5, 5) = 1 / (0.01 * 0.01);
    EXPECT_TRUE(graph.AddPoseConstraint(c));
    if (k % 3 == 0) {
      plugin::PositionConstraint g;
      g.stamp = Stamp(k);
      g.position_M = truth.translation() + Eigen::Vector3d(n(rng), n(rng), n(rng));
      g.information = Eigen::Matrix3d::Identity();
      EXPECT_TRUE(graph.AddPositionConstraint(g));
    }
    plugin::CostConstraint pull;
    pull.stamp = Stamp(k);
    pull.kind = "reprojection";
    pull.cost = std::make_shared<ceres::AutoDiffCostFunction<Pull, 3, 3, 4>>(new Pull);
    pull.loss = std::make_shared<ceres::HuberLoss>(0.5);
    EXPECT_TRUE(graph.AddCostConstraint(pull));
    const auto summary = graph.Optimize();
    EXPECT_TRUE(summary.covariance_ok);
    out.push_back(graph.Newest());
  }
  return out;
}

TEST(PoseGraph, ChainCovarianceEqualsTheSparseFactorization) {
  PoseGraphOptions chain;
  chain.window_size = 6;
  PoseGraphOptions sparse = chain;
  sparse.covariance_method = "sparse";
  const auto a = RunMixedWindow(chain, 15);
  const auto b = RunMixedWindow(sparse, 15);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_TRUE(a[i].pose.isApprox(b[i].pose, 1e-12));
    EXPECT_TRUE(a[i].covariance.isApprox(b[i].covariance, 1e-8)) << i << "\n"
                                                                 << a[i].covariance << "\n\n"
                                                                 << b[i].covariance;
  }
}

TEST(PoseGraph, AnalyticAndAutoDiffFactorsAndAllLinearSolversAgree) {
  PoseGraphOptions reference;
  reference.window_size = 6;
  reference.analytic_jacobians = false;
  reference.linear_solver = "sparse_normal_cholesky";
  reference.covariance_method = "sparse";
  const auto expected = RunMixedWindow(reference, 15);
  for (const char* solver : {"sparse_normal_cholesky", "dense_normal_cholesky", "dense_qr",
                             "dense_schur", "sparse_schur"}) {
    PoseGraphOptions o;
    o.window_size = 6;
    o.linear_solver = solver;
    const auto got = RunMixedWindow(o, 15);
    ASSERT_EQ(got.size(), expected.size());
    for (size_t i = 0; i < got.size(); ++i) {
      EXPECT_LT((got[i].pose.translation() - expected[i].pose.translation()).norm(), 1e-4)
          << solver << " update " << i;
      EXPECT_TRUE(got[i].covariance.isApprox(expected[i].covariance, 1e-3)) << solver << " " << i;
    }
  }
}

TEST(PoseGraph, NodesMustComeInStampOrder) {
  PoseGraph graph;
  EXPECT_FALSE(graph.AddNode(Stamp(1), Pose(), Diagonal(0.1, 0.1)));  // not initialized
  graph.Initialize(Stamp(10), PoseWithCovariance{});
  EXPECT_FALSE(graph.AddNode(Stamp(10), Pose(), Diagonal(0.1, 0.1)));
  EXPECT_FALSE(graph.AddNode(Stamp(5), Pose(), Diagonal(0.1, 0.1)));
  EXPECT_TRUE(graph.AddNode(Stamp(11), Pose(), Diagonal(0.1, 0.1)));
  EXPECT_EQ(graph.size(), 2);
}

TEST(PoseGraph, OptionsAreValidated) {
  PoseGraphOptions o;
  std::string error;
  EXPECT_TRUE(o.IsValid(&error));
  o.window_size = 1;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_EQ(error.rfind("window_size:", 0), 0u);
  o = PoseGraphOptions();
  o.linear_solver = "cholmod";
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_EQ(error.rfind("linear_solver:", 0), 0u);
  o = PoseGraphOptions();
  o.covariance_method = "ceres";
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_EQ(error.rfind("covariance_method:", 0), 0u);
}

}  // namespace
}  // namespace mozard::server
