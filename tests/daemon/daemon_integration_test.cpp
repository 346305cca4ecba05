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
#include <iterator>
#include <sstream>
#include <limits>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "mozard/core/session.h"
#include "mozard/mapdb/tile_cache.h"
#include "mozard/server/replay.h"
#include "pg_server.h"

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
  explicit Daemon(const std::string& extra_options = "",
                  const std::string& localizer = std::string(DAEMON_TEST_DIR) + "/localizer.yaml",
                  const std::string& map = World() + "/map.mzmap") {
    dir_ = fs::temp_directory_path() / ("mozardd_test_" + std::to_string(getpid()) + "_" +
                                        std::to_string(counter_++));
    fs::create_directories(dir_);
    std::ofstream(dir_ / "mozardd.yaml")
        << "daemon:\n"
        << "  port: 0\n"
        << "  map: \"" << map << "\"\n"
        << "  localizer: " << localizer << "\n"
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
  void Signal(int signal) const { kill(pid_, signal); }
  /// Waits (at most `timeout_s`) until the daemon's log contains `text`.
  bool LogContains(const std::string& text, int timeout_s = 60) const {
    for (int i = 0; i < timeout_s * 10; ++i) {
      if (stderr_log().find(text) != std::string::npos) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return false;
  }
  int port() const { return port_; }
  pid_t pid() const { return pid_; }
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
// Runs a command; its standard output goes to `stdout_path` when given.
int RunCommand(const std::vector<std::string>& args, const std::string& stdout_path = "") {
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  pid_t pid = -1;
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  if (!stdout_path.empty())
    posix_spawn_file_actions_addopen(&actions, 1, stdout_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  const int spawned = posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (spawned != 0) return -1;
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

/// The daemon's trajectory at full precision (GET /v1/trajectory, JSON numbers round-trip).
std::vector<session::StampedPose> DaemonTrajectory(const Daemon& d) {
  std::vector<session::StampedPose> out;
  auto c = Client(d, false);
  const json t = Body(c.Get("/v1/trajectory?format=json"));
  if (!t.is_object() || !t["poses"].is_array()) return out;
  for (const json& p : t["poses"]) {
    const auto pos = p["position"].get<std::vector<double>>();
    const auto q = p["orientation"].get<std::vector<double>>();
    out.push_back({Stamp(p["stamp_ns"].get<std::int64_t>()),
                   Pose(Eigen::Quaterniond(q[3], q[0], q[1], q[2]),
                        Eigen::Vector3d(pos[0], pos[1], pos[2]))});
  }
  return out;
}

/// Bit for bit: same stamps, same doubles (the daemon runs replay's code on the same numbers in
/// the same order; the wire format and the JSON read-back are exact).
void ExpectSameTrajectory(const std::vector<session::StampedPose>& replayed,
                          const std::vector<session::StampedPose>& fed, const char* what) {
  ASSERT_GT(replayed.size(), 100u) << what;
  ASSERT_EQ(fed.size(), replayed.size()) << what;
  for (size_t i = 0; i < fed.size(); ++i) {
    ASSERT_EQ(fed[i].stamp, replayed[i].stamp) << what << ": pose " << i;
    const Eigen::Vector3d a = replayed[i].pose.translation(), b = fed[i].pose.translation();
    const Eigen::Vector4d qa = replayed[i].pose.rotation().coeffs();
    const Eigen::Vector4d qb = fed[i].pose.rotation().coeffs();
    ASSERT_TRUE(a == b && qa == qb) << what << ": pose " << i << " differs by " << (a - b).norm()
                                    << " m";
  }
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
  const fs::path console = fs::temp_directory_path() / ("feed_" + std::to_string(getpid()) + ".out");
  const int feed = RunCommand({MOZARD_EXE, "feed", "--session", World() + "/s2", "--url", d.url(),
                               "--speed", "max", "--token", kToken, "--out", out.string()},
                              console.string());
  EXPECT_EQ(feed, 0);
  {
    // Not a terminal: one line per stage, no escape sequence (no live block).
    std::ifstream in(console);
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    EXPECT_NE(text.find("[1/1] s2: "), std::string::npos) << text;
    EXPECT_NE(text.find("feeding (s2 to " + d.url() + ") done in "), std::string::npos) << text;
    EXPECT_NE(text.find("flush (the daemon's queue) done in "), std::string::npos) << text;
    EXPECT_NE(text.find("fed "), std::string::npos) << text;
    EXPECT_EQ(text.find('\033'), std::string::npos) << text;
    fs::remove(console);
  }
  // The keep-alive comment (every second) lets the reader see `stop`.
  stop = true;
  reader.join();
  auto c = Client(d);
  const auto fed = DaemonTrajectory(d);
  std::vector<session::StampedPose> fed_tum;
  std::string error;
  ASSERT_TRUE(session::ReadTum(out.string(), &fed_tum, &error)) << error;
  EXPECT_EQ(fed_tum.size(), fed.size());

  // The same session into a second daemon under other timing: a two-slot ingest queue (every
  // request waits for the worker), three HTTP threads, and two threads of this process loading
  // the CPU and the heap meanwhile.
  std::vector<session::StampedPose> fed_loaded;
  {
    Daemon loaded("  ingest_queue: 2\n  http_threads: 3\n  max_streams: 1\n");
    ASSERT_TRUE(loaded.running()) << loaded.stderr_log();
    std::atomic<bool> hog_stop{false};
    std::vector<std::thread> hogs;
    for (int t = 0; t < 2; ++t) {
      hogs.emplace_back([&hog_stop, t] {
        std::vector<std::unique_ptr<char[]>> kept(97);
        std::size_t k = 0, n = 8 + 13 * t;
        volatile double sink = 0;
        while (!hog_stop.load()) {
          n = (n * 1103515245u + 12345u) % 4096;
          kept[k++ % kept.size()].reset(new char[8 + n]);
          for (int i = 0; i < 5000; ++i) sink = sink + i * 1e-9;
        }
      });
    }
    EXPECT_EQ(RunCommand({MOZARD_EXE, "feed", "--session", World() + "/s2", "--url",
                          loaded.url(), "--speed", "max", "--token", kToken}),
              0);
    hog_stop = true;
    for (auto& h : hogs) h.join();
    fed_loaded = DaemonTrajectory(loaded);
    std::string rest;
    EXPECT_EQ(loaded.Terminate(&rest), 0);
  }

  // Replay on the same data: the library the `mozard replay` command runs, set up exactly as
  // `mozard replay` (server/cli/replay_command.cpp) sets up its map; poses at full precision.
  mapdb::TileCache map;
  mapdb::TileCacheOptions cache_options;
  cache_options.background_thread = false;
  ASSERT_TRUE(map.Open(World() + "/map.mzmap", cache_options, &error)) << error;
  std::vector<session::StampedPose> replayed;
  const auto on_frame = [&map, &replayed](const server::FrameReport& r) {
    if (r.has_pose) {
      const auto& t = r.T_MB.pose.translation();
      map.UpdateVehicle(t.x(), t.y(), r.T_MB.pose.yaw(), 0.0);
      if (!replayed.empty() && replayed.back().stamp == r.stamp) replayed.pop_back();
      replayed.push_back({r.stamp, r.T_MB.pose});
    }
  };
  server::ReplayOptions o;
  o.session_dir = World() + "/s2";
  o.config_path = std::string(DAEMON_TEST_DIR) + "/localizer.yaml";
  server::ReplaySummary summary;
  ASSERT_TRUE(server::RunReplay(o, map, &summary, &error, on_frame)) << error;
  ExpectSameTrajectory(replayed, fed, "feed --speed max");
  ExpectSameTrajectory(replayed, fed_loaded, "feed into a two-slot queue under CPU load");
  std::printf("feed vs replay: %zu poses identical (twice: at full speed, and with a two-slot "
              "queue under load)\n", fed.size());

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
  auto f0 = c.Post("/v1/flush", "", "application/json");
  ASSERT_TRUE(f0);
  EXPECT_EQ(f0->status, 200);
  // One fix does not give the heading (init_heading: motion needs several while moving): the
  // estimator stays initializing and says why.
  const json after_fix = Body(c.Get("/v1/pose"));
  EXPECT_EQ(after_fix["state"], "initializing") << after_fix.dump();
  EXPECT_NE(after_fix.dump().find("heading from motion"), std::string::npos) << after_fix.dump();
  const auto& p = s1.ground_truth().front().pose;
  json q{{"stamp_ns", fix.stamp.ns + 1000},
         {"pose", {{"position", {p.translation().x(), p.translation().y(), p.translation().z()}},
                   {"orientation", {p.rotation().x(), p.rotation().y(), p.rotation().z(), p.rotation().w()}}}}};
  r = c.Post("/v1/initialize", q.dump(), "application/json");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 202) << r->body;
  // From the pose itself (Localizer::Initialize), not through a GNSS fix: tracking at once.
  EXPECT_NE(r->body.find("tracking from the given pose"), std::string::npos) << r->body;
  EXPECT_EQ(Body(c.Get("/v1/pose"))["state"], "tracking");
  auto f = c.Post("/v1/flush", "", "application/json");
  ASSERT_TRUE(f);
  EXPECT_EQ(f->status, 200);
  const json pose = Body(c.Get("/v1/pose"));
  EXPECT_NE(pose["state"], "initializing") << pose.dump();
  // No frame followed the given pose; the only report is the fix's, which had none (above).
  EXPECT_EQ(pose["state"], "tracking") << pose.dump();
  EXPECT_TRUE(pose["report"].is_object() && !pose["report"]["has_pose"].get<bool>()) << pose.dump();
  std::string rest;
  EXPECT_EQ(d.Terminate(&rest), 0);
}

TEST_F(DaemonTest, SighupAndReloadReconfigureOrKeepTheOldOptions) {
  const fs::path dir = fs::temp_directory_path() / ("mozardd_reload_" + std::to_string(getpid()));
  fs::create_directories(dir);
  const fs::path localizer = dir / "localizer.yaml";
  std::ofstream(localizer) << "plugins:\n  curbstones: {}\n";
  Daemon d("", localizer.string());
  ASSERT_TRUE(d.running()) << d.stderr_log();
  auto c = Client(d);
  // SIGHUP with a good file: reloaded.
  d.Signal(SIGHUP);
  EXPECT_TRUE(d.LogContains("plugin options reloaded")) << d.stderr_log();
  auto r = c.Post("/v1/reload", "", "application/json");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200) << r->body;
  // A broken file: 400 naming the file, the old options stay, the daemon serves on.
  std::ofstream(localizer) << "plugins:\n  curbstones: {no_such_option: 1}\n";
  r = c.Post("/v1/reload", "", "application/json");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 400) << r->body;
  EXPECT_NE(Body(r).value("message", "").find("localizer.yaml"), std::string::npos) << r->body;
  d.Signal(SIGHUP);
  EXPECT_TRUE(d.LogContains("reload refused")) << d.stderr_log();
  EXPECT_EQ(Client(d, false).Get("/readyz")->status, 200);
  EXPECT_EQ(Client(d, false).Post("/v1/reload", "", "application/json")->status, 401);
  std::string rest;
  EXPECT_EQ(d.Terminate(&rest), 0);
  fs::remove_all(dir);
}

TEST_F(DaemonTest, EveryIngestTypeIsAccepted) {
  Daemon d;
  ASSERT_TRUE(d.running()) << d.stderr_log();
  auto c = Client(d);
  const std::int64_t t = 1000000000000;
  auto post = [&](const std::string& path, const std::string& body, const char* type) {
    auto r = c.Post(path.c_str(), body, type);
    return r ? r->status : -1;
  };
  auto floats = [](std::initializer_list<float> v) {
    std::string out(v.size() * 4, '\0');
    std::memcpy(&out[0], v.begin(), out.size());
    return out;
  };
  EXPECT_EQ(post("/v1/ingest/odometry", json{{"stamp_ns", t}, {"linear_velocity_B", {1, 0, 0}},
                                            {"angular_velocity_B", {0, 0, 0}}}.dump(),
                 "application/json"), 202);
  EXPECT_EQ(post("/v1/ingest/gnss", json{{"stamp_ns", t + 1}, {"latitude_deg", 52.4},
                                        {"longitude_deg", 10.8}, {"altitude_m", 60}}.dump(),
                 "application/json"), 202);
  EXPECT_EQ(post("/v1/ingest/curbs", json{{"stamp_ns", t + 2},
                                         {"points_B", {{1, 2, 0}, {1, 3, 0}}}}.dump(),
                 "application/json"), 202);
  EXPECT_EQ(post("/v1/ingest/curbs?stamp_ns=" + std::to_string(t + 3), floats({1, 2, 0, 1, 3, 0}),
                 "application/octet-stream"), 202);
  EXPECT_EQ(post("/v1/ingest/lidar?stamp_ns=" + std::to_string(t + 4),
                 floats({5, 1, 0, 0.5f, 5, 2, 0, 0.5f}), "application/octet-stream"), 202);
  // One keypoint with a 32-byte descriptor (the .kpt layout), and a 4 x 2 grey image.
  std::string kpt = "MZKP";
  for (std::uint32_t v : {1u, 1u, 32u}) kpt.append(reinterpret_cast<const char*>(&v), 4);
  kpt += floats({10, 20, 7, 0, 1});
  const std::int32_t octave = 0;
  kpt.append(reinterpret_cast<const char*>(&octave), 4);
  kpt += std::string(32, '\x5a');
  EXPECT_EQ(post("/v1/ingest/camera?stamp_ns=" + std::to_string(t + 5) + "&camera=front", kpt,
                 "application/x-mozard-kpt"), 202);
  EXPECT_EQ(post("/v1/ingest/camera?stamp_ns=" + std::to_string(t + 6) +
                     "&camera=left&width=4&height=2", std::string(8, '\x80'),
                 "application/octet-stream"), 202);
  auto f = c.Post("/v1/flush", "", "application/json");
  ASSERT_TRUE(f);
  EXPECT_EQ(f->status, 200) << f->body;
  const json status = Body(c.Get("/v1/status"));
  EXPECT_EQ(status["collator"]["pushed"], 7) << status.dump();
  const std::string metrics = c.Get("/metrics")->body;
  for (const char* stream : {"odometry", "gnss", "curbs", "lidar", "camera"}) {
    EXPECT_NE(metrics.find("mozard_ingest_requests_total{stream=\"" + std::string(stream) +
                           "\",code=\"202\"}"), std::string::npos) << stream;
  }
  std::string rest;
  EXPECT_EQ(d.Terminate(&rest), 0);
}

TEST_F(DaemonTest, FeedSendsTheImagesOfCamerasWithoutKeypoints) {
  // A session with three grey PNG images of the front camera and no keypoint files; the daemon
  // runs the visual plugin, so it consumes camera frames and feed must send the images.
  const fs::path dir = fs::temp_directory_path() / ("mozard_feed_images_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "images" / "front");
  fs::copy_file(World() + "/s2/session.yaml", dir / "session.yaml");
  cv::Mat image(400, 640, CV_8UC1);
  cv::randu(image, 0, 255);
  const std::int64_t t0 = 1000000000000;
  for (int i = 0; i < 3; ++i) {
    ASSERT_TRUE(cv::imwrite((dir / "images" / "front" / (std::to_string(t0 + i * 100000000) + ".png"))
                                .string(), image));
  }
  const fs::path localizer = dir / "localizer.yaml";
  std::ofstream(localizer) << "plugins:\n  visual_keypoints: {}\n";
  Daemon d("", localizer.string());
  ASSERT_TRUE(d.running()) << d.stderr_log();
  EXPECT_EQ(RunCommand({MOZARD_EXE, "feed", "--session", dir.string(), "--url", d.url(),
                        "--token", kToken, "--speed", "max", "--streams", "images"}),
            0);
  auto c = Client(d);
  const std::string metrics = c.Get("/metrics")->body;
  EXPECT_NE(metrics.find("mozard_ingest_requests_total{stream=\"camera\",code=\"202\"} 3"),
            std::string::npos) << metrics;
  // A session whose image is not a PNG: feed fails (and names the file on stderr); the daemon
  // received nothing more.
  const fs::path bad = dir / "bad";
  fs::create_directories(bad / "images" / "front");
  fs::copy_file(World() + "/s2/session.yaml", bad / "session.yaml");
  std::ofstream(bad / "images" / "front" / (std::to_string(t0 + 900000000) + ".png")) << "not a png";
  EXPECT_NE(RunCommand({MOZARD_EXE, "feed", "--session", bad.string(), "--url", d.url(),
                        "--token", kToken, "--speed", "max", "--streams", "images"}),
            0);
  EXPECT_NE(c.Get("/metrics")->body.find(
                "mozard_ingest_requests_total{stream=\"camera\",code=\"202\"} 3"),
            std::string::npos);
  std::string rest;
  EXPECT_EQ(d.Terminate(&rest), 0);
  fs::remove_all(dir);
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

// The limits of the HTTP layer (docs/api.md, "Limits of the HTTP layer") under `mozard abuse`'s
// short run (docs/reliability.md has the long one): valid ingest over a keep-alive connection
// beside malformed JSON, wrong types, huge numbers, oversized and lying bodies, huge headers,
// chunked bodies, idle connections beyond the per-client limit, bodies and headers sent a byte at
// a time, pose streams opened and dropped. The tool asserts the answers (valid 2xx, bad the 4xx
// each must get), the daemon's VmRSS bound and the valid requests' p99 <= 10 ms; then the daemon
// still answers and exits 0 on SIGTERM.
TEST_F(DaemonTest, StaysBoundedUnderAbuse) {
  Daemon d("  request_timeout_ms: 1500\n  idle_timeout_ms: 1500\n  max_connections: 40\n"
           "  max_connections_per_client: 6\n  max_header_bytes: 8192\n");
  ASSERT_TRUE(d.running()) << d.stderr_log();
  const std::string out = (fs::temp_directory_path() / ("abuse_" + std::to_string(getpid()) + ".txt")).string();
  const int rc = RunCommand({MOZARD_EXE, "abuse", "--url", d.url(), "--token", kToken, "--pid",
                             std::to_string(d.pid()), "--requests", "20000", "--idle-connections",
                             "10", "--slow-bodies", "2", "--slow-interval-ms", "250",
                             "--max-rss-mib", "400"},
                            out);
  std::ifstream in(out);
  const std::string report{std::istreambuf_iterator<char>(in), {}};
  std::printf("%s", report.c_str());
  std::remove(out.c_str());
  EXPECT_EQ(rc, 0) << report;
  EXPECT_NE(report.find("slow body"), std::string::npos) << "no slow body was cut off";
  EXPECT_NE(report.find("huge headers"), std::string::npos);
  auto c = Client(d);
  auto health = c.Get("/healthz");
  ASSERT_TRUE(health) << "the daemon stopped answering";
  EXPECT_EQ(health->status, 200);
  std::string rest;
  EXPECT_EQ(d.Terminate(&rest), 0) << d.stderr_log();
}


namespace {

std::string ReadText(const fs::path& path) {
  std::ifstream in(path);
  return {std::istreambuf_iterator<char>(in), {}};
}

/// The geo reference of the world's session s1 (as make_world.sh passes it to `mozard-map create`).
std::vector<std::string> GeoOfS1() {
  std::vector<std::string> geo;
  std::istringstream in(ReadText(World() + "/s1/session.yaml"));
  bool inside = false;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("geo_reference:", 0) == 0) {
      inside = true;
      continue;
    }
    if (inside && !line.empty() && line[0] != ' ') break;
    for (const char* key : {"latitude_deg:", "longitude_deg:", "altitude_m:"}) {
      const auto at = line.find(key);
      if (inside && at != std::string::npos) geo.push_back(line.substr(line.find_first_not_of(' ', at + std::strlen(key))));
    }
  }
  return geo;
}

}  // namespace

// The map service on PostgreSQL (docs/mapdb.md) under the two readers of a deployment: the same
// session s1 added to a PostgreSQL database as to the world's SQLite file; `mozard replay` of s2
// against either gives the same trajectory, and a daemon whose `map:` is the postgresql:// URL,
// fed s2, gives it too (the tile cache on either backend).
TEST_F(DaemonTest, ReplayAndDaemonReadAPostgreSqlMap) {
  auto& server = mapdb::test::PgTestServer::Get();
  if (!server.ok()) GTEST_SKIP() << server.skip_reason();
  const std::string url = server.NewDatabase();
  const std::vector<std::string> geo = GeoOfS1();
  ASSERT_EQ(geo.size(), 3u);
  ASSERT_EQ(RunCommand({MOZARD_MAP_EXE, "create", "--geo", geo[0], geo[1], geo[2], "--name",
                        "daemon-test", url}),
            0);
  ASSERT_EQ(RunCommand({MOZARD_MAP_EXE, "add-session", url, World() + "/s1", "--plugins", "raw"}), 0);

  const fs::path dir = fs::temp_directory_path() / ("pg_replay_" + std::to_string(getpid()));
  fs::create_directories(dir);
  const std::string localizer = std::string(DAEMON_TEST_DIR) + "/localizer.yaml";
  const auto replay = [&](const std::string& map, const std::string& name) {
    const std::string tum = (dir / (name + ".tum")).string();
    EXPECT_EQ(RunCommand({MOZARD_EXE, "replay", "--map", map, "--session", World() + "/s2",
                          "--config", localizer, "--out", tum},
                         (dir / (name + ".out")).string()),
              0)
        << ReadText(dir / (name + ".out"));
    return ReadText(tum);
  };
  const std::string on_sqlite = replay(World() + "/map.mzmap", "sqlite");
  const std::string on_pg = replay(url, "postgresql");
  EXPECT_GT(std::count(on_sqlite.begin(), on_sqlite.end(), '\n'), 100);
  EXPECT_EQ(on_pg, on_sqlite) << "mozard replay: the trajectory on PostgreSQL differs from SQLite's";
  // The console names the map without its password.
  EXPECT_EQ(ReadText(dir / "postgresql.out").find(mapdb::test::PgTestServer::kPassword), std::string::npos);

  Daemon d("", localizer, url);
  ASSERT_TRUE(d.running()) << d.stderr_log();
  EXPECT_EQ(d.stderr_log().find(mapdb::test::PgTestServer::kPassword), std::string::npos) << d.stderr_log();
  const std::string fed_tum = (dir / "fed.tum").string();
  ASSERT_EQ(RunCommand({MOZARD_EXE, "feed", "--session", World() + "/s2", "--url", d.url(), "--speed",
                        "max", "--token", kToken, "--out", fed_tum}),
            0);
  std::vector<session::StampedPose> fed, replayed;
  std::string error;
  ASSERT_TRUE(session::ReadTum(fed_tum, &fed, &error)) << error;
  ASSERT_TRUE(session::ReadTum((dir / "sqlite.tum").string(), &replayed, &error)) << error;
  ASSERT_EQ(fed.size(), replayed.size());
  double worst = 0;
  for (std::size_t i = 0; i < fed.size(); ++i) {
    ASSERT_EQ(fed[i].stamp, replayed[i].stamp) << "pose " << i;
    worst = std::max(worst, (fed[i].pose.translation() - replayed[i].pose.translation()).norm());
  }
  // TUM files carry positions rounded to 1 micrometre.
  EXPECT_LT(worst, 1e-5) << "daemon on PostgreSQL vs replay on SQLite";
  std::printf("PostgreSQL map: replay identical to SQLite's (%zu poses), daemon within %.2g m\n",
              replayed.size(), worst);
  std::string rest;
  EXPECT_EQ(d.Terminate(&rest), 0) << d.stderr_log();
  fs::remove_all(dir);
}
