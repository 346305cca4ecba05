#include "mozard/server/collator.h"

#include <cstdio>

#include "mozard/core/config.h"

namespace mozard::server {
namespace {

using plugin::MeasurementType;

int Order(MeasurementType type) { return static_cast<int>(type); }

}  // namespace

SensorData SensorData::From(const WheelOdometry& m) {
  SensorData d;
  d.type = MeasurementType::kWheelOdometry;
  d.stamp = m.stamp;
  d.odometry = m;
  return d;
}
SensorData SensorData::From(const GnssFix& m) {
  SensorData d;
  d.type = MeasurementType::kGnss;
  d.stamp = m.stamp;
  d.gnss = m;
  return d;
}
SensorData SensorData::From(CurbObservation m) {
  SensorData d;
  d.type = MeasurementType::kCurbs;
  d.stamp = m.stamp;
  d.curbs = std::move(m);
  return d;
}
SensorData SensorData::From(LidarScan m) {
  SensorData d;
  d.type = MeasurementType::kLidarScan;
  d.stamp = m.stamp;
  d.scan = std::move(m);
  return d;
}
SensorData SensorData::From(CameraFrame m) {
  SensorData d;
  d.type = MeasurementType::kCameraFrames;
  d.stamp = m.stamp;
  d.camera_frames.push_back(std::move(m));
  return d;
}

plugin::Measurement SensorData::View() const {
  plugin::Measurement m;
  m.type = type;
  m.stamp = stamp;
  switch (type) {
    case MeasurementType::kWheelOdometry: m.odometry = &odometry; break;
    case MeasurementType::kGnss: m.gnss = &gnss; break;
    case MeasurementType::kCurbs: m.curbs = &curbs; break;
    case MeasurementType::kLidarScan: m.scan = &scan; break;
    case MeasurementType::kCameraFrames: m.camera_frames = &camera_frames; break;
  }
  return m;
}

bool CollatorOptions::IsValid(std::string* error) const {
  if (!(max_delay_s >= 0 && max_delay_s <= 60)) {
    if (error) *error = "max_delay_s: must be in [0, 60] seconds";
    return false;
  }
  if (max_queued < 1) {
    if (error) *error = "max_queued: must be >= 1";
    return false;
  }
  return true;
}

void ReadOptions(config::Section& section, CollatorOptions* o) {
  section.Get("max_delay_s", &o->max_delay_s);
  section.Get("max_queued", &o->max_queued);
  section.Validate([o](std::string* e) { return o->IsValid(e); });
}

std::string CollatorStats::BriefReport() const {
  char buf[160];
  std::snprintf(buf, sizeof(buf),
                "collator: %lld pushed, %lld released, %lld late (max %.3f s behind), %lld duplicate",
                static_cast<long long>(pushed), static_cast<long long>(released),
                static_cast<long long>(late), max_lateness.ToSeconds(),
                static_cast<long long>(duplicate));
  return buf;
}

Collator::Collator(const CollatorOptions& options) : options_(options) {}

void Collator::Reset() {
  queue_.clear();
  seen_.clear();
  newest_ = released_ = Stamp();
  any_released_ = false;
  stats_ = CollatorStats();
}

bool Collator::Push(SensorData data) {
  ++stats_.pushed;
  const std::string stream = plugin::ToString(data.type);
  const std::string camera =
      data.type == MeasurementType::kCameraFrames && !data.camera_frames.empty()
          ? data.camera_frames.front().camera
          : std::string();
  const auto seen_key = std::make_tuple(data.stamp.ns, Order(data.type), camera);
  if (seen_.count(seen_key)) {
    ++stats_.duplicate;
    ++stats_.duplicate_by_stream[stream];
    return false;
  }
  const Key group_key(data.stamp.ns, Order(data.type), std::string());
  const bool group_released = any_released_ && data.stamp == released_ &&
                              seen_.count(std::make_tuple(data.stamp.ns, Order(data.type), "#"));
  if (any_released_ && (data.stamp < released_ || group_released)) {
    ++stats_.late;
    ++stats_.late_by_stream[stream];
    const Duration behind = released_ - data.stamp;
    if (stats_.max_lateness < behind) stats_.max_lateness = behind;
    return false;
  }
  seen_.insert(seen_key);
  auto it = queue_.find(group_key);
  if (it != queue_.end() && data.type == MeasurementType::kCameraFrames) {
    for (auto& frame : data.camera_frames) it->second.camera_frames.push_back(std::move(frame));
  } else {
    queue_.emplace(group_key, std::move(data));
  }
  if (newest_ < Stamp(std::get<0>(group_key))) newest_ = Stamp(std::get<0>(group_key));
  return true;
}

std::vector<SensorData> Collator::Release(bool all) {
  std::vector<SensorData> out;
  const Stamp horizon = newest_ - Duration::FromSeconds(options_.max_delay_s);
  while (!queue_.empty()) {
    auto it = queue_.begin();
    const bool overfull = static_cast<int>(queue_.size()) > options_.max_queued;
    if (!all && !overfull && Stamp(std::get<0>(it->first)) > horizon) break;
    released_ = it->second.stamp;
    any_released_ = true;
    seen_.insert(std::make_tuple(released_.ns, std::get<1>(it->first), std::string("#")));
    out.push_back(std::move(it->second));
    queue_.erase(it);
  }
  // Forget what can no longer be confused with a new arrival (anything older is late anyway).
  while (!seen_.empty() && std::get<0>(*seen_.begin()) < released_.ns) seen_.erase(seen_.begin());
  stats_.released += static_cast<std::int64_t>(out.size());
  return out;
}

std::vector<SensorData> Collator::Pop() { return Release(false); }
std::vector<SensorData> Collator::Flush() { return Release(true); }

}  // namespace mozard::server
