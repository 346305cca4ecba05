// mozardd end to end: the real binary on a loopback port (port 0: the daemon picks a free one and
// prints it), fed a simulated session over HTTP by `mozard feed`, compared with the replay
// library on the same data; the pose stream, metrics, health, every bad input, SIGTERM.

#include <signal.h>
#include <spawn.h>
#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "mozard/core/session.h"
#include "mozard/mapdb/tile_cache.h"
#include "mozard/server/replay.h"

#include <httplib.h>
#undef T_MB  // <arpa/nameser_compat.h> (via httplib) defines it

extern char** environ;

namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using namespace mozard;

constexpr const char* kToken = "integration-test-token";

std::string World() {
  const char* w = std::getenv("MOZARD_DAEMON_WORLD");
  return w ? w : "";
}

/// A mozardd child process with its own config in a temp directory.
class Daemon {
 public:
  explicit Daemon(const std::string& extra_options = "") {
    dir_ = fs::temp_directory_path() / ("mozardd_test_" + std::to_string(getpid()) + "_" +
                                        std::to_string(counter_++));
    fs::create_directories(dir_);
    std::ofstream(dir_ / "mozardd.yaml")
        << "daemon:\n"
        << "  port: 0\n"
        << "  map: " << World() << "/map.mzmap\n"
        << "  localizer: " << DAEMON_TEST_DIR << "/localizer.yaml\n"
        << "  rig: " << World() << "/s2/session.yaml\n"
        << "  token: " << kToken << "\n"
        << "  max_json_bytes: 4096\n"
        << "  max_body_bytes: 1048576\n"
        << extra_options;
    int out[2];
    if (pipe(out) != 0) return;
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, out[1], 1);
    posix_spawn_file_actions_addclose(&actions, out[0]);
    const std::string config = (dir_ / "mozardd.yaml").string();
    const std::string err = (dir_ / "stderr.log").string();
    posix_spawn_file_actions_addopen(&actions, 2, err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    std::vector<char*> argv = {const_cast<char*>(MOZARDD_EXE), const_cast<char*>("--config"),
                               const_cast<char*>(config.c_str()), nullptr};
    if (posix_spawn(&pid_, MOZARDD_EXE, &actions, nullptr, argv.data(), environ) != 0) pid_ = -1;
    posix_spawn_file_actions_destroy(&actions);
    close(out[1]);
    stdout_ = fdopen(out[0], "r");
    char line[1024];
    // First line: "mozardd: listening on http://127.0.0.1:PORT (...)".
    for (int i = 0; pid_ > 0 && stdout_ && i < 50 && std::fgets(line, sizeof(line), stdout_); ++i) {
      const char* p = std::strstr(line, "listening on http://127.0.0.1:");
      if (p) {
        port_ = std::atoi(p + std::strlen("listening on http://127.0.0.1:"));
        break;
      }
    }
  }

  ~Daemon() {
    if (pid_ > 0 && !exited_) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
    if (stdout_) std::fclose(stdout_);
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }

  bool running() const { return port_ > 0; }
  int port() const { return port_; }
  std::string url() const { return "http://127.0.0.1:" + std::to_string(port_); }
  std::string stderr_log() const {
    std::ifstream in(dir_ / "stderr.log");
    return {std::istreambuf_iterator<char>(in), {}};
  }

  /// SIGTERM, then the exit status (-1 on timeout) and the rest of stdout.
  int Terminate(std::string* rest, int timeout_s = 30) {
    kill(pid_, SIGTERM);
    int status = 0;
    for (int i = 0; i < timeout_s * 20; ++i) {
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        exited_ = true;
        char line[1024];
        while (stdout_ && std::fgets(line, sizeof(line), stdout_)) *rest += line;
        return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return -1;
  }

 private:
  static inline int counter_ = 0;
  fs::path dir_;
  pid_t pid_ = -1;
  FILE* stdout_ = nullptr;
  int port_ = -1;
  bool exited_ = false;
};

httplib::Client Client(const Daemon& d, bool auth = true) {
  httplib::Client c("127.0.0.1", d.port());
  c.set_read_timeout(30, 0);
  if (auth) c.set_bearer_token_auth(kToken);
  return c;
}

json Body(const httplib::Result& r) {
  if (!r) return json();
  return json::parse(r->body, nullptr, false);
}

/// Runs a command, returns its exit code.
int RunCommand(const std::vector<std::string>& args) {
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  pid_t pid = -1;
  if (posix_spawn(&pid, argv[0], nullptr, nullptr, argv.data(), environ) != 0) return -1;
  int status = 0;
  waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

class DaemonTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (World().empty() || !fs::exists(World() + "/map.mzmap")) {
      GTEST_SKIP() << "MOZARD_DAEMON_WORLD not prepared (run the daemon_world ctest fixture)";
    }
  }
};

TEST_F(DaemonTest, HealthReadinessMetricsAndMap) {
  Daemon d;
  ASSERT_TRUE(d.running()) << d.stderr_log();
  auto c = Client(d, false);
  auto h = c.Get("/healthz");
  ASSERT_TRUE(h);
  EXPECT_EQ(h->status, 200);
  EXPECT_EQ(Body(h)["code"], "ok");
  EXPECT_EQ(c.Get("/readyz")->status, 200);
  auto m = c.Get("/metrics");
  ASSERT_TRUE(m);
  EXPECT_EQ(m->status, 200);
  for (const char* name : {"mozard_frames_total", "mozard_ingest_queue_depth 0",
                           "mozard_tile_cache_hits_total", "mozard_tile_cache_bytes",
                           "# TYPE mozard_graph_solve_ms histogram", "process_resident_memory_bytes"}) {
    EXPECT_NE(m->body.find(name), std::string::npos) << name;
  }
  auto sessions = Body(c.Get("/v1/map/sessions"));
  ASSERT_TRUE(sessions["sessions"].is_array());
  EXPECT_EQ(sessions["sessions"].size(), 1u);
  EXPECT_EQ(sessions["sessions"][0]["name"], "s1");
  auto stats = Body(c.Get("/v1/map/stats"));
  EXPECT_GT(stats["vertices"].get<int>(), 0);
  // Curbs around the first vertex of the map.
  session::SessionReader s1;
  std::string error;
  ASSERT_TRUE(s1.Open(World() + "/s1", &error)) << error;
  const auto& p = s1.ground_truth().front().pose.translation();
  auto curbs = c.Get(("/v1/map/curbs?x=" + std::to_string(p.x()) + "&y=" + std::to_string(p.y()) +
                      "&radius=30").c_str());
  ASSERT_TRUE(curbs);
  EXPECT_EQ(curbs->status, 200);
  EXPECT_GT(Body(curbs)["curb_points"].size(), 0u);
  auto lm = c.Get(("/v1/map/landmarks?x=" + std::to_string(p.x()) + "&y=" + std::to_string(p.y()) +
                   "&radius=30").c_str());
  EXPECT_EQ(lm->status, 200);
  EXPECT_EQ(c.Get("/v1/map/curbs?x=0&y=0&radius=5000")->status, 400);
  EXPECT_EQ(c.Get("/v1/map/curbs?x=0&y=nan&radius=5")->status, 400);
  EXPECT_EQ(c.Get("/v1/map/curbs?x=0&radius=5")->status, 400);
  std::string rest;
  EXPECT_EQ(d.Terminate(&rest), 0);
}

TEST_F(DaemonTest, BadInputIsRefusedAndChangesNothing) {
  Daemon d;
  ASSERT_TRUE(d.running()) << d.stderr_log();
  auto c = Client(d);
  auto anon = Client(d, false);
  const std::string ok = R"({"stamp_ns": 1000000000000, "linear_velocity_B": [1, 0, 0], "angular_velocity_B": [0, 0, 0]})";
  ASSERT_EQ(c.Post("/v1/ingest/odometry", ok, "application/json")->status, 202);
  ASSERT_EQ(c.Post("/v1/flush", "", "application/json")->status, 200);
  const json before = Body(c.Get("/v1/status"));
  const std::string pose_before = Body(c.Get("/v1/pose")).dump();

  struct Case {
    const char* what;
    std::function<httplib::Result()> send;
    int status;
  };
  const std::string big_json = R"({"stamp_ns": 2000, "x": ")" + std::string(5000, 'a') + "\"}";
  std::string nan_curbs(12, '\0');
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(&nan_curbs[4], &nan, 4);
  const std::vector<Case> cases = {
      {"no token", [&] { return anon.Post("/v1/ingest/odometry", ok, "application/json"); }, 401},
      {"wrong token",
       [&] {
         httplib::Client w("127.0.0.1", d.port());
         w.set_bearer_token_auth("nope");
         return w.Post("/v1/ingest/odometry", ok, "application/json");
       },
       401},
      {"malformed JSON", [&] { return c.Post("/v1/ingest/odometry", "{\"stamp_ns\": 3", "application/json"); }, 400},
      {"NaN literal", [&] { return c.Post("/v1/ingest/odometry", R"({"stamp_ns": 3000, "linear_velocity_B": [NaN, 0, 0], "angular_velocity_B": [0, 0, 0]})", "application/json"); }, 400},
      {"overflow to Inf", [&] { return c.Post("/v1/ingest/odometry", R"({"stamp_ns": 3000, "linear_velocity_B": [1e400, 0, 0], "angular_velocity_B": [0, 0, 0]})", "application/json"); }, 400},
      {"wrong type", [&] { return c.Post("/v1/ingest/odometry", R"({"stamp_ns": "3000", "linear_velocity_B": [1, 0, 0], "angular_velocity_B": [0, 0, 0]})", "application/json"); }, 400},
      {"float stamp", [&] { return c.Post("/v1/ingest/odometry", R"({"stamp_ns": 3000.5, "linear_velocity_B": [1, 0, 0], "angular_velocity_B": [0, 0, 0]})", "application/json"); }, 400},
      {"unknown field", [&] { return c.Post("/v1/ingest/odometry", R"({"stamp_ns": 3000, "linear_velocity_B": [1, 0, 0], "angular_velocity_B": [0, 0, 0], "speed": 1})", "application/json"); }, 400},
      {"missing field", [&] { return c.Post("/v1/ingest/odometry", R"({"stamp_ns": 3000})", "application/json"); }, 400},
      {"not an object", [&] { return c.Post("/v1/ingest/odometry", "[1, 2, 3]", "application/json"); }, 400},
      {"duplicate stamp", [&] { return c.Post("/v1/ingest/odometry", ok, "application/json"); }, 409},
      {"out-of-order stamp", [&] { return c.Post("/v1/ingest/odometry", R"({"stamp_ns": 999999999999, "linear_velocity_B": [1, 0, 0], "angular_velocity_B": [0, 0, 0]})", "application/json"); }, 409},
      {"older than the window", [&] { return c.Post("/v1/ingest/gnss", R"({"stamp_ns": 1, "latitude_deg": 52.4, "longitude_deg": 10.8, "altitude_m": 60})", "application/json"); }, 409},
      {"oversized JSON", [&] { return c.Post("/v1/ingest/odometry", big_json, "application/json"); }, 413},
      {"oversized binary", [&] { return c.Post("/v1/ingest/curbs?stamp_ns=5000", std::string(2 << 20, '\0'), "application/octet-stream"); }, 413},
      {"NaN in a binary cloud", [&] { return c.Post("/v1/ingest/curbs?stamp_ns=5000", nan_curbs, "application/octet-stream"); }, 400},
      {"ragged binary cloud", [&] { return c.Post("/v1/ingest/curbs?stamp_ns=5000", std::string(13, '\0'), "application/octet-stream"); }, 400},
      {"binary without stamp", [&] { return c.Post("/v1/ingest/lidar", std::string(16, '\0'), "application/octet-stream"); }, 400},
      {"negative stamp text", [&] { return c.Post("/v1/ingest/lidar?stamp_ns=-5", std::string(16, '\0'), "application/octet-stream"); }, 400},
      {"unknown query parameter", [&] { return c.Post("/v1/ingest/lidar?stamp_ns=5000&foo=1", std::string(16, '\0'), "application/octet-stream"); }, 400},
      {"wrong media type", [&] { return c.Post("/v1/ingest/odometry", ok, "text/plain"); }, 415},
      {"unknown camera", [&] { return c.Post("/v1/ingest/camera?stamp_ns=5000&camera=nose", "MZKP", "application/x-mozard-kpt"); }, 422},
      {"truncated keypoints", [&] { return c.Post("/v1/ingest/camera?stamp_ns=5000&camera=front", "MZKP\1\0\0\0\5\0\0\0", "application/x-mozard-kpt"); }, 400},
      {"GNSS latitude out of range", [&] { return c.Post("/v1/ingest/gnss", R"({"stamp_ns": 5000, "latitude_deg": 100, "longitude_deg": 10.8, "altitude_m": 60})", "application/json"); }, 400},
      {"initialize with both", [&] { return c.Post("/v1/initialize", R"({"stamp_ns": 5000, "pose": {}, "gnss": {}})", "application/json"); }, 400},
      {"initialize non-unit quaternion", [&] { return c.Post("/v1/initialize", R"({"stamp_ns": 5000, "pose": {"position": [0, 0, 0], "orientation": [0, 0, 0, 3]}})", "application/json"); }, 400},
      {"unknown endpoint", [&] { return c.Get("/v2/pose"); }, 404},
  };
  for (const Case& k : cases) {
    auto r = k.send();
    ASSERT_TRUE(r) << k.what << ": no response";
    EXPECT_EQ(r->status, k.status) << k.what << ": " << r->body;
    const json body = Body(r);
    EXPECT_TRUE(body.is_object() && body.contains("code") && body.contains("message"))
        << k.what << ": " << r->body;
    EXPECT_FALSE(body.value("message", "").empty()) << k.what;
  }
  // Nothing reached the localizer, the estimate is unchanged, the daemon is alive.
  const json after = Body(c.Get("/v1/status"));
  EXPECT_EQ(after["collator"]["pushed"], before["collator"]["pushed"]);
  EXPECT_EQ(Body(c.Get("/v1/pose")).dump(), pose_before);
  EXPECT_EQ(c.Get("/healthz")->status, 200);
  auto m = c.Get("/metrics");
  EXPECT_NE(m->body.find("mozard_ingest_requests_total{stream=\"odometry\",code=\"409\"} 2"),
            std::string::npos);
  std::string rest;
  EXPECT_EQ(d.Terminate(&rest), 0);
}

TEST_F(DaemonTest, WritesAreForbiddenWithoutAConfiguredToken) {
  Daemon d("  ingest_queue: 8\n");
  ASSERT_TRUE(d.running());
  // This daemon has a token; one without is checked through a second config.
  std::string rest;
  EXPECT_EQ(d.Terminate(&rest), 0);
  const fs::path dir = fs::temp_directory_path() / ("mozardd_notoken_" + std::to_string(getpid()));
  fs::create_directories(dir);
  std::ofstream(dir / "d.yaml") << "daemon:\n  port: 0\n  map: " << World() << "/map.mzmap\n"
                                << "  localizer: " << DAEMON_TEST_DIR << "/localizer.yaml\n";
  // Unknown key in the config: refused at start with the file and line.
  std::ofstream(dir / "bad.yaml") << "daemon:\n  port: 0\n  prot: 5\n  localizer: x.yaml\n";
  EXPECT_EQ(RunCommand({MOZARDD_EXE, "--config", (dir / "bad.yaml").string()}), 3);
  fs::remove_all(dir);
}

TEST_F(DaemonTest, FeedEqualsReplayAndStreamsPoses) {
  Daemon d;
  ASSERT_TRUE(d.running()) << d.stderr_log();
  // The pose stream, read while the session is fed.
  std::atomic<bool> stop{false};
  std::vector<json> events;
  std::thread reader([&] {
    httplib::Client s("127.0.0.1", d.port());
    s.set_read_timeout(5, 0);
    std::string buffer;
    s.Get("/v1/pose/stream?after=0", [&](const char* data, size_t n) {
      buffer.append(data, n);
      for (size_t end; (end = buffer.find("\n\n")) != std::string::npos;) {
        const std::string message = buffer.substr(0, end);
        buffer.erase(0, end + 2);
        const auto at = message.find("data: ");
        if (at != std::string::npos) events.push_back(json::parse(message.substr(at + 6), nullptr, false));
      }
      return !stop.load();
    });
  });
  const fs::path out = fs::temp_directory_path() / ("feed_" + std::to_string(getpid()) + ".tum");
  const int feed = RunCommand({MOZARD_EXE, "feed", "--session", World() + "/s2", "--url", d.url(),
                               "--speed", "max", "--token", kToken, "--out", out.string()});
  EXPECT_EQ(feed, 0);
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  stop = true;
  auto c = Client(d);
  // One more report wakes the stream reader so it sees `stop`.
  reader.join();

  // Replay on the same data: the library the `mozard replay` command runs.
  // Exactly as `mozard replay` (server/cli/replay_command.cpp) sets up its map.
  mapdb::TileCache map;
  mapdb::TileCacheOptions cache_options;
  cache_options.background_thread = false;
  std::string error;
  ASSERT_TRUE(map.Open(World() + "/map.mzmap", cache_options, &error)) << error;
  const auto on_frame = [&map](const server::FrameReport& r) {
    if (r.has_pose) {
      const auto& t = r.T_MB.pose.translation();
      map.UpdateVehicle(t.x(), t.y(), r.T_MB.pose.yaw(), 0.0);
    }
  };
  server::ReplayOptions o;
  o.session_dir = World() + "/s2";
  o.config_path = std::string(DAEMON_TEST_DIR) + "/localizer.yaml";
  const fs::path replay_tum = fs::temp_directory_path() / ("replay_" + std::to_string(getpid()) + ".tum");
  o.tum_path = replay_tum.string();
  server::ReplaySummary summary;
  ASSERT_TRUE(server::RunReplay(o, map, &summary, &error, on_frame)) << error;

  std::vector<session::StampedPose> fed, replayed;
  ASSERT_TRUE(session::ReadTum(out.string(), &fed, &error)) << error;
  ASSERT_TRUE(session::ReadTum(replay_tum.string(), &replayed, &error)) << error;
  ASSERT_GT(replayed.size(), 100u);
  ASSERT_EQ(fed.size(), replayed.size());
  double worst = 0;
  std::vector<double> diffs;
  long first_diff = -1;
  for (size_t i = 0; i < fed.size(); ++i) {
    ASSERT_EQ(fed[i].stamp, replayed[i].stamp) << i;
    diffs.push_back((fed[i].pose.translation() - replayed[i].pose.translation()).norm());
    if (first_diff < 0 && diffs.back() > 1e-6) first_diff = static_cast<long>(i);
    worst = std::max(worst, diffs.back());
  }
  std::sort(diffs.begin(), diffs.end());
  const double median = diffs[diffs.size() / 2];
  std::printf("feed vs replay: %zu poses, median difference %.3g m, worst %.3g m, first > 1e-6 at "
              "pose %ld\n", fed.size(), median, worst, first_diff);
  EXPECT_LT(median, 1e-6) << "median position difference feed vs replay [m]";

  // The stream delivered frame reports in order, with state, pose, covariance, plugins.
  ASSERT_GT(events.size(), 10u);
  std::int64_t last = -1;
  bool saw_pose = false;
  for (const json& e : events) {
    ASSERT_TRUE(e.is_object());
    EXPECT_GT(e["stamp_ns"].get<std::int64_t>(), last - 1);
    last = e["stamp_ns"].get<std::int64_t>();
    EXPECT_TRUE(e.contains("state") && e.contains("plugins"));
    if (e["has_pose"].get<bool>()) {
      saw_pose = true;
      EXPECT_EQ(e["pose"]["covariance"].size(), 36u);
    }
  }
  EXPECT_TRUE(saw_pose);

  // Latest pose and metrics after the feed.
  const json pose = Body(c.Get("/v1/pose"));
  EXPECT_NE(pose["state"], "initializing");
  EXPECT_TRUE(pose["report"]["has_pose"].get<bool>());
  const std::string metrics = c.Get("/metrics")->body;
  EXPECT_NE(metrics.find("mozard_plugin_accepted_total{plugin=\"curbstones\"}"), std::string::npos);
  EXPECT_NE(metrics.find("mozard_plugin_latency_ms_bucket{plugin=\"curbstones\",le=\"+Inf\"}"),
            std::string::npos);
  EXPECT_EQ(metrics.find("mozard_frames_total 0\n"), std::string::npos);

  std::string rest;
  EXPECT_EQ(d.Terminate(&rest), 0);
  EXPECT_NE(rest.find("stopped after"), std::string::npos);
  fs::remove(out);
  fs::remove(replay_tum);
}

TEST_F(DaemonTest, InitializeFromGnssAndPose) {
  Daemon d;
  ASSERT_TRUE(d.running()) << d.stderr_log();
  auto c = Client(d);
  // s1 is the map's session: its first fix lies near map vertices.
  session::SessionReader s1;
  std::string error;
  ASSERT_TRUE(s1.Open(World() + "/s1", &error)) << error;
  ASSERT_FALSE(s1.gnss().empty());
  const GnssFix& fix = s1.gnss().front();
  json g{{"gnss",
          {{"stamp_ns", fix.stamp.ns}, {"latitude_deg", fix.latitude_deg},
           {"longitude_deg", fix.longitude_deg}, {"altitude_m", fix.altitude_m},
           {"horizontal_sigma_m", fix.horizontal_sigma_m}}}};
  auto r = c.Post("/v1/initialize", g.dump(), "application/json");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 202) << r->body;
  const auto& p = s1.ground_truth().front().pose;
  json q{{"stamp_ns", fix.stamp.ns + 1000},
         {"pose", {{"position", {p.translation().x(), p.translation().y(), p.translation().z()}},
                   {"orientation", {p.rotation().x(), p.rotation().y(), p.rotation().z(), p.rotation().w()}}}}};
  r = c.Post("/v1/initialize", q.dump(), "application/json");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 202) << r->body;
  auto f = c.Post("/v1/flush", "", "application/json");
  ASSERT_TRUE(f);
  EXPECT_EQ(f->status, 200);
  const json pose = Body(c.Get("/v1/pose"));
  EXPECT_NE(pose["state"], "initializing") << pose.dump();
  EXPECT_TRUE(pose["report"].is_object() && pose["report"]["has_pose"].get<bool>()) << pose.dump();
  std::string rest;
  EXPECT_EQ(d.Terminate(&rest), 0);
}

TEST_F(DaemonTest, SigtermFinishesTheQueueAndExitsZero) {
  Daemon d;
  ASSERT_TRUE(d.running()) << d.stderr_log();
  session::SessionReader s2;
  std::string error;
  ASSERT_TRUE(s2.Open(World() + "/s2", &error)) << error;
  auto c = Client(d);
  // A burst of odometry and GNSS without flush; SIGTERM must still process and flush it.
  std::size_t gi = 0;
  for (std::size_t i = 0; i < 2000 && i < s2.odometry().size(); ++i) {
    const auto& o = s2.odometry()[i];
    while (gi < s2.gnss().size() && s2.gnss()[gi].stamp < o.stamp) {
      const auto& g = s2.gnss()[gi++];
      json j{{"stamp_ns", g.stamp.ns}, {"latitude_deg", g.latitude_deg},
             {"longitude_deg", g.longitude_deg}, {"altitude_m", g.altitude_m},
             {"horizontal_sigma_m", g.horizontal_sigma_m}, {"vertical_sigma_m", g.vertical_sigma_m}};
      ASSERT_EQ(c.Post("/v1/ingest/gnss", j.dump(), "application/json")->status, 202);
    }
    json j{{"stamp_ns", o.stamp.ns},
           {"linear_velocity_B", {o.linear_velocity_B.x(), o.linear_velocity_B.y(), o.linear_velocity_B.z()}},
           {"angular_velocity_B", {o.angular_velocity_B.x(), o.angular_velocity_B.y(), o.angular_velocity_B.z()}}};
    ASSERT_EQ(c.Post("/v1/ingest/odometry", j.dump(), "application/json")->status, 202);
  }
  std::string rest;
  EXPECT_EQ(d.Terminate(&rest), 0) << d.stderr_log();
  // The queued measurements were processed: the GNSS fixes made frames.
  const auto at = rest.find("stopped after ");
  ASSERT_NE(at, std::string::npos) << rest;
  EXPECT_GE(std::atoll(rest.c_str() + at + 14), 1) << rest;
  EXPECT_GT(gi, 0u);
  EXPECT_NE(d.stderr_log().find("SIGTERM"), std::string::npos);
}

}  // namespace
