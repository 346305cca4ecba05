// The heading from motion: GNSS fixes fitted to the odometry path (motion_heading.h).
#include "mozard/server/motion_heading.h"

#include <cmath>
#include <random>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

namespace mozard::server {
namespace {

/// A drive on a circle arc (curvature `k`, 1/m) or a line (k = 0) at 10 m/s, heading `yaw0` in M,
/// GNSS at 1 Hz with white noise `noise` per axis and a constant bias; the odometry frame O is
/// rotated by `o_yaw` and shifted against M (it starts anywhere).
struct HeadingDrive {
  double yaw0 = 0.0, k = 0.0, noise = 1.0, o_yaw = 1.0;
  Eigen::Vector2d bias{1.5, -1.0};
  unsigned seed = 1;

  Pose TruthAt(double s) const {  // B in M after s metres
    if (k == 0.0) {
      return Pose::FromXYZYaw(100 + s * std::cos(yaw0), 50 + s * std::sin(yaw0), 0, yaw0);
    }
    const double a = yaw0 + k * s;
    return Pose::FromXYZYaw(100 + (std::sin(a) - std::sin(yaw0)) / k,
                            50 - (std::cos(a) - std::cos(yaw0)) / k, 0, a);
  }

  void Feed(MotionHeading* m, int fixes, double speed = 10.0) const {
    std::mt19937 rng(seed);
    std::normal_distribution<double> n(0.0, noise);
    const Pose T_OM = Pose::FromXYZYaw(-30, 7, 0, o_yaw) * TruthAt(0).inverse();
    for (int i = 0; i < fixes; ++i) {
      const double s = speed * i;
      const Pose T_MB = TruthAt(s);
      const Eigen::Vector2d fix = T_MB.translation().head<2>() + bias + Eigen::Vector2d(n(rng), n(rng));
      m->Add(Stamp::FromSeconds(i), fix, 2.5, T_OM * T_MB, s);
    }
  }
};

TEST(MotionHeading, DecidesTheHeadingOfAStraightDriveEitherWay) {
  for (double yaw0 : {0.3, 0.3 + M_PI, -2.0}) {
    MotionHeading m;
    HeadingDrive d;
    d.yaw0 = yaw0;
    d.Feed(&m, 3);
    MotionFit fit = m.Fit();
    EXPECT_FALSE(fit.decided);
    EXPECT_EQ(fit.kind, "too few GNSS fixes");
    m.Reset();
    d.Feed(&m, 12);
    fit = m.Fit();
    ASSERT_TRUE(fit.decided) << fit.reason;
    EXPECT_NEAR(WrapAngle(fit.NewestYaw() - yaw0), 0.0, 3 * fit.yaw_sigma_rad) << fit.reason;
    EXPECT_LT(fit.yaw_sigma_rad, 0.05);
    // The position of the fitted path carries the (constant) GNSS bias, not more.
    EXPECT_LT((fit.NewestPosition() - d.TruthAt(110).translation().head<2>()).norm(), 4.0);
  }
}

TEST(MotionHeading, CurvedPathInARotatedOdometryFrame) {
  MotionHeading m;
  HeadingDrive d;
  d.yaw0 = 1.0;
  d.k = 1.0 / 60.0;  // a 60 m radius bend
  d.o_yaw = -2.5;
  d.Feed(&m, 10);
  const MotionFit fit = m.Fit();
  ASSERT_TRUE(fit.decided) << fit.reason;
  EXPECT_NEAR(WrapAngle(fit.NewestYaw() - (1.0 + 90.0 / 60.0)), 0.0, 3 * fit.yaw_sigma_rad);
}

TEST(MotionHeading, OverstatedFixSigmasAreScaledToTheResiduals) {
  // Six fixes over 20 m claiming 2.5 m: with 0.3 m of real noise the residuals show it and the
  // heading is decided; with 2.5 m of real noise it is not.
  for (double noise : {0.3, 2.5}) {
    MotionHeading m;
    HeadingDrive d;
    d.noise = noise;
    d.Feed(&m, 6, /*speed=*/4.0);
    const MotionFit fit = m.Fit();
    EXPECT_EQ(fit.decided, noise < 1.0) << fit.reason;
    if (noise < 1.0) {
      EXPECT_LT(fit.noise_scale, 0.5);
      EXPECT_GE(fit.noise_scale, 0.3 / 2.5 - 1e-12);  // the floor: 0.3 m
      EXPECT_NEAR(WrapAngle(fit.NewestYaw() - d.yaw0), 0.0, 3 * fit.yaw_sigma_rad);
    } else {
      EXPECT_DOUBLE_EQ(fit.noise_scale, 1.0);  // never above the reported sigma
    }
  }
}

TEST(MotionHeading, StandingStillOrCreepingIsNotEnough) {
  MotionHeading m;
  HeadingDrive d;
  d.Feed(&m, 40, /*speed=*/0.0);
  MotionFit fit = m.Fit();
  EXPECT_FALSE(fit.decided);
  EXPECT_EQ(fit.kind, "not moved far enough") << fit.reason;
  m.Reset();
  d.Feed(&m, 8, /*speed=*/1.0);  // 7 m with 2.5 m fixes
  fit = m.Fit();
  EXPECT_FALSE(fit.decided);
  EXPECT_GT(fit.yaw_sigma_rad, 0.05);
  EXPECT_NE(fit.reason.find("keep driving"), std::string::npos);
}

TEST(MotionHeading, AnOldOutlierIsDroppedANewOneBlocks) {
  HeadingDrive d;
  d.noise = 0.5;
  MotionHeading m;
  std::mt19937 rng(3);
  const Pose T_OM = Pose::FromXYZYaw(0, 0, 0, 0.7);
  for (int i = 0; i < 12; ++i) {
    const Pose T_MB = d.TruthAt(10.0 * i);
    Eigen::Vector2d fix = T_MB.translation().head<2>();
    if (i == 4) fix += Eigen::Vector2d(0, 25);  // multipath
    m.Add(Stamp::FromSeconds(i), fix, 2.5, T_OM * T_MB, 10.0 * i);
  }
  MotionFit fit = m.Fit();
  ASSERT_TRUE(fit.decided) << fit.reason;
  EXPECT_EQ(fit.used, 11);
  EXPECT_NEAR(WrapAngle(fit.NewestYaw() - d.yaw0), 0.0, 0.02);
  // A jump in the newest fix is not explained away by the older ones.
  const Pose T_MB = d.TruthAt(120);
  m.Add(Stamp::FromSeconds(12), T_MB.translation().head<2>() + Eigen::Vector2d(20, 0), 2.5,
        T_OM * T_MB, 120);
  fit = m.Fit();
  EXPECT_FALSE(fit.decided);
  EXPECT_EQ(fit.kind, "the newest GNSS fix is an outlier") << fit.reason;
}

TEST(MotionHeading, TheWindowKeepsTheRecentPath) {
  MotionHeadingOptions o;
  o.window_m = 50.0;
  MotionHeading m(o);
  HeadingDrive d;
  d.Feed(&m, 30);
  EXPECT_LE(m.size(), 6);
  EXPECT_GE(m.size(), 5);
  const MotionFit fit = m.Fit();
  EXPECT_LE(fit.path_m, 50.0);
}

TEST(MotionHeadingOptions, Validation) {
  std::string error;
  MotionHeadingOptions o;
  EXPECT_TRUE(o.IsValid(&error));
  o.min_fixes = 2;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("motion_min_fixes"), std::string::npos);
  o = MotionHeadingOptions();
  o.max_fixes = 3;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("motion_max_fixes"), std::string::npos);
}

}  // namespace
}  // namespace mozard::server
