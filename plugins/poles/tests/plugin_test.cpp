// PolesPlugin as the host sees it: the contract, configuration errors, bad scans refused with a
// reason, and the vertical slice on simulated scans: a map built from one session of a small
// simulated city, then every scan of the next session tracked from a prior 0.8 m off along the
// road, against the exact trajectory.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <limits>
#include <unistd.h>

#include "mozard/core/session.h"
#include "mozard/mapdb/add_session.h"
#include "mozard/mapdb/map_store.h"
#include "mozard/sim/simulator.h"
#include "mozard/poles/pole_extractor.h"
#include "mozard/poles/pole_map.h"
#include "mozard/testing/wall.h"
#include "plugin_ptr.h"
#include "synthetic_scan.h"

namespace mozard::poles {
namespace {

namespace fs = std::filesystem;
using testing::PluginPtr;

class NoMap : public plugin::MapAccess {
 public:
  std::vector<MapVertex> Vertices(const Disc&) const override { return {}; }
  std::vector<CurbSpline> CurbSplines(const Disc&) const override { return {}; }
  std::vector<CurbPoints> CurbPointSets(const Disc&) const override { return {}; }
  std::vector<VisualLandmark> Landmarks(const Disc&) const override { return {}; }
  std::vector<GenericElement> Generic(const std::string&, const Disc&) const override { return {}; }
  bool GetGeoReference(GeoReference*) const override { return false; }
};

SensorRig LidarRig() {
  SensorRig rig;
  rig.has_lidar = true;
  rig.T_BL = Pose::FromXYZYaw(1.2, 0, 1.9, 0);
  return rig;
}

TEST(PolesPlugin, Contract) {
  PluginPtr plugin;
  EXPECT_STREQ(plugin.d->name, "poles");
  EXPECT_EQ(plugin.d->abi_version, plugin::kAbiVersion);
  ASSERT_EQ(plugin.p->consumes().size(), 1u);
  EXPECT_EQ(plugin.p->consumes()[0], plugin::MeasurementType::kLidarScan);
  ASSERT_EQ(plugin.p->map_layers().size(), 1u);
  EXPECT_EQ(plugin.p->map_layers()[0].layer, kPoleLayer);
  EXPECT_EQ(plugin.p->owned_layers(), std::vector<std::string>{kPoleLayer});
}

TEST(PolesPlugin, ConfigurationErrorsNameTheKey) {
  PluginPtr plugin;
  std::string error;
  EXPECT_TRUE(plugin.Configure("extractor: {max_range_m: 35}\ntracking: {min_inliers: 3}\n", &error)) << error;
  EXPECT_FALSE(plugin.Configure("tracking: {min_inlier: 3}\n", &error));
  EXPECT_NE(error.find("min_inlier"), std::string::npos) << error;
  EXPECT_FALSE(plugin.Configure("extractor: {cell_m: -1}\n", &error));
  EXPECT_NE(error.find("poles.yaml:1"), std::string::npos) << error;
  EXPECT_NE(error.find("cell_m"), std::string::npos) << error;
  EXPECT_FALSE(plugin.Configure("map: {merge_radius_m: 0}\n", &error));
  EXPECT_NE(error.find("merge_radius_m"), std::string::npos) << error;
  // config/poles.yaml lists every key with its default and loads as it is.
  config::Section root;
  ASSERT_TRUE(config::Section::LoadFile(std::string(MOZARD_SOURCE_DIR) + "/config/poles.yaml", &root, &error))
      << error;
  EXPECT_TRUE(plugin.p->Configure(root, &error)) << error;
}

TEST(PolesPlugin, RefusesBadScansWithAReason) {
  PluginPtr plugin;
  std::string error;
  ASSERT_TRUE(plugin.Configure("", &error)) << error;
  ASSERT_TRUE(plugin.p->SetRig(LidarRig(), &error)) << error;
  NoMap map;
  plugin::Prior prior;
  prior.valid = true;
  LidarScan scan;
  scan.stamp = Stamp(42);
  plugin::Measurement m;
  m.type = plugin::MeasurementType::kLidarScan;
  m.stamp = scan.stamp;
  m.scan = &scan;
  auto r = plugin.p->Process(m, prior, map);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(r.reason.find("has no points"), std::string::npos) << r.reason;
  testing::Scene scene;
  scene.poles = {{10, 5, 0.1, 6}};
  scan.points_L = testing::CastScan(scene, LidarRig().T_BL, 16, 1.0);
  scan.points_L[3].z = std::numeric_limits<float>::quiet_NaN();
  scan.points_L[7].intensity = std::numeric_limits<float>::infinity();
  r = plugin.p->Process(m, prior, map);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(r.reason.find("2 points that are not finite"), std::string::npos) << r.reason;
  scan.points_L[3].z = 0, scan.points_L[7].intensity = 0;
  ASSERT_TRUE(plugin.p->SetRig(SensorRig(), &error)) << error;  // no lidar: the frame is refused
  r = plugin.p->Process(m, prior, map);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(r.reason.find("has no lidar"), std::string::npos) << r.reason;
  m.type = plugin::MeasurementType::kCurbs;
  r = plugin.p->Process(m, prior, map);
  EXPECT_NE(r.reason.find("consumes LiDAR scans"), std::string::npos) << r.reason;
}

TEST(PolesPlugin, ScanFilesOfTheWrongSizeOrWithNaNAreRefusedByTheReader) {
  const fs::path dir = fs::temp_directory_path() / ("mozard_poles_bad_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  std::string error;
  std::vector<LidarPoint> points;
  {
    std::ofstream(dir / "short.bin", std::ios::binary).write("0123456789abcdefXYZ", 19);
    std::ofstream(dir / "empty.bin", std::ios::binary);
    const float nan[4] = {1, std::numeric_limits<float>::quiet_NaN(), 0, 0};
    std::ofstream(dir / "nan.bin", std::ios::binary).write(reinterpret_cast<const char*>(nan), 16);
    std::ofstream(dir / "bad.txt") << "1 2 3 0.5\n1 2 nan 0.5\n";
  }
  EXPECT_FALSE(session::ReadKittiScan((dir / "short.bin").string(), &points, &error));
  EXPECT_NE(error.find("short.bin"), std::string::npos);
  EXPECT_NE(error.find("not a multiple of 16"), std::string::npos) << error;
  EXPECT_FALSE(session::ReadKittiScan((dir / "empty.bin").string(), &points, &error));
  EXPECT_NE(error.find("no points"), std::string::npos) << error;
  EXPECT_FALSE(session::ReadKittiScan((dir / "nan.bin").string(), &points, &error));
  EXPECT_NE(error.find("not finite"), std::string::npos) << error;
  EXPECT_FALSE(session::ReadKittiScan((dir / "bad.txt").string(), &points, &error));
  EXPECT_NE(error.find("bad.txt:2"), std::string::npos) << error;
  fs::remove_all(dir);
}

// The vertical slice on simulated scans.
// Map poles behind a wall: the map answers Visible as an occupancy layer would (hidden when the
// segment from the sensor to the point, less the 0.6 m clearance at its end, crosses the wall).
class WalledPoleMap : public NoMap {
 public:
  std::vector<GenericElement> poles;
  bool wall = true;
  mozard::testing::Wall box{Eigen::Vector3d{2.0, 3.0, 0.0}, Eigen::Vector3d{25.0, 3.5, 4.0}};
  mutable std::vector<Eigen::Vector3d> sensors;
  std::vector<GenericElement> Generic(const std::string& layer, const Disc&) const override {
    return layer == kPoleLayer ? poles : std::vector<GenericElement>{};
  }
  bool Hidden(const Eigen::Vector3d& from, const Eigen::Vector3d& to) const { return box.Hides(from, to); }
  void Visible(const Eigen::Vector3d& sensor_M, const std::vector<Eigen::Vector3d>& points_M,
               std::vector<std::uint8_t>* visible) const override {
    sensors.push_back(sensor_M);
    visible->assign(points_M.size(), 1);
    for (std::size_t i = 0; i < points_M.size(); ++i)
      if (wall && Hidden(sensor_M, points_M[i])) (*visible)[i] = 0;
  }
};

TEST(PolesPlugin, AWallBetweenTheLidarAndMapPolesDropsThemBeforeAssociation) {
  testing::Scene scene;
  scene.poles = {{10, 8, 0.1, 6}, {20, 8, 0.1, 6}, {15, -6, 0.1, 6}, {30, -5, 0.1, 6}};  // two behind the wall
  WalledPoleMap map;
  for (std::size_t i = 0; i < scene.poles.size(); ++i) {
    PoleLandmark pole;
    pole.id = ElementId(static_cast<std::int64_t>(i + 1));
    pole.session = SessionId(1);
    pole.position_M = Eigen::Vector3d(scene.poles[i].x, scene.poles[i].y, 0);
    pole.radius_m = scene.poles[i].radius, pole.height_m = scene.poles[i].height;
    pole.observations = 5;
    GenericElement e = ToElement(pole);
    e.id = pole.id;
    map.poles.push_back(e);
  }
  LidarScan scan;
  scan.stamp = Stamp(42);
  scan.points_L = testing::CastScan(scene, LidarRig().T_BL, 16, 1.0);
  plugin::Measurement m;
  m.type = plugin::MeasurementType::kLidarScan;
  m.stamp = scan.stamp;
  m.scan = &scan;
  plugin::Prior prior;
  prior.valid = true;
  prior.T_MB.covariance = Covariance6d::Identity() * 0.01;
  std::string error;
  PluginPtr off;
  ASSERT_TRUE(off.Configure("", &error)) << error;  // the default: nothing asked, nothing dropped
  ASSERT_TRUE(off.p->SetRig(LidarRig(), &error)) << error;
  auto r = off.p->Process(m, prior, map);
  EXPECT_EQ(r.stats.at("map_poles"), 4.0) << r.reason;
  EXPECT_EQ(r.stats.count("hidden_poles"), 0u);
  EXPECT_TRUE(map.sensors.empty());

  PluginPtr on;
  ASSERT_TRUE(on.Configure("drop_hidden: true\n", &error)) << error;
  ASSERT_TRUE(on.p->SetRig(LidarRig(), &error)) << error;
  r = on.p->Process(m, prior, map);
  ASSERT_EQ(map.sensors.size(), 1u);
  EXPECT_NEAR((map.sensors[0] - LidarRig().T_BL.translation()).norm(), 0.0, 1e-9);  // from the LiDAR
  EXPECT_EQ(r.stats.at("hidden_poles"), 2.0) << r.reason;
  EXPECT_EQ(r.stats.at("map_poles"), 2.0);
  map.wall = false;  // without the wall nothing is hidden
  r = on.p->Process(m, prior, map);
  EXPECT_EQ(r.stats.at("hidden_poles"), 0.0);
  EXPECT_EQ(r.stats.at("map_poles"), 4.0);
}

TEST(PolesPlugin, TracksSimulatedScansAgainstAMapOfAnotherSession) {
  const fs::path dir = fs::temp_directory_path() / ("mozard_poles_sim_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  sim::CityOptions co;
  co.seed = 3;
  co.km = 0.3;
  co.sessions = 2;
  co.curbs = false;
  sim::LidarOptions lidar;
  ASSERT_TRUE(sim::LidarPreset("vlp32", &lidar));
  lidar.scan_rate_hz = 1;
  co.noise.lidar = lidar;
  const sim::City city = sim::GenerateCity(co);
  std::string error;
  sim::SimSummary sim_summary;
  ASSERT_TRUE(sim::WriteCity(city, dir.string(), &sim_summary, &error, 2)) << error;
  session::SessionReader s1, s2;
  ASSERT_TRUE(s1.Open((dir / "s1").string(), &error)) << error;
  ASSERT_TRUE(s2.Open((dir / "s2").string(), &error)) << error;

  PluginPtr plugin;
  ASSERT_TRUE(plugin.Configure("", &error)) << error;
  ASSERT_TRUE(plugin.p->SetRig(s2.info().rig, &error)) << error;
  mapdb::MapStore store;
  ASSERT_TRUE(store.Create((dir / "map.db").string(), {}, &error)) << error;
  mapdb::AddSessionSummary added;
  ASSERT_TRUE(mapdb::AddSessionToMap(store, s1, s1.ground_truth(), {plugin.p}, {}, &added, &error)) << error;
  std::printf("map from s1: %s\n", plugin.p->MapBuildReport().c_str());

  const auto exact = sim::ExactTrajectory(city, 2);
  mapdb::StoreMapAccess map(&store);
  {  // The map's poles against the world's: most kept poles stand where a world pole stands.
    const auto& path = s1.ground_truth();
    ASSERT_FALSE(path.empty());
    const auto landmarks = MergeLandmarks(map.Generic(
        kPoleLayer, Disc{path.front().pose.translation().x(), path.front().pose.translation().y(), 1e4}));
    int real = 0, seen = 0, found = 0;
    for (const auto& l : landmarks)
      for (const auto& w : city.world.poles)
        if ((l.position_M.head<2>() - w.base.head<2>()).norm() < 0.5) {
          ++real;
          break;
        }
    for (const auto& w : city.world.poles) {
      bool near_path = false;
      for (const auto& v : path) near_path = near_path || (v.pose.translation().head<2>() - w.base.head<2>()).norm() < 15;
      if (!near_path) continue;
      ++seen;
      for (const auto& l : landmarks)
        if ((l.position_M.head<2>() - w.base.head<2>()).norm() < 0.5) {
          ++found;
          break;
        }
    }
    std::printf("map poles: %zu, %d within 0.5 m of a world pole; world poles within 15 m of s1's path: %d, %d in "
                "the map\n", landmarks.size(), real, seen, found);
    EXPECT_GE(real, static_cast<int>(landmarks.size()) * 8 / 10);
  }
  int frames = 0, accepted = 0, close = 0;
  double worst = 0;
  for (Stamp stamp : s2.lidar_stamps()) {
    const auto it = std::lower_bound(exact.begin(), exact.end(), stamp,
                                     [](const session::StampedPose& p, Stamp s) { return p.stamp < s; });
    if (it == exact.end() || it->stamp != stamp) continue;
    LidarScan scan;
    ASSERT_TRUE(s2.ReadLidar(stamp, &scan, &error)) << error;
    plugin::Prior prior;
    prior.valid = true;
    prior.T_MB.pose = it->pose * Pose::FromXYZYaw(0.8, -0.2, 0, 0.01);
    prior.T_MB.covariance = Covariance6d::Identity() * 1e-4;
    prior.T_MB.covariance(0, 0) = 1.0, prior.T_MB.covariance(1, 1) = 0.25, prior.T_MB.covariance(5, 5) = 0.001;
    plugin::Measurement m;
    m.type = plugin::MeasurementType::kLidarScan;
    m.stamp = stamp;
    m.scan = &scan;
    const auto r = plugin.p->Process(m, prior, map);
    ++frames;
    if (!r.accepted) continue;
    ++accepted;
    const Pose& est = r.constraints.poses.at(0).T_MB;
    const Eigen::Vector3d e_B = it->pose.rotation().inverse() * (est.translation() - it->pose.translation());
    worst = std::max(worst, e_B.head<2>().norm());
    if (e_B.head<2>().norm() < 0.2) ++close;
  }
  std::printf("s2: %d of %d scans accepted, %d within 0.2 m of the exact pose (worst %.2f m)\n", accepted, frames,
              close, worst);
  ASSERT_GT(frames, 30);
  EXPECT_GE(accepted, frames / 2);
  EXPECT_GE(close, accepted * 95 / 100);
  EXPECT_LT(worst, 0.5);
  fs::remove_all(dir);
}

// The extractor on simulated VLP-32C scans of a city it was never looked at on (seed 11; the
// parameters were frozen before, docs/poles.md), against the world's poles: per scan, a world
// pole counts for the recall when it is 2.5-20 m from the sensor and in its line of sight (the
// scan has a return within 0.5 m of it, 0.3-1.9 m above its base: the rule of the KITTI test); a
// detection is correct when a world pole (any) stands within 0.5 m (exact poses here).
TEST(PolesPlugin, SimulatedVlp32ScansOfAnUnseenCityAgainstTheWorldsPoles) {
  const fs::path dir = fs::temp_directory_path() / ("mozard_poles_unseen_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  sim::CityOptions co;
  co.seed = 11;
  co.km = 0.3;
  co.sessions = 1;
  co.curbs = false;
  sim::LidarOptions lidar;
  ASSERT_TRUE(sim::LidarPreset("vlp32", &lidar));
  lidar.scan_rate_hz = 1;
  co.noise.lidar = lidar;
  const sim::City city = sim::GenerateCity(co);
  std::string error;
  sim::SimSummary sim_summary;
  ASSERT_TRUE(sim::WriteCity(city, dir.string(), &sim_summary, &error, 2)) << error;
  session::SessionReader s1;
  ASSERT_TRUE(s1.Open((dir / "s1").string(), &error)) << error;
  const Pose T_BL = s1.info().rig.T_BL;
  const auto exact = sim::ExactTrajectory(city, 1);
  PoleExtractor extractor;
  constexpr double kMatchM = 0.5, kRecallRangeM = 20.0;
  int scans = 0, visible = 0, found = 0, detections = 0, correct = 0;
  for (Stamp stamp : s1.lidar_stamps()) {
    const auto it = std::lower_bound(exact.begin(), exact.end(), stamp,
                                     [](const session::StampedPose& p, Stamp t) { return p.stamp < t; });
    if (it == exact.end() || it->stamp != stamp) continue;
    LidarScan scan;
    ASSERT_TRUE(s1.ReadLidar(stamp, &scan, &error)) << error;
    ++scans;
    const Pose T_ML = it->pose * T_BL;
    const auto poles = extractor.Extract(scan.points_L, T_BL);
    std::vector<Eigen::Vector2d> found_M;
    for (const auto& d : poles) found_M.push_back((it->pose * d.position_B).head<2>());
    std::vector<Eigen::Vector3d> points_M;
    for (const auto& q : scan.points_L) points_M.push_back(T_ML * Eigen::Vector3d(q.x, q.y, q.z));
    const Eigen::Vector2d sensor = T_ML.translation().head<2>();
    for (const auto& p : found_M) {
      ++detections;
      for (const auto& w : city.world.poles)
        if ((w.base.head<2>() - p).norm() <= kMatchM) {
          ++correct;
          break;
        }
    }
    for (const auto& w : city.world.poles) {
      const double range = (w.base.head<2>() - sensor).norm();
      if (range < extractor.options().min_range_m || range > kRecallRangeM) continue;
      bool seen = false;
      for (const auto& q : points_M) {
        const double h = q.z() - w.base.z();
        if (h >= 0.3 && h <= 1.9 && (q.head<2>() - w.base.head<2>()).squaredNorm() <= 0.25) {
          seen = true;
          break;
        }
      }
      if (!seen) continue;
      ++visible;
      for (const auto& p : found_M)
        if ((w.base.head<2>() - p).norm() <= kMatchM) {
          ++found;
          break;
        }
    }
  }
  fs::remove_all(dir);
  const double recall = static_cast<double>(found) / std::max(1, visible);
  const double precision = static_cast<double>(correct) / std::max(1, detections);
  std::printf("unseen city (seed 11, 0.3 km, VLP-32C), %d scans: recall %.3f (%d / %d world poles within %.0f m "
              "and in sight), precision %.3f (%d / %d) at %.1f m\n",
              scans, recall, found, visible, kRecallRangeM, precision, correct, detections, kMatchM);
  ASSERT_GT(visible, 50);
  // Floors below the figures measured once on 2026-12-21 with the parameters frozen: recall 0.805
  // (294 / 365), precision 0.820 (487 / 594).
  EXPECT_GE(recall, 0.72);
  EXPECT_GE(precision, 0.74);
}

}  // namespace
}  // namespace mozard::poles
