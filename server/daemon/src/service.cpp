#include "service.h"

#include <chrono>
#include <algorithm>
#include <cmath>
#include <filesystem>

#include <spdlog/spdlog.h>

#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "mozard/geodesy.h"

namespace mozard::daemon {
namespace {

namespace fs = std::filesystem;

bool Fail(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

std::string Resolve(const std::string& base_file, const std::string& path) {
  if (path.empty() || fs::path(path).is_absolute()) return path;
  return (fs::path(base_file).parent_path() / path).lexically_normal().string();
}

/// The collator's stream name of a measurement (cameras are separate streams).
std::string StreamOf(const server::SensorData& d) {
  std::string s = plugin::ToString(d.type);
  if (d.type == plugin::MeasurementType::kCameraFrames && !d.camera_frames.empty()) {
    s += ":" + d.camera_frames.front().camera;
  }
  return s;
}

void ReadOptions(config::Section& s, DaemonOptions* o) {
  s.Get("bind", &o->bind);
  s.Get("port", &o->port);
  s.Get("map", &o->map);
  s.Get("localizer", &o->localizer);
  s.Get("plugins", &o->plugins);
  s.Get("rig", &o->rig);
  s.Get("token", &o->token);
  s.Get("max_body_bytes", &o->max_body_bytes);
  s.Get("max_json_bytes", &o->max_json_bytes);
  s.Get("ingest_queue", &o->ingest_queue);
  s.Get("ingest_wait_ms", &o->ingest_wait_ms);
  s.Get("http_threads", &o->http_threads);
  s.Get("max_streams", &o->max_streams);
  s.Get("max_connections", &o->max_connections);
  s.Get("max_connections_per_client", &o->max_connections_per_client);
  s.Get("max_header_bytes", &o->max_header_bytes);
  s.Get("request_timeout_ms", &o->request_timeout_ms);
  s.Get("idle_timeout_ms", &o->idle_timeout_ms);
  s.Get("trajectory_capacity", &o->trajectory_capacity);
  s.Get("tile_cache_mib", &o->tile_cache_mib);
  s.Get("prefetch_radius_m", &o->prefetch_radius_m);
  s.Get("visibility", &o->visibility);
  s.Get("stale_tiles", &o->stale_tiles);
  s.Get("stale_scan_spacing_m", &o->stale_scan_spacing_m);
  s.Validate([o](std::string* e) { return o->IsValid(e); });
}

}  // namespace

struct LocalizationService::Job {
  enum class Kind { kData, kFlush, kReset, kReload } kind = Kind::kData;
  server::SensorData data;
  server::LocalizerConfig localizer;  ///< kReload
  bool done = false;
  Outcome outcome;
  std::int64_t frames = 0;
};

bool DaemonOptions::IsValid(std::string* error) const {
  if (bind.empty()) return Fail(error, "bind: must not be empty");
  if (port < 0 || port > 65535) return Fail(error, "port: must be in 0..65535");
  if (localizer.empty()) return Fail(error, "localizer: the localizer config file is required");
  if (max_body_bytes < 1024) return Fail(error, "max_body_bytes: must be >= 1024");
  if (max_json_bytes < 256 || max_json_bytes > max_body_bytes) {
    return Fail(error, "max_json_bytes: must be in 256..max_body_bytes");
  }
  if (ingest_queue < 1) return Fail(error, "ingest_queue: must be >= 1");
  if (ingest_wait_ms < 0) return Fail(error, "ingest_wait_ms: must be >= 0");
  if (http_threads < 2 || http_threads > 256) return Fail(error, "http_threads: must be in 2..256");
  if (max_streams < 0 || max_streams >= http_threads) {
    return Fail(error, "max_streams: must be in 0..http_threads-1");
  }
  if (max_connections < http_threads || max_connections > 100000) {
    return Fail(error, "max_connections: must be in http_threads..100000");
  }
  if (max_connections_per_client < 1 || max_connections_per_client > max_connections) {
    return Fail(error, "max_connections_per_client: must be in 1..max_connections");
  }
  if (max_header_bytes < 1024 || max_header_bytes > (1 << 20)) {
    return Fail(error, "max_header_bytes: must be in 1024..1048576");
  }
  if (request_timeout_ms < 100 || request_timeout_ms > 3600000) {
    return Fail(error, "request_timeout_ms: must be in 100..3600000");
  }
  if (idle_timeout_ms < 100 || idle_timeout_ms > 3600000) {
    return Fail(error, "idle_timeout_ms: must be in 100..3600000");
  }
  if (trajectory_capacity < 1) return Fail(error, "trajectory_capacity: must be >= 1");
  if (!(tile_cache_mib > 0)) return Fail(error, "tile_cache_mib: must be > 0");
  if (!(stale_scan_spacing_m >= 0 && stale_scan_spacing_m <= 1000))
    return Fail(error, "stale_scan_spacing_m: must be in [0, 1000] m");
  if (!(prefetch_radius_m >= 0)) return Fail(error, "prefetch_radius_m: must be >= 0");
  return true;
}

bool LoadDaemonConfig(const std::string& path, DaemonConfig* config, std::string* error) {
  config::Section root;
  if (!config::Section::LoadFile(path, &root, error)) return false;
  DaemonConfig c;
  c.source = path;
  config::Section daemon = root.Child("daemon");
  ReadOptions(daemon, &c.daemon);
  if (!root.Finish(error)) return false;
  // A relative map path is relative to the config file; a database URL stays as it is.
  if (!mapdb::IsDatabaseUrl(c.daemon.map)) c.daemon.map = Resolve(path, c.daemon.map);
  c.daemon.localizer = Resolve(path, c.daemon.localizer);
  c.daemon.rig = Resolve(path, c.daemon.rig);
  if (!server::LoadLocalizerConfig(c.daemon.localizer, c.daemon.plugins, &c.localizer, error)) {
    return false;
  }
  if (!c.daemon.rig.empty()) {
    session::SessionInfo info;
    if (!session::ReadSessionInfo(c.daemon.rig, &info, error)) return false;
    c.rig = info.rig;
  }
  *config = std::move(c);
  return true;
}

bool ParseDaemonOptions(const std::string& yaml, const std::string& source, DaemonOptions* options,
                        std::string* error) {
  config::Section root;
  if (!config::Section::LoadString(yaml, source, &root, error)) return false;
  DaemonOptions o;
  config::Section daemon = root.Child("daemon");
  ReadOptions(daemon, &o);
  if (!root.Finish(error)) return false;
  *options = std::move(o);
  return true;
}

bool ReloadLocalizerConfig(const DaemonConfig& current, server::LocalizerConfig* localizer,
                           std::string* error) {
  return server::LoadLocalizerConfig(current.daemon.localizer, current.daemon.plugins, localizer,
                                     error);
}

std::unique_ptr<LocalizationService> LocalizationService::Create(const DaemonConfig& config,
                                                                 std::string* error) {
  std::unique_ptr<LocalizationService> s(new LocalizationService());
  s->config_ = config;
  const DaemonOptions& o = config.daemon;
  if (o.map.empty()) return Fail(error, "daemon.map: no map file given (set it or pass --map)"), nullptr;
  mapdb::TileCacheOptions cache;
  cache.byte_budget = static_cast<std::int64_t>(o.tile_cache_mib * 1024.0 * 1024.0);
  cache.prefetch_radius_m = o.prefetch_radius_m;
  cache.connection.synchronous_full = false;  // read-only
  cache.background_thread = false;  // deterministic, as replay: prefetching in UpdateVehicle
  if (!s->map_.Open(o.map, cache, error)) return nullptr;
  if (!s->admin_.Open(o.map, mapdb::OpenMode::kReadOnly, error, cache.connection)) return nullptr;
  std::vector<std::string> layers;
  if (!s->admin_.Layers(&layers, error)) return nullptr;
  s->has_occupancy_ = std::find(layers.begin(), layers.end(), occupancy::kOccupancyLayer) != layers.end();
  if (s->has_occupancy_ && o.visibility) s->visible_map_ = std::make_unique<occupancy::OccupancyMapAccess>(&s->map_);
  if (s->has_occupancy_ && o.stale_tiles)
    s->stale_ = std::make_unique<occupancy::StaleTileDetector>(occupancy::OccupancyOptions(),
                                                               occupancy::StaleTileOptions());
  const plugin::MapAccess& access =
      s->visible_map_ ? static_cast<const plugin::MapAccess&>(*s->visible_map_) : s->map_;
  s->localizer_ = server::Localizer::Create(config.localizer, access, error);
  if (!s->localizer_) return nullptr;
  if (!o.rig.empty() && !s->localizer_->SetRig(config.rig, error)) return nullptr;
  s->latest_.state = s->localizer_->state();
  s->worker_ = std::thread([p = s.get()] { p->WorkerLoop(); });
  return s;
}

LocalizationService::~LocalizationService() { Shutdown(); }

Outcome LocalizationService::Enqueue(Job job, bool wait_done) {
  auto shared = std::make_shared<Job>(std::move(job));
  std::unique_lock<std::mutex> lock(queue_mutex_);
  if (stopping_) return Outcome::Error(503, "the daemon is shutting down");
  queue_.push_back(shared);
  queue_cv_.notify_all();
  if (!wait_done) return Outcome::Ok("queued");
  space_cv_.wait(lock, [&] { return shared->done; });
  Outcome out = shared->outcome;
  if (shared->kind == Job::Kind::kFlush) out.message = std::to_string(shared->frames);
  return out;
}

Outcome LocalizationService::Ingest(server::SensorData data) {
  const std::string stream = StreamOf(data);
  const Duration window = Duration::FromSeconds(config_.localizer.collator.max_delay_s);
  std::unique_lock<std::mutex> lock(queue_mutex_);
  const auto capacity = static_cast<size_t>(config_.daemon.ingest_queue);
  if (!space_cv_.wait_for(lock, std::chrono::milliseconds(config_.daemon.ingest_wait_ms),
                          [&] { return stopping_ || queue_.size() < capacity; })) {
    return Outcome::Error(503, "ingest queue full (" + std::to_string(capacity) +
                                   " measurements): retry later");
  }
  if (stopping_) return Outcome::Error(503, "the daemon is shutting down");
  auto last = last_stamp_.find(stream);
  if (last != last_stamp_.end() && data.stamp <= last->second) {
    return Outcome::Error(
        409, (data.stamp == last->second ? "duplicate stamp " : "out-of-order stamp ") +
                 ToString(data.stamp) + " on stream '" + stream + "': the last one was " +
                 ToString(last->second) + "; stamps must increase per stream");
  }
  if (any_stamp_ && data.stamp < newest_stamp_ - window) {
    return Outcome::Error(409, "stamp " + ToString(data.stamp) + " on stream '" + stream +
                                   "' is older than the collation window (" +
                                   std::to_string(config_.localizer.collator.max_delay_s) +
                                   " s) behind the newest stamp " + ToString(newest_stamp_));
  }
  last_stamp_[stream] = data.stamp;
  if (!any_stamp_ || data.stamp > newest_stamp_) newest_stamp_ = data.stamp;
  any_stamp_ = true;
  auto job = std::make_shared<Job>();
  job->data = std::move(data);
  queue_.push_back(std::move(job));
  queue_cv_.notify_all();
  return Outcome::Ok("queued");
}

Outcome LocalizationService::InitializeFromGnss(const GnssFix& fix) {
  Job reset;
  reset.kind = Job::Kind::kReset;
  Outcome out = Enqueue(std::move(reset), true);
  if (!out.ok()) return out;
  out = Ingest(server::SensorData::From(fix));
  if (!out.ok()) return out;
  return Outcome::Ok("reset; initializing from the GNSS fix at " + ToString(fix.stamp));
}

Outcome LocalizationService::InitializeFromPose(Stamp stamp, const PoseWithCovariance& T_MB) {
  // The queued measurements go first (the reset job waits for them), then the estimator starts
  // tracking from the pose itself (server::Localizer::Initialize: no GNSS fix and no map
  // geo-reference needed; the pose and covariance are validated there).
  Job reset;
  reset.kind = Job::Kind::kReset;
  Outcome out = Enqueue(std::move(reset), true);
  if (!out.ok()) return out;
  std::string error;
  server::EstimatorState state = server::EstimatorState::kTracking;
  {
    std::lock_guard<std::mutex> lock(localizer_mutex_);
    if (!localizer_->Initialize(stamp, T_MB, &error)) return Outcome::Error(422, error);
    state = localizer_->state();
  }
  {
    std::lock_guard<std::mutex> lock(report_mutex_);
    latest_.state = state;
  }
  return Outcome::Ok("reset; tracking from the given pose at " + ToString(stamp));
}

Outcome LocalizationService::Flush(std::int64_t* frames) {
  Job job;
  job.kind = Job::Kind::kFlush;
  Outcome out = Enqueue(std::move(job), true);
  if (out.ok() && frames) *frames = std::stoll(out.message);
  if (out.ok()) out.message = "flushed";
  return out;
}

Outcome LocalizationService::Reload() {
  Job job;
  job.kind = Job::Kind::kReload;
  std::string error;
  if (!ReloadLocalizerConfig(config_, &job.localizer, &error)) return Outcome::Error(400, error);
  return Enqueue(std::move(job), true);
}

void LocalizationService::WorkerLoop() {
  for (;;) {
    std::shared_ptr<Job> job;
    {
      std::unique_lock<std::mutex> lock(queue_mutex_);
      queue_cv_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
      if (queue_.empty()) break;  // stopping and drained
      job = queue_.front();
      queue_.pop_front();
      space_cv_.notify_all();
    }
    std::vector<server::FrameReport> reports;
    {
      std::lock_guard<std::mutex> lock(localizer_mutex_);
      switch (job->kind) {
        case Job::Kind::kData:
          if (job->data.type == plugin::MeasurementType::kWheelOdometry) {
            last_speed_mps_ = job->data.odometry.linear_velocity_B.norm();
          }
          if (stale_ && config_.rig.has_lidar && job->data.type == plugin::MeasurementType::kLidarScan) {
            pending_scans_.push_back(job->data.scan);  // compared once its frame is localized
            if (pending_scans_.size() > 8) pending_scans_.pop_front();
          }
          reports = localizer_->Add(std::move(job->data));
          break;
        case Job::Kind::kFlush:
          reports = localizer_->Flush();
          job->frames = static_cast<std::int64_t>(reports.size());
          break;
        case Job::Kind::kReset:
          localizer_->Reset();
          break;
        case Job::Kind::kReload: {
          std::string error;
          if (!localizer_->Reconfigure(job->localizer, &error)) {
            job->outcome = Outcome::Error(400, error);
            spdlog::warn("reload refused: {}", error);
          } else {
            job->outcome = Outcome::Ok("plugin options reloaded from " +
                                       config_.daemon.localizer);
            spdlog::info("plugin options reloaded from {}", config_.daemon.localizer);
          }
          break;
        }
      }
      // Tile prefetching around every new pose, inside this thread and exactly as `mozard replay`
      // does it, so the daemon's map queries (and estimates) equal replay's.
      for (const auto& r : reports) {
        if (!r.has_pose) continue;
        const auto& t = r.T_MB.pose.translation();
        map_.UpdateVehicle(t.x(), t.y(), r.T_MB.pose.yaw(), 0.0);
      }
    }
    if (stale_) CompareScans(reports);
    Publish(reports);
    if (job->kind != Job::Kind::kData) {
      std::lock_guard<std::mutex> lock(queue_mutex_);
      job->done = true;
      space_cv_.notify_all();
    }
  }
  // Stopping: whatever the collator still holds is processed (graceful shutdown).
  std::vector<server::FrameReport> reports;
  {
    std::lock_guard<std::mutex> lock(localizer_mutex_);
    reports = localizer_->Flush();
  }
  Publish(reports);
  std::lock_guard<std::mutex> lock(queue_mutex_);
  worker_done_ = true;
  space_cv_.notify_all();
}

// Pending scans whose frame is localized (a report within 0.1 s of the scan's stamp) are
// compared with the occupancy layer, one per `stale_scan_spacing_m` of travel (worker thread).
void LocalizationService::CompareScans(const std::vector<server::FrameReport>& reports) {
  for (const auto& r : reports) {
    if (!r.has_pose || !r.localized) continue;
    while (!pending_scans_.empty() && pending_scans_.front().stamp.ns < r.stamp.ns - 100000000) pending_scans_.pop_front();
    if (pending_scans_.empty() || pending_scans_.front().stamp.ns > r.stamp.ns + 100000000) continue;
    LidarScan scan = std::move(pending_scans_.front());
    pending_scans_.pop_front();
    const Pose T_ML = r.T_MB.pose * config_.rig.T_BL;
    if ((T_ML.translation() - last_compared_).norm() < config_.daemon.stale_scan_spacing_m) continue;
    last_compared_ = T_ML.translation();
    occupancy::ScanInMap m;
    m.origin_M = T_ML.translation();
    m.stamp = scan.stamp;
    m.points_M.reserve(scan.points_L.size());
    for (const LidarPoint& p : scan.points_L)
      if (std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z))
        m.points_M.push_back((T_ML * Eigen::Vector3d(p.x, p.y, p.z)).cast<float>());
    std::lock_guard<std::mutex> lock(stale_mutex_);
    stale_->AddScan(m, map_);
  }
}

bool LocalizationService::StaleTiles(std::string* list, std::size_t* stale, std::size_t* observed) const {
  if (!stale_) return false;
  std::lock_guard<std::mutex> lock(stale_mutex_);
  *list = stale_->ListJson();
  const auto tiles = stale_->Tiles();
  *observed = tiles.size();
  *stale = 0;
  for (const auto& t : tiles) *stale += t.stale ? 1 : 0;
  return true;
}

void LocalizationService::Publish(const std::vector<server::FrameReport>& reports) {
  if (reports.empty()) return;
  for (const auto& r : reports) {
    metrics_.RecordFrame(r);
    if (!r.event.empty()) spdlog::info("{}: {}", ToString(r.stamp), r.event);
  }
  std::lock_guard<std::mutex> lock(report_mutex_);
  for (const auto& r : reports) {
    if (r.has_pose) {
      // As replay: one pose per stamp, the newest report of that stamp wins.
      if (!trajectory_.empty() && trajectory_.back().stamp == r.stamp) trajectory_.pop_back();
      trajectory_.push_back({r.stamp, r.T_MB.pose});
      while (trajectory_.size() > static_cast<size_t>(config_.daemon.trajectory_capacity)) {
        trajectory_.pop_front();
      }
    }
  }
  for (const auto& r : reports) {
    recent_.emplace_back(++latest_.sequence, r);
    if (recent_.size() > kRecentReports) recent_.pop_front();
  }
  latest_.report = reports.back();
  latest_.state = reports.back().state;
  report_cv_.notify_all();
}

void LocalizationService::Shutdown() {
  {
    std::lock_guard<std::mutex> lock(queue_mutex_);
    stopping_ = true;
    queue_cv_.notify_all();
    space_cv_.notify_all();
  }
  {
    std::lock_guard<std::mutex> lock(report_mutex_);
    report_cv_.notify_all();
  }
  if (worker_.joinable()) worker_.join();
}

PoseSnapshot LocalizationService::Latest() const {
  std::lock_guard<std::mutex> lock(report_mutex_);
  return latest_;
}

PoseSnapshot LocalizationService::WaitForReport(std::int64_t after, int timeout_ms) const {
  std::unique_lock<std::mutex> lock(report_mutex_);
  report_cv_.wait_for(lock, std::chrono::milliseconds(timeout_ms),
                      [&] { return stopping_.load() || latest_.sequence > after; });
  return latest_;
}

std::vector<TrajectoryPoint> LocalizationService::Trajectory() const {
  std::lock_guard<std::mutex> lock(report_mutex_);
  return {trajectory_.begin(), trajectory_.end()};
}

std::vector<std::pair<std::int64_t, server::FrameReport>> LocalizationService::ReportsAfter(
    std::int64_t after, int timeout_ms) const {
  std::unique_lock<std::mutex> lock(report_mutex_);
  report_cv_.wait_for(lock, std::chrono::milliseconds(timeout_ms),
                      [&] { return stopping_.load() || latest_.sequence > after; });
  std::vector<std::pair<std::int64_t, server::FrameReport>> out;
  for (const auto& entry : recent_) {
    if (entry.first > after) out.push_back(entry);
  }
  return out;
}

bool LocalizationService::MapSessions(std::vector<mapdb::SessionRecord>* sessions,
                                      std::string* error) const {
  std::lock_guard<std::mutex> lock(admin_mutex_);
  return admin_.Sessions(sessions, error);
}

bool LocalizationService::MapStatistics(mapdb::MapStats* stats, std::string* error) const {
  std::lock_guard<std::mutex> lock(admin_mutex_);
  return admin_.Stats(stats, error);
}

bool LocalizationService::ready() const { return localizer_ && !stopping_; }

std::size_t LocalizationService::queue_depth() const {
  std::lock_guard<std::mutex> lock(queue_mutex_);
  return queue_.size();
}

server::LocalizerSummary LocalizationService::summary() const {
  std::lock_guard<std::mutex> lock(localizer_mutex_);
  return localizer_->summary();
}

std::vector<std::string> LocalizationService::consumed_streams() const {
  std::lock_guard<std::mutex> lock(localizer_mutex_);
  std::vector<std::string> out;
  for (auto t : {plugin::MeasurementType::kWheelOdometry, plugin::MeasurementType::kGnss,
                 plugin::MeasurementType::kCurbs, plugin::MeasurementType::kLidarScan,
                 plugin::MeasurementType::kCameraFrames}) {
    if (localizer_->Consumes(t)) out.push_back(plugin::ToString(t));
  }
  return out;
}

std::vector<std::string> LocalizationService::plugin_names() const {
  std::lock_guard<std::mutex> lock(localizer_mutex_);
  return localizer_->plugin_names();
}

}  // namespace mozard::daemon
