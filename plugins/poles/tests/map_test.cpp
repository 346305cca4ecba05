// The pole map layer: payload round trip and refusals, the merged view over sessions, map
// building from a session's scans, and the layer through a real map file (R*Tree query).
#include <gtest/gtest.h>

#include <filesystem>
#include <unistd.h>

#include "mozard/core/session.h"
#include "mozard/mapdb/add_session.h"
#include "mozard/mapdb/map_store.h"
#include "mozard/poles/pole_map.h"
#include "plugin_ptr.h"
#include "synthetic_scan.h"

namespace mozard::poles {
namespace {

namespace fs = std::filesystem;

PoleLandmark Landmark(std::int64_t id, double x, double y, int observations, std::int64_t root = -1) {
  PoleLandmark p;
  p.id = ElementId(id);
  if (root >= 0) p.root = ElementId(root);
  p.session = SessionId(1);
  p.position_M = Eigen::Vector3d(x, y, 0.5);
  p.radius_m = 0.1;
  p.height_m = 6;
  p.observations = observations;
  return p;
}

TEST(PoleLayer, PayloadRoundTripAndBox) {
  const PoleLandmark p = Landmark(7, 10.25, -3.5, 12, 3);
  const GenericElement e = ToElement(p);
  EXPECT_EQ(e.layer, kPoleLayer);
  EXPECT_EQ(e.data.size(), 48u);
  EXPECT_LE(e.box_min.x(), 10.25 - 0.1);
  EXPECT_GE(e.box_max.z(), 0.5 + 6);
  PoleLandmark q;
  std::string error;
  ASSERT_TRUE(FromElement(e, &q, &error)) << error;
  EXPECT_EQ(q.position_M, p.position_M);
  EXPECT_EQ(q.observations, 12);
  EXPECT_EQ(q.root, ElementId(3));
  EXPECT_FLOAT_EQ(static_cast<float>(q.radius_m), 0.1f);
}

TEST(PoleLayer, RefusesMalformedPayloads) {
  GenericElement e = ToElement(Landmark(7, 1, 2, 3));
  PoleLandmark q;
  std::string error;
  GenericElement short_one = e;
  short_one.data.resize(40);
  EXPECT_FALSE(FromElement(short_one, &q, &error));
  EXPECT_NE(error.find("40 bytes, expected 48"), std::string::npos) << error;
  GenericElement version = e;
  version.data[0] = 9;
  EXPECT_FALSE(FromElement(version, &q, &error));
  EXPECT_NE(error.find("version 9"), std::string::npos) << error;
  GenericElement nan = ToElement(Landmark(7, std::nan(""), 2, 3));
  EXPECT_FALSE(FromElement(nan, &q, &error));
  EXPECT_NE(error.find("not finite"), std::string::npos) << error;
  GenericElement zero = ToElement(Landmark(7, 1, 2, 0));
  EXPECT_FALSE(FromElement(zero, &q, &error));
  std::size_t malformed = 0;
  EXPECT_EQ(MergeLandmarks({short_one, e, version}, &malformed).size(), 1u);
  EXPECT_EQ(malformed, 2u);
}

TEST(PoleLayer, MergesReobservationsIntoTheirRoot) {
  const std::vector<GenericElement> elements = {
      ToElement(Landmark(1, 10, 0, 10)), ToElement(Landmark(2, 10.2, 0, 30, 1)),
      ToElement(Landmark(3, 50, 0, 5)),  ToElement(Landmark(4, 90, 0, 4, 99)),  // root 99 not in the query
      ToElement(Landmark(2, 10.2, 0, 30, 1))};                                    // twice (two tiles)
  const auto merged = MergeLandmarks(elements);
  ASSERT_EQ(merged.size(), 3u);
  EXPECT_EQ(merged[0].id, ElementId(1));
  EXPECT_EQ(merged[0].observations, 40);
  EXPECT_EQ(merged[0].sessions, 2);
  EXPECT_NEAR(merged[0].position_M.x(), (10 * 10 + 30 * 10.2) / 40.0, 1e-12);
  EXPECT_EQ(merged[1].id, ElementId(3));
  EXPECT_EQ(merged[2].id, ElementId(4));  // orphan stands alone
  EXPECT_FALSE(merged[2].root.valid());
}

// A session directory of `n` scans driving along x past poles, with exact poses.
struct DrivePast {
  std::string dir;
  std::vector<session::StampedPose> poses;
  testing::Scene scene;
};

DrivePast WriteDrive(const std::string& dir, const std::vector<testing::Cylinder>& poles, double y_offset) {
  DrivePast d;
  d.dir = dir;
  d.scene.poles = poles;
  session::SessionInfo info;
  info.name = fs::path(dir).filename().string();
  info.date = "2026-12-21";
  info.rig.has_lidar = true;
  info.rig.T_BL = Pose::FromXYZYaw(1.2, 0, 1.9, 0);
  session::SessionWriter w;
  std::string error;
  EXPECT_TRUE(w.Create(dir, info, &error)) << error;
  for (int k = 0; k < 12; ++k) {
    const Stamp stamp(1'000'000'000LL * (k + 1));
    const Pose T_MB = Pose::FromXYZYaw(5.0 * k, y_offset, 0, 0);
    d.poses.push_back({stamp, T_MB});
    // The scene is in M; the caster wants it in B.
    testing::Scene local;
    for (auto c : poles) {
      c.x -= T_MB.translation().x(), c.y -= T_MB.translation().y();
      local.poles.push_back(c);
    }
    LidarScan scan;
    scan.stamp = stamp;
    scan.points_L = testing::CastScan(local, info.rig.T_BL, 32, 0.4);
    EXPECT_TRUE(w.WriteLidar(scan, &error)) << error;
  }
  EXPECT_TRUE(w.WriteGroundTruth(d.poses, &error)) << error;
  return d;
}

TEST(PoleLayer, BuildsAndMergesSessionsInAMapFile) {
  const fs::path tmp = fs::temp_directory_path() / ("mozard_poles_map_" + std::to_string(::getpid()));
  fs::remove_all(tmp);
  fs::create_directories(tmp);
  const std::vector<testing::Cylinder> poles = {{10, 6, 0.1, 7}, {30, -6, 0.1, 7}, {45, 6, 0.05, 3}};
  const DrivePast s1 = WriteDrive((tmp / "s1").string(), poles, 0.0);
  const DrivePast s2 = WriteDrive((tmp / "s2").string(), poles, 0.3);
  std::string error;
  testing::PluginPtr plugin;
  ASSERT_TRUE(plugin.Configure("", &error)) << error;
  mapdb::MapStore store;
  ASSERT_TRUE(store.Create((tmp / "map.db").string(), {}, &error)) << error;
  for (const DrivePast* s : {&s1, &s2}) {
    session::SessionReader reader;
    ASSERT_TRUE(reader.Open(s->dir, &error)) << error;
    mapdb::AddSessionSummary summary;
    ASSERT_TRUE(mapdb::AddSessionToMap(store, reader, s->poses, {plugin.p}, {}, &summary, &error)) << error;
    ASSERT_EQ(summary.builder_reports.size(), 1u);
    std::printf("%s\n", summary.builder_reports[0].c_str());
  }
  mapdb::ElementQuery q;
  q.disc = {25, 0, 60};
  q.layers = {kPoleLayer};
  mapdb::QueryResult result;
  ASSERT_TRUE(store.Query(q, &result, &error)) << error;
  EXPECT_EQ(result.generic.size(), 2 * poles.size());  // three roots of s1, three re-observations
  const auto merged = MergeLandmarks(result.generic);
  ASSERT_EQ(merged.size(), poles.size());
  for (const auto& c : poles) {
    bool found = false;
    for (const auto& m : merged) {
      if (std::hypot(m.position_M.x() - c.x, m.position_M.y() - c.y) > 0.1) continue;
      found = true;
      EXPECT_EQ(m.sessions, 2);
      EXPECT_GE(m.observations, 8);  // within 40 m of most of the 2 x 12 scans
      EXPECT_GT(m.height_m, std::min(c.height, 2.0));  // the +2 deg beam sees up to 2.5-3 m here
    }
    EXPECT_TRUE(found) << "no merged pole at " << c.x << ", " << c.y;
  }
  mapdb::CheckReport check;
  ASSERT_TRUE(store.Check(&check, &error)) << error;
  EXPECT_TRUE(check.ok);
  fs::remove_all(tmp);
}

TEST(PoleMapOptions, Validation) {
  PoleMapOptions o;
  std::string error;
  EXPECT_TRUE(o.IsValid(&error)) << error;
  o.min_detection_ratio = 2;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("min_detection_ratio"), std::string::npos);
  o = PoleMapOptions();
  o.extractor.cell_m = 0;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("extractor.cell_m"), std::string::npos) << error;
}

}  // namespace
}  // namespace mozard::poles
