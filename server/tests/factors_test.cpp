// Numerical Jacobian checks (ceres::GradientChecker) and residual semantics of every graph factor.
#include "mozard/server/factors.h"

#include <cmath>
#include <random>

#include <ceres/ceres.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>

namespace mozard::server {
namespace {

Matrix6d RandomInformation(int seed, int rank = 6) {
  std::srand(seed);
  Eigen::Matrix<double, 6, 6> A = Eigen::Matrix<double, 6, 6>::Random();
  for (int i = rank; i < 6; ++i) A.row(i).setZero();
  return A.transpose() * A + (rank == 6 ? 0.1 : 0.0) * Matrix6d::Identity();
}

void ExpectJacobiansCorrect(const ceres::CostFunction& cost, std::vector<double*> blocks,
                            std::vector<const ceres::Manifold*> manifolds,
                            double relative_precision = 1e-6) {
  ceres::NumericDiffOptions numeric;
  numeric.relative_step_size = 1e-7;
  ceres::GradientChecker checker(&cost, &manifolds, numeric);
  ceres::GradientChecker::ProbeResults results;
  EXPECT_TRUE(checker.Probe(blocks.data(), relative_precision, &results)) << results.error_log;
}

struct Block {
  double p[3];
  double q[4];
  explicit Block(const Pose& T) {
    p[0] = T.translation().x(), p[1] = T.translation().y(), p[2] = T.translation().z();
    q[0] = T.rotation().x(), q[1] = T.rotation().y(), q[2] = T.rotation().z(), q[3] = T.rotation().w();
  }
};

TEST(Factors, PoseFactorJacobiansMatchNumerical) {
  ceres::EigenQuaternionManifold qm;
  const Pose measured = Pose::FromXYZRPY(3, -2, 0.5, 0.1, -0.05, 2.0);
  for (int rank : {6, 3, 1}) {
    const auto cost = PoseFactor::Create(measured, RandomInformation(rank, rank));
    Block x(Pose::FromXYZRPY(3.4, -1.7, 0.3, 0.15, 0.02, 2.3));
    ExpectJacobiansCorrect(*cost, {x.p, x.q}, {nullptr, &qm});
  }
}

TEST(Factors, RelativePoseFactorJacobiansMatchNumerical) {
  ceres::EigenQuaternionManifold qm;
  const Pose Ti = Pose::FromXYZRPY(1, 2, 0, 0.02, 0.01, 0.7);
  const Pose Tj = Pose::FromXYZRPY(2.5, 3.1, 0.1, 0.03, -0.02, 0.9);
  const Pose measured = Pose::FromXYZRPY(1.7, 0.1, 0.0, 0.0, 0.0, 0.25);
  Matrix6d cov = linalg::Inverse(RandomInformation(7));
  const auto cost = RelativePoseFactor::Create(measured, cov);
  Block i(Ti), j(Tj);
  ExpectJacobiansCorrect(*cost, {i.p, i.q, j.p, j.q}, {nullptr, &qm, nullptr, &qm});
}

TEST(Factors, PositionFactorJacobiansMatchNumerical) {
  Eigen::Matrix3d info;
  info << 4, 1, 0, 1, 3, 0.5, 0, 0.5, 0.2;
  const auto cost = PositionFactor::Create(Eigen::Vector3d(1, 2, 3), info);
  double p[3] = {1.5, 1.0, 2.0};
  ExpectJacobiansCorrect(*cost, {p}, {nullptr});
}

/// Tangent-space Jacobians (ambient x PlusJacobian, as Ceres uses them) and residuals of two
/// cost functions of the same residual agree.
void ExpectSameTangentJacobians(const ceres::CostFunction& a, const ceres::CostFunction& b,
                                std::vector<double*> blocks, std::vector<bool> is_quaternion) {
  ceres::EigenQuaternionManifold qm;
  const int m = a.num_residuals();
  ASSERT_EQ(m, b.num_residuals());
  const auto& sizes = a.parameter_block_sizes();
  std::vector<std::vector<double>> ja(sizes.size()), jb(sizes.size());
  std::vector<double*> pa, pb;
  for (size_t i = 0; i < sizes.size(); ++i) {
    ja[i].resize(m * sizes[i]);
    jb[i].resize(m * sizes[i]);
    pa.push_back(ja[i].data());
    pb.push_back(jb[i].data());
  }
  Eigen::VectorXd ra(m), rb(m);
  ASSERT_TRUE(a.Evaluate(blocks.data(), ra.data(), pa.data()));
  ASSERT_TRUE(b.Evaluate(blocks.data(), rb.data(), pb.data()));
  EXPECT_LT((ra - rb).norm(), 1e-9 * (1 + ra.norm()));
  using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  for (size_t i = 0; i < sizes.size(); ++i) {
    Eigen::Map<RowMajor> A(ja[i].data(), m, sizes[i]), B(jb[i].data(), m, sizes[i]);
    RowMajor ta = A, tb = B;
    if (is_quaternion[i]) {
      Eigen::Matrix<double, 4, 3, Eigen::RowMajor> M;
      qm.PlusJacobian(blocks[i], M.data());
      ta = A * M;
      tb = B * M;
    }
    EXPECT_LT((ta - tb).norm(), 1e-8 * (1 + tb.norm()))
        << "block " << i << "\n" << ta << "\n\n" << tb;
  }
}

TEST(Factors, AutoDiffReferencesMatchNumerical) {
  ceres::EigenQuaternionManifold qm;
  const Pose measured = Pose::FromXYZRPY(3, -2, 0.5, 0.1, -0.05, 2.0);
  Block x(Pose::FromXYZRPY(3.4, -1.7, 0.3, 0.15, 0.02, 2.3));
  ExpectJacobiansCorrect(*PoseFactor::CreateAutoDiff(measured, RandomInformation(5)), {x.p, x.q},
                         {nullptr, &qm});
  Block i(Pose::FromXYZRPY(1, 2, 0, 0.02, 0.01, 0.7));
  Block j(Pose::FromXYZRPY(2.5, 3.1, 0.1, 0.03, -0.02, 0.9));
  ExpectJacobiansCorrect(
      *RelativePoseFactor::CreateAutoDiff(measured, linalg::Inverse(RandomInformation(7))),
      {i.p, i.q, j.p, j.q}, {nullptr, &qm, nullptr, &qm});
  double p[3] = {1.5, 1.0, 2.0};
  ExpectJacobiansCorrect(
      *PositionFactor::CreateAutoDiff(Eigen::Vector3d(1, 2, 3), Eigen::Matrix3d::Identity()), {p},
      {nullptr});
}

TEST(Factors, AnalyticJacobiansMatchAutoDiffOverManyPoses) {
  // Random poses and errors from tiny (the small-angle branch of J_r^-1) to nearly pi.
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  ceres::EigenQuaternionManifold qm;
  auto random_pose = [&](double angle) {
    return Pose::FromXYZRPY(10 * u(rng), 10 * u(rng), u(rng), angle * u(rng), angle * u(rng),
                            3.0 * u(rng));
  };
  for (int trial = 0; trial < 40; ++trial) {
    const double spread = trial < 10 ? 1e-7 : (trial < 20 ? 0.1 : 1.5);
    const Pose measured = random_pose(0.3);
    const Pose estimate = measured * Pose::FromXYZRPY(u(rng), u(rng), u(rng), spread * u(rng),
                                                      spread * u(rng), spread * u(rng));
    const Matrix6d info = RandomInformation(100 + trial, trial % 3 == 0 ? 3 : 6);
    Block x(estimate);
    ExpectSameTangentJacobians(*PoseFactor::Create(measured, info),
                               *PoseFactor::CreateAutoDiff(measured, info), {x.p, x.q},
                               {false, true});
    const Pose Ti = random_pose(0.3);
    const Pose Tj = Ti * measured * Pose::FromXYZRPY(u(rng), u(rng), u(rng), spread * u(rng),
                                                     spread * u(rng), spread * u(rng));
    const Matrix6d cov = linalg::Inverse(RandomInformation(200 + trial));
    Block bi(Ti), bj(Tj);
    ExpectSameTangentJacobians(*RelativePoseFactor::Create(measured, cov),
                               *RelativePoseFactor::CreateAutoDiff(measured, cov),
                               {bi.p, bi.q, bj.p, bj.q}, {false, true, false, true});
    // Numerically too, at a looser tolerance: with lever arms of ~10 m the checker's central
    // differences lose the 1e-6 relative accuracy (the autodiff reference fails it the same way);
    // the exact comparison is the one against autodiff above.
    if (trial % 5 == 0 && spread <= 0.1) {
      ExpectJacobiansCorrect(*PoseFactor::Create(measured, info), {x.p, x.q}, {nullptr, &qm},
                             1e-3);
      ExpectJacobiansCorrect(*RelativePoseFactor::Create(measured, cov), {bi.p, bi.q, bj.p, bj.q},
                             {nullptr, &qm, nullptr, &qm}, 1e-3);
    }
  }
}

TEST(Factors, RightJacobianInverseInvertsTheFirstOrderLog) {
  for (const double angle : {0.0, 1e-6, 0.3, 2.0, 3.1}) {
    const Eigen::Vector3d phi = angle * Eigen::Vector3d(0.48, -0.6, 0.64);
    const Eigen::Vector3d d(1e-6, -2e-6, 1.5e-6);
    const Eigen::Vector3d axis = angle > 0 ? phi.normalized() : Eigen::Vector3d::UnitX();
    const Eigen::Quaterniond a(Eigen::AngleAxisd(phi.norm(), axis));
    const Eigen::Quaterniond b(Eigen::AngleAxisd(d.norm(), d.normalized()));
    const Eigen::Vector3d log_ab = internal::LogQuaternion<double>(a * b);
    EXPECT_LT((log_ab - phi - RightJacobianInverse(phi) * d).norm(), 1e-10) << angle;
  }
  EXPECT_TRUE(RightJacobianInverse(Eigen::Vector3d(M_PI, 0, 0)).allFinite());
}

TEST(Factors, PoseFactorResidualIsWhitenedBodyFrameError) {
  // A pose displaced by delta in the body frame of the measurement: residual = S * delta.
  const Pose measured = Pose::FromXYZYaw(10, 5, 0, 1.0);
  Vector6d delta;
  delta << 0.3, -0.2, 0.1, 0.01, -0.02, 0.05;
  const Pose estimate = measured.Boxplus(delta);
  Matrix6d info = Matrix6d::Identity();
  info(1, 1) = 100.0;  // lateral sigma 0.1 m
  const auto cost = PoseFactor::Create(measured, info);
  Block x(estimate);
  double* blocks[2] = {x.p, x.q};
  Vector6d residual;
  ASSERT_TRUE(cost->Evaluate(blocks, residual.data(), nullptr));
  const double chi2 = residual.squaredNorm();
  EXPECT_NEAR(chi2, delta.transpose() * info * delta, 1e-9);
}

TEST(Factors, RankDeficientInformationConstrainsOnlyItsDirections) {
  // Information only on lateral y: moving along x costs nothing.
  Matrix6d info = Matrix6d::Zero();
  info(1, 1) = 25.0;
  const Pose measured = Pose::FromXYZYaw(0, 0, 0, 0.0);
  const auto cost = PoseFactor::Create(measured, info);
  Block along(Pose::FromXYZYaw(5.0, 0, 0, 0.0));
  Block across(Pose::FromXYZYaw(0.0, 0.2, 0, 0.0));
  Vector6d r1, r2;
  double* b1[2] = {along.p, along.q};
  double* b2[2] = {across.p, across.q};
  cost->Evaluate(b1, r1.data(), nullptr);
  cost->Evaluate(b2, r2.data(), nullptr);
  EXPECT_NEAR(r1.squaredNorm(), 0.0, 1e-12);
  EXPECT_NEAR(r2.squaredNorm(), 25.0 * 0.04, 1e-9);
}

TEST(Factors, SqrtInformationRoundTrips) {
  const Matrix6d info = RandomInformation(3);
  const Matrix6d S = SqrtInformation(info);
  EXPECT_TRUE((S.transpose() * S).isApprox(info, 1e-9));
  Matrix6d indefinite = Matrix6d::Zero();
  indefinite(0, 0) = 1.0;
  indefinite(1, 1) = -1e-12;  // rounding noise
  const Matrix6d S2 = SqrtInformation(indefinite);
  EXPECT_TRUE(S2.allFinite());
  EXPECT_NEAR((S2.transpose() * S2)(0, 0), 1.0, 1e-9);
}

TEST(Factors, TangentCovarianceConversionRoundTrips) {
  const Eigen::Quaterniond q = Pose::FromXYZRPY(0, 0, 0, 0.2, -0.1, 1.2).rotation();
  const Matrix6d body = linalg::Inverse(RandomInformation(11));
  const Matrix6d back = CeresTangentToBodyCovariance(q, BodyToCeresTangentCovariance(q, body));
  EXPECT_TRUE(back.isApprox(body, 1e-9));
}

}  // namespace
}  // namespace mozard::server
