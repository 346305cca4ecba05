// The map-building step on a real session directory: curbs/ read through SessionReader, attached
// to vertices, parameterized, written to a MapLayerSink; and detect-curbs' session step.
#include <cmath>
#include <filesystem>
#include <random>

#include <gtest/gtest.h>

#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "mozard/curbstones/bspline.h"
#include "mozard/curbstones/detector.h"
#include "mozard/curbstones/parameterization.h"
#include "recording_sink.h"

namespace mozard::curbstones {
namespace {

namespace fs = std::filesystem;

using testing::RecordingSink;

std::string TempDir(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / ("mozard_curbmap_" + name + "_" +
                                                  std::to_string(::getpid()));
  fs::remove_all(p);
  return p.string();
}

session::SessionInfo Info() {
  session::SessionInfo info;
  info.name = "curbs";
  info.date = "2019-08-21";
  info.rig.has_lidar = true;
  info.rig.T_BL = Pose::FromXYZYaw(0.0, 0.0, 1.7, 0.0);
  return info;
}

// The car drives along x at 5 m/s; a curb at y = +4 (world) is seen at 10 Hz as the part of the
// line within 15 m, in the body frame.
TEST(BuildCurbLayers, SessionCurbsBecomeSplinesAtTheirPlace) {
  const std::string dir = TempDir("build");
  session::SessionWriter writer;
  std::string error;
  ASSERT_TRUE(writer.Create(dir, Info(), &error)) << error;
  std::vector<MapVertex> vertices;
  std::mt19937 rng(1);
  std::normal_distribution<float> noise(0.f, 0.03f);
  for (int k = 0; k < 80; ++k) {
    const double x = 0.5 * k;
    MapVertex v;
    v.id = VertexId(1000 + k);
    v.stamp = Stamp(100000000LL * k);
    v.T_MB = Pose::FromXYZYaw(x, 0.0, 0.0, 0.0);
    vertices.push_back(v);
    CurbObservation obs;
    obs.stamp = v.stamp + Duration::Milliseconds(10);  // not exactly on the vertex
    for (double s = -15; s <= 15; s += 0.2) {
      obs.points_B.emplace_back(float(s) + noise(rng), 4.0f + noise(rng), 0.1f + noise(rng));
    }
    ASSERT_TRUE(writer.WriteCurbs(obs, &error)) << error;
  }
  session::SessionReader reader;
  ASSERT_TRUE(reader.Open(dir, &error)) << error;
  plugin::MapBuildInput input;
  input.session = &reader;
  input.vertices = vertices;
  input.session_id = SessionId(7);
  RecordingSink sink;
  CurbMapSummary summary;
  ASSERT_TRUE(BuildCurbLayers(input, CurbMapOptions(), &sink, &summary, &error)) << error;
  std::cout << summary.BriefReport() << "\n";
  EXPECT_EQ(summary.attach.observations, 80);
  EXPECT_EQ(summary.attach.attached, 80);
  ASSERT_GE(sink.splines.size(), 2u);  // ~70 m of curb: several 20 m sub-clusters
  EXPECT_TRUE(sink.points.empty());
  for (const auto& s : sink.splines) {
    EXPECT_EQ(s.session, SessionId(7));
    EXPECT_GE(s.source_vertex.value, 1000);
    EXPECT_LT(s.source_vertex.value, 1080);
    std::vector<Eigen::Vector3f> samples;
    SplineSampler().Sample(s, &samples);
    for (const auto& q : samples) EXPECT_NEAR(q.y(), 4.0, 0.15);
  }
  fs::remove_all(dir);
}

TEST(BuildCurbLayers, ErrorsNameTheProblem) {
  plugin::MapBuildInput input;
  RecordingSink sink;
  std::string error;
  EXPECT_FALSE(BuildCurbLayers(input, CurbMapOptions(), &sink, nullptr, &error));
  EXPECT_NE(error.find("no session"), std::string::npos) << error;
  CurbMapOptions bad;
  bad.attach.max_time_offset_s = 0;
  EXPECT_FALSE(BuildCurbLayers(input, bad, &sink, nullptr, &error));
  EXPECT_NE(error.find("max_time_offset_s"), std::string::npos) << error;
}

TEST(DetectSessionCurbs, FillsCurbsFromLidar) {
  const std::string dir = TempDir("detect");
  session::SessionWriter writer;
  std::string error;
  ASSERT_TRUE(writer.Create(dir, Info(), &error)) << error;
  // A flat road with a 12 cm curb at y = 4 m, seen by 24 rings.
  LidarScan scan;
  scan.stamp = Stamp(5000);
  for (int r = 0; r < 24; ++r) {
    const double el = (-24.0 + 0.9 * r) * M_PI / 180.0;
    for (int k = 0; k < 1800; ++k) {
      const double az = M_PI - 2 * M_PI * k / 1800.0;
      const Eigen::Vector3d d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      double t = -1.7 / d.z();
      if (t * d.y() > 4.0) {
        const double t_face = 4.0 / d.y();
        t = (t_face * d.z() <= -1.58) ? t_face : -1.58 / d.z();
      }
      const Eigen::Vector3d p = t * d;
      scan.points_L.push_back({float(p.x()), float(p.y()), float(p.z()), 0.f});
    }
  }
  ASSERT_TRUE(writer.WriteLidar(scan, &error)) << error;
  CurbDetectorOptions options;
  options.expected_rings = 24;
  SessionDetectionSummary summary;
  ASSERT_TRUE(DetectSessionCurbs(dir, options, false, &summary, &error)) << error;
  EXPECT_EQ(summary.scans, 1);
  EXPECT_EQ(summary.written, 1);
  EXPECT_GT(summary.curb_points, 10);
  session::SessionReader reader;
  ASSERT_TRUE(reader.Open(dir, &error)) << error;
  ASSERT_EQ(reader.curb_stamps().size(), 1u);
  CurbObservation obs;
  ASSERT_TRUE(reader.ReadCurbs(Stamp(5000), &obs, &error)) << error;
  for (const auto& p : obs.points_B) {
    EXPECT_NEAR(p.y(), 4.0, 0.3);
    EXPECT_NEAR(p.z(), 0.06, 0.1);  // body frame (LiDAR 1.7 m up)
  }
  // A second run refuses to overwrite, unless asked.
  EXPECT_FALSE(DetectSessionCurbs(dir, options, false, &summary, &error));
  EXPECT_NE(error.find("--overwrite"), std::string::npos) << error;
  EXPECT_TRUE(DetectSessionCurbs(dir, options, true, &summary, &error)) << error;
  fs::remove_all(dir);
}

TEST(CurbDetectorOptions, ReadFromTheConfigFile) {
  config::Section root;
  std::string error;
  ASSERT_TRUE(config::Section::LoadFile(MOZARD_SOURCE_DIR "/config/curbstones.yaml", &root, &error))
      << error;
  config::Section d = root.Child("detector");
  CurbDetectorOptions o;
  o.min_step_m = 1.0;
  ReadOptions(d, &o);
  EXPECT_TRUE(d.ok());
  const CurbDetectorOptions defaults;
  EXPECT_DOUBLE_EQ(o.min_step_m, defaults.min_step_m);
  EXPECT_DOUBLE_EQ(o.max_face_width_m, defaults.max_face_width_m);
  EXPECT_EQ(o.ring_mode, defaults.ring_mode);
}

}  // namespace
}  // namespace mozard::curbstones
