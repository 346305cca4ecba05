// Visual localization without a pose (global_match.h): descriptor matches against every landmark
// around a rough position, PnP RANSAC per camera, then the windowed tracking decides.
#include "mozard/visual/global_match.h"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>

#include "in_memory_map.h"
#include "mozard/core/config.h"
#include "mozard/visual/visual_keypoints_plugin.h"
#include "mozard/core/linalg.h"
#include "synthetic_rig.h"

namespace mozard::visual {
namespace {

using testing::Cameras;

/// Heading 160 deg: far from anything a map vertex or the prior could have suggested.
testing::RenderedScene FarHeadingScene(int keypoints_per_camera = 600) {
  return testing::RenderedScene(Pose::FromXYZRPY(6.0, -1.0, 0.1, 0.01, -0.02, 160.0 * M_PI / 180.0), 11,
                                keypoints_per_camera, 0.7, 300);
}

TEST(GlobalMatch, LocalizesWithoutAPoseAndGivesAFullRankInformation) {
  const auto scene = FarHeadingScene();
  const MapTracker tracker(TrackerOptions(), Cameras(scene.rig));
  const GlobalMatchResult r = MatchWithoutPose(GlobalMatchOptions(), tracker, scene.frame_ptrs,
                                               scene.camera_of_frame, scene.landmarks);
  ASSERT_TRUE(r.success) << r.reason;
  EXPECT_LT((r.T_MB.translation() - scene.truth.translation()).norm(), 0.05) << r.reason;
  EXPECT_LT(LogSO3(r.T_MB.rotation().conjugate() * scene.truth.rotation()).norm(), 0.3 * M_PI / 180);
  EXPECT_GE(r.tracking.inliers, GlobalMatchOptions().min_inliers);
  EXPECT_GT(r.ransac_inliers, 50);
  EXPECT_NE(r.reason.find("global match"), std::string::npos) << r.reason;
  const auto eig = linalg::EigenSymmetric(Matrix6d(r.information));
  EXPECT_GT(eig.values.minCoeff(), 1.0);  // every direction observed (sigma < 1 m / rad)
  // The information is consistent with the accuracy: sigma of x and y a few cm at most.
  const Matrix6d covariance = linalg::Inverse(r.information);
  EXPECT_LT(std::sqrt(covariance(0, 0)), 0.05);
  EXPECT_LT(std::sqrt(covariance(1, 1)), 0.05);
}

TEST(GlobalMatch, AMapOfOtherLandmarksGivesNoPose) {
  const auto scene = FarHeadingScene();
  const MapTracker tracker(TrackerOptions(), Cameras(scene.rig));
  // Same places, other descriptors: no descriptor matches, or none consistent.
  const std::vector<VisualLandmark> strangers = testing::StreetLandmarks(4000, 99);
  const GlobalMatchResult r =
      MatchWithoutPose(GlobalMatchOptions(), tracker, scene.frame_ptrs, scene.camera_of_frame, strangers);
  EXPECT_FALSE(r.success);
  EXPECT_FALSE(r.reason.empty());
  const GlobalMatchResult none =
      MatchWithoutPose(GlobalMatchOptions(), tracker, scene.frame_ptrs, scene.camera_of_frame, {});
  EXPECT_FALSE(none.success);
  EXPECT_EQ(none.reason, "no map landmarks around the position hint");
}

TEST(GlobalMatch, ThePluginLocalizesFromTheHostsPositionHintWhileInitializing) {
  const auto scene = FarHeadingScene();
  testing::InMemoryMap map;
  for (const auto& lm : scene.landmarks) map.AddLandmark(lm);
  VisualKeypointsPlugin plugin;
  std::string error;
  ASSERT_TRUE(plugin.SetRig(scene.rig, &error)) << error;
  plugin::Measurement m;
  m.type = plugin::MeasurementType::kCameraFrames;
  m.stamp = Stamp::FromSeconds(0.0);
  m.camera_frames = &scene.frames;
  plugin::Prior prior;  // not valid: the host is initializing
  plugin::FrameResult r = plugin.Process(m, prior, map);
  EXPECT_FALSE(r.accepted);
  EXPECT_EQ(r.reason, "no pose prior yet (initializing)");
  // A GNSS fix 12 m off with a 10 m sigma.
  prior.has_position_hint = true;
  prior.position_hint_M = scene.truth.translation() + Eigen::Vector3d(8.0, -9.0, 0.0);
  prior.position_hint_sigma_m = 10.0;
  r = plugin.Process(m, prior, map);
  ASSERT_TRUE(r.accepted) << r.reason;
  ASSERT_EQ(r.constraints.poses.size(), 1u);
  EXPECT_TRUE(r.constraints.costs.empty());
  EXPECT_EQ(r.stats.at("global"), 1.0);
  EXPECT_LT((r.constraints.poses[0].T_MB.translation() - scene.truth.translation()).norm(), 0.05);
  // The next frame 0.5 s later: no second attempt within min_interval_s (1 s).
  m.stamp = Stamp::FromSeconds(0.5);
  r = plugin.Process(m, prior, map);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(r.reason.find("next global match attempt"), std::string::npos) << r.reason;
  // A hint far from where the frames were taken: the landmarks there are not these.
  m.stamp = Stamp::FromSeconds(2.0);
  prior.position_hint_M = Eigen::Vector3d(500.0, 500.0, 0.0);
  r = plugin.Process(m, prior, map);
  EXPECT_FALSE(r.accepted);
  EXPECT_EQ(r.stats.at("landmarks"), 0.0);
  // Switched off: the plugin waits for the host's pose, as before.
  config::Section root;
  ASSERT_TRUE(config::Section::LoadString("global: {enabled: false}\n", "t.yaml", &root, &error));
  ASSERT_TRUE(plugin.Configure(root, &error)) << error;
  ASSERT_TRUE(plugin.SetRig(scene.rig, &error)) << error;
  prior.position_hint_M = scene.truth.translation();
  r = plugin.Process(m, prior, map);
  EXPECT_FALSE(r.accepted);
  EXPECT_EQ(r.reason, "no pose prior yet (initializing)");
}

TEST(GlobalMatchOptions, BadValuesAreRefusedWithTheKey) {
  config::Section root;
  std::string error;
  ASSERT_TRUE(config::Section::LoadString("global: {min_inliers: 2}\n", "t.yaml", &root, &error));
  config::Section s = root.Child("global");
  GlobalMatchOptions o;
  ReadOptions(s, &o);
  EXPECT_FALSE(root.Finish(&error));
  EXPECT_NE(error.find("min_inliers"), std::string::npos) << error;
  ASSERT_TRUE(config::Section::LoadString("global: {max_radius_m: 10, min_radius_m: 20}\n", "t.yaml",
                                          &root, &error));
  s = root.Child("global");
  o = GlobalMatchOptions();
  ReadOptions(s, &o);
  EXPECT_FALSE(root.Finish(&error));
  EXPECT_NE(error.find("max_radius_m"), std::string::npos) << error;
}

}  // namespace
}  // namespace mozard::visual
