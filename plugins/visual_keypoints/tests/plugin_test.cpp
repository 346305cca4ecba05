#include "mozard/visual/visual_keypoints_plugin.h"

#include <filesystem>

#include <ceres/cost_function.h>
#include <gtest/gtest.h>

#include "in_memory_map.h"
#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "synthetic_rig.h"

namespace mozard::visual {
namespace {

namespace fs = std::filesystem;

TEST(VisualKeypointsPlugin, ConfigureRejectsUnknownKeysAndBadValues) {
  VisualKeypointsPlugin plugin;
  std::string error;
  config::Section root;
  ASSERT_TRUE(config::Section::LoadString(
      "visual_keypoints:\n  landmark_radius_m: 40\n  tracker:\n    min_inliers: 12\n"
      "  features:\n    detector: brisk\n",
      "vk.yaml", &root, &error));
  config::Section s = root.Child("visual_keypoints");
  ASSERT_TRUE(plugin.Configure(s, &error)) << error;
  ASSERT_TRUE(root.Finish(&error)) << error;
  EXPECT_EQ(plugin.options().tracker.min_inliers, 12);
  EXPECT_EQ(plugin.options().features.detector, "brisk");
  EXPECT_EQ(plugin.map_layers().at(0).radius_m, 40.0);

  config::Section bad_root;
  ASSERT_TRUE(config::Section::LoadString("vk:\n  tracker:\n    ratio: 1.5\n", "vk.yaml",
                                          &bad_root, &error));
  config::Section bad = bad_root.Child("vk");
  VisualKeypointsPlugin other;
  EXPECT_FALSE(other.Configure(bad, &error));
  EXPECT_FALSE(bad_root.Finish(&error));
  EXPECT_NE(error.find("ratio"), std::string::npos) << error;

  config::Section unknown_root;
  ASSERT_TRUE(config::Section::LoadString("vk:\n  tracker:\n    windw: 3\n", "vk.yaml", &unknown_root,
                                          &error));
  config::Section unknown = unknown_root.Child("vk");
  VisualKeypointsPlugin third;
  EXPECT_TRUE(third.Configure(unknown, &error));
  EXPECT_FALSE(unknown_root.Finish(&error));
  EXPECT_NE(error.find("vk.yaml:3:"), std::string::npos) << error;
  EXPECT_NE(error.find("windw"), std::string::npos) << error;
}

TEST(VisualKeypointsPlugin, ProcessReturnsReprojectionConstraintsWhenLocalized) {
  const SensorRig rig = testing::SurroundRig();
  testing::InMemoryMap map;
  for (const auto& lm : testing::StreetLandmarks(4000, 5)) map.AddLandmark(lm);
  VisualKeypointsPlugin plugin;
  std::string error;
  ASSERT_TRUE(plugin.SetRig(rig, &error)) << error;
  const Pose truth = Pose::FromXYZYaw(2.0, -1.0, 0.0, 0.3);
  std::vector<CameraFrame> frames;
  for (size_t c = 0; c < rig.cameras.size(); ++c)
    frames.push_back(testing::RenderFrame(rig.cameras[c], truth, map.landmarks(), 1000, 0.5, 7 + c));
  plugin::Measurement m;
  m.type = plugin::MeasurementType::kCameraFrames;
  m.stamp = Stamp(42);
  m.camera_frames = &frames;
  plugin::Prior prior;
  prior.T_MB.pose = truth.Boxplus((Vector6d() << 0.3, 0.2, 0.0, 0.0, 0.0, 0.02).finished());
  prior.T_MB.covariance = Matrix6d::Identity() * 0.09;
  prior.T_MB.covariance.bottomRightCorner<3, 3>() = Eigen::Matrix3d::Identity() * 1e-3;

  plugin::FrameResult r = plugin.Process(m, prior, map);
  EXPECT_FALSE(r.accepted);
  EXPECT_EQ(r.reason, "no pose prior yet (initializing)");

  prior.valid = true;
  r = plugin.Process(m, prior, map);
  ASSERT_TRUE(r.accepted) << r.reason;
  EXPECT_GE(r.stats.at("inliers"), 10);
  EXPECT_GE(r.stats.at("matched"), r.stats.at("inliers"));
  EXPECT_GE(r.stats.at("candidates"), r.stats.at("matched"));
  ASSERT_EQ(r.constraints.costs.size(), static_cast<size_t>(r.stats.at("inliers")));
  EXPECT_GT(r.milliseconds, 0.0);
  // Each cost is small at the true pose and larger at the prior.
  double p[3] = {truth.translation().x(), truth.translation().y(), truth.translation().z()};
  double q[4] = {truth.rotation().x(), truth.rotation().y(), truth.rotation().z(), truth.rotation().w()};
  const double* params[2] = {p, q};
  double sum_truth = 0;
  for (const auto& c : r.constraints.costs) {
    EXPECT_EQ(c.kind, "reprojection");
    EXPECT_EQ(c.stamp, Stamp(42));
    ASSERT_TRUE(c.loss);
    double res[2];
    ASSERT_TRUE(c.cost->Evaluate(params, res, nullptr));
    sum_truth += res[0] * res[0] + res[1] * res[1];
  }
  EXPECT_LT(sum_truth / r.constraints.costs.size(), 2.0 * 2.0);

  // Frames of cameras the rig does not know are reported.
  std::vector<CameraFrame> strangers = frames;
  for (auto& f : strangers) f.camera = "nope";
  m.camera_frames = &strangers;
  r = plugin.Process(m, prior, map);
  EXPECT_FALSE(r.accepted);
  EXPECT_EQ(r.reason, "no frame of a camera of the rig");
}

TEST(VisualKeypointsPlugin, BuildsLandmarksFromASessionAndMergesASecondOne) {
  SensorRig rig = testing::SurroundRig();
  rig.cameras.resize(2);  // front and left
  const auto truth = testing::StreetLandmarks(3000, 21);
  const fs::path dir = fs::temp_directory_path() / ("mozard_vk_build_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  session::SessionInfo info;
  info.name = "synthetic";
  info.date = "2026-12-13";
  info.rig = rig;
  session::SessionWriter writer;
  std::string error;
  ASSERT_TRUE(writer.Create(dir.string(), info, &error)) << error;
  std::vector<session::StampedPose> poses;
  for (int k = 0; k < 8; ++k) {
    const Stamp s(1000000000LL + k * 100000000LL);
    const Pose T_MB = Pose::FromXYZYaw(-8.0 + 1.2 * k, 0.1 * k, 0, 0.01 * k);
    poses.push_back({s, T_MB});
    for (size_t c = 0; c < rig.cameras.size(); ++c) {
      CameraFrame f = testing::RenderFrame(rig.cameras[c], T_MB, truth, 800, 0.4, 31 * k + c);
      f.stamp = s;
      ASSERT_TRUE(writer.WriteKeypoints(f, &error)) << error;
    }
  }
  ASSERT_TRUE(writer.WriteGroundTruth(poses, &error)) << error;
  session::SessionReader reader;
  ASSERT_TRUE(reader.Open(dir.string(), &error)) << error;

  plugin::MapBuildInput input;
  input.session = &reader;
  input.session_id = SessionId(1);
  for (size_t i = 0; i < poses.size(); ++i)
    input.vertices.push_back({VertexId(static_cast<std::int64_t>(i) + 10), SessionId(1), poses[i].stamp, poses[i].pose});
  testing::InMemoryMap map;
  VisualKeypointsPlugin plugin;
  ASSERT_TRUE(plugin.BuildMapLayers(input, &map, &error)) << error;
  const size_t first = map.landmarks().size();
  ASSERT_GT(first, 100u) << plugin.last_build_summary().BriefReport();
  for (const auto& lm : map.landmarks()) {
    EXPECT_EQ(lm.session, SessionId(1));
    EXPECT_GE(lm.source_vertex.value, 10);
  }
  // The same drive again as a second session: its landmarks re-observe the first session's.
  input.session_id = SessionId(2);
  input.existing = &map;
  ASSERT_TRUE(plugin.BuildMapLayers(input, &map, &error)) << error;
  EXPECT_GT(map.updates(), static_cast<int>(0.8 * first));
  EXPECT_LT(map.landmarks().size(), first + first / 5);
  EXPECT_EQ(plugin.last_build_summary().merged, map.updates());
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mozard::visual
