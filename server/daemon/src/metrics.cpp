#include "metrics.h"

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

namespace mozard::daemon {
namespace {

std::string Number(double v) {
  if (std::isinf(v)) return v > 0 ? "+Inf" : "-Inf";
  if (std::isnan(v)) return "NaN";
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.9g", v);
  return buf;
}

/// Label values escape backslash, quote and newline.
std::string Escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '\\' || c == '"') out += '\\', out += c;
    else if (c == '\n') out += "\\n";
    else out += c;
  }
  return out;
}

std::string Label(const std::string& key, const std::string& value) {
  return key + "=\"" + Escape(value) + "\"";
}

void Help(std::string* out, const std::string& name, const char* type, const char* help) {
  *out += "# HELP " + name + " " + help + "\n# TYPE " + name + " " + type + "\n";
}

void Line(std::string* out, const std::string& name, const std::string& labels, double v) {
  *out += name;
  if (!labels.empty()) *out += "{" + labels + "}";
  *out += " " + Number(v) + "\n";
}

}  // namespace

Histogram::Histogram(std::vector<double> bounds)
    : bounds_(std::move(bounds)), counts_(bounds_.size() + 1, 0) {}

std::vector<double> Histogram::DefaultMillisecondBounds() {
  return {0.1, 0.25, 0.5, 1, 2, 2.5, 5, 10, 25, 50, 100, 250, 1000};
}

void Histogram::Observe(double value) {
  if (!std::isfinite(value)) return;
  size_t i = 0;
  while (i < bounds_.size() && value > bounds_[i]) ++i;
  ++counts_[i];
  sum_ += value;
  ++count_;
}

void Histogram::Write(const std::string& name, const std::string& labels, std::string* out) const {
  const std::string sep = labels.empty() ? "" : labels + ",";
  std::int64_t cumulative = 0;
  for (size_t i = 0; i <= bounds_.size(); ++i) {
    cumulative += counts_[i];
    const std::string le = i < bounds_.size() ? Number(bounds_[i]) : "+Inf";
    Line(out, name + "_bucket", sep + Label("le", le), static_cast<double>(cumulative));
  }
  Line(out, name + "_sum", labels, sum_);
  Line(out, name + "_count", labels, static_cast<double>(count_));
}

void Metrics::RecordFrame(const server::FrameReport& report) {
  std::lock_guard<std::mutex> lock(mutex_);
  ++frames_;
  if (report.localized) ++localized_;
  ++frames_by_state_[server::ToString(report.state)];
  for (const auto& p : report.plugins) {
    ++(p.accepted ? accepted_ : rejected_)[p.plugin];
    if (!p.accepted) accepted_.emplace(p.plugin, 0);
    else rejected_.emplace(p.plugin, 0);
    plugin_ms_[p.plugin].Observe(p.milliseconds);
  }
  solve_ms_.Observe(report.graph.solve_ms);
  covariance_ms_.Observe(report.graph.covariance_ms);
  frame_ms_.Observe(report.total_ms);
}

void Metrics::RecordIngest(const std::string& stream, int status) {
  std::lock_guard<std::mutex> lock(mutex_);
  ++ingest_[{stream, status}];
}

void Metrics::RecordRequest(const std::string& route, int status) {
  std::lock_guard<std::mutex> lock(mutex_);
  ++requests_[{route, status}];
}

void Metrics::RecordLatency(const std::string& route, double milliseconds) {
  std::lock_guard<std::mutex> lock(mutex_);
  request_ms_[route].Observe(milliseconds);
}

std::string Metrics::Render(const Sampled& s) const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::string out;
  Help(&out, "mozard_frames_total", "counter", "Frames processed by the localizer.");
  Line(&out, "mozard_frames_total", "", static_cast<double>(frames_));
  Help(&out, "mozard_localized_frames_total", "counter",
       "Frames a map-constraint plugin accepted.");
  Line(&out, "mozard_localized_frames_total", "", static_cast<double>(localized_));
  Help(&out, "mozard_frames_by_state_total", "counter", "Frames by estimator state after them.");
  for (const auto& [state, n] : frames_by_state_) {
    Line(&out, "mozard_frames_by_state_total", Label("state", state), static_cast<double>(n));
  }
  Help(&out, "mozard_estimator_state", "gauge",
       "Estimator state: 0 initializing, 1 tracking, 2 dead_reckoning, 3 lost.");
  Line(&out, "mozard_estimator_state", "", s.state);

  Help(&out, "mozard_plugin_accepted_total", "counter", "Frames a plugin accepted.");
  for (const auto& [p, n] : accepted_) {
    Line(&out, "mozard_plugin_accepted_total", Label("plugin", p), static_cast<double>(n));
  }
  Help(&out, "mozard_plugin_rejected_total", "counter", "Frames a plugin rejected.");
  for (const auto& [p, n] : rejected_) {
    Line(&out, "mozard_plugin_rejected_total", Label("plugin", p), static_cast<double>(n));
  }
  Help(&out, "mozard_plugin_latency_ms", "histogram", "Plugin processing time per frame [ms].");
  for (const auto& [p, h] : plugin_ms_) h.Write("mozard_plugin_latency_ms", Label("plugin", p), &out);
  Help(&out, "mozard_graph_solve_ms", "histogram", "Ceres solve time per frame [ms].");
  solve_ms_.Write("mozard_graph_solve_ms", "", &out);
  Help(&out, "mozard_graph_covariance_ms", "histogram", "Newest-pose covariance time [ms].");
  covariance_ms_.Write("mozard_graph_covariance_ms", "", &out);
  Help(&out, "mozard_frame_ms", "histogram", "Total time per frame [ms].");
  frame_ms_.Write("mozard_frame_ms", "", &out);

  Help(&out, "mozard_ingest_queue_depth", "gauge", "Measurements waiting for the localizer.");
  Line(&out, "mozard_ingest_queue_depth", "", static_cast<double>(s.queue_depth));
  Help(&out, "mozard_ingest_queue_capacity", "gauge", "Capacity of the ingest queue.");
  Line(&out, "mozard_ingest_queue_capacity", "", static_cast<double>(s.queue_capacity));
  Help(&out, "mozard_ingest_requests_total", "counter", "Ingest requests by stream and status.");
  for (const auto& [key, n] : ingest_) {
    Line(&out, "mozard_ingest_requests_total",
         Label("stream", key.first) + "," + Label("code", std::to_string(key.second)),
         static_cast<double>(n));
  }
  Help(&out, "mozard_collator_dropped_total", "counter", "Measurements the collator dropped.");
  Line(&out, "mozard_collator_dropped_total", Label("reason", "late"),
       static_cast<double>(s.collator_late));
  Line(&out, "mozard_collator_dropped_total", Label("reason", "duplicate"),
       static_cast<double>(s.collator_duplicate));

  Help(&out, "mozard_tile_cache_hits_total", "counter", "Tile lookups served from memory.");
  Line(&out, "mozard_tile_cache_hits_total", "", static_cast<double>(s.tile_hits));
  Help(&out, "mozard_tile_cache_misses_total", "counter", "Tile lookups that had to load.");
  Line(&out, "mozard_tile_cache_misses_total", "", static_cast<double>(s.tile_misses));
  Help(&out, "mozard_tile_cache_prefetched_total", "counter", "Tiles loaded by the prefetcher.");
  Line(&out, "mozard_tile_cache_prefetched_total", "", static_cast<double>(s.tile_prefetched));
  Help(&out, "mozard_tile_cache_evicted_total", "counter", "Tiles dropped for the byte budget.");
  Line(&out, "mozard_tile_cache_evicted_total", "", static_cast<double>(s.tile_evicted));
  Help(&out, "mozard_tile_cache_tiles", "gauge", "Tiles held in memory.");
  Line(&out, "mozard_tile_cache_tiles", "", static_cast<double>(s.tiles));
  Help(&out, "mozard_tile_cache_bytes", "gauge", "Bytes held by the tile cache.");
  Line(&out, "mozard_tile_cache_bytes", "", static_cast<double>(s.tile_bytes));

  if (s.has_stale_tiles) {
    Help(&out, "mozard_stale_tiles", "gauge",
         "Map tiles whose occupancy the localized LiDAR scans contradict (GET /v1/map/stale_tiles).");
    Line(&out, "mozard_stale_tiles", "", static_cast<double>(s.stale_tiles));
    Help(&out, "mozard_stale_tiles_observed", "gauge", "Map tiles the compared scans observed.");
    Line(&out, "mozard_stale_tiles_observed", "", static_cast<double>(s.observed_tiles));
  }

  Help(&out, "mozard_http_requests_total", "counter", "HTTP requests by route and status.");
  for (const auto& [key, n] : requests_) {
    Line(&out, "mozard_http_requests_total",
         Label("route", key.first) + "," + Label("code", std::to_string(key.second)),
         static_cast<double>(n));
  }
  Help(&out, "mozard_http_request_ms", "histogram", "HTTP handling time by route [ms].");
  for (const auto& [route, h] : request_ms_) h.Write("mozard_http_request_ms", Label("route", route), &out);

  Help(&out, "process_resident_memory_bytes", "gauge", "Resident memory size in bytes.");
  Line(&out, "process_resident_memory_bytes", "", static_cast<double>(s.resident_bytes));
  Help(&out, "mozard_uptime_seconds", "gauge", "Seconds since the daemon started.");
  Line(&out, "mozard_uptime_seconds", "", s.uptime_s);
  return out;
}

std::int64_t ResidentBytes() {
  std::ifstream in("/proc/self/statm");
  std::int64_t size = 0, resident = 0;
  if (!(in >> size >> resident)) return 0;
  return resident * static_cast<std::int64_t>(sysconf(_SC_PAGESIZE));
}

}  // namespace mozard::daemon
