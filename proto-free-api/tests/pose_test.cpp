#include "mozard/pose.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

namespace mozard {
namespace {

Pose RandomPose(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  return Pose::FromXYZRPY(u(rng) * 10, u(rng) * 10, u(rng), u(rng), u(rng) / 2, u(rng));
}

TEST(Pose, ComposeFollowsTheFrameConvention) {
  // B is 1 m ahead of A and turned left by 90 degrees; a point 1 m ahead of B lies at (1, 1) in A.
  const Pose T_AB = Pose::FromXYZYaw(1, 0, 0, M_PI / 2);
  const Eigen::Vector3d p_A = T_AB * Eigen::Vector3d(1, 0, 0);
  EXPECT_NEAR(p_A.x(), 1.0, 1e-12);
  EXPECT_NEAR(p_A.y(), 1.0, 1e-12);
  const Pose T_BC = Pose::FromXYZYaw(2, 0, 0, 0);
  const Pose T_AC = T_AB * T_BC;
  EXPECT_NEAR(T_AC.translation().y(), 2.0, 1e-12);
  EXPECT_NEAR(T_AC.yaw(), M_PI / 2, 1e-12);
}

TEST(Pose, InverseAndMatrixAgree) {
  std::mt19937 rng(1);
  for (int i = 0; i < 50; ++i) {
    const Pose T = RandomPose(rng);
    EXPECT_TRUE((T * T.inverse()).isApprox(Pose::Identity(), 1e-12));
    const Eigen::Matrix4d m = T.matrix() * T.inverse().matrix();
    EXPECT_TRUE(m.isApprox(Eigen::Matrix4d::Identity(), 1e-12));
    EXPECT_TRUE(Pose(T.isometry()).isApprox(T, 1e-12));
  }
}

TEST(Pose, BoxplusAndBoxminusAreInverse) {
  std::mt19937 rng(2);
  std::normal_distribution<double> n(0.0, 0.3);
  for (int i = 0; i < 100; ++i) {
    const Pose T = RandomPose(rng);
    Vector6d d;
    for (int k = 0; k < 6; ++k) d[k] = n(rng);
    const Pose U = T.Boxplus(d);
    EXPECT_TRUE(U.Boxminus(T).isApprox(d, 1e-9)) << U.Boxminus(T).transpose() << " vs " << d.transpose();
  }
}

TEST(Pose, PerturbationIsInTheBodyFrame) {
  // A vehicle heading north (yaw 90 deg): a lateral (body y) step of 1 m moves it west.
  const Pose T_MB = Pose::FromXYZYaw(0, 0, 0, M_PI / 2);
  Vector6d d = Vector6d::Zero();
  d[1] = 1.0;
  EXPECT_NEAR(T_MB.Boxplus(d).translation().x(), -1.0, 1e-12);
}

TEST(SO3, ExpLogRoundTripIncludingSmallAndLargeAngles) {
  for (double angle : {0.0, 1e-12, 1e-6, 0.5, 3.0, M_PI - 1e-6}) {
    const Eigen::Vector3d phi = angle * Eigen::Vector3d(1, -2, 0.5).normalized();
    EXPECT_TRUE(LogSO3(ExpSO3(phi)).isApprox(phi, 1e-9) || phi.norm() < 1e-11) << angle;
  }
  EXPECT_TRUE(Skew(Eigen::Vector3d(1, 2, 3)) * Eigen::Vector3d(4, 5, 6) ==
              Eigen::Vector3d(1, 2, 3).cross(Eigen::Vector3d(4, 5, 6)));
}

TEST(Angles, WrapAngleStaysInRange) {
  EXPECT_NEAR(WrapAngle(3 * M_PI), M_PI, 1e-12);
  EXPECT_NEAR(WrapAngle(-M_PI / 2 - 2 * M_PI), -M_PI / 2, 1e-12);
  EXPECT_NEAR(WrapAngle(0.1), 0.1, 1e-15);
}

}  // namespace
}  // namespace mozard
