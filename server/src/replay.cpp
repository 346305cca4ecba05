#include "mozard/server/replay.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <thread>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <spdlog/spdlog.h>

#include "mozard/core/session.h"

namespace mozard::server {
namespace {

using plugin::MeasurementType;
using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

/// One entry of the replay's timeline: which stream, which stamp, which item.
struct Event {
  Stamp stamp;
  int kind = 0;  ///< 0 odometry, 1 gnss, 2 curbs, 3 lidar, 4 keypoints, 5 image
  std::size_t index = 0;
  std::string camera;
  bool operator<(const Event& o) const {
    return stamp != o.stamp ? stamp < o.stamp : kind < o.kind;
  }
};

std::vector<Event> Timeline(const session::SessionReader& s, const Localizer& localizer,
                            const ReplayOptions& o) {
  std::vector<Event> events;
  for (std::size_t i = 0; i < s.odometry().size(); ++i) events.push_back({s.odometry()[i].stamp, 0, i, {}});
  for (std::size_t i = 0; i < s.gnss().size(); ++i) events.push_back({s.gnss()[i].stamp, 1, i, {}});
  if (localizer.Consumes(MeasurementType::kCurbs)) {
    for (std::size_t i = 0; i < s.curb_stamps().size(); ++i) events.push_back({s.curb_stamps()[i], 2, i, {}});
  }
  if (o.feed_lidar && localizer.Consumes(MeasurementType::kLidarScan)) {
    for (std::size_t i = 0; i < s.lidar_stamps().size(); ++i) events.push_back({s.lidar_stamps()[i], 3, i, {}});
  }
  if (localizer.Consumes(MeasurementType::kCameraFrames)) {
    for (const auto& [camera, stamps] : s.keypoint_stamps()) {
      for (std::size_t i = 0; i < stamps.size(); ++i) events.push_back({stamps[i], 4, i, camera});
    }
    if (o.feed_images) {
      for (const auto& [camera, stamps] : s.image_stamps()) {
        if (s.keypoint_stamps().count(camera)) continue;  // keypoints win
        for (std::size_t i = 0; i < stamps.size(); ++i) events.push_back({stamps[i], 5, i, camera});
      }
    }
  }
  std::stable_sort(events.begin(), events.end());
  return events;
}

bool Load(const session::SessionReader& s, const Event& e, SensorData* out, std::string* error) {
  switch (e.kind) {
    case 0: *out = SensorData::From(s.odometry()[e.index]); return true;
    case 1: *out = SensorData::From(s.gnss()[e.index]); return true;
    case 2: {
      CurbObservation obs;
      if (!s.ReadCurbs(e.stamp, &obs, error)) return false;
      obs.stamp = e.stamp;
      *out = SensorData::From(std::move(obs));
      return true;
    }
    case 3: {
      LidarScan scan;
      if (!s.ReadLidar(e.stamp, &scan, error)) return false;
      scan.stamp = e.stamp;
      *out = SensorData::From(std::move(scan));
      return true;
    }
    case 4: {
      CameraFrame frame;
      if (!s.ReadKeypoints(e.camera, e.stamp, &frame, error)) return false;
      frame.stamp = e.stamp;
      frame.camera = e.camera;
      *out = SensorData::From(std::move(frame));
      return true;
    }
    case 5: {
      const std::string path = s.ImagePath(e.camera, e.stamp);
      const cv::Mat image = cv::imread(path, cv::IMREAD_GRAYSCALE);
      if (image.empty()) {
        if (error) *error = path + ": cannot read the image (not a PNG the decoder understands)";
        return false;
      }
      CameraFrame frame;
      frame.stamp = e.stamp;
      frame.camera = e.camera;
      frame.image.width = image.cols;
      frame.image.height = image.rows;
      frame.image.pixels.resize(static_cast<std::size_t>(image.cols) * image.rows);
      for (int r = 0; r < image.rows; ++r) {
        std::copy(image.ptr<std::uint8_t>(r), image.ptr<std::uint8_t>(r) + image.cols,
                  frame.image.pixels.begin() + static_cast<std::ptrdiff_t>(r) * image.cols);
      }
      *out = SensorData::From(std::move(frame));
      return true;
    }
  }
  return false;
}

}  // namespace

bool ReplayOptions::IsValid(std::string* error) const {
  if (session_dir.empty()) {
    if (error) *error = "session_dir: a session directory is required";
    return false;
  }
  if (!(speed > 0)) {
    if (error) *error = "speed: must be > 0";
    return false;
  }
  return true;
}

std::string ReplaySummary::BriefReport() const {
  char buf[256];
  std::snprintf(buf, sizeof(buf),
                "replay: %lld measurements, %lld frames, %lld poses in %.2f s (%.1f frames/s, "
                "%.2f s in the localizer); ",
                static_cast<long long>(measurements), static_cast<long long>(frames),
                static_cast<long long>(poses), wall_s, frames_per_s(), processing_s);
  return buf + localizer.BriefReport();
}

std::string FrameToJson(const FrameReport& r) {
  nlohmann::ordered_json j;
  j["stamp"] = r.stamp.ns;
  j["type"] = plugin::ToString(r.type);
  j["state"] = ToString(r.state);
  j["localized"] = r.localized;
  std::vector<std::string> modalities;
  for (const auto& p : r.plugins) {
    if (p.accepted && p.map_constraint) modalities.push_back(p.plugin);
  }
  j["modalities"] = modalities;
  if (r.has_pose) {
    const Pose& T = r.T_MB.pose;
    const Eigen::Quaterniond q = T.rotation();
    j["T_MB"] = {{"t", {T.translation().x(), T.translation().y(), T.translation().z()}},
                 {"q", {q.x(), q.y(), q.z(), q.w()}}};
    j["yaw"] = T.yaw();
    std::vector<double> sigma(6), cov(36);
    for (int i = 0; i < 6; ++i) sigma[i] = std::sqrt(std::max(0.0, r.T_MB.covariance(i, i)));
    for (int i = 0; i < 36; ++i) cov[i] = r.T_MB.covariance(i / 6, i % 6);
    j["sigma"] = sigma;
    j["covariance"] = cov;
  } else {
    j["T_MB"] = nullptr;
  }
  j["constraints"] = r.constraints;
  nlohmann::ordered_json plugins = nlohmann::ordered_json::object();
  for (const auto& p : r.plugins) {
    nlohmann::ordered_json x;
    x["accepted"] = p.accepted;
    x["reason"] = p.reason;
    nlohmann::ordered_json stats = nlohmann::ordered_json::object();
    for (const auto& [k, v] : p.stats) stats[k] = std::isfinite(v) ? nlohmann::ordered_json(v) : nullptr;
    x["stats"] = stats;
    x["ms"] = p.milliseconds;
    x["constraints"] = p.constraints;
    x["added"] = p.constraints_added;
    plugins[p.plugin] = x;
  }
  j["plugins"] = plugins;
  j["graph"] = {{"poses", r.graph.nodes},
                {"factors", r.graph.residual_blocks},
                {"iterations", r.graph.iterations},
                {"solve_ms", r.graph.solve_ms},
                {"covariance_ms", r.graph.covariance_ms}};
  j["ms"] = r.total_ms;
  if (!r.event.empty()) j["event"] = r.event;
  return j.dump();
}

bool RunReplay(const ReplayOptions& options, const plugin::MapAccess& map, ReplaySummary* summary,
               std::string* error, const FrameCallback& on_frame) {
  LocalizerConfig config;
  if (!options.config_path.empty()) {
    if (!LoadLocalizerConfig(options.config_path, options.plugins, &config, error)) return false;
  } else if (!ParseLocalizerConfig("{}", "<defaults>", options.plugins, &config, error)) {
    return false;
  }
  return RunReplay(options, config, map, summary, error, on_frame);
}

bool RunReplay(const ReplayOptions& options, const LocalizerConfig& config,
               const plugin::MapAccess& map, ReplaySummary* summary, std::string* error,
               const FrameCallback& on_frame) {
  const auto start = Clock::now();
  std::string why;
  if (!options.IsValid(&why)) {
    if (error) *error = why;
    return false;
  }
  session::SessionReader session;
  if (!session.Open(options.session_dir, error)) return false;
  auto localizer = Localizer::Create(config, map, error);
  if (!localizer) return false;
  if (!localizer->SetRig(session.info().rig, error)) return false;

  std::ofstream frames;
  if (!options.frames_path.empty()) {
    frames.open(options.frames_path, std::ios::trunc);
    if (!frames) {
      if (error) *error = options.frames_path + ": cannot write the frames file";
      return false;
    }
  }
  ReplaySummary s;
  std::vector<session::StampedPose> poses;
  double in_localizer = 0.0;
  auto handle = [&](std::vector<FrameReport> reports) {
    for (const FrameReport& r : reports) {
      ++s.frames;
      if (frames.is_open()) frames << FrameToJson(r) << '\n';
      if (r.has_pose) {
        // Frames of several modalities can share a stamp: the later report replaces the pose.
        if (!poses.empty() && poses.back().stamp == r.stamp) poses.pop_back();
        poses.push_back({r.stamp, r.T_MB.pose});
      }
      if (on_frame) on_frame(r);
    }
  };

  const std::vector<Event> events = Timeline(session, *localizer, options);
  const Clock::time_point wall0 = Clock::now();
  const Stamp sensor0 = events.empty() ? Stamp() : events.front().stamp;
  for (const Event& e : events) {
    SensorData data;
    if (!Load(session, e, &data, error)) return false;
    if (options.realtime) {
      const double due = (e.stamp - sensor0).ToSeconds() / options.speed;
      std::this_thread::sleep_until(wall0 + std::chrono::duration_cast<Clock::duration>(
                                                std::chrono::duration<double>(due)));
    }
    ++s.measurements;
    const auto t = Clock::now();
    auto reports = localizer->Add(std::move(data));
    in_localizer += Seconds(t);
    handle(std::move(reports));
  }
  const auto t = Clock::now();
  auto rest = localizer->Flush();
  in_localizer += Seconds(t);
  handle(std::move(rest));

  if (frames.is_open()) {
    frames.flush();
    if (!frames) {
      if (error) *error = options.frames_path + ": write failed (disk full?)";
      return false;
    }
  }
  if (!options.tum_path.empty() && !session::WriteTum(options.tum_path, poses, error)) return false;
  s.poses = static_cast<std::int64_t>(poses.size());
  s.localizer = localizer->summary();
  s.processing_s = in_localizer;
  s.wall_s = Seconds(start);
  spdlog::info("{}", s.BriefReport());
  if (summary) *summary = s;
  return true;
}

}  // namespace mozard::server
