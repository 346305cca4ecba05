// PolesPlugin: the pole modality as a mozard::plugin::ModalityPlugin (docs/poles.md). Per LiDAR
// scan: PoleExtractor (the `extractor:` block of config/poles.yaml), then PoleTracker (the
// `tracking:` block) against the map's pole layer; map building is BuildPoleLayer (`map:`).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>

#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "mozard/plugin.h"
#include "mozard/poles/pole_extractor.h"
#include "mozard/poles/pole_map.h"
#include "mozard/poles/pole_tracker.h"

namespace mozard::poles {

class PolesPlugin : public plugin::ModalityPlugin {
 public:
  PolesPlugin() : extractor_(std::make_unique<PoleExtractor>()) {}

  std::string name() const override { return "poles"; }
  std::vector<plugin::MeasurementType> consumes() const override { return {plugin::MeasurementType::kLidarScan}; }
  std::vector<plugin::LayerRequest> map_layers() const override {
    return {{kPoleLayer, tracker_.options().map_radius_m}};
  }
  std::vector<std::string> owned_layers() const override { return {kPoleLayer}; }

  bool Configure(config::Section& options, std::string* error) override {
    PoleExtractorOptions extractor_options;
    PoleMapOptions map_options;
    PoleTrackerOptions tracker_options;
    config::Section extractor = options.Child("extractor");
    ReadOptions(extractor, &extractor_options);
    config::Section map = options.Child("map");
    ReadOptions(map, &map_options);
    config::Section tracking = options.Child("tracking");
    ReadOptions(tracking, &tracker_options);
    bool drop_hidden = false;
    options.Get("drop_hidden", &drop_hidden);
    if (!options.ok()) {
      std::string problems;
      options.Finish(&problems);
      if (error) *error = problems.empty() ? "invalid poles options" : problems;
      return false;
    }
    map_options.extractor = extractor_options;
    map_options_ = map_options;
    extractor_ = std::make_unique<PoleExtractor>(extractor_options);
    tracker_ = PoleTracker(tracker_options);
    drop_hidden_ = drop_hidden;
    return true;
  }

  bool SetRig(const SensorRig& rig, std::string* error) override {
    // A rig without a LiDAR is accepted (a session of curbs and cameras only sends no scans);
    // scans that come anyway are refused frame by frame.
    (void)error;
    rig_ = rig;
    return true;
  }

  plugin::FrameResult Process(const plugin::Measurement& m, const plugin::Prior& prior,
                              const plugin::MapAccess& map) override {
    const auto start = std::chrono::steady_clock::now();
    plugin::FrameResult r = Track(m, prior, map);
    r.milliseconds = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    return r;
  }

  bool BuildMapLayers(const plugin::MapBuildInput& input, plugin::MapLayerSink* sink, std::string* error) override {
    PoleMapSummary summary;
    const SensorRig& rig = input.session ? input.session->info().rig : rig_;
    const bool ok = BuildPoleLayer(input, rig, map_options_, sink, &summary, error);
    last_build_ = ok ? summary.BriefReport() : std::string();
    return ok;
  }
  std::string MapBuildReport() const override { return last_build_; }

 private:
  plugin::FrameResult Track(const plugin::Measurement& m, const plugin::Prior& prior, const plugin::MapAccess& map) {
    plugin::FrameResult r;
    if (m.type != plugin::MeasurementType::kLidarScan || !m.scan) {
      r.reason = std::string("poles consumes LiDAR scans, got ") + plugin::ToString(m.type);
      return r;
    }
    const LidarScan& scan = *m.scan;
    r.stats["input_points"] = static_cast<double>(scan.points_L.size());
    if (scan.points_L.empty()) {
      r.reason = "scan at " + std::to_string(scan.stamp.ns) + " ns has no points";
      return r;
    }
    std::size_t bad = 0;
    for (const LidarPoint& p : scan.points_L)
      if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z) || !std::isfinite(p.intensity)) ++bad;
    if (bad > 0) {
      r.reason = "scan at " + std::to_string(scan.stamp.ns) + " ns has " + std::to_string(bad) +
                 " points that are not finite (NaN/Inf): refused";
      return r;
    }
    if (!rig_.has_lidar) {
      r.reason = "the sensor rig has no lidar (rig.lidar.T_BL in session.yaml): scans cannot be placed";
      return r;
    }
    if (!prior.valid) {
      r.reason = "no pose prior yet (initializing)";
      return r;
    }
    const auto t0 = std::chrono::steady_clock::now();
    PoleExtractionSummary es;
    const std::vector<PoleDetection> detections = extractor_->Extract(scan.points_L, rig_.T_BL, &es);
    const double extract_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    const Eigen::Vector3d p = prior.T_MB.pose.translation();
    std::size_t malformed = 0;
    std::vector<PoleLandmark> poles =
        MergeLandmarks(map.Generic(kPoleLayer, Disc{p.x(), p.y(), tracker_.options().map_radius_m}), &malformed);
    const std::size_t hidden = drop_hidden_ ? DropHidden(map, prior.T_MB.pose * rig_.T_BL.translation(), &poles) : 0;
    const auto t1 = std::chrono::steady_clock::now();
    r = tracker_.Track(m.stamp, detections, prior.T_MB, poles);
    if (drop_hidden_) r.stats["hidden_poles"] = static_cast<double>(hidden);
    r.stats["input_points"] = static_cast<double>(scan.points_L.size());
    r.stats["extract_ms"] = extract_ms;
    r.stats["track_ms"] = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t1).count();
    if (malformed > 0) r.stats["malformed_map_poles"] = static_cast<double>(malformed);
    return r;
  }

  // Map poles the host's occupancy layer hides from the LiDAR (plugin::MapAccess::Visible, the
  // pole's axis 1 m above its foot, or half its height when lower) leave the candidates.
  static std::size_t DropHidden(const plugin::MapAccess& map, const Eigen::Vector3d& sensor_M,
                                std::vector<PoleLandmark>* poles) {
    std::vector<Eigen::Vector3d> points;
    points.reserve(poles->size());
    for (const PoleLandmark& pole : *poles)
      points.push_back(pole.position_M + Eigen::Vector3d(0, 0, std::min(1.0, 0.5 * pole.height_m)));
    std::vector<std::uint8_t> visible;
    map.Visible(sensor_M, points, &visible);
    std::size_t kept = 0;
    for (std::size_t i = 0; i < poles->size(); ++i)
      if (i >= visible.size() || visible[i]) (*poles)[kept++] = (*poles)[i];
    const std::size_t hidden = poles->size() - kept;
    poles->resize(kept);
    return hidden;
  }

  bool drop_hidden_ = false;  // `drop_hidden` (config/poles.yaml), off by default
  SensorRig rig_;
  PoleMapOptions map_options_;
  std::unique_ptr<PoleExtractor> extractor_;
  PoleTracker tracker_;
  std::string last_build_;
};

}  // namespace mozard::poles

MOZARD_PLUGIN(mozard::poles::PolesPlugin, poles)
