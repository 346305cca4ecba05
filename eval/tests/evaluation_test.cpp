// The evaluation harness against numbers computed by hand (see the comments).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "mozard/eval/evaluation.h"

namespace mozard::eval {
namespace {

using session::StampedPose;
constexpr double kDeg = M_PI / 180.0;

Stamp S(double seconds) { return Stamp::FromSeconds(seconds); }

/// Reference: heading north (yaw 90 deg) at 1 m/s, one pose per second, t = 0..10 s, 10 m.
std::vector<StampedPose> NorthReference() {
  std::vector<StampedPose> ref;
  for (int i = 0; i <= 10; ++i) ref.push_back({S(i), Pose::FromXYZYaw(0, i, 0, M_PI / 2)});
  return ref;
}

/// Estimates at t = 0, 2, 4, 6, 8 s with offsets (world frame) and yaw errors:
///   t0 (+0.1, 0, 0)     planar 0.1  lateral 0.1 (east is the body's -y)  yaw 0
///   t2 (0, +0.3, 0)     planar 0.3  lateral 0   (along track)            yaw +2 deg
///   t4 (+0.3, +0.4, 0)  planar 0.5  lateral 0.3                          yaw +1 deg
///   t6 (0, 0, +0.2)     planar 0    lateral 0   (height only: 3D 0.2)    yaw 0
///   t8 (-0.2, 0, 0)     planar 0.2  lateral 0.2                          yaw -4 deg
std::vector<StampedPose> Estimates() {
  struct E {
    double t, dx, dy, dz, dyaw_deg;
  };
  const E e[] = {{0, 0.1, 0, 0, 0}, {2, 0, 0.3, 0, 2}, {4, 0.3, 0.4, 0, 1}, {6, 0, 0, 0.2, 0}, {8, -0.2, 0, 0, -4}};
  std::vector<StampedPose> est;
  for (const E& x : e)
    est.push_back({S(x.t), Pose::FromXYZYaw(x.dx, x.t + x.dy, x.dz, M_PI / 2 + x.dyaw_deg * kDeg)});
  return est;
}

TEST(Percentile, InterpolatesLinearlyBetweenOrderStatistics) {
  EXPECT_DOUBLE_EQ(Percentile({4, 1, 3, 2}, 50), 2.5);
  EXPECT_DOUBLE_EQ(Percentile({4, 1, 3, 2}, 90), 3.7);  // rank 0.9 * 3 = 2.7
  EXPECT_DOUBLE_EQ(Percentile({5}, 90), 5);
  EXPECT_DOUBLE_EQ(Percentile({}, 50), 0);
}

TEST(Evaluate, ErrorsMatchHandComputedValues) {
  EvalResult r;
  std::string error;
  ASSERT_TRUE(Evaluate(Estimates(), NorthReference(), nullptr, EvalOptions(), &r, &error)) << error;
  EXPECT_EQ(r.associated, 5);
  EXPECT_EQ(r.evaluated, 5);
  // planar sorted 0 0.1 0.2 0.3 0.5: median 0.2, p90 rank 3.6 -> 0.3 + 0.6 * 0.2 = 0.42
  EXPECT_NEAR(r.planar_m.median, 0.2, 1e-9);
  EXPECT_NEAR(r.planar_m.p90, 0.42, 1e-9);
  EXPECT_NEAR(r.planar_m.mean, 0.22, 1e-9);
  EXPECT_NEAR(r.planar_m.rmse, std::sqrt(0.39 / 5), 1e-9);
  EXPECT_NEAR(r.planar_m.max, 0.5, 1e-9);
  // lateral sorted 0 0 0.1 0.2 0.3: median 0.1, p90 0.2 + 0.6 * 0.1 = 0.26
  EXPECT_NEAR(r.lateral_m.median, 0.1, 1e-9);
  EXPECT_NEAR(r.lateral_m.p90, 0.26, 1e-9);
  EXPECT_EQ(r.wrong_lateral, 0);  // none beyond 0.5 m
  // along-track (north) sorted 0 0 0 0.3 0.4: median 0, p90 0.3 + 0.6 * 0.1 = 0.36
  EXPECT_NEAR(r.along_m.median, 0.0, 1e-9);
  EXPECT_NEAR(r.along_m.p90, 0.36, 1e-9);
  // orientation sorted 0 0 1 2 4 deg: median 1, p90 2 + 0.6 * 2 = 3.2
  EXPECT_NEAR(r.orientation_deg.median, 1.0, 1e-9);
  EXPECT_NEAR(r.orientation_deg.p90, 3.2, 1e-9);
  // ATE 3D: sqrt((0.01 + 0.09 + 0.25 + 0.04 + 0.04) / 5), no alignment
  EXPECT_NEAR(r.ate_rmse_m, std::sqrt(0.43 / 5), 1e-9);
  EXPECT_NEAR(r.ate_planar_rmse_m, std::sqrt(0.39 / 5), 1e-9);
}

TEST(Evaluate, CountsLocalizedPosesLaterallyBeyondTheWrongLockDistance) {
  EvalOptions o;
  o.wrong_lateral_m = 0.25;  // lateral 0.3 (t4) is beyond, 0.2 (t8) and the along-track 0.3 not
  EvalResult r;
  std::string error;
  ASSERT_TRUE(Evaluate(Estimates(), NorthReference(), nullptr, o, &r, &error)) << error;
  EXPECT_EQ(r.wrong_lateral, 1);
  EXPECT_NE(r.ToJson().find("\"wrong_lateral\": 1"), std::string::npos) << r.ToJson();
  o.wrong_lateral_m = 0.0;
  EXPECT_FALSE(Evaluate(Estimates(), NorthReference(), nullptr, o, &r, &error));
  EXPECT_NE(error.find("wrong_lateral_m"), std::string::npos) << error;
}

TEST(Evaluate, RecallWithoutFramesCountsEachPoseForItsHoldTime) {
  EvalResult r;
  std::string error;
  // Five poses 2 s apart hold 0.5 s each: 5 * 0.5 m of 10 m.
  EvalOptions half;
  half.max_frame_hold_s = 0.5;
  half.hold_frame_periods = 0;  // a fixed hold
  ASSERT_TRUE(Evaluate(Estimates(), NorthReference(), nullptr, half, &r, &error)) << error;
  EXPECT_NEAR(r.reference_distance_m, 10.0, 1e-9);
  EXPECT_NEAR(r.recall, 0.25, 1e-9);
  // Holding up to 3 s each pose covers the 2 m to the next one (the last one to the end).
  EvalOptions o;
  o.max_frame_hold_s = 3.0;
  ASSERT_TRUE(Evaluate(Estimates(), NorthReference(), nullptr, o, &r, &error)) << error;
  EXPECT_NEAR(r.recall, 1.0, 1e-9);
}

TEST(Evaluate, AFailedFrameBetweenTwoSuccessesDoesNotCutTheCoverage) {
  // Successes every 1 s (curbs), failures at +0.5 s (a camera in a park): with a 1.2 s hold the
  // successes cover everything up to the last one at 8 s; from 8 s on only 1.2 s more: 9.2 of 10 m.
  std::vector<FrameStatus> frames;
  for (int i = 0; i <= 8; ++i) {
    frames.push_back({S(i), true});
    frames.push_back({Stamp(S(i).ns + 500000000), false});
  }
  EvalOptions o;
  o.max_frame_hold_s = 1.2;
  EvalResult r;
  std::string error;
  ASSERT_TRUE(Evaluate(Estimates(), NorthReference(), &frames, o, &r, &error)) << error;
  EXPECT_EQ(r.localized_frames, 9);
  EXPECT_NEAR(r.recall, 0.92, 1e-9);
}

TEST(Evaluate, FramesDecideSuccessAndWhichPosesAreEvaluated) {
  std::vector<FrameStatus> frames;
  for (int i = 0; i <= 10; ++i) frames.push_back({S(i), !(i >= 3 && i <= 5)});
  EvalOptions o;
  o.max_frame_hold_s = 1.0;
  o.hold_frame_periods = 0;  // a fixed hold
  EvalResult r;
  std::string error;
  ASSERT_TRUE(Evaluate(Estimates(), NorthReference(), &frames, o, &r, &error)) << error;
  // Localized frames 0 1 2 6 7 8 9 each cover 1 m (frame 10 is at the end): 7 of 10 m.
  EXPECT_EQ(r.localized_frames, 8);
  EXPECT_NEAR(r.recall, 0.7, 1e-9);
  // The estimate at t = 4 s belongs to a failed frame: planar 0 0.1 0.2 0.3 remain.
  EXPECT_EQ(r.evaluated, 4);
  EXPECT_NEAR(r.planar_m.median, 0.15, 1e-9);
  EXPECT_NEAR(r.planar_m.p90, 0.27, 1e-9);
}

TEST(Evaluate, AssociatesOnlyWithinTheTolerance) {
  auto est = Estimates();
  est[1].stamp = S(2.5);  // halfway between reference poses
  est[2].stamp = S(4.005);
  EvalResult r;
  std::string error;
  ASSERT_TRUE(Evaluate(est, NorthReference(), nullptr, EvalOptions(), &r, &error)) << error;
  EXPECT_EQ(r.associated, 4);
}

TEST(Evaluate, InterpolatesASparseReferenceWhenAsked) {
  // An estimate at t = 2.5 s exactly on the reference's track (y = 2.5) and 0.1 m east of it.
  std::vector<StampedPose> est{{S(2.5), Pose::FromXYZYaw(0.1, 2.5, 0, M_PI / 2)}};
  EvalResult r;
  std::string error;
  EvalOptions o;
  ASSERT_TRUE(Evaluate(est, NorthReference(), nullptr, o, &r, &error)) << error;
  EXPECT_EQ(r.associated, 0);  // no reference pose within 0.01 s
  o.interpolate_max_gap_s = 1.0;
  ASSERT_TRUE(Evaluate(est, NorthReference(), nullptr, o, &r, &error)) << error;
  EXPECT_EQ(r.associated, 1);
  EXPECT_NEAR(r.planar_m.median, 0.1, 1e-9);  // against (0, 2.5), not the nearest pose (0, 2 or 3)
  EXPECT_NEAR(r.lateral_m.median, 0.1, 1e-9);
  o.interpolate_max_gap_s = 0.5;  // the 1 s step is too long to interpolate
  ASSERT_TRUE(Evaluate(est, NorthReference(), nullptr, o, &r, &error)) << error;
  EXPECT_EQ(r.associated, 0);
  o.interpolate_max_gap_s = -1;
  EXPECT_FALSE(Evaluate(est, NorthReference(), nullptr, o, &r, &error));
  EXPECT_NE(error.find("interpolate_max_gap_s"), std::string::npos) << error;
}

TEST(Evaluate, UnsynchronizedReferenceIsInterpolatedByDefaultAndTheRestIsExplained) {
  // KITTI's case: a 10 Hz reference whose stamps lie 0.04 s off the estimates' (the OXTS packets
  // are not synchronized with the cameras), driving north at 10 m/s; the estimate is exact.
  std::vector<StampedPose> ref, est;
  for (int i = 0; i < 50; ++i) ref.push_back({S(0.1 * i), Pose::FromXYZYaw(0, 1.0 * i, 0, M_PI / 2)});
  for (int i = 0; i < 50; ++i) est.push_back({S(0.1 * i + 0.04), Pose::FromXYZYaw(0, 1.0 * i + 0.4, 0, M_PI / 2)});
  // The last estimate (4.94 s) lies beyond the reference's end (4.9 s); a reference gap of 1 s
  // at 2.0-3.0 s (packets lost) leaves the estimates in it without a reference.
  ref.erase(ref.begin() + 21, ref.begin() + 30);
  std::vector<FrameStatus> frames;
  for (const auto& e : est) frames.push_back({e.stamp, e.stamp != S(1.04)});
  EvalResult r;
  std::string error;
  ASSERT_TRUE(Evaluate(est, ref, &frames, EvalOptions(), &r, &error)) << error;
  EXPECT_EQ(r.estimate_poses, 50);
  EXPECT_EQ(r.without_reference, 11);  // 2.04 .. 2.94 s (10) and 4.94 s
  EXPECT_EQ(r.not_localized, 1);       // 1.04 s
  EXPECT_EQ(r.without_status, 0);
  EXPECT_EQ(r.evaluated, 38);
  EXPECT_EQ(r.interpolated, 39);
  EXPECT_NEAR(r.planar_m.max, 0.0, 1e-9);  // against the reference at the estimate's stamp
  const std::string report = r.FullReport();
  EXPECT_NE(report.find("evaluated 38 of 50 estimated poses"), std::string::npos) << report;
  EXPECT_NE(report.find("11 without a reference at their stamp"), std::string::npos) << report;
  EXPECT_NE(report.find("1 not localized"), std::string::npos) << report;
  // The nearest pose alone (the old default) pairs none of them within 0.01 s.
  EvalOptions nearest;
  nearest.interpolate_max_gap_s = 0;
  ASSERT_TRUE(Evaluate(est, ref, &frames, nearest, &r, &error)) << error;
  EXPECT_EQ(r.evaluated, 0);
  EXPECT_EQ(r.without_reference, 50);
}

TEST(Evaluate, AFrameOfASlowSensorHoldsOneAndAHalfOfItsPeriods) {
  // Every frame of a 5 Hz camera localized (KITTI's every second image): the hold of 0.15 s
  // alone covered 0.15 of every 0.2 s (75 % recall); 1.5 periods cover it all.
  std::vector<StampedPose> ref, est;
  for (int i = 0; i <= 100; ++i) ref.push_back({S(0.1 * i), Pose::FromXYZYaw(0, 1.0 * i, 0, M_PI / 2)});
  for (int i = 0; i <= 50; ++i) est.push_back({S(0.2 * i), Pose::FromXYZYaw(0, 2.0 * i, 0, M_PI / 2)});
  EvalResult r;
  std::string error;
  ASSERT_TRUE(Evaluate(est, ref, nullptr, EvalOptions(), &r, &error)) << error;
  EXPECT_NEAR(r.frame_hold_s, 0.3, 1e-9);
  EXPECT_NEAR(r.recall, 1.0, 1e-9);
  EXPECT_NE(r.FullReport().find("a localized frame covers 0.30 s"), std::string::npos) << r.FullReport();
  EvalOptions fixed;
  fixed.hold_frame_periods = 0;
  ASSERT_TRUE(Evaluate(est, ref, nullptr, fixed, &r, &error)) << error;
  EXPECT_NEAR(r.frame_hold_s, 0.15, 1e-9);
  EXPECT_NEAR(r.recall, 0.75, 1e-6);
  fixed.hold_frame_periods = -1;
  EXPECT_FALSE(Evaluate(est, ref, nullptr, fixed, &r, &error));
  EXPECT_NE(error.find("hold_frame_periods"), std::string::npos) << error;
}

TEST(Evaluate, ReferenceGapsAreNotTravel) {
  std::vector<StampedPose> ref;
  for (int i = 0; i <= 5; ++i) ref.push_back({S(i), Pose::FromXYZYaw(i, 0, 0, 0)});
  for (int i = 0; i <= 5; ++i) ref.push_back({S(100 + i), Pose::FromXYZYaw(500 + i, 0, 0, 0)});
  EvalResult r;
  std::string error;
  ASSERT_TRUE(Evaluate(ref, ref, nullptr, EvalOptions(), &r, &error)) << error;
  EXPECT_NEAR(r.reference_distance_m, 10.0, 1e-9);
  EXPECT_NEAR(r.planar_m.max, 0.0, 1e-12);
}

TEST(Evaluate, ReferenceNoiseAndStandingAreNotTravel) {
  // 5 s standing with 2 cm jitter at 100 Hz, then 10 m at 1 m/s with the same jitter.
  std::vector<StampedPose> ref;
  for (int i = 0; i <= 1500; ++i) {
    const double t = i * 0.01;
    const double x = t < 5 ? 0.0 : t - 5;
    const double jx = 0.02 * std::sin(i * 1.7), jy = 0.02 * std::cos(i * 2.3);
    ref.push_back({S(t), Pose::FromXYZYaw(x + jx, jy, 0, 0)});
  }
  EvalResult r;
  std::string error;
  ASSERT_TRUE(Evaluate(ref, ref, nullptr, EvalOptions(), &r, &error)) << error;
  EXPECT_NEAR(r.reference_distance_m, 10.0, 0.1);
  EvalOptions raw;
  raw.min_travel_step_m = 0;  // every 100 Hz step counts: the jitter inflates the distance
  ASSERT_TRUE(Evaluate(ref, ref, nullptr, raw, &r, &error)) << error;
  EXPECT_GT(r.reference_distance_m, 20.0);
}

TEST(Evaluate, RpeSeesScaleButNotAConstantOffset) {
  std::vector<StampedPose> ref, offset, scaled;
  for (int i = 0; i <= 20; ++i) {
    ref.push_back({S(i), Pose::FromXYZYaw(i, 0, 0, 0)});
    offset.push_back({S(i), Pose::FromXYZYaw(i + 0.5, 0.3, 0, 0)});
    scaled.push_back({S(i), Pose::FromXYZYaw(1.1 * i, 0, 0, 0)});
  }
  EvalResult r;
  std::string error;
  ASSERT_TRUE(Evaluate(offset, ref, nullptr, EvalOptions(), &r, &error)) << error;
  EXPECT_EQ(r.rpe_translation_m.count, 11);  // pairs (0,10) .. (10,20)
  EXPECT_NEAR(r.rpe_translation_m.max, 0.0, 1e-9);
  EXPECT_NEAR(r.ate_rmse_m, std::sqrt(0.34), 1e-9);
  ASSERT_TRUE(Evaluate(scaled, ref, nullptr, EvalOptions(), &r, &error)) << error;
  EXPECT_NEAR(r.rpe_translation_m.median, 1.0, 1e-9);  // 11 m estimated over 10 m
  EXPECT_NEAR(r.rpe_rotation_deg.max, 0.0, 1e-9);
}

TEST(Evaluate, RejectsBadInputWithAMessage) {
  EvalResult r;
  std::string error;
  EXPECT_FALSE(Evaluate(Estimates(), {}, nullptr, EvalOptions(), &r, &error));
  EXPECT_NE(error.find("reference"), std::string::npos);
  auto est = Estimates();
  std::swap(est[0], est[1]);
  EXPECT_FALSE(Evaluate(est, NorthReference(), nullptr, EvalOptions(), &r, &error));
  EXPECT_NE(error.find("estimate"), std::string::npos);
  EvalOptions o;
  o.rpe_distance_m = 0;
  EXPECT_FALSE(Evaluate(Estimates(), NorthReference(), nullptr, o, &r, &error));
  EXPECT_EQ(error.rfind("rpe_distance_m:", 0), 0u);
}

TEST(Evaluate, JsonCarriesTheMetrics) {
  EvalResult r;
  std::string error;
  EvalOptions o;
  o.max_frame_hold_s = 0.5;
  o.hold_frame_periods = 0;  // a fixed hold
  ASSERT_TRUE(Evaluate(Estimates(), NorthReference(), nullptr, o, &r, &error)) << error;
  const std::string json = r.ToJson();
  EXPECT_NE(json.find("\"recall\""), std::string::npos);
  EXPECT_NE(json.find("\"lateral_m\""), std::string::npos);
  EXPECT_NE(r.BriefReport().find("recall 25.00 %"), std::string::npos);
}

class FramesFile : public ::testing::Test {
 protected:
  std::string Write(const std::string& text) {
    path_ = (std::filesystem::temp_directory_path() / ("frames_" + std::to_string(::getpid()) + ".jsonl")).string();
    std::ofstream(path_) << text;
    return path_;
  }
  void TearDown() override { std::filesystem::remove(path_); }
  std::string path_;
};

TEST_F(FramesFile, ReadsSortsAndMergesLinesOfOneStamp) {
  const std::string p = Write(
      "{\"stamp\": 300, \"localized\": false}\n\n"
      "{\"stamp\": 100, \"localized\": true, \"modalities\": [\"visual\"]}\n"
      "{\"stamp\": 300, \"localized\": true}\n");
  std::vector<FrameStatus> f;
  std::string error;
  ASSERT_TRUE(ReadFramesJsonl(p, &f, &error)) << error;
  ASSERT_EQ(f.size(), 2u);
  EXPECT_EQ(f[0].stamp.ns, 100);
  EXPECT_TRUE(f[1].localized);
}

TEST_F(FramesFile, NamesFileAndLineOfABrokenLine) {
  const std::string p = Write("{\"stamp\": 1, \"localized\": true}\n{\"stamp\": 2.5, \"localized\": true}\n");
  std::vector<FrameStatus> f;
  std::string error;
  EXPECT_FALSE(ReadFramesJsonl(p, &f, &error));
  EXPECT_NE(error.find(p + ":2:"), std::string::npos) << error;
  EXPECT_FALSE(ReadFramesJsonl(Write("not json\n"), &f, &error));
  EXPECT_NE(error.find(":1:"), std::string::npos);
  EXPECT_FALSE(ReadFramesJsonl(Write("{\"stamp\": 1}\n"), &f, &error));
  EXPECT_NE(error.find("localized"), std::string::npos);
  EXPECT_FALSE(ReadFramesJsonl("/nonexistent/frames.jsonl", &f, &error));
}

}  // namespace
}  // namespace mozard::eval
