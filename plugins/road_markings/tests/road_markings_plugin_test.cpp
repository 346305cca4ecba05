// RoadMarkingsPlugin through its exported descriptor, as the host sees it: configuration, bad
// scans, map building from a session on disk and tracking a scan of another drive against it.
#include <filesystem>

#include <gtest/gtest.h>

#include "mozard/core/config.h"
#include "mozard/plugin.h"
#include "synthetic_markings.h"

extern "C" const mozard::plugin::PluginDescriptor* mozard_plugin_descriptor_road_markings();

namespace mozard::road_markings {
namespace {

struct PluginPtr {
  const plugin::PluginDescriptor* d = mozard_plugin_descriptor_road_markings();
  plugin::ModalityPlugin* p = d->create();
  ~PluginPtr() { d->destroy(p); }
};

plugin::Measurement ScanMeasurement(const LidarScan& scan) {
  plugin::Measurement m;
  m.type = plugin::MeasurementType::kLidarScan;
  m.stamp = scan.stamp;
  m.scan = &scan;
  return m;
}

TEST(RoadMarkingsPlugin, ContractAndTheShippedConfig) {
  PluginPtr plugin;
  EXPECT_STREQ(plugin.d->name, "road_markings");
  EXPECT_EQ(plugin.p->consumes(), std::vector<plugin::MeasurementType>{plugin::MeasurementType::kLidarScan});
  ASSERT_EQ(plugin.p->map_layers().size(), 1u);
  EXPECT_EQ(plugin.p->map_layers()[0].layer, kLayer);
  EXPECT_EQ(plugin.p->owned_layers(), std::vector<std::string>{kLayer});
  config::Section root;
  std::string error;
  ASSERT_TRUE(config::Section::LoadFile(std::string(MOZARD_SOURCE_DIR) + "/config/road_markings.yaml", &root, &error))
      << error;
  EXPECT_TRUE(plugin.p->Configure(root, &error)) << error;
  EXPECT_TRUE(root.Finish(&error)) << error;  // every key of the shipped file is read
  config::Section bad;
  ASSERT_TRUE(config::Section::LoadString("tracking:\n  min_explained: 2\n  blur: [1]\n", "p.yaml", &bad, &error));
  EXPECT_FALSE(plugin.p->Configure(bad, &error));
  EXPECT_NE(error.find("p.yaml:2:18: key 'tracking.min_explained': must be in [0, 1]"), std::string::npos) << error;
  EXPECT_NE(error.find("unknown key 'tracking.blur'"), std::string::npos) << error;
  EXPECT_NE(error.find("p.yaml"), std::string::npos) << error;
}

TEST(RoadMarkingsPlugin, RefusesBadScansWithTheReason) {
  PluginPtr plugin;
  SensorRig rig;
  rig.has_lidar = true;
  std::string error;
  ASSERT_TRUE(plugin.p->SetRig(rig, &error));
  testing::MemoryMap map;
  plugin::Prior prior;
  LidarScan scan;
  scan.stamp = Stamp(1234);
  plugin::FrameResult r = plugin.p->Process(ScanMeasurement(scan), prior, map);
  EXPECT_FALSE(r.accepted);
  EXPECT_EQ(r.reason, "refused: scan 1234: empty scan (no points)");
  scan.points_L = {{1, 2, 3, 0.5f}, {4, 5, 6, 0.5f}, {7, 8, std::nanf(""), 0.5f}};
  r = plugin.p->Process(ScanMeasurement(scan), prior, map);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(r.reason.find("scan 1234: point 2 is not finite"), std::string::npos) << r.reason;
  scan.points_L[2].z = 0;
  scan.points_L[1].intensity = -INFINITY;
  r = plugin.p->Process(ScanMeasurement(scan), prior, map);
  EXPECT_NE(r.reason.find("point 1 is not finite"), std::string::npos) << r.reason;
  // Another measurement type.
  plugin::Measurement m;
  m.type = plugin::MeasurementType::kGnss;
  r = plugin.p->Process(m, prior, map);
  EXPECT_NE(r.reason.find("consumes LiDAR scans"), std::string::npos) << r.reason;
  // A good scan before the estimator has a pose.
  scan.points_L[1].intensity = 0.2f;
  r = plugin.p->Process(ScanMeasurement(scan), prior, map);
  EXPECT_EQ(r.reason, "no pose prior yet (initializing)");
}

TEST(RoadMarkingsPlugin, BuildsTheMapFromOneDriveAndTracksAnother) {
  const std::vector<testing::Strip> strips = testing::Street(-40, 120, 40.0);
  testing::SessionFixture f = testing::WriteSession("plugin", strips, 0, 80);
  ASSERT_TRUE(f.error.empty()) << f.error;
  session::SessionReader reader;
  std::string error;
  ASSERT_TRUE(reader.Open(f.dir.string(), &error)) << error;
  PluginPtr plugin;
  ASSERT_TRUE(plugin.p->SetRig(f.rig, &error));
  plugin::MapBuildInput input;
  input.session = &reader;
  input.vertices = f.vertices;
  input.session_id = SessionId(1);
  testing::RecordingSink sink;
  ASSERT_TRUE(plugin.p->BuildMapLayers(input, &sink, &error)) << error;
  EXPECT_NE(plugin.p->MapBuildReport().find("road markings: 17 scans"), std::string::npos) << plugin.p->MapBuildReport();
  testing::MemoryMap map(sink.generic);
  // Another drive, 0.3 m further left, with a prior 0.7 m behind and 0.25 m right of the truth.
  int accepted = 0;
  for (double x : {20.0, 33.0, 47.5}) {
    const Pose truth = Pose::FromXYZYaw(x, -1.45, 0, 0.01);
    testing::ScanOptions o;
    o.seed = static_cast<unsigned>(x);
    LidarScan scan = testing::SyntheticScan(strips, truth, f.rig.T_BL, o);
    scan.stamp = Stamp(static_cast<std::int64_t>(x * 1e9));
    plugin::Prior prior;
    prior.valid = true;
    prior.T_MB.pose = truth * Pose::FromXYZYaw(-0.7, -0.25, 0, 0.3 * M_PI / 180);
    prior.T_MB.covariance = Matrix6d::Identity() * 0.25;
    const plugin::FrameResult r = plugin.p->Process(ScanMeasurement(scan), prior, map);
    SCOPED_TRACE(std::to_string(x) + ": " + r.BriefReport());
    if (!r.accepted) continue;
    ++accepted;
    ASSERT_EQ(r.constraints.poses.size(), 1u);
    const Vector6d e = r.constraints.poses[0].T_MB.Boxminus(truth);
    EXPECT_LT(std::abs(e[1]), 0.03);
    EXPECT_LT(std::abs(e[5]), 0.2 * M_PI / 180);
    if (r.stats.at("along_observed") > 0) {
      EXPECT_LT(std::abs(e[0]), 0.08);
    }
    EXPECT_GT(r.milliseconds, 0.0);
  }
  EXPECT_EQ(accepted, 3);
  // Without a prior the plugin waits.
  LidarScan scan = testing::SyntheticScan(strips, Pose::FromXYZYaw(20, -1.5, 0, 0), f.rig.T_BL);
  const plugin::FrameResult r = plugin.p->Process(ScanMeasurement(scan), plugin::Prior(), map);
  EXPECT_EQ(r.reason, "no pose prior yet (initializing)");
  std::filesystem::remove_all(f.dir);
}

}  // namespace
}  // namespace mozard::road_markings
