// The KITTI experiment of issue 6: import the real drive twice (even frames = mapping session,
// odd frames = query session), build the landmark map from the mapping session with its OXTS
// poses, then localize every query frame with the plugin, the prior coming from the previous
// estimate and the (perturbed) odometry as the host would give it. Reports recall and median
// position error against OXTS. Set MOZARD_VK_DEBUG_DIR to get a PNG of the matches.
#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <iostream>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "kitti_drive.h"
#include "mozard/core/session.h"
#include "mozard/visual/features.h"
#include "mozard/visual/kitti_raw.h"
#include "mozard/visual/map_builder.h"
#include "mozard/visual/visual_keypoints_plugin.h"

namespace mozard::visual {
namespace {

namespace fs = std::filesystem;
using testing::IntegrateOdometry;

void RenderMatches(const std::string& path, const GrayImage& image, const CameraFrame& frame,
                   const TrackingSummary& s, const std::vector<VisualLandmark>& landmarks,
                   const Camera& camera, int camera_index) {
  cv::Mat grey(image.height, image.width, CV_8UC1, const_cast<std::uint8_t*>(image.pixels.data()));
  cv::Mat bgr;
  cv::cvtColor(grey, bgr, cv::COLOR_GRAY2BGR);
  for (const auto& kp : frame.keypoints) cv::circle(bgr, {int(kp.x), int(kp.y)}, 2, {160, 160, 160}, 1);
  const Pose T_CM = camera.T_BC().inverse() * s.T_MB.inverse();
  for (const auto& m : s.matches) {
    if (m.camera != camera_index) continue;
    const auto& kp = frame.keypoints[m.keypoint];
    cv::circle(bgr, {int(kp.x), int(kp.y)}, 4, {0, 0, 255}, 1);  // matched, outlier: red
  }
  for (const auto& m : s.inlier_matches) {
    if (m.camera != camera_index) continue;
    const auto& kp = frame.keypoints[m.keypoint];
    Eigen::Vector2d uv;
    if (camera.Project(T_CM * landmarks[m.landmark].position, &uv))
      cv::line(bgr, {int(kp.x), int(kp.y)}, {int(uv.x()), int(uv.y())}, {255, 255, 0}, 1);
    cv::circle(bgr, {int(kp.x), int(kp.y)}, 4, {0, 220, 0}, 2);  // inlier: green
  }
  cv::putText(bgr, s.BriefReport(), {10, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, {0, 255, 255}, 1);
  cv::imwrite(path, bgr);
}

TEST(KittiVisual, MapFromEveryOtherFrameLocalizesTheRest) {
  if (!testing::KittiDrivePresent()) GTEST_SKIP() << "KITTI data absent: " << testing::KittiDrive();
  const fs::path tmp = fs::temp_directory_path() / ("mozard_kitti_visual_" + std::to_string(::getpid()));
  fs::remove_all(tmp);
  std::string error;

  // 1. Two sessions from one drive: even frames map, odd frames are localized.
  session::SessionReader map_session, query_session;
  ASSERT_TRUE(testing::ImportEvenOdd(tmp, &map_session, &query_session, &error)) << error;

  // 2. The landmark map from the mapping session's OXTS poses.
  VisualKeypointsPlugin plugin;
  VisualKeypointsOptions options;
  options.features.max_features = 2000;
  ASSERT_TRUE(plugin.SetOptions(options, &error)) << error;
  testing::InMemoryMap map;
  ASSERT_TRUE(testing::BuildLandmarkMap(plugin, map_session, &map, &error)) << error;
  std::cout << "map: " << plugin.last_build_summary().BriefReport() << "\n";
  ASSERT_GT(map.landmarks().size(), 500u);

  // 3. Localize every query frame.
  const SensorRig& rig = query_session.info().rig;
  ASSERT_TRUE(plugin.SetRig(rig, &error)) << error;
  const FeatureExtractor extractor(plugin.options().features);
  std::map<Stamp, std::vector<std::string>> frames_by_stamp;
  for (const auto& [camera, stamps] : query_session.image_stamps())
    for (Stamp s : stamps) frames_by_stamp[s].push_back(camera);
  const auto& truth = query_session.ground_truth();
  const auto& odometry = query_session.odometry();

  Matrix6d growth_per_s = Matrix6d::Zero();
  growth_per_s.diagonal() << 0.2 * 0.2, 0.2 * 0.2, 0.1 * 0.1, 1e-4, 1e-4, 4e-4;
  Matrix6d localized_covariance = Matrix6d::Zero();
  localized_covariance.diagonal() << 0.1 * 0.1, 0.1 * 0.1, 0.1 * 0.1, 3e-5, 3e-5, 3e-5;

  plugin::Prior prior;
  prior.valid = true;
  Stamp last_stamp;
  bool first = true;
  int total = 0, accepted = 0;
  double distance_total = 0, distance_localized = 0;
  std::vector<double> errors, planar_errors, yaw_errors;
  Pose last_truth;
  bool last_ok = false;
  bool rendered = false;
  for (const auto& [stamp, cameras] : frames_by_stamp) {
    Pose T_true;
    if (!InterpolatePose(truth, stamp, 0.25, &T_true)) continue;
    if (first) {
      // Initialization as from a GNSS fix and heading: 0.5 m and 1 degree off.
      prior.T_MB.pose = T_true.Boxplus((Vector6d() << 0.3, 0.4, 0.0, 0.0, 0.0, 0.017).finished());
      prior.T_MB.covariance = Matrix6d::Zero();
      prior.T_MB.covariance.diagonal() << 1.0, 1.0, 0.25, 1e-3, 1e-3, 3e-3;
      first = false;
    } else {
      // Odometry prediction, with a 2 % speed error and a 0.3 deg/s yaw-rate bias.
      const Pose delta = IntegrateOdometry(odometry, last_stamp, stamp, 1.02, 0.005);
      prior.T_MB.pose = prior.T_MB.pose * delta;
      prior.T_MB.covariance += growth_per_s * (stamp - last_stamp).ToSeconds();
      distance_total += (T_true.translation() - last_truth.translation()).norm();
      if (last_ok) distance_localized += (T_true.translation() - last_truth.translation()).norm();
    }
    prior.stamp = stamp;
    std::vector<CameraFrame> frames;
    std::vector<GrayImage> images;
    for (const std::string& camera : cameras) {
      GrayImage image;
      ASSERT_TRUE(ReadGrayImage(query_session.ImagePath(camera, stamp), &image, &error)) << error;
      CameraFrame f;
      f.stamp = stamp;
      f.camera = camera;
      ASSERT_TRUE(extractor.Extract(image, &f, &error)) << error;
      frames.push_back(std::move(f));
      images.push_back(std::move(image));
    }
    plugin::Measurement m;
    m.type = plugin::MeasurementType::kCameraFrames;
    m.stamp = stamp;
    m.camera_frames = &frames;
    const Disc query_disc{prior.T_MB.pose.translation().x(), prior.T_MB.pose.translation().y(),
                          plugin.options().landmark_radius_m};
    const plugin::FrameResult r = plugin.Process(m, prior, map);
    ++total;
    last_ok = r.accepted;
    if (r.accepted) {
      ++accepted;
      const Pose& T = plugin.last_summary().T_MB;
      errors.push_back((T.translation() - T_true.translation()).norm());
      planar_errors.push_back((T.translation() - T_true.translation()).head<2>().norm());
      yaw_errors.push_back(std::abs(WrapAngle(T.yaw() - T_true.yaw())) * 180 / M_PI);
      prior.T_MB.pose = T;
      prior.T_MB.covariance = localized_covariance;
    } else {
      std::cout << "frame " << stamp.ns << " not localized: " << r.reason << " ("
                << plugin.last_summary().BriefReport() << ")\n";
    }
    if (const char* dir = std::getenv("MOZARD_VK_DEBUG_DIR"); dir && r.accepted && !rendered && total > 20) {
      // The landmarks in the order the plugin saw them (the same radius query).
      RenderMatches(std::string(dir) + "/kitti_visual_matches.png", images[0], frames[0],
                    plugin.last_summary(), map.Landmarks(query_disc), Camera(rig.cameras[0]), 0);
      rendered = true;
    }
    last_truth = T_true;
    last_stamp = stamp;
  }
  auto median = [](std::vector<double> v) {
    if (v.empty()) return std::numeric_limits<double>::infinity();
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  const double recall = total ? static_cast<double>(accepted) / total : 0.0;
  const double distance_recall = distance_total > 0 ? distance_localized / distance_total : 0.0;
  std::cout << "KITTI visual: " << accepted << "/" << total << " frames localized (recall "
            << 100 * recall << " %, by distance " << 100 * distance_recall << " %), median error "
            << median(errors) << " m (planar " << median(planar_errors) << " m, yaw "
            << median(yaw_errors) << " deg), map " << map.landmarks().size() << " landmarks\n";
  EXPECT_EQ(total, 60);
  EXPECT_GE(recall, 0.95);
  EXPECT_LE(median(errors), 0.3);
  fs::remove_all(tmp);
}

}  // namespace
}  // namespace mozard::visual
