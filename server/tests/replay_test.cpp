// RunReplay on a small recorded session (written with SessionWriter): outputs and their schema.
#include "mozard/server/replay.h"

#include <cmath>
#include <filesystem>
#include <fstream>

#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "memory_map.h"
#include "mozard/core/session.h"
#include "mozard/geodesy.h"

namespace mozard::server {
namespace {

namespace fs = std::filesystem;

struct Fixture {
  fs::path dir;
  testing::MemoryMap map;
};

Fixture WriteSession(const std::string& name) {
  Fixture f;
  f.dir = fs::temp_directory_path() / ("mozard_replay_test_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(f.dir);
  f.map.geo_reference = GeoReference{52.4, 10.8, 60.0};
  for (int i = -20; i < 100; ++i) {
    MapVertex v;
    v.id = VertexId(i + 20);
    v.T_MB = Pose::FromXYZYaw(i, 2.0, 0, 0);
    f.map.vertices.push_back(v);
  }
  session::SessionInfo info;
  info.name = "t";
  info.date = "2026-12-13";
  info.geo_reference = f.map.geo_reference;
  session::SessionWriter w;
  std::string error;
  EXPECT_TRUE(w.Create(f.dir.string(), info, &error)) << error;
  std::vector<WheelOdometry> odo;
  std::vector<GnssFix> fixes;
  for (int k = 0; k <= 500; ++k) {  // 5 s at 10 m/s
    WheelOdometry o;
    o.stamp = Stamp(1000000000LL + k * 10000000LL);
    o.linear_velocity_B.x() = 10.0;
    odo.push_back(o);
    if (k % 50 == 0) {
      GnssFix g;
      g.stamp = o.stamp;
      EnuToGeodetic(*info.geo_reference, Eigen::Vector3d(0.1 * k, 2.0, 0), &g.latitude_deg,
                    &g.longitude_deg, &g.altitude_m);
      g.horizontal_sigma_m = 1.0;
      fixes.push_back(g);
    }
    if (k % 10 == 5) {
      CurbObservation c;
      c.stamp = o.stamp;
      c.points_B = {Eigen::Vector3f(1, 3, 0)};
      EXPECT_TRUE(w.WriteCurbs(c, &error)) << error;
    }
  }
  EXPECT_TRUE(w.WriteOdometry(odo, &error)) << error;
  EXPECT_TRUE(w.WriteGnss(fixes, &error)) << error;
  return f;
}

TEST(Replay, WritesTumAndOneJsonLinePerFrame) {
  Fixture f = WriteSession("ok");
  ReplayOptions o;
  o.session_dir = f.dir.string();
  o.plugins = {"gnss_position"};
  o.tum_path = (f.dir / "est.tum").string();
  o.frames_path = (f.dir / "frames.jsonl").string();
  ReplaySummary summary;
  std::string error;
  int callbacks = 0;
  ASSERT_TRUE(RunReplay(o, f.map, &summary, &error, [&](const FrameReport&) { ++callbacks; })) << error;
  EXPECT_EQ(summary.frames, 11);  // the GNSS fixes (the curbs have no consumer here)
  EXPECT_EQ(callbacks, 11);
  EXPECT_EQ(summary.localizer.localized_frames, 0);  // gnss_position is no map constraint
  std::vector<session::StampedPose> est;
  ASSERT_TRUE(session::ReadTum(o.tum_path, &est, &error)) << error;
  // The heading from motion needs 4 fixes 5 m apart (exact fixes claiming 1 m: the residuals
  // scale it to the 0.3 m floor) before the first pose.
  constexpr int kInitializing = 3;
  EXPECT_EQ(est.size(), 11u - kInitializing);
  EXPECT_NEAR(est.back().pose.translation().x(), 50.0, 1.0);
  std::ifstream in(o.frames_path);
  std::string line;
  int lines = 0;
  while (std::getline(in, line)) {
    const auto j = nlohmann::json::parse(line);
    EXPECT_TRUE(j["stamp"].is_number_integer());
    EXPECT_TRUE(j["localized"].is_boolean());
    EXPECT_EQ(j["type"], "gnss");
    EXPECT_TRUE(j["plugins"]["gnss_position"]["accepted"].is_boolean());
    if (lines == 0) {
      EXPECT_EQ(j["event"].get<std::string>().rfind("cannot initialize: heading from motion", 0), 0u)
          << j["event"];
    }
    if (lines < kInitializing) {
      EXPECT_EQ(j["state"], "initializing");
    } else {
      EXPECT_EQ(j["T_MB"]["q"].size(), 4u);
      EXPECT_EQ(j["covariance"].size(), 36u);
    }
    if (lines == kInitializing) {
      EXPECT_EQ(j["event"].get<std::string>().rfind("initializing -> tracking", 0), 0u);
    } else if (lines > kInitializing) {
      EXPECT_EQ(j["plugins"]["gnss_position"]["added"], 1);
    }
    ++lines;
  }
  EXPECT_EQ(lines, 11);
  fs::remove_all(f.dir);
}

TEST(Replay, ClearErrorsForMissingSessionAndUnwritableOutputs) {
  testing::MemoryMap map;
  ReplayOptions o;
  ReplaySummary s;
  std::string error;
  EXPECT_FALSE(RunReplay(o, map, &s, &error));
  EXPECT_NE(error.find("session_dir"), std::string::npos) << error;
  o.session_dir = "/nonexistent/session";
  EXPECT_FALSE(RunReplay(o, map, &s, &error));
  EXPECT_NE(error.find("/nonexistent/session"), std::string::npos) << error;
  Fixture f = WriteSession("bad");
  o.session_dir = f.dir.string();
  o.frames_path = "/nonexistent/dir/frames.jsonl";
  EXPECT_FALSE(RunReplay(o, f.map, &s, &error));
  EXPECT_NE(error.find("/nonexistent/dir/frames.jsonl"), std::string::npos) << error;
  o.frames_path.clear();
  o.config_path = "/nonexistent/localizer.yaml";
  EXPECT_FALSE(RunReplay(o, f.map, &s, &error));
  EXPECT_NE(error.find("/nonexistent/localizer.yaml"), std::string::npos) << error;
  fs::remove_all(f.dir);
}

}  // namespace
}  // namespace mozard::server
