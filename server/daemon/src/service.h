#pragma once
/// \file The daemon's core, independent of HTTP: the map (tile cache), the Localizer on one worker
/// thread fed by a bounded ingest queue, stamp checks, the latest pose and report history, and
/// the numbers /metrics serves.
///
///   DaemonConfig config;
///   if (!LoadDaemonConfig("config/mozardd.yaml", &config, &error)) ...
///   auto service = LocalizationService::Create(config, &error);
///   service->Ingest(server::SensorData::From(odometry), &message);   // from HTTP threads
///   service->Shutdown();   // finishes the frame in work, processes the queue, flushes

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "metrics.h"
#include "mozard/mapdb/tile_cache.h"
#include "mozard/occupancy/stale_tiles.h"
#include "mozard/occupancy/visibility.h"
#include "mozard/rig.h"
#include "mozard/server/localizer.h"

namespace mozard::daemon {

/// The `daemon:` block of config/mozardd.yaml.
struct DaemonOptions {
  std::string bind = "127.0.0.1";  ///< listen address; loopback unless configured otherwise
  int port = 8750;                 ///< 1..65535 (0: pick a free port, printed at start)
  std::string map;                 ///< map file, opened read-only (relative to the config file)
  std::string localizer;           ///< localizer config file (relative to the config file)
  std::vector<std::string> plugins;  ///< plugin selection/order (empty: all in the localizer file)
  std::string rig;                 ///< a session.yaml whose `rig` is the vehicle's ("" = none)
  std::string token;               ///< bearer token for write endpoints (env MOZARD_TOKEN wins)
  std::int64_t max_body_bytes = 64ll << 20;  ///< binary bodies (clouds, images) [bytes]
  std::int64_t max_json_bytes = 64ll << 10;  ///< JSON bodies [bytes]
  int ingest_queue = 1024;      ///< measurements waiting for the worker, >= 1
  int ingest_wait_ms = 10000;   ///< a full queue makes the request wait this long, then 503
  int http_threads = 16;        ///< request threads (SSE streams and a browser's keep-alive connections hold one each), >= 2
  int max_streams = 4;          ///< concurrent /v1/pose/stream clients, >= 0
  int max_connections = 64;     ///< open connections (served + waiting for a thread); more: 503
  int max_connections_per_client = 12;  ///< open connections per peer address; more: 429
  int max_header_bytes = 16384;   ///< request line + headers [bytes]; more: 431
  int request_timeout_ms = 10000;  ///< a request's line, headers and body must arrive in this; else 408
  int idle_timeout_ms = 10000;     ///< a keep-alive connection without a request is closed after this
  int trajectory_capacity = 200000;  ///< poses kept for /v1/trajectory (oldest dropped), >= 1
  double tile_cache_mib = 256;  ///< tile cache byte budget [MiB], > 0
  double prefetch_radius_m = 150;  ///< tile prefetch around the vehicle [m], >= 0
  /// When the map has an occupancy layer: offer the plugins its visibility service
  /// (plugin::MapAccess::Visible; docs/occupancy.md).
  bool visibility = true;
  /// When the map has an occupancy layer: compare localized LiDAR scans with it and serve the
  /// stale tiles (GET /v1/map/stale_tiles, mozard_stale_tiles); one scan per this much travel [m].
  bool stale_tiles = true;
  double stale_scan_spacing_m = 5.0;

  bool IsValid(std::string* error) const;
};

struct DaemonConfig {
  DaemonOptions daemon;
  server::LocalizerConfig localizer;
  SensorRig rig;
  std::string source;  ///< the daemon config file
};

/// Reads config/mozardd.yaml and the localizer file it names. Relative paths are resolved against
/// the directory of `path`. Errors name the file and line.
bool LoadDaemonConfig(const std::string& path, DaemonConfig* config, std::string* error);
/// The `daemon:` block of a config text alone (no localizer file, no paths resolved): what
/// LoadDaemonConfig reads first. Unknown keys and invalid values are errors naming `source`.
bool ParseDaemonOptions(const std::string& yaml, const std::string& source, DaemonOptions* options,
                        std::string* error);
/// Re-reads only the localizer file (SIGHUP).
bool ReloadLocalizerConfig(const DaemonConfig& current, server::LocalizerConfig* localizer,
                           std::string* error);

/// The outcome of a request to the service, with the HTTP status it maps to.
struct Outcome {
  int status = 200;
  std::string message = "ok";
  static Outcome Ok(std::string m = "ok") { return {200, std::move(m)}; }
  static Outcome Error(int s, std::string m) { return {s, std::move(m)}; }
  bool ok() const { return status < 400; }
};

/// A pose with the context it was estimated in.
struct PoseSnapshot {
  std::int64_t sequence = 0;  ///< number of frame reports so far (0: none yet)
  server::EstimatorState state = server::EstimatorState::kInitializing;
  server::FrameReport report;  ///< the newest frame report (valid when sequence > 0)
};

struct TrajectoryPoint {
  Stamp stamp;
  Pose T_MB;
};

class LocalizationService {
 public:
  static std::unique_ptr<LocalizationService> Create(const DaemonConfig& config,
                                                     std::string* error);
  ~LocalizationService();
  LocalizationService(const LocalizationService&) = delete;
  LocalizationService& operator=(const LocalizationService&) = delete;

  /// Checks the stamp against its stream (strictly increasing per stream, not older than the
  /// collator's window behind the newest stamp) and queues the measurement. 409 on a duplicate
  /// or out-of-order stamp, 503 when the queue stays full or the service is stopping.
  Outcome Ingest(server::SensorData data);
  /// Back to initializing, then (from_gnss) the fix is processed as the first measurement, or
  /// (pose) a GNSS fix synthesized at the pose's position (see docs/api.md).
  Outcome InitializeFromGnss(const GnssFix& fix);
  Outcome InitializeFromPose(Stamp stamp, const PoseWithCovariance& T_MB);
  /// Processes everything queued and held by the collator; waits for it.
  Outcome Flush(std::int64_t* frames);
  /// Re-reads the localizer file and reconfigures the plugins (SIGHUP).
  Outcome Reload();

  /// Stops accepting input, finishes the queue, flushes the Localizer and joins the worker.
  void Shutdown();

  PoseSnapshot Latest() const;
  /// Blocks until a report newer than `after_sequence` exists, the timeout passes or the service
  /// stops; returns the newest snapshot.
  PoseSnapshot WaitForReport(std::int64_t after_sequence, int timeout_ms) const;
  /// Poses of frames with a pose, oldest first (at most trajectory_capacity).
  std::vector<TrajectoryPoint> Trajectory() const;
  /// Reports with a sequence number above `after_sequence` still in the recent history (the
  /// last kRecentReports), oldest first; waits up to `timeout_ms` for one when there is none.
  std::vector<std::pair<std::int64_t, server::FrameReport>> ReportsAfter(
      std::int64_t after_sequence, int timeout_ms) const;
  static constexpr std::size_t kRecentReports = 256;

  /// Map queries through the read-only admin connection.
  bool MapSessions(std::vector<mapdb::SessionRecord>* sessions, std::string* error) const;
  bool MapStatistics(mapdb::MapStats* stats, std::string* error) const;

  bool ready() const;  ///< map open and Localizer created, not stopping
  bool stopping() const { return stopping_.load(); }
  std::size_t queue_depth() const;
  server::LocalizerSummary summary() const;
  mapdb::TileCacheStats tile_cache_stats() const { return map_.stats(); }
  /// The stale-tile list so far (StaleTileDetector::ListJson); false when the map has no
  /// occupancy layer or `daemon.stale_tiles` is off.
  bool StaleTiles(std::string* list, std::size_t* stale, std::size_t* observed) const;
  bool has_occupancy() const { return has_occupancy_; }
  const mapdb::TileCache& map() const { return map_; }
  const DaemonConfig& config() const { return config_; }
  Metrics& metrics() { return metrics_; }
  std::vector<std::string> plugin_names() const;
  /// Measurement types (plugin::ToString names) a plugin or the estimator consumes.
  std::vector<std::string> consumed_streams() const;

 private:
  struct Job;
  LocalizationService() = default;
  Outcome Enqueue(Job job, bool wait_done);
  void WorkerLoop();
  void Publish(const std::vector<server::FrameReport>& reports);

  void CompareScans(const std::vector<server::FrameReport>& reports);

  DaemonConfig config_;
  mapdb::TileCache map_;
  bool has_occupancy_ = false;
  std::unique_ptr<occupancy::OccupancyMapAccess> visible_map_;  ///< map_ with the visibility service
  // Stale tiles: scans waiting for their localized frame (worker thread), and the detector.
  std::deque<LidarScan> pending_scans_;
  Eigen::Vector3d last_compared_ = Eigen::Vector3d::Constant(1e300);
  mutable std::mutex stale_mutex_;
  std::unique_ptr<occupancy::StaleTileDetector> stale_;
  mapdb::MapStore admin_;  ///< read-only, for sessions and stats
  mutable std::mutex admin_mutex_;
  std::unique_ptr<server::Localizer> localizer_;  ///< used by the worker thread only
  mutable std::mutex localizer_mutex_;             ///< guards localizer_ (summary(), Reload)
  Metrics metrics_;

  mutable std::mutex queue_mutex_;
  std::condition_variable queue_cv_, space_cv_;
  std::deque<std::shared_ptr<Job>> queue_;
  std::map<std::string, Stamp> last_stamp_;  ///< per stream (camera frames: per camera)
  Stamp newest_stamp_;
  bool any_stamp_ = false;
  std::atomic<bool> stopping_{false};
  bool worker_done_ = false;
  std::thread worker_;

  mutable std::mutex report_mutex_;
  mutable std::condition_variable report_cv_;
  PoseSnapshot latest_;
  std::deque<TrajectoryPoint> trajectory_;
  std::deque<std::pair<std::int64_t, server::FrameReport>> recent_;
  double last_speed_mps_ = 0.0;
};

}  // namespace mozard::daemon
