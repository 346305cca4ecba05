// CurbstonePlugin: the curbstone modality as a mozard::plugin::ModalityPlugin. Map building is
// the parameterization of parameterization.h (the `map:` block of config/curbstones.yaml); per
// LiDAR frame of curb detections, CurbTracker (the `tracking:` block) gives one pose constraint.

#include <chrono>
#include <memory>

#include "mozard/core/config.h"
#include "mozard/curbstones/curb_tracker.h"
#include "mozard/curbstones/parameterization.h"
#include "mozard/plugin.h"

namespace mozard::curbstones {

class CurbstonePlugin : public plugin::ModalityPlugin {
 public:
  CurbstonePlugin() : tracker_(std::make_unique<CurbTracker>()) {}

  std::string name() const override { return "curbstones"; }

  std::vector<plugin::MeasurementType> consumes() const override {
    return {plugin::MeasurementType::kCurbs};
  }

  std::vector<plugin::LayerRequest> map_layers() const override {
    const ReferenceRetrievalOptions& r = tracker_->options().retrieval;
    const double radius = r.r_lookup_m + r.map_radius_m;
    return {{layers::kCurbSplines, radius}, {layers::kCurbPoints, radius}};
  }

  bool Configure(config::Section& options, std::string* error) override {
    CurbMapOptions map_options;
    CurbTrackerOptions tracking_options;
    config::Section map = options.Child("map");
    ReadOptions(map, &map_options);
    config::Section tracking = options.Child("tracking");
    ReadOptions(tracking, &tracking_options);
    // `detector:` configures `mozard detect-curbs` (the detection step), not the plugin.
    if (options.Has("detector")) options.Skip("detector");
    if (!options.ok()) {
      // The sections recorded every problem with file and line; hand them over in one message.
      std::string problems;
      options.Finish(&problems);
      if (error) *error = problems.empty() ? "invalid curbstones options" : problems;
      return false;
    }
    map_options_ = map_options;
    tracker_ = std::make_unique<CurbTracker>(tracking_options);
    return true;
  }

  bool SetRig(const SensorRig& rig, std::string* error) override {
    // Curb detections arrive in the body frame; the rig is not needed.
    (void)rig, (void)error;
    return true;
  }

  plugin::FrameResult Process(const plugin::Measurement& measurement, const plugin::Prior& prior,
                              const plugin::MapAccess& map) override {
    const auto start = std::chrono::steady_clock::now();
    plugin::FrameResult result;
    if (measurement.type != plugin::MeasurementType::kCurbs || !measurement.curbs) {
      result.reason = std::string("curbstones consumes curbs, got ") +
                      plugin::ToString(measurement.type);
    } else if (!prior.valid) {
      result.reason = "no pose prior yet (initializing)";
      result.stats["input_points"] = static_cast<double>(measurement.curbs->points_B.size());
    } else {
      result = tracker_->Track(*measurement.curbs, prior.T_MB.pose, map, &prior.T_MB.covariance);
    }
    result.milliseconds =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    return result;
  }

  bool BuildMapLayers(const plugin::MapBuildInput& input, plugin::MapLayerSink* sink,
                      std::string* error) override {
    CurbMapSummary summary;
    const bool ok = BuildCurbLayers(input, map_options_, sink, &summary, error);
    tracker_->ClearCache();  // the map changed
    last_build_ = ok ? summary.BriefReport() : std::string();
    return ok;
  }

  std::string MapBuildReport() const override { return last_build_; }

 private:
  CurbMapOptions map_options_;
  std::unique_ptr<CurbTracker> tracker_;
  std::string last_build_;
};

}  // namespace mozard::curbstones

MOZARD_PLUGIN(mozard::curbstones::CurbstonePlugin, curbstones)
