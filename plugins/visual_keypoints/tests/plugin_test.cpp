#include "mozard/visual/visual_keypoints_plugin.h"

#include <filesystem>
#include <map>

#include <ceres/cost_function.h>
#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include "in_memory_map.h"
#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "mozard/core/linalg.h"
#include "mozard/testing/wall.h"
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

TEST(VisualKeypointsPlugin, ConfigureRejectsBadGraphCostAndThreads) {
  const struct {
    const char* yaml;
    const char* key;
  } cases[] = {
      {"vk:\n  graph:\n    cost: everything\n", "cost"},
      {"vk:\n  graph:\n    factors_per_camera: 2\n", "factors_per_camera"},
      {"vk:\n  graph:\n    pose_min_inliers: -1\n", "pose_min_inliers"},
      {"vk:\n  graph:\n    factor_per_camera: 20\n", "factor_per_camera"},
      {"vk:\n  extraction_threads: 0\n", "extraction_threads"},
      {"vk:\n  features:\n    grid_cols: 4\n    grid_rows: 0\n", "grid_cols"},
      {"vk:\n  features:\n    grid_cols: 40\n    grid_rows: 40\n    max_features: 1000\n", "grid_cols"},
  };
  for (const auto& c : cases) {
    std::string error;
    config::Section root;
    ASSERT_TRUE(config::Section::LoadString(c.yaml, "vk.yaml", &root, &error)) << error;
    config::Section s = root.Child("vk");
    VisualKeypointsPlugin plugin;
    const bool configured = plugin.Configure(s, &error);
    const bool finished = root.Finish(&error);
    EXPECT_FALSE(configured && finished) << c.yaml;
    EXPECT_NE(error.find(c.key), std::string::npos) << c.yaml << ": " << error;
    EXPECT_NE(error.find("vk.yaml:"), std::string::npos) << c.yaml << ": " << error;
  }
  VisualKeypointsOptions options;
  options.graph.cost = "all";
  std::string error;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_EQ(error.rfind("graph.cost:", 0), 0u) << error;
}

// config/visual_keypoints.yaml documents every key with its default: it must load without an
// unknown key and give the defaults of the code.
TEST(VisualKeypointsPlugin, ConfigFileHoldsTheDefaults) {
  const std::string path = std::string(MOZARD_SOURCE_DIR) + "/config/visual_keypoints.yaml";
  std::string error;
  config::Section root;
  ASSERT_TRUE(config::Section::LoadFile(path, &root, &error)) << error;
  config::Section s = root.Child("visual_keypoints");
  VisualKeypointsPlugin plugin;
  ASSERT_TRUE(plugin.Configure(s, &error)) << error;
  ASSERT_TRUE(root.Finish(&error)) << error;
  const VisualKeypointsOptions defaults, &read = plugin.options();
  EXPECT_EQ(read.landmark_radius_m, defaults.landmark_radius_m);
  EXPECT_EQ(read.extraction_threads, defaults.extraction_threads);
  EXPECT_EQ(read.drop_occluded, defaults.drop_occluded);
  EXPECT_EQ(read.graph.cost, defaults.graph.cost);
  EXPECT_EQ(read.graph.factors_per_camera, defaults.graph.factors_per_camera);
  EXPECT_EQ(read.graph.pose_min_inliers, defaults.graph.pose_min_inliers);
  EXPECT_EQ(read.features.max_features, defaults.features.max_features);
  EXPECT_EQ(read.features.pyramid_levels, defaults.features.pyramid_levels);
  EXPECT_EQ(read.features.scale_factor, defaults.features.scale_factor);
  EXPECT_EQ(read.features.fast_threshold, defaults.features.fast_threshold);
  EXPECT_EQ(read.features.grid_cols, defaults.features.grid_cols);
  EXPECT_EQ(read.features.grid_rows, defaults.features.grid_rows);
  EXPECT_EQ(read.tracker.max_refine_points, defaults.tracker.max_refine_points);
  EXPECT_EQ(read.global.enabled, defaults.global.enabled);
  EXPECT_EQ(read.global.min_radius_m, defaults.global.min_radius_m);
  EXPECT_EQ(read.global.max_radius_m, defaults.global.max_radius_m);
  EXPECT_EQ(read.global.max_hamming, defaults.global.max_hamming);
  EXPECT_EQ(read.global.ratio, defaults.global.ratio);
  EXPECT_EQ(read.global.ransac_iterations, defaults.global.ransac_iterations);
  EXPECT_EQ(read.global.min_inliers, defaults.global.min_inliers);
  EXPECT_EQ(read.global.max_rival_ratio, defaults.global.max_rival_ratio);
  EXPECT_EQ(read.global.min_interval_s, defaults.global.min_interval_s);
  EXPECT_EQ(read.tracker.min_inliers, defaults.tracker.min_inliers);
  EXPECT_EQ(read.mapping.max_depth_m, defaults.mapping.max_depth_m);
}

// A localized frame as the plugin sees it: the synthetic surround rig, its rendered keypoints,
// the prior 0.36 m and 1.1 deg off.
struct LocalizedFrame {
  SensorRig rig = testing::SurroundRig();
  testing::InMemoryMap map;
  Pose truth = Pose::FromXYZYaw(2.0, -1.0, 0.0, 0.3);
  std::vector<CameraFrame> frames;
  plugin::Measurement measurement;
  plugin::Prior prior;
  LocalizedFrame() {
    for (const auto& lm : testing::StreetLandmarks(4000, 5)) map.AddLandmark(lm);
    for (size_t c = 0; c < rig.cameras.size(); ++c)
      frames.push_back(testing::RenderFrame(rig.cameras[c], truth, map.landmarks(), 1000, 0.5, 7 + c));
    measurement.type = plugin::MeasurementType::kCameraFrames;
    measurement.stamp = Stamp(42);
    measurement.camera_frames = &frames;
    prior.T_MB.pose = truth.Boxplus((Vector6d() << 0.3, 0.2, 0.0, 0.0, 0.0, 0.02).finished());
    prior.T_MB.covariance = Matrix6d::Identity() * 0.09;
    prior.T_MB.covariance.bottomRightCorner<3, 3>() = Eigen::Matrix3d::Identity() * 1e-3;
    prior.valid = true;
  }
  plugin::FrameResult Process(VisualKeypointsPlugin* plugin, const std::string& cost, int per_camera = 40,
                              int pose_min_inliers = 40) {
    VisualKeypointsOptions options;
    options.graph.cost = cost;
    options.graph.factors_per_camera = per_camera;
    options.graph.pose_min_inliers = pose_min_inliers;
    std::string error;
    EXPECT_TRUE(plugin->SetOptions(options, &error)) << error;
    EXPECT_TRUE(plugin->SetRig(rig, &error)) << error;
    return plugin->Process(measurement, prior, map);
  }
};

// The pose constraint is the Gauss-Newton (Laplace) form of the reprojection factors: its
// information equals sum w J^T J of the reprojection costs at the estimate, J by central
// differences along pose.h's [rho phi] perturbation, w the Huber weight of each residual.
TEST(VisualKeypointsPlugin, PoseConstraintCarriesTheInformationOfTheReprojectionFactors) {
  LocalizedFrame f;
  VisualKeypointsPlugin plugin;
  const plugin::FrameResult pose = f.Process(&plugin, "pose");
  ASSERT_TRUE(pose.accepted) << pose.reason;
  ASSERT_EQ(pose.constraints.costs.size(), 1u);
  EXPECT_TRUE(pose.constraints.poses.empty());
  const plugin::CostConstraint& c = pose.constraints.costs[0];
  EXPECT_EQ(c.stamp, Stamp(42));
  EXPECT_EQ(c.kind, "visual_pose");
  ASSERT_TRUE(c.loss);
  const Pose T_est = plugin.last_summary().T_MB;
  const Matrix6d information = plugin.last_summary().information;
  EXPECT_LT((T_est.translation() - f.truth.translation()).norm(), 0.05);
  // The cost: zero at the estimate, delta^T H delta beside it.
  auto evaluate = [](const plugin::CostConstraint& cost, const Pose& T, double* r) {
    double p[3] = {T.translation().x(), T.translation().y(), T.translation().z()};
    double q[4] = {T.rotation().x(), T.rotation().y(), T.rotation().z(), T.rotation().w()};
    const double* params[2] = {p, q};
    return cost.cost->Evaluate(params, r, nullptr);
  };
  ASSERT_EQ(c.cost->num_residuals(), 6);
  Eigen::Matrix<double, 6, 1> r;
  ASSERT_TRUE(evaluate(c, T_est, r.data()));
  EXPECT_LT(r.norm(), 1e-6);
  const Vector6d delta = (Vector6d() << 0.01, -0.02, 0.005, 0.001, -0.002, 0.003).finished();
  ASSERT_TRUE(evaluate(c, T_est.Boxplus(delta), r.data()));
  EXPECT_NEAR(r.squaredNorm(), delta.dot(information * delta), 1e-6 * delta.dot(information * delta));
  const plugin::FrameResult all = f.Process(&plugin, "reprojection");
  ASSERT_TRUE(all.accepted) << all.reason;
  ASSERT_EQ(all.constraints.costs.size(), static_cast<size_t>(all.stats.at("inliers")));
  ASSERT_EQ(all.stats.at("inliers"), pose.stats.at("inliers"));  // the same tracking

  const double huber = plugin.options().tracker.huber_px / plugin.options().tracker.pixel_sigma;
  auto residual = [](const plugin::CostConstraint& cost, const Pose& T, Eigen::Vector2d* r) {
    double p[3] = {T.translation().x(), T.translation().y(), T.translation().z()};
    double q[4] = {T.rotation().x(), T.rotation().y(), T.rotation().z(), T.rotation().w()};
    const double* params[2] = {p, q};
    return cost.cost->Evaluate(params, r->data(), nullptr);
  };
  Matrix6d H = Matrix6d::Zero();
  const double h = 1e-6;
  for (const plugin::CostConstraint& cost : all.constraints.costs) {
    Eigen::Vector2d r0;
    ASSERT_TRUE(residual(cost, T_est, &r0));
    Eigen::Matrix<double, 2, 6> J;
    for (int k = 0; k < 6; ++k) {
      Eigen::Vector2d rp, rm;
      ASSERT_TRUE(residual(cost, T_est.Boxplus(Vector6d::Unit(k) * h), &rp));
      ASSERT_TRUE(residual(cost, T_est.Boxplus(Vector6d::Unit(k) * -h), &rm));
      J.col(k) = (rp - rm) / (2 * h);
    }
    const double w = r0.norm() <= huber ? 1.0 : huber / r0.norm();
    H += w * J.transpose() * J;
  }
  EXPECT_LT((information - H).norm(), 1e-4 * H.norm()) << "plugin:\n" << information << "\nnumerical:\n" << H;
  EXPECT_GT(linalg::EigenvaluesSymmetric(Matrix6d(information)).minCoeff(), 0.0);

  // A frame with fewer inliers than pose_min_inliers gets reprojection factors instead.
  const int inliers = static_cast<int>(pose.stats.at("inliers"));
  const plugin::FrameResult few = f.Process(&plugin, "pose", 40, inliers + 1);
  ASSERT_TRUE(few.accepted) << few.reason;
  ASSERT_EQ(few.constraints.costs.size(), static_cast<size_t>(inliers));
  EXPECT_EQ(few.constraints.costs[0].kind, "reprojection");
  const plugin::FrameResult enough = f.Process(&plugin, "pose", 40, inliers);
  ASSERT_EQ(enough.constraints.costs.size(), 1u);
  EXPECT_EQ(enough.constraints.costs[0].kind, "visual_pose");
}

TEST(VisualKeypointsPlugin, ReprojectionSubsetIsBoundedPerCameraAndSpread) {
  LocalizedFrame f;
  VisualKeypointsPlugin plugin;
  const plugin::FrameResult r = f.Process(&plugin, "reprojection_subset", 12);
  ASSERT_TRUE(r.accepted) << r.reason;
  EXPECT_TRUE(r.constraints.poses.empty());
  std::map<int, int> inliers_per_camera;
  for (const auto& m : plugin.last_summary().inlier_matches) ++inliers_per_camera[m.camera];
  size_t expected = 0;
  for (const auto& [camera, n] : inliers_per_camera) expected += std::min(n, 12);
  EXPECT_EQ(r.constraints.costs.size(), expected);
  EXPECT_LT(r.constraints.costs.size(), static_cast<size_t>(r.stats.at("inliers")));
  for (const auto& c : r.constraints.costs) EXPECT_EQ(c.kind, "reprojection");
}

// SpreadSubset: a cell gives its second match only after every occupied cell gave its first.
TEST(SpreadSubset, TakesOneMatchPerCellBeforeTheNext) {
  CameraModel model = testing::SurroundRig().cameras[0];
  model.width = 400;
  model.height = 400;  // 4 cells of 200 px for per_camera = 4
  const std::vector<Camera> cameras = {Camera(model)};
  CameraFrame frame;
  std::vector<LandmarkMatch> matches;
  // 20 matches crowded in the top-left cell (distances 10..29), one in each other cell (40).
  for (int i = 0; i < 20; ++i) {
    frame.keypoints.push_back({static_cast<float>(10 + i), 10.0f, 7, 0, 1, 0});
    matches.push_back({0, i, i, 10 + i});
  }
  for (const auto& [x, y] : {std::pair{300.0f, 50.0f}, {50.0f, 300.0f}, {300.0f, 300.0f}}) {
    frame.keypoints.push_back({x, y, 7, 0, 1, 0});
    matches.push_back({0, static_cast<int>(frame.keypoints.size()) - 1, 100, 40});
  }
  const std::vector<LandmarkMatch> subset = SpreadSubset(matches, {&frame}, cameras, 4);
  ASSERT_EQ(subset.size(), 4u);
  int crowded = 0, best_of_crowded = 0;
  for (const auto& m : subset) {
    crowded += m.landmark < 20;
    best_of_crowded += m.landmark == 0;  // the smallest distance of the crowded cell
  }
  EXPECT_EQ(crowded, 1);
  EXPECT_EQ(best_of_crowded, 1);
  // More wanted than there are: all of them.
  EXPECT_EQ(SpreadSubset(matches, {&frame}, cameras, 100).size(), matches.size());
  // A camera without a frame gives nothing.
  EXPECT_TRUE(SpreadSubset(matches, {nullptr}, cameras, 4).empty());
}

TEST(VisualKeypointsPlugin, ExtractsTheImagesInParallelAndReportsStageTimes) {
  LocalizedFrame f;
  // Images instead of keypoints: a textured image per camera (no landmark will match them).
  std::vector<CameraFrame> images;
  for (size_t c = 0; c < f.rig.cameras.size(); ++c) {
    CameraFrame frame;
    frame.stamp = Stamp(42);
    frame.camera = f.rig.cameras[c].name;
    frame.image.width = f.rig.cameras[c].width;
    frame.image.height = f.rig.cameras[c].height;
    frame.image.pixels.resize(static_cast<size_t>(frame.image.width) * frame.image.height);
    for (size_t i = 0; i < frame.image.pixels.size(); ++i)
      frame.image.pixels[i] = static_cast<std::uint8_t>((i * 2654435761u + c * 97) >> 13);
    images.push_back(std::move(frame));
  }
  f.measurement.camera_frames = &images;
  for (int threads : {1, 2, 4}) {
    VisualKeypointsPlugin plugin;
    VisualKeypointsOptions options;
    options.extraction_threads = threads;
    std::string error;
    ASSERT_TRUE(plugin.SetOptions(options, &error)) << error;
    ASSERT_TRUE(plugin.SetRig(f.rig, &error)) << error;
    const plugin::FrameResult r = plugin.Process(f.measurement, f.prior, f.map);
    EXPECT_FALSE(r.accepted);
    EXPECT_EQ(r.stats.at("landmarks"), 4000) << r.reason;
    EXPECT_GT(r.stats.at("candidates"), 0) << r.reason;
    EXPECT_LT(r.stats.at("matched"), 10) << r.reason;
    for (const char* key : {"extract_wall_ms", "extract_cpu_ms", "extract_cpu_max_ms", "query_cpu_ms",
                            "match_cpu_ms", "pose_cpu_ms", "after_extraction_cpu_ms", "after_extraction_wall_ms"})
      EXPECT_TRUE(r.stats.count(key)) << key;
    EXPECT_GT(r.stats.at("extract_cpu_ms"), 0.0);
    EXPECT_GE(r.stats.at("extract_cpu_ms"), r.stats.at("extract_cpu_max_ms"));
  }
  // A broken image: the reason says that extraction failed and for which camera.
  for (auto& frame : images) frame.image.pixels.resize(10);
  VisualKeypointsPlugin plugin;
  std::string error;
  ASSERT_TRUE(plugin.SetRig(f.rig, &error)) << error;
  const plugin::FrameResult r = plugin.Process(f.measurement, f.prior, f.map);
  EXPECT_FALSE(r.accepted);
  EXPECT_EQ(r.reason.rfind("feature extraction failed: camera '", 0), 0u) << r.reason;
}

TEST(VisualKeypointsPlugin, ProcessReturnsReprojectionConstraintsWhenLocalized) {
  const SensorRig rig = testing::SurroundRig();
  testing::InMemoryMap map;
  for (const auto& lm : testing::StreetLandmarks(4000, 5)) map.AddLandmark(lm);
  VisualKeypointsPlugin plugin;
  std::string error;
  VisualKeypointsOptions options;
  options.graph.cost = "reprojection";
  ASSERT_TRUE(plugin.SetOptions(options, &error)) << error;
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

// The map with a wall: Visible says what an occupancy layer would, a landmark is hidden when
// the segment from the sensor to it (less the 0.6 m clearance at its end) crosses the wall's box.
class WalledMap : public testing::InMemoryMap {
 public:
  bool wall = true;
  mozard::testing::Wall box{Eigen::Vector3d{-10.0, 4.0, 0.0}, Eigen::Vector3d{14.0, 4.5, 10.0}};
  mutable std::vector<Eigen::Vector3d> sensors;
  bool Hidden(const Eigen::Vector3d& from, const Eigen::Vector3d& to) const { return box.Hides(from, to); }
  void Visible(const Eigen::Vector3d& sensor_M, const std::vector<Eigen::Vector3d>& points_M,
               std::vector<std::uint8_t>* visible) const override {
    sensors.push_back(sensor_M);
    visible->assign(points_M.size(), 1);
    for (std::size_t i = 0; i < points_M.size(); ++i)
      if (wall && Hidden(sensor_M, points_M[i])) (*visible)[i] = 0;
  }
};

TEST(VisualKeypointsPlugin, AWallBetweenCamerasAndLandmarksDropsThemBeforeMatching) {
  LocalizedFrame f;
  WalledMap walled;
  for (const VisualLandmark& lm : f.map.landmarks()) walled.AddLandmark(lm);
  VisualKeypointsOptions options;
  std::string error;
  VisualKeypointsPlugin plugin;
  // Off (the default): the wall changes nothing, the service is not asked.
  ASSERT_TRUE(plugin.SetOptions(options, &error)) << error;
  ASSERT_TRUE(plugin.SetRig(f.rig, &error)) << error;
  const plugin::FrameResult off = plugin.Process(f.measurement, f.prior, walled);
  EXPECT_EQ(off.stats.count("occluded"), 0u);
  EXPECT_TRUE(walled.sensors.empty());
  const double all = off.stats.at("landmarks");

  options.drop_occluded = true;
  ASSERT_TRUE(plugin.SetOptions(options, &error)) << error;
  ASSERT_TRUE(plugin.SetRig(f.rig, &error)) << error;
  const plugin::FrameResult on = plugin.Process(f.measurement, f.prior, walled);
  ASSERT_EQ(walled.sensors.size(), 1u);
  // Asked from the cameras' centre at the prior (a metre or two above the road).
  EXPECT_LT((walled.sensors[0].head<2>() - f.prior.T_MB.pose.translation().head<2>()).norm(), 3.0);
  EXPECT_GT(walled.sensors[0].z(), f.prior.T_MB.pose.translation().z());
  // Exactly the landmarks behind the wall (the facade at y = 8 seen across it) are dropped.
  const Eigen::Vector3d t = f.prior.T_MB.pose.translation();
  int behind = 0;
  for (const VisualLandmark& lm : walled.Landmarks(Disc{t.x(), t.y(), options.landmark_radius_m}))
    behind += walled.Hidden(walled.sensors[0], lm.position) ? 1 : 0;
  EXPECT_GT(behind, 100);
  EXPECT_EQ(on.stats.at("occluded"), behind);
  EXPECT_EQ(on.stats.at("landmarks"), all - behind);
  EXPECT_TRUE(on.accepted) << on.reason;  // the other facade and the cross streets still localize

  // Without the wall nothing is hidden.
  walled.wall = false;
  const plugin::FrameResult open = plugin.Process(f.measurement, f.prior, walled);
  EXPECT_EQ(open.stats.at("occluded"), 0.0);
  EXPECT_EQ(open.stats.at("landmarks"), all);
}

}  // namespace
}  // namespace mozard::visual
