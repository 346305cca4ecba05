// The daemon's estimate is a function of the measurement stream only: the daemon's service
// (worker thread, ingest queue, tile cache) fed the first minute of a simulated session through
// the wire format gives bit for bit the poses of the replay loop (`server::RunReplay`'s: the
// Localizer on the caller's thread, prefetching after every pose) -- at full speed, with a
// one-slot queue, with jittered arrivals from two producer threads that deliver the streams in a
// different order, and with threads that churn the heap and the CPU meanwhile.
//
// Why exact and not "close": both sides run the same code on the same numbers in the same order,
// so any difference is a bug. The one found this way: Ceres' enable_fast_removal made the order
// of the residual blocks depend on heap addresses (server/src/pose_graph.cpp).

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "mozard/core/session.h"
#include "mozard/mapdb/tile_cache.h"
#include "mozard/server/localizer.h"
#include "service.h"
#include "wire.h"

namespace {

namespace fs = std::filesystem;
using namespace mozard;

constexpr double kSeconds = 60.0;  ///< sensor time used from the session

std::string World() {
  const char* w = std::getenv("MOZARD_DAEMON_WORLD");
  return w ? w : "";
}

struct StampedResult {
  Stamp stamp;
  Pose T_MB;
};

/// The session's odometry, GNSS and curbs of the first kSeconds in replay's order (stamp, then
/// odometry < gnss < curbs), each passed through the daemon's wire format as `mozard feed` does.
std::vector<server::SensorData> WireStream(std::string* error) {
  session::SessionReader s;
  std::vector<server::SensorData> out;
  if (!s.Open(World() + "/s2", error)) return out;
  struct Item {
    Stamp stamp;
    int kind;
    std::size_t index;
  };
  std::vector<Item> items;
  for (std::size_t i = 0; i < s.odometry().size(); ++i) items.push_back({s.odometry()[i].stamp, 0, i});
  for (std::size_t i = 0; i < s.gnss().size(); ++i) items.push_back({s.gnss()[i].stamp, 1, i});
  for (std::size_t i = 0; i < s.curb_stamps().size(); ++i) items.push_back({s.curb_stamps()[i], 2, i});
  std::stable_sort(items.begin(), items.end(), [](const Item& a, const Item& b) {
    return a.stamp != b.stamp ? a.stamp < b.stamp : a.kind < b.kind;
  });
  if (items.empty()) return out;
  const Stamp end = items.front().stamp + Duration::FromSeconds(kSeconds);
  for (const Item& e : items) {
    if (end < e.stamp) break;
    if (e.kind == 0) {
      WheelOdometry m;
      const auto j = nlohmann::json::parse(daemon::EncodeOdometry(s.odometry()[e.index]).dump());
      if (!daemon::DecodeOdometry(j, &m, error)) return {};
      out.push_back(server::SensorData::From(m));
    } else if (e.kind == 1) {
      GnssFix m;
      const auto j = nlohmann::json::parse(daemon::EncodeGnss(s.gnss()[e.index]).dump());
      if (!daemon::DecodeGnss(j, &m, error)) return {};
      out.push_back(server::SensorData::From(m));
    } else {
      CurbObservation read, m;
      if (!s.ReadCurbs(e.stamp, &read, error)) return {};
      if (!daemon::DecodeCurbsBinary(daemon::EncodeCurbsBinary(read), &m, error)) return {};
      m.stamp = e.stamp;
      out.push_back(server::SensorData::From(std::move(m)));
    }
  }
  return out;
}

/// What `mozard replay` computes on the stream: the Localizer on this thread, the tile cache
/// without its background thread, prefetching after every pose.
std::vector<StampedResult> Replay(const std::vector<server::SensorData>& stream,
                                  std::string* error) {
  std::vector<StampedResult> poses;
  mapdb::TileCache map;
  mapdb::TileCacheOptions cache;
  cache.background_thread = false;
  if (!map.Open(World() + "/map.mzmap", cache, error)) return poses;
  server::LocalizerConfig config;
  if (!server::LoadLocalizerConfig(std::string(DAEMON_TEST_DIR) + "/localizer.yaml", {}, &config,
                                   error)) {
    return poses;
  }
  auto localizer = server::Localizer::Create(config, map, error);
  session::SessionReader s;
  if (!localizer || !s.Open(World() + "/s2", error) || !localizer->SetRig(s.info().rig, error)) {
    return poses;
  }
  auto handle = [&](const std::vector<server::FrameReport>& reports) {
    for (const auto& r : reports) {
      if (!r.has_pose) continue;
      if (!poses.empty() && poses.back().stamp == r.stamp) poses.pop_back();
      poses.push_back({r.stamp, r.T_MB.pose});
      const auto& t = r.T_MB.pose.translation();
      map.UpdateVehicle(t.x(), t.y(), r.T_MB.pose.yaw(), 0.0);
    }
  };
  for (const auto& d : stream) handle(localizer->Add(d));
  handle(localizer->Flush());
  return poses;
}

std::unique_ptr<daemon::LocalizationService> MakeService(const std::string& extra,
                                                         std::string* error) {
  const fs::path dir = fs::temp_directory_path() / ("mozardd_det_" + std::to_string(getpid()));
  fs::create_directories(dir);
  const fs::path yaml = dir / "mozardd.yaml";
  std::ofstream(yaml) << "daemon:\n"
                      << "  map: " << World() << "/map.mzmap\n"
                      << "  localizer: " << DAEMON_TEST_DIR << "/localizer.yaml\n"
                      << "  rig: " << World() << "/s2/session.yaml\n"
                      << extra;
  daemon::DaemonConfig config;
  const bool ok = daemon::LoadDaemonConfig(yaml.string(), &config, error);
  fs::remove_all(dir);
  if (!ok) return nullptr;
  return daemon::LocalizationService::Create(config, error);
}

std::vector<StampedResult> TrajectoryOf(daemon::LocalizationService& service) {
  std::vector<StampedResult> out;
  for (const auto& p : service.Trajectory()) out.push_back({p.stamp, p.T_MB});
  return out;
}

/// Bitwise comparison of the poses; the first difference is reported.
void ExpectIdentical(const std::vector<StampedResult>& expected,
                     const std::vector<StampedResult>& actual, const char* what) {
  ASSERT_EQ(expected.size(), actual.size()) << what;
  for (std::size_t i = 0; i < expected.size(); ++i) {
    ASSERT_EQ(expected[i].stamp, actual[i].stamp) << what << ": pose " << i;
    const Eigen::Vector3d& a = expected[i].T_MB.translation();
    const Eigen::Vector3d& b = actual[i].T_MB.translation();
    const Eigen::Vector4d qa = expected[i].T_MB.rotation().coeffs();
    const Eigen::Vector4d qb = actual[i].T_MB.rotation().coeffs();
    ASSERT_TRUE(std::memcmp(a.data(), b.data(), sizeof(double) * 3) == 0 &&
                std::memcmp(qa.data(), qb.data(), sizeof(double) * 4) == 0)
        << what << ": pose " << i << " at " << ToString(expected[i].stamp) << " differs by "
        << (a - b).norm() << " m (replay " << a.transpose() << ", daemon " << b.transpose()
        << ")";
  }
}

/// Threads that keep the CPU busy and churn the heap (allocations of random sizes kept for a
/// while), so the worker's allocations land elsewhere than in the replay run.
class Disturbance {
 public:
  explicit Disturbance(int threads) {
    for (int t = 0; t < threads; ++t) {
      threads_.emplace_back([this, t] {
        std::mt19937 rng(1234 + t);
        std::vector<std::unique_ptr<char[]>> kept(97);
        std::size_t k = 0;
        volatile double sink = 0;
        while (!stop_.load()) {
          const std::size_t n = 8 + rng() % 2000;
          kept[k++ % kept.size()].reset(new char[n]);
          for (int i = 0; i < 2000; ++i) sink = sink + i * 1e-9;
        }
      });
    }
  }
  ~Disturbance() {
    stop_ = true;
    for (auto& t : threads_) t.join();
  }

 private:
  std::atomic<bool> stop_{false};
  std::vector<std::thread> threads_;
};

class DaemonDeterminismTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (World().empty() || !fs::exists(World() + "/map.mzmap")) return;
    std::string error;
    stream_ = new std::vector<server::SensorData>(WireStream(&error));
    ASSERT_FALSE(stream_->empty()) << error;
    replay_ = new std::vector<StampedResult>(Replay(*stream_, &error));
    ASSERT_GT(replay_->size(), 100u) << error;
  }
  static void TearDownTestSuite() {
    delete stream_;
    delete replay_;
    stream_ = nullptr;
    replay_ = nullptr;
  }
  void SetUp() override {
    if (World().empty() || !fs::exists(World() + "/map.mzmap")) {
      GTEST_SKIP() << "MOZARD_DAEMON_WORLD not prepared (run the daemon_world ctest fixture)";
    }
    ASSERT_TRUE(stream_ && replay_);
  }
  static std::vector<server::SensorData>* stream_;
  static std::vector<StampedResult>* replay_;
};
std::vector<server::SensorData>* DaemonDeterminismTest::stream_ = nullptr;
std::vector<StampedResult>* DaemonDeterminismTest::replay_ = nullptr;

TEST_F(DaemonDeterminismTest, ReplayItselfIsRepeatable) {
  std::string error;
  Disturbance disturb(1);
  ExpectIdentical(*replay_, Replay(*stream_, &error), "replay twice");
}

TEST_F(DaemonDeterminismTest, ServiceAtFullSpeedEqualsReplay) {
  std::string error;
  auto service = MakeService("", &error);
  ASSERT_TRUE(service) << error;
  for (const auto& d : *stream_) ASSERT_TRUE(service->Ingest(d).ok());
  std::int64_t frames = 0;
  ASSERT_TRUE(service->Flush(&frames).ok());
  ExpectIdentical(*replay_, TrajectoryOf(*service), "full speed");
  EXPECT_EQ(service->summary().collator.late, 0);
}

TEST_F(DaemonDeterminismTest, ServiceUnderJitterReorderingAndLoadEqualsReplay) {
  // A one-slot queue (every Ingest waits for the worker), two producers -- odometry on one
  // thread, GNSS and curbs on the other -- that sleep at random and may run up to 0.1 s of
  // sensor time apart (inside the collator's 0.2 s window, so the arrival order across streams
  // differs from replay's), and two threads loading the CPU and the heap.
  std::string error;
  auto service = MakeService("  ingest_queue: 1\n", &error);
  ASSERT_TRUE(service) << error;
  Disturbance disturb(2);
  std::vector<const server::SensorData*> odometry, others;
  for (const auto& d : *stream_) {
    (d.type == plugin::MeasurementType::kWheelOdometry ? odometry : others).push_back(&d);
  }
  std::atomic<std::int64_t> progress[2] = {{0}, {0}};  // stamp each producer will send next
  std::atomic<int> refused{0};
  const std::int64_t lead = Duration::FromSeconds(0.1).ns;
  auto produce = [&](int me, const std::vector<const server::SensorData*>& items, int seed) {
    std::mt19937 rng(seed);
    for (const server::SensorData* d : items) {
      progress[me] = d->stamp.ns;
      // Stay within `lead` of the other producer (it may be done: INT64_MAX).
      while (d->stamp.ns - progress[1 - me].load() > lead) std::this_thread::yield();
      if (rng() % 8 == 0) std::this_thread::sleep_for(std::chrono::microseconds(rng() % 300));
      if (!service->Ingest(*d).ok()) ++refused;
    }
    progress[me] = std::numeric_limits<std::int64_t>::max();
  };
  std::thread a(produce, 0, std::cref(odometry), 1);
  std::thread b(produce, 1, std::cref(others), 2);
  a.join();
  b.join();
  EXPECT_EQ(refused.load(), 0);
  std::int64_t frames = 0;
  ASSERT_TRUE(service->Flush(&frames).ok());
  EXPECT_EQ(service->summary().collator.late, 0);
  ExpectIdentical(*replay_, TrajectoryOf(*service), "jitter, reordering and load");
}

}  // namespace
