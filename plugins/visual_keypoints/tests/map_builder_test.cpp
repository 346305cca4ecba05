#include "mozard/visual/map_builder.h"

#include <gtest/gtest.h>

#include "mozard/visual/features.h"
#include "synthetic_rig.h"

namespace mozard::visual {
namespace {

// A forward-looking stereo pair (0.5 m baseline) on the synthetic rig's front camera.
SensorRig StereoRig() {
  SensorRig rig;
  CameraModel left = testing::SurroundRig().cameras[0];
  left.name = "left";
  left.type = CameraModel::Type::kPinholeRadTan;
  left.fx = left.fy = 600;
  left.distortion = {-0.2, 0.05, 0.001, -0.001, 0.0};
  CameraModel right = left;
  right.name = "right";
  right.T_BC = Pose(left.T_BC.rotation(), left.T_BC.translation() + Eigen::Vector3d(0, -0.5, 0));
  rig.cameras = {left, right};
  return rig;
}

std::vector<MapBuildFrame> DriveFrames(const SensorRig& rig, const std::vector<VisualLandmark>& landmarks,
                                       int count) {
  std::vector<MapBuildFrame> frames;
  for (int k = 0; k < count; ++k) {
    MapBuildFrame f;
    f.stamp = Stamp(k * 100000000LL);
    f.T_MB = Pose::FromXYZYaw(-10.0 + 1.5 * k, 0.2 * std::sin(0.3 * k), 0.0, 0.02 * k);
    for (size_t c = 0; c < rig.cameras.size(); ++c) {
      f.frames.push_back(testing::RenderFrame(rig.cameras[c], f.T_MB, landmarks, 800, 0.4, 1000 * k + c));
      f.camera_of_frame.push_back(static_cast<int>(c));
    }
    frames.push_back(std::move(f));
  }
  return frames;
}

// The true landmark a built one stems from: the one with the closest descriptor.
const VisualLandmark& Truth(const std::vector<VisualLandmark>& truth, const VisualLandmark& lm) {
  int best = 1 << 20;
  size_t arg = 0;
  for (size_t i = 0; i < truth.size(); ++i) {
    const int d = HammingDistance(truth[i].descriptors.data(), lm.descriptors.data(), 32);
    if (d < best) best = d, arg = i;
  }
  return truth[arg];
}

using testing::Cameras;

TEST(LandmarkMapBuilder, TriangulatesTracksFromKnownPoses) {
  const SensorRig rig = StereoRig();
  const auto truth = testing::StreetLandmarks(3000, 11);
  const auto frames = DriveFrames(rig, truth, 8);
  const LandmarkMapBuilder builder(MapBuilderOptions(), Cameras(rig));
  MapBuildSummary summary;
  const auto built = builder.Build(frames, &summary);
  ASSERT_GT(built.size(), 200u) << summary.BriefReport();
  EXPECT_EQ(summary.landmarks, static_cast<int>(built.size()));
  EXPECT_GT(summary.links, 0);
  std::vector<double> errors;
  for (const auto& b : built) {
    errors.push_back((Truth(truth, b.landmark).position - b.landmark.position).norm());
    EXPECT_GE(b.landmark.observation_count, 3);
    EXPECT_EQ(b.landmark.descriptors.size(), 32u);
    EXPECT_LE(b.rms_px, 2.0);
  }
  std::sort(errors.begin(), errors.end());
  EXPECT_LT(errors[errors.size() / 2], 0.1) << summary.BriefReport();
  EXPECT_LT(errors[errors.size() * 95 / 100], 1.0);
}

TEST(LandmarkMapBuilder, TrackLengthAndParallaxRejectTracks) {
  const SensorRig rig = StereoRig();
  const auto truth = testing::StreetLandmarks(3000, 11);
  const auto frames = DriveFrames(rig, truth, 6);
  MapBuilderOptions strict;
  strict.min_track_length = 6;
  strict.min_parallax_deg = 8.0;
  MapBuildSummary loose_summary, strict_summary;
  const auto loose = LandmarkMapBuilder(MapBuilderOptions(), Cameras(rig)).Build(frames, &loose_summary);
  const auto tight = LandmarkMapBuilder(strict, Cameras(rig)).Build(frames, &strict_summary);
  EXPECT_LT(tight.size(), loose.size() / 2);
  EXPECT_GT(strict_summary.rejected_length, loose_summary.rejected_length);
  EXPECT_GT(strict_summary.rejected_parallax, loose_summary.rejected_parallax);
  for (const auto& b : tight) EXPECT_GE(b.landmark.observation_count, 6);
  std::string error;
  MapBuilderOptions invalid;
  invalid.min_track_length = 1;
  EXPECT_FALSE(invalid.IsValid(&error));
  EXPECT_EQ(error.rfind("min_track_length:", 0), 0u);
}

TEST(LandmarkMapBuilder, FindsReobservationsOfExistingLandmarks) {
  const SensorRig rig = StereoRig();
  const auto truth = testing::StreetLandmarks(3000, 11);
  const LandmarkMapBuilder builder(MapBuilderOptions(), Cameras(rig));
  MapBuildSummary s1;
  const auto first = builder.Build(DriveFrames(rig, truth, 6), &s1);
  std::vector<VisualLandmark> existing;
  for (size_t i = 0; i < first.size(); ++i) {
    existing.push_back(first[i].landmark);
    existing.back().id = LandmarkId(static_cast<std::int64_t>(i) + 100);
  }
  // A second drive over the same street: most landmarks re-observe the first drive's.
  MapBuildSummary s2;
  const auto second = builder.Build(DriveFrames(rig, truth, 6), &s2);
  const auto merges = builder.FindReobservations(second, existing);
  int merged = 0;
  for (size_t i = 0; i < merges.size(); ++i) {
    if (merges[i] < 0) continue;
    ++merged;
    EXPECT_LT((existing[merges[i]].position - second[i].landmark.position).norm(), 0.5);
  }
  EXPECT_GT(merged, static_cast<int>(0.8 * second.size()));
  // Different landmarks nearby are not merged.
  const auto foreign = testing::StreetLandmarks(3000, 12);
  std::vector<BuiltLandmark> others;
  for (const auto& lm : foreign) others.push_back({lm, 0, 0.0});
  int wrong = 0;
  for (int m : builder.FindReobservations(others, existing)) wrong += m >= 0;
  EXPECT_EQ(wrong, 0);
}

TEST(InterpolatePose, InterpolatesBetweenNeighboursAndRefusesGaps) {
  std::vector<session::StampedPose> poses = {
      {Stamp(0), Pose::FromXYZYaw(0, 0, 0, 0)}, {Stamp(100000000), Pose::FromXYZYaw(1, 0, 0, 0.2)},
      {Stamp(1000000000), Pose::FromXYZYaw(2, 0, 0, 0.2)}};
  Pose p;
  ASSERT_TRUE(InterpolatePose(poses, Stamp(50000000), 0.2, &p));
  EXPECT_NEAR(p.translation().x(), 0.5, 1e-9);
  EXPECT_NEAR(p.yaw(), 0.1, 1e-9);
  EXPECT_TRUE(InterpolatePose(poses, Stamp(0), 0.2, &p));
  EXPECT_FALSE(InterpolatePose(poses, Stamp(500000000), 0.2, &p));  // 0.4 s from a pose
  EXPECT_FALSE(InterpolatePose(poses, Stamp(-1), 0.2, &p));
  EXPECT_FALSE(InterpolatePose(poses, Stamp(2000000000), 0.2, &p));
}

}  // namespace
}  // namespace mozard::visual
