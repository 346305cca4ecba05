#include "mozard/server/odometry.h"
#include "mozard/core/linalg.h"

#include <cmath>

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

namespace mozard::server {
namespace {

WheelOdometry Twist(double t, double v, double w) {
  WheelOdometry o;
  o.stamp = Stamp::FromSeconds(t);
  o.linear_velocity_B = Eigen::Vector3d(v, 0, 0);
  o.angular_velocity_B = Eigen::Vector3d(0, 0, w);
  return o;
}

TEST(Odometry, StraightLineIntegratesDistance) {
  OdometryIntegrator odo;
  for (int i = 0; i <= 100; ++i) odo.Add(Twist(i * 0.01, 10.0, 0.0));
  const RelativeMotion m = odo.Integrate(Stamp::FromSeconds(0.2), Stamp::FromSeconds(0.7));
  EXPECT_NEAR(m.T_ij.translation().x(), 5.0, 1e-9);
  EXPECT_NEAR(m.T_ij.translation().y(), 0.0, 1e-9);
  EXPECT_NEAR(m.distance_m, 5.0, 1e-9);
  EXPECT_FALSE(m.extrapolated);
}

TEST(Odometry, CircleMatchesClosedForm) {
  // v = 5 m/s, w = 0.5 rad/s: a circle of radius 10 m; after pi/2 rad, (10, 10).
  OdometryIntegrator odo;
  for (int i = 0; i <= 400; ++i) odo.Add(Twist(i * 0.01, 5.0, 0.5));
  const double t = M_PI;  // w t = pi/2
  const RelativeMotion m = odo.Integrate(Stamp(0), Stamp::FromSeconds(t));
  EXPECT_NEAR(m.T_ij.translation().x(), 10.0, 1e-3);
  EXPECT_NEAR(m.T_ij.translation().y(), 10.0, 1e-3);
  EXPECT_NEAR(m.T_ij.yaw(), M_PI / 2, 1e-6);
}

TEST(Odometry, CovarianceGrowsWithDistanceAndLateralFromHeading) {
  OdometryIntegrator odo;
  for (int i = 0; i <= 1000; ++i) odo.Add(Twist(i * 0.01, 10.0, 0.0));
  const RelativeMotion a = odo.Integrate(Stamp(0), Stamp::FromSeconds(1.0));
  const RelativeMotion b = odo.Integrate(Stamp(0), Stamp::FromSeconds(4.0));
  EXPECT_GT(b.covariance(0, 0), 3.5 * a.covariance(0, 0));  // ~ linear in distance
  // Heading uncertainty turns into lateral uncertainty: lateral grows faster than longitudinal.
  EXPECT_GT(b.covariance(1, 1), b.covariance(0, 0));
  EXPECT_TRUE(b.covariance.isApprox(b.covariance.transpose(), 1e-12));
  auto es = linalg::EigenSymmetric(Matrix6d(b.covariance));
  EXPECT_GT(es.values.minCoeff(), 0.0);
}

TEST(Odometry, StepSizeDoesNotChangeTheNoise) {
  OdometryOptions fine, coarse;
  fine.max_step_s = 0.001;
  coarse.max_step_s = 0.1;
  OdometryIntegrator a(fine), b(coarse);
  for (int i = 0; i <= 10; ++i) a.Add(Twist(i * 0.1, 8.0, 0.1)), b.Add(Twist(i * 0.1, 8.0, 0.1));
  const auto ma = a.Integrate(Stamp(0), Stamp::FromSeconds(1.0));
  const auto mb = b.Integrate(Stamp(0), Stamp::FromSeconds(1.0));
  EXPECT_NEAR(ma.covariance(0, 0), mb.covariance(0, 0), 0.02 * ma.covariance(0, 0));
  EXPECT_NEAR(ma.covariance(5, 5), mb.covariance(5, 5), 0.02 * ma.covariance(5, 5));
}

TEST(Odometry, ExtrapolationIsFlagged) {
  OdometryIntegrator odo;
  odo.Add(Twist(0.0, 1.0, 0.0));
  EXPECT_FALSE(odo.Add(Twist(0.0, 2.0, 0.0)));  // not after the last sample
  const auto m = odo.Integrate(Stamp(0), Stamp::FromSeconds(2.0));
  EXPECT_TRUE(m.extrapolated);
  EXPECT_NEAR(m.T_ij.translation().x(), 2.0, 1e-9);
}

TEST(Odometry, BeforeTheFirstSampleTheVehicleStands) {
  OdometryIntegrator odo;
  odo.Add(Twist(1.0, 10.0, 0.0));
  const auto m = odo.Integrate(Stamp::FromSeconds(0.5), Stamp::FromSeconds(1.5));
  EXPECT_NEAR(m.T_ij.translation().x(), 5.0, 1e-9);
}

TEST(Odometry, OptionsAreValidated) {
  OdometryOptions o;
  std::string error;
  EXPECT_TRUE(o.IsValid(&error));
  o.max_step_s = 0;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_EQ(error.rfind("max_step_s:", 0), 0u);
}

TEST(Odometry, AdjointMatchesComposition) {
  // T Exp(delta) == Exp(Ad(T) delta) T, checked through Boxplus.
  const Pose T = Pose::FromXYZRPY(1, -2, 0.5, 0.1, 0.2, -0.4);
  Vector6d delta;
  delta << 0.01, 0.02, -0.01, 0.003, -0.002, 0.004;
  const Pose lhs = T.Boxplus(delta);           // T Exp(delta)
  const Pose rhs = Pose().Boxplus(Adjoint(T) * delta) * T;
  EXPECT_TRUE(lhs.isApprox(rhs, 1e-4));
}

}  // namespace
}  // namespace mozard::server
