#pragma once
/// \file Time-ordered collation of all sensor streams before they reach the plugins and the graph.
///
/// Measurements may arrive out of order (different sensor drivers, network). The collator holds
/// them for at most `max_delay_s` of sensor time: a measurement is released once a newer one at
/// least `max_delay_s` later has arrived (or on Flush()), so everything released is in stamp
/// order. A measurement older than one already released is *late*; one whose stream and stamp
/// were already seen is a *duplicate*: both are dropped and counted, never reordered into the past.
/// Camera frames of the rig with the same stamp are grouped into one kCameraFrames measurement.

#include <cstdint>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "mozard/measurements.h"
#include "mozard/plugin.h"
#include "mozard/stamp.h"

namespace mozard::config {
class Section;
}

namespace mozard::server {

/// A measurement that owns its data (the collator's and the Localizer's input).
struct SensorData {
  plugin::MeasurementType type = plugin::MeasurementType::kWheelOdometry;
  Stamp stamp;
  WheelOdometry odometry;
  GnssFix gnss;
  CurbObservation curbs;
  LidarScan scan;
  std::vector<CameraFrame> camera_frames;  ///< one frame per push; grouped on release

  static SensorData From(const WheelOdometry& m);
  static SensorData From(const GnssFix& m);
  static SensorData From(CurbObservation m);
  static SensorData From(LidarScan m);
  static SensorData From(CameraFrame m);
  /// A view for plugin::ModalityPlugin::Process (valid while this object lives).
  plugin::Measurement View() const;
};

struct CollatorOptions {
  double max_delay_s = 0.2;  ///< [s] sensor-time delay a measurement may arrive late by, >= 0
  int max_queued = 100000;   ///< measurements held at most (the oldest are released beyond)

  bool IsValid(std::string* error) const;
};
void ReadOptions(config::Section& section, CollatorOptions* options);

/// Counts since construction (or Reset), per stream name (ToString(MeasurementType)).
struct CollatorStats {
  std::int64_t pushed = 0;
  std::int64_t released = 0;
  std::int64_t late = 0;
  std::int64_t duplicate = 0;
  std::map<std::string, std::int64_t> late_by_stream, duplicate_by_stream;
  Duration max_lateness;  ///< how far behind the released stamp the latest late one was
  std::string BriefReport() const;
};

class Collator {
 public:
  explicit Collator(const CollatorOptions& options = {});

  /// Adds a measurement. False when it was dropped as late or duplicate (and counted).
  bool Push(SensorData data);
  /// Measurements that can be released now, in stamp order (odometry before other types at
  /// equal stamps, so a frame sees the odometry of its own stamp).
  std::vector<SensorData> Pop();
  /// Releases everything held (end of a replay).
  std::vector<SensorData> Flush();
  void Reset();

  const CollatorStats& stats() const { return stats_; }
  std::size_t queued() const { return queue_.size(); }

 private:
  /// (stamp, type order, camera name) -> data; camera frames of one stamp share one entry.
  using Key = std::tuple<std::int64_t, int, std::string>;
  std::vector<SensorData> Release(bool all);

  CollatorOptions options_;
  std::map<Key, SensorData> queue_;
  std::set<std::tuple<std::int64_t, int, std::string>> seen_;  ///< released or queued, pruned
  Stamp newest_;
  Stamp released_;
  bool any_released_ = false;
  CollatorStats stats_;
};

}  // namespace mozard::server
