// RoadMarkingsPlugin: the road-marking modality as a mozard::plugin::ModalityPlugin. Per LiDAR
// scan: marking points (extractor.h, the `extractor:` block of config/road_markings.yaml), tracked
// against the map's marking layer (marking_tracker.h, `tracking:`); map building from a session's
// scans (marking_map.h, `map:`).
#include <chrono>

#include <fmt/format.h>

#include "mozard/core/config.h"
#include "mozard/plugin.h"
#include "mozard/road_markings/extractor.h"
#include "mozard/road_markings/marking_map.h"
#include "mozard/road_markings/marking_tracker.h"

namespace mozard::road_markings {

class RoadMarkingsPlugin : public plugin::ModalityPlugin {
 public:
  std::string name() const override { return "road_markings"; }
  std::vector<plugin::MeasurementType> consumes() const override {
    return {plugin::MeasurementType::kLidarScan};
  }
  std::vector<plugin::LayerRequest> map_layers() const override {
    return {{kLayer, tracker_.options().map_radius_m}};
  }
  std::vector<std::string> owned_layers() const override { return {kLayer}; }

  bool Configure(config::Section& options, std::string* error) override {
    MarkingExtractorOptions extractor;
    MarkingMapOptions map;
    MarkingTrackerOptions tracking;
    config::Section e = options.Child("extractor");
    ReadOptions(e, &extractor);
    config::Section m = options.Child("map");
    ReadOptions(m, &map);
    config::Section t = options.Child("tracking");
    ReadOptions(t, &tracking);
    if (!options.Finish(error)) return false;
    extractor_ = MarkingExtractor(extractor);
    map_options_ = map;
    tracker_ = MarkingTracker(tracking);
    return true;
  }

  bool SetRig(const SensorRig& rig, std::string* error) override {
    (void)error;
    rig_ = rig;
    return true;
  }

  plugin::FrameResult Process(const plugin::Measurement& measurement, const plugin::Prior& prior,
                              const plugin::MapAccess& map) override {
    const auto start = std::chrono::steady_clock::now();
    plugin::FrameResult result = Run(measurement, prior, map);
    result.milliseconds =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    return result;
  }

  bool BuildMapLayers(const plugin::MapBuildInput& input, plugin::MapLayerSink* sink,
                      std::string* error) override {
    MarkingMapSummary summary;
    const bool ok = BuildMarkingLayer(input, rig_, extractor_.options(), map_options_, sink, &summary, error);
    tracker_.ClearCache();  // the map changed
    last_build_ = ok ? summary.BriefReport() : std::string();
    return ok;
  }
  std::string MapBuildReport() const override { return last_build_; }

 private:
  plugin::FrameResult Run(const plugin::Measurement& m, const plugin::Prior& prior,
                          const plugin::MapAccess& map) {
    plugin::FrameResult r;
    if (m.type != plugin::MeasurementType::kLidarScan || !m.scan) {
      r.reason = std::string("road_markings consumes LiDAR scans, got ") + plugin::ToString(m.type);
      return r;
    }
    std::string why;
    if (!CheckScan(*m.scan, fmt::format("scan {}", m.stamp.ns), &why)) {
      r.reason = "refused: " + why;
      return r;
    }
    MarkingExtraction extraction;
    extractor_.Extract(*m.scan, LidarInBody(rig_), &extraction);
    if (!prior.valid) {
      r.reason = "no pose prior yet (initializing)";
      r.stats["input_points"] = static_cast<double>(extraction.points.size());
      return r;
    }
    r = tracker_.Track(extraction.points, m.stamp, prior.T_MB.pose, &prior.T_MB.covariance, map);
    r.stats["scan_points"] = static_cast<double>(extraction.input_points);
    return r;
  }

  SensorRig rig_;
  MarkingExtractor extractor_;
  MarkingMapOptions map_options_;
  MarkingTracker tracker_;
  std::string last_build_;
};

}  // namespace mozard::road_markings

MOZARD_PLUGIN(mozard::road_markings::RoadMarkingsPlugin, road_markings)
