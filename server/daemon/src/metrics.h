#pragma once
/// \file Counters and histograms of the daemon, written in the Prometheus text exposition format
/// (version 0.0.4). Thread safe.

#include <cstdint>
#include <map>
#include <mutex>
#include <string>
#include <vector>

#include "mozard/server/localizer.h"

namespace mozard::daemon {

/// A cumulative histogram with fixed bucket bounds (le), like a Prometheus client's.
class Histogram {
 public:
  explicit Histogram(std::vector<double> bounds = DefaultMillisecondBounds());
  void Observe(double value);
  /// Appends `name_bucket{labels,le=..}`, `name_sum`, `name_count` lines.
  void Write(const std::string& name, const std::string& labels, std::string* out) const;
  std::int64_t count() const { return count_; }
  static std::vector<double> DefaultMillisecondBounds();

 private:
  std::vector<double> bounds_;
  std::vector<std::int64_t> counts_;  ///< per bucket, not cumulative; last = +Inf
  double sum_ = 0.0;
  std::int64_t count_ = 0;
};

class Metrics {
 public:
  /// A frame report from the worker: per-plugin accepted/rejected and latency, graph times.
  void RecordFrame(const server::FrameReport& report);
  /// An ingest request: stream ("odometry", "gnss", ...) and the HTTP status it got.
  void RecordIngest(const std::string& stream, int status);
  /// Any HTTP response: its route and status.
  void RecordRequest(const std::string& route, int status);
  /// Handling time of a routed request.
  void RecordLatency(const std::string& route, double milliseconds);

  /// Gauges and counters owned elsewhere, sampled when /metrics is served.
  struct Sampled {
    std::size_t queue_depth = 0;
    std::size_t queue_capacity = 0;
    int state = 0;  ///< EstimatorState as int
    std::int64_t tile_hits = 0, tile_misses = 0, tile_prefetched = 0, tile_evicted = 0;
    std::int64_t tiles = 0, tile_bytes = 0;
    std::int64_t collator_late = 0, collator_duplicate = 0;
    std::int64_t resident_bytes = 0;
    double uptime_s = 0.0;
    bool has_stale_tiles = false;  ///< the stale-tile detector runs (occupancy layer, daemon.stale_tiles)
    std::size_t stale_tiles = 0, observed_tiles = 0;
  };
  std::string Render(const Sampled& sampled) const;

 private:
  mutable std::mutex mutex_;
  std::int64_t frames_ = 0, localized_ = 0;
  std::map<std::string, std::int64_t> frames_by_state_;
  std::map<std::string, std::int64_t> accepted_, rejected_;
  std::map<std::string, Histogram> plugin_ms_;
  Histogram solve_ms_, covariance_ms_, frame_ms_;
  std::map<std::pair<std::string, int>, std::int64_t> ingest_;
  std::map<std::pair<std::string, int>, std::int64_t> requests_;
  std::map<std::string, Histogram> request_ms_;
};

/// The resident set size of this process [bytes] (from /proc/self/statm), 0 when unknown.
std::int64_t ResidentBytes();

}  // namespace mozard::daemon
