// Marking tracking: the mask and its gradient, lateral/yaw from lines with along-track
// degenerate, along-track from dashes and stop lines, ambiguity of repeated dashes, the sanity
// check and the innovation gate.
#include <gtest/gtest.h>

#include "mozard/road_markings/marking_tracker.h"
#include "synthetic_markings.h"

namespace mozard::road_markings {
namespace {

using testing::Strip;

Matrix6d Covariance(double sx, double sy, double syaw_deg) {
  Matrix6d c = Matrix6d::Identity() * 1e-4;
  c(0, 0) = sx * sx, c(1, 1) = sy * sy;
  const double yaw = syaw_deg * M_PI / 180.0;
  c(5, 5) = yaw * yaw;
  return c;
}

struct TrackRun {
  plugin::FrameResult result;
  Vector6d error = Vector6d::Zero();  ///< estimate (-) truth, body frame
};

TrackRun Track(const std::vector<Strip>& strips, const Pose& truth, const Pose& prior, const Matrix6d* cov,
          MarkingTracker* tracker = nullptr) {
  MarkingTracker local;
  MarkingTracker& t = tracker ? *tracker : local;
  testing::MemoryMap map(testing::TrueMap(strips));
  TrackRun run;
  run.result = t.Track(testing::PaintedPoints(strips, truth), Stamp(42), prior, cov, map);
  if (!run.result.constraints.poses.empty()) run.error = run.result.constraints.poses[0].T_MB.Boxminus(truth);
  return run;
}

TEST(MarkingMask, ValueGradientAndHessian) {
  MarkingElement e;
  e.width_m = 0.15f;
  e.vertices = {{0, 0, 0}, {3, 0, 0}};
  MarkingMask mask;
  mask.Build({&e}, 3.0);
  EXPECT_NEAR(mask.Value({1.5, 0}, 0.1, nullptr), 1.0, 1e-3);
  EXPECT_NEAR(mask.Value({0.0, 0}, 0.1, nullptr), 0.5, 0.01);  // at a closed end: half
  EXPECT_LT(mask.Value({1.5, 0.6}, 0.1, nullptr), 1e-4);
  EXPECT_EQ(mask.Value({50, 50}, 0.1, nullptr), 0.0);
  for (const Eigen::Vector2d& p : {Eigen::Vector2d(0.05, 0.03), Eigen::Vector2d(2.9, -0.1), Eigen::Vector2d(1.0, 0.12)}) {
    Eigen::Vector2d g;
    mask.Value(p, 0.1, &g);
    const double h = 1e-4;
    for (int i = 0; i < 2; ++i) {
      Eigen::Vector2d d = Eigen::Vector2d::Zero();
      d[i] = h;
      const double numeric = (mask.Value(p + d, 0.1, nullptr) - mask.Value(p - d, 0.1, nullptr)) / (2 * h);
      EXPECT_NEAR(g[i], numeric, 1e-2 * std::max(1.0, std::abs(numeric))) << p.transpose() << " axis " << i;
    }
    // The Hessian against differences of the gradient (the tabulated normal is piecewise linear,
    // so the tolerance is loose).
    Eigen::Matrix2d H;
    mask.Value(p, 0.1, &g, &H);
    for (int i = 0; i < 2; ++i) {
      Eigen::Vector2d d = Eigen::Vector2d::Zero(), gp, gm;
      d[i] = h;
      mask.Value(p + d, 0.1, &gp);
      mask.Value(p - d, 0.1, &gm);
      const Eigen::Vector2d numeric = (gp - gm) / (2 * h);
      for (int j = 0; j < 2; ++j)
        EXPECT_NEAR(H(j, i), numeric[j], 0.05 * std::max(10.0, std::abs(numeric[j])))
            << p.transpose() << " H(" << j << "," << i << ")";
    }
  }
  // An open end continues: no fall-off there.
  e.open_end = true;
  mask.Build({&e}, 3.0);
  EXPECT_NEAR(mask.Value({3.0, 0}, 0.1, nullptr), 1.0, 1e-3);
}

TEST(MarkingTracker, SolidLinesFixLateralAndYawButNotAlong) {
  const std::vector<Strip> strips = testing::EdgeLinesOnly(-100, 100);
  const Pose truth = Pose::FromXYZYaw(0, -1.75, 0, 0);
  const Pose prior = Pose::FromXYZYaw(0.6, -1.45, 0, 1.0 * M_PI / 180);
  const Matrix6d cov = Covariance(1.0, 0.5, 2.0);
  const TrackRun run = Track(strips, truth, prior, &cov);
  ASSERT_TRUE(run.result.accepted) << run.result.reason;
  EXPECT_LT(std::abs(run.error[1]), 0.02);
  EXPECT_LT(std::abs(run.error[5]), 0.1 * M_PI / 180);
  const Matrix6d& info = run.result.constraints.poses[0].information;
  EXPECT_GT(info(1, 1), 100.0);
  EXPECT_LT(info(0, 0), 1e-6 * info(1, 1));  // nothing along a continuous line
  EXPECT_EQ(info(2, 2), 0.0);
  EXPECT_NE(run.result.reason.find("degenerate along body x"), std::string::npos) << run.result.reason;
  EXPECT_EQ(run.result.stats.at("along_observed"), 0.0);
}

TEST(MarkingTracker, DashesAndStopLinesFixAlongTheRoad) {
  const std::vector<Strip> strips = testing::Street(-100, 100, 12.0);
  const Pose truth = Pose::FromXYZYaw(1.0, -1.75, 0, 0.01);
  for (const double along : {-0.8, 0.5, 1.0}) {
    const Pose prior = truth * Pose::FromXYZYaw(along, 0.2, 0, -0.5 * M_PI / 180);
    const Matrix6d cov = Covariance(0.6, 0.3, 1.0);
    const TrackRun run = Track(strips, truth, prior, &cov);
    ASSERT_TRUE(run.result.accepted) << along << ": " << run.result.reason;
    EXPECT_LT(std::abs(run.error[0]), 0.05) << along << ": " << run.result.reason;
    EXPECT_LT(std::abs(run.error[1]), 0.02) << along;
    EXPECT_LT(std::abs(run.error[5]), 0.2 * M_PI / 180) << along;
    const Matrix6d& info = run.result.constraints.poses[0].information;
    EXPECT_GT(info(0, 0), 0.1) << along;  // from a few dash ends: weaker than lateral
    EXPECT_EQ(run.result.stats.at("along_observed"), 1.0);
  }
}

TEST(MarkingTracker, RepeatedDashesUnderALoosePriorGiveNoAlongTrack) {
  // Dashes only (9 m period), prior along sigma 4 m: the rival 9 m ahead fits as well.
  std::vector<Strip> strips = testing::EdgeLinesOnly(-100, 100);
  for (double x = -99; x < 100; x += 9) strips.push_back({{x, 0}, {x + 3, 0}, 0.15});
  const Pose truth = Pose::FromXYZYaw(0, -1.75, 0, 0);
  const Pose prior = truth * Pose::FromXYZYaw(0.3, 0.1, 0, 0);
  const Matrix6d loose = Covariance(4.0, 0.3, 1.0);
  const TrackRun run = Track(strips, truth, prior, &loose);
  ASSERT_TRUE(run.result.accepted) << run.result.reason;
  EXPECT_NE(run.result.reason.find("along-track ambiguous"), std::string::npos) << run.result.reason;
  EXPECT_LT(run.result.constraints.poses[0].information(0, 0), 1e-4 * run.result.constraints.poses[0].information(1, 1));
  EXPECT_LT(std::abs(run.error[1]), 0.02);
  // With a tracked prior (0.3 m) the rivals are excluded and the dashes inform along the road.
  const Matrix6d tight = Covariance(0.3, 0.3, 1.0);
  const TrackRun tracked = Track(strips, truth, prior, &tight);
  ASSERT_TRUE(tracked.result.accepted) << tracked.result.reason;
  EXPECT_EQ(tracked.result.stats.at("along_observed"), 1.0) << tracked.result.reason;
  EXPECT_LT(std::abs(tracked.error[0]), 0.1);
}

TEST(MarkingTracker, SanityCheckAndGate) {
  const std::vector<Strip> strips = testing::Street(-100, 100, 12.0);
  const Pose truth = Pose::FromXYZYaw(1.0, -1.75, 0, 0);
  // The gate: a confident prior 0.8 m off along the road.
  const Pose off = truth * Pose::FromXYZYaw(0.8, 0, 0, 0);
  const Matrix6d confident = Covariance(0.05, 0.05, 0.2);
  TrackRun run = Track(strips, truth, off, &confident);
  EXPECT_FALSE(run.result.accepted);
  EXPECT_NE(run.result.reason.find("disagrees with the prior"), std::string::npos) << run.result.reason;
  EXPECT_EQ(run.result.stats.at("prior_disagreement"), 1.0);
  // Too little marking in the frame.
  MarkingTracker tracker;
  testing::MemoryMap map(testing::TrueMap(strips));
  std::vector<MarkingPoint> few = testing::PaintedPoints({{{2, 0}, {3, 0}, 0.15}}, truth);
  plugin::FrameResult r = tracker.Track(few, Stamp(1), truth, nullptr, map);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(r.reason.find("too little marking observed"), std::string::npos) << r.reason;
  // No markings in the map here.
  testing::MemoryMap empty;
  r = tracker.Track(testing::PaintedPoints(strips, truth), Stamp(1), truth, nullptr, empty);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(r.reason.find("too little marking in the map"), std::string::npos) << r.reason;
  // Markings the map does not have (a street crossing this one at right angles).
  std::vector<Strip> crossing = strips;
  for (Strip& s : crossing) {
    s.a = Eigen::Vector2d(1.0 - (s.a.y() + 1.75), -1.75 + (s.a.x() - 1.0));
    s.b = Eigen::Vector2d(1.0 - (s.b.y() + 1.75), -1.75 + (s.b.x() - 1.0));
  }
  r = tracker.Track(testing::PaintedPoints(crossing, truth), Stamp(1), truth, nullptr, map);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(r.reason.find("do not match the map"), std::string::npos) << r.reason;
}

TEST(MarkingTracker, OptionsValidation) {
  MarkingTrackerOptions o;
  std::string error;
  EXPECT_TRUE(o.IsValid(&error));
  o.blur_m = {};
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_EQ(error, "blur_m: needs at least one level");
  o = {};
  o.rival_offsets_m = {3, -1};
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("rival_offsets_m"), std::string::npos);
}

}  // namespace
}  // namespace mozard::road_markings
