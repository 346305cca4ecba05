/// `mozard feed`: streams a recorded session into a running mozardd over its HTTP API, in stamp
/// order (odometry first at equal stamps, like the collator), in real time or as fast as the
/// daemon takes it; then flushes the daemon and reads its trajectory back.

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <fstream>
#include <map>
#include <memory>
#include <set>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "mozard/core/command.h"
#include "mozard/core/progress.h"
#include "mozard/core/session.h"
#include "wire.h"

// Last, and without its DNS macros: <arpa/nameser_compat.h> (pulled in by httplib) defines T_MB.
#include <httplib.h>
#undef T_MB

namespace mozard::daemon {
namespace {

struct FeedArgs {
  std::string session;
  std::string url = "http://127.0.0.1:8750";
  std::string speed = "1.0";
  std::string token;
  std::string out;
  double time_offset_s = 0.0;  ///< added to every stamp sent (a second lap of the same session)
  double duration_s = 0.0;     ///< only the first this many seconds of the session (0: all)
  std::vector<std::string> streams = {"odometry", "gnss", "curbs", "lidar", "keypoints", "images"};
};

/// One measurement to send, by reference into the session.
struct Event {
  Stamp stamp;
  int order = 0;  ///< odometry 0, then gnss, curbs, lidar, camera frames
  std::size_t index = 0;
  std::string camera;
  bool image = false;  ///< a camera frame from images/<camera>/ (grey PNG), not keypoints
};

class Feeder {
 public:
  Feeder(const FeedArgs& args, const session::SessionReader& reader)
      : args_(args), reader_(reader), client_(args.url) {
    client_.set_keep_alive(true);
    client_.set_tcp_nodelay(true);
    client_.set_read_timeout(60, 0);
    client_.set_write_timeout(60, 0);
    client_.set_connection_timeout(5, 0);
    if (!args.token.empty()) client_.set_bearer_token_auth(args.token.c_str());
  }

  /// Sends one request, retrying while the daemon answers 503 (queue full). False on a
  /// transport error; `status` is the final HTTP status.
  bool Post(const std::string& path, const std::string& body, const char* type, int* status,
            std::string* response) {
    for (int attempt = 0;; ++attempt) {
      auto res = client_.Post(path.c_str(), body, type);
      if (!res) {
        *response = "no response from " + args_.url + " (" + httplib::to_string(res.error()) + ")";
        return false;
      }
      *status = res->status;
      *response = res->body;
      if (res->status != 503 || attempt >= 50) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  }

  int Send(const Event& e, std::string* what) {
    std::string path, body, message;
    const char* type = "application/json";
    std::string error;
    const Duration offset = Duration::FromSeconds(args_.time_offset_s);
    const Stamp stamp = e.stamp + offset;
    switch (e.order) {
      case 0: {
        WheelOdometry m = reader_.odometry()[e.index];
        m.stamp = m.stamp + offset;
        path = "/v1/ingest/odometry";
        body = EncodeOdometry(m).dump();
        break;
      }
      case 1: {
        GnssFix m = reader_.gnss()[e.index];
        m.stamp = m.stamp + offset;
        path = "/v1/ingest/gnss";
        body = EncodeGnss(m).dump();
        break;
      }
      case 2: {
        CurbObservation obs;
        if (!reader_.ReadCurbs(e.stamp, &obs, &error)) return *what = error, -1;
        path = "/v1/ingest/curbs?stamp_ns=" + ToString(stamp);
        body = EncodeCurbsBinary(obs);
        type = kOctetStream;
        break;
      }
      case 3: {
        LidarScan scan;
        if (!reader_.ReadLidar(e.stamp, &scan, &error)) return *what = error, -1;
        path = "/v1/ingest/lidar?stamp_ns=" + ToString(stamp);
        body = EncodeLidarBinary(scan);
        type = kOctetStream;
        break;
      }
      default: {
        if (e.image) {
          const std::string file = reader_.ImagePath(e.camera, e.stamp);
          const cv::Mat image = cv::imread(file, cv::IMREAD_GRAYSCALE);
          if (image.empty()) return *what = file + ": cannot read the image (not a PNG)", -1;
          body.resize(static_cast<std::size_t>(image.cols) * static_cast<std::size_t>(image.rows));
          for (int r = 0; r < image.rows; ++r) {
            std::copy(image.ptr<char>(r), image.ptr<char>(r) + image.cols,
                      body.begin() + static_cast<std::ptrdiff_t>(r) * image.cols);
          }
          path = "/v1/ingest/camera?stamp_ns=" + ToString(stamp) + "&camera=" +
                 httplib::detail::encode_query_param(e.camera) +
                 "&width=" + std::to_string(image.cols) + "&height=" + std::to_string(image.rows);
          type = kOctetStream;
          break;
        }
        CameraFrame frame;
        if (!reader_.ReadKeypoints(e.camera, e.stamp, &frame, &error)) return *what = error, -1;
        path = "/v1/ingest/camera?stamp_ns=" + ToString(stamp) + "&camera=" +
               httplib::detail::encode_query_param(e.camera);
        body = EncodeKeypoints(frame);
        type = kKeypointsType;
        break;
      }
    }
    int status = 0;
    if (!Post(path, body, type, &status, &message)) return *what = message, -1;
    if (status != 202) *what = path + ": HTTP " + std::to_string(status) + ": " + message;
    return status;
  }

  httplib::Client& client() { return client_; }

 private:
  const FeedArgs& args_;
  const session::SessionReader& reader_;
  httplib::Client client_;
};

int RunFeed(const FeedArgs& args) {
  double speed = 0.0;  // 0: as fast as possible
  if (args.speed != "max") {
    char* end = nullptr;
    speed = std::strtod(args.speed.c_str(), &end);
    if (end != args.speed.c_str() + args.speed.size() || !(speed > 0.0) || speed > 1e6) {
      std::fprintf(stderr, "mozard feed: --speed: a positive factor or 'max', got '%s'\n",
                   args.speed.c_str());
      return cli::kExitUsage;
    }
  }
  if (!(args.duration_s >= 0.0 && args.duration_s <= 1e7)) {
    std::fprintf(stderr, "mozard feed: --duration: seconds >= 0 (0: the whole session), got %g\n",
                 args.duration_s);
    return cli::kExitUsage;
  }
  if (!(args.time_offset_s >= 0.0 && args.time_offset_s <= 1e6)) {
    std::fprintf(stderr, "mozard feed: --time-offset: seconds in [0, 1e6], got %g\n",
                 args.time_offset_s);
    return cli::kExitUsage;
  }
  const std::set<std::string> streams(args.streams.begin(), args.streams.end());
  for (const auto& s : streams) {
    if (!std::set<std::string>{"odometry", "gnss", "curbs", "lidar", "keypoints", "images"}.count(s)) {
      std::fprintf(stderr, "mozard feed: --streams: unknown stream '%s'\n", s.c_str());
      return cli::kExitUsage;
    }
  }
  session::SessionReader reader;
  std::string error;
  if (!reader.Open(args.session, &error)) {
    std::fprintf(stderr, "mozard feed: %s\n", error.c_str());
    return cli::kExitBadInput;
  }

  Feeder feeder(args, reader);
  if (auto res = feeder.client().Get("/readyz"); !res || res->status != 200) {
    std::fprintf(stderr, "mozard feed: the daemon at %s is not ready%s\n", args.url.c_str(),
                 res ? (": " + res->body).c_str() : " (no response)");
    return cli::kExitFailed;
  }

  // Send only what the daemon's localizer consumes (as replay does).
  std::set<std::string> consumed;
  if (auto res = feeder.client().Get("/v1/status"); res && res->status == 200) {
    const auto status = nlohmann::json::parse(res->body, nullptr, false);
    if (status.is_object() && status.contains("consumes") && status["consumes"].is_array()) {
      for (const auto& t : status["consumes"]) {
        if (t.is_string()) consumed.insert(t.get<std::string>());
      }
    }
  }
  auto wanted = [&](const char* stream, const char* type) {
    return streams.count(stream) && consumed.count(type);
  };
  std::vector<Event> events;
  if (wanted("odometry", "wheel_odometry")) {
    for (size_t i = 0; i < reader.odometry().size(); ++i) events.push_back({reader.odometry()[i].stamp, 0, i, ""});
  }
  if (wanted("gnss", "gnss")) {
    for (size_t i = 0; i < reader.gnss().size(); ++i) events.push_back({reader.gnss()[i].stamp, 1, i, ""});
  }
  if (wanted("curbs", "curbs")) {
    for (Stamp s : reader.curb_stamps()) events.push_back({s, 2, 0, ""});
  }
  if (wanted("lidar", "lidar_scan")) {
    for (Stamp s : reader.lidar_stamps()) events.push_back({s, 3, 0, ""});
  }
  if (wanted("keypoints", "camera_frames")) {
    for (const auto& [camera, stamps] : reader.keypoint_stamps()) {
      for (Stamp s : stamps) events.push_back({s, 4, 0, camera});
    }
  }
  // Grey images of the cameras that have no keypoint files (keypoints win, as in replay); the
  // daemon's visual plugin extracts the features.
  if (wanted("images", "camera_frames")) {
    for (const auto& [camera, stamps] : reader.image_stamps()) {
      if (reader.keypoint_stamps().count(camera)) continue;
      for (Stamp s : stamps) events.push_back({s, 4, 0, camera, true});
    }
  }
  std::stable_sort(events.begin(), events.end(), [](const Event& a, const Event& b) {
    return std::tie(a.stamp.ns, a.order, a.camera) < std::tie(b.stamp.ns, b.order, b.camera);
  });
  if (args.duration_s > 0.0 && !events.empty()) {
    const Stamp end = events.front().stamp + Duration::FromSeconds(args.duration_s);
    events.erase(std::find_if(events.begin(), events.end(),
                              [&](const Event& e) { return e.stamp >= end; }),
                 events.end());
  }

  // On a terminal a live line with the share of the drive sent; otherwise one line per stage.
  cli::Progress progress(std::cout, cli::ConsoleProgressOptions("mozard feed", "sessions"));
  const std::string name = std::filesystem::path(args.session).filename().string();
  progress.SetTotal(1);
  progress.Stage("feeding", name + " to " + args.url);
  const int id = progress.Begin(name);
  const double span = events.empty() ? 0.0 : (events.back().stamp - events.front().stamp).ToSeconds();
  const auto wall0 = std::chrono::steady_clock::now();
  std::map<int, std::int64_t> rejected;  // by HTTP status
  std::int64_t sent = 0;
  for (const Event& e : events) {
    if (span > 0) progress.Advance(id, (e.stamp - events.front().stamp).ToSeconds() / span);
    if (speed > 0.0) {
      const double dt = (e.stamp - events.front().stamp).ToSeconds() / speed;
      std::this_thread::sleep_until(wall0 + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                                std::chrono::duration<double>(dt)));
    }
    std::string what;
    const int status = feeder.Send(e, &what);
    if (status < 0) {
      progress.Close();
      std::fprintf(stderr, "mozard feed: %s\n", what.c_str());
      return what.find("no response") != std::string::npos ? cli::kExitFailed : cli::kExitBadInput;
    }
    ++sent;
    if (status != 202) {
      if (rejected[status]++ < 5) progress.Print("mozard feed: " + what);
      if (status == 401 || status == 403) {
        progress.Close();
        std::fprintf(stderr, "mozard feed: %s\n", what.c_str());
        return cli::kExitFailed;
      }
    }
  }
  std::int64_t rejected_total = 0;
  for (const auto& [code, n] : rejected) rejected_total += n;
  char line[200];
  std::snprintf(line, sizeof(line), "%s: %lld measurements sent (%lld rejected) of %.1f s of driving", name.c_str(),
                static_cast<long long>(sent), static_cast<long long>(rejected_total), span);
  progress.End(id, line);
  progress.Stage("flush", "the daemon's queue");
  int status = 0;
  std::string body;
  const bool flushed = feeder.Post("/v1/flush", "", "application/json", &status, &body) && status == 200;
  progress.Close();
  if (!flushed) {
    std::fprintf(stderr, "mozard feed: flush failed: %s\n", body.c_str());
    return cli::kExitFailed;
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  std::printf("fed %lld measurements (%lld rejected) of %.1f s of driving in %.2f s (%.1fx)\n",
              static_cast<long long>(sent), static_cast<long long>(rejected_total), span, wall,
              wall > 0 ? span / wall : 0.0);

  if (!args.out.empty()) {
    auto res = feeder.client().Get("/v1/trajectory?format=tum");
    if (!res || res->status != 200) {
      std::fprintf(stderr, "mozard feed: reading the trajectory failed\n");
      return cli::kExitFailed;
    }
    std::ofstream out(args.out);
    out << res->body;
    if (!out) {
      std::fprintf(stderr, "mozard feed: cannot write %s\n", args.out.c_str());
      return cli::kExitFailed;
    }
    std::printf("trajectory written to %s\n", args.out.c_str());
  }
  return rejected_total == 0 ? cli::kExitOk : cli::kExitFailed;
}

}  // namespace
}  // namespace mozard::daemon

MOZARD_COMMAND(feed, "Stream a recorded session into a running mozardd", [](CLI::App& app) {
  auto args = std::make_shared<mozard::daemon::FeedArgs>();
  app.add_option("--session", args->session, "Session directory")->required();
  app.add_option("--url", args->url, "Daemon URL (default http://127.0.0.1:8750)");
  app.add_option("--speed", args->speed, "Replay speed factor, or 'max' (default 1.0)");
  app.add_option("--token", args->token, "Bearer token (default: env MOZARD_TOKEN)");
  app.add_option("--out", args->out, "Write the daemon's trajectory (TUM) here after the feed");
  app.add_option("--time-offset", args->time_offset_s,
                 "Seconds added to every stamp (feed a session again as a second lap)");
  app.add_option("--duration", args->duration_s,
                 "Only the first this many seconds of the session (default 0: all of it)");
  app.add_option("--streams", args->streams,
                 "Streams to send (default: odometry gnss curbs lidar keypoints images)")
      ->delimiter(',');
  return [args]() {
    if (args->token.empty()) {
      if (const char* env = std::getenv("MOZARD_TOKEN")) args->token = env;
    }
    return mozard::daemon::RunFeed(*args);
  };
});
