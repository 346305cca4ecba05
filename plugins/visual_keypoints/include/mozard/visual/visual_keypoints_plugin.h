#pragma once
/// \file The visual keypoint modality plugin (the VIZARD baseline): consumes camera frames (all
/// cameras of the rig at one stamp), tracks them against the map's landmarks (MapTracker) and
/// returns reprojection cost constraints on T_MB; builds the landmark layer from sessions with
/// known poses (LandmarkMapBuilder). Exported as `visual_keypoints`.

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "mozard/plugin.h"
#include "mozard/visual/features.h"
#include "mozard/visual/global_match.h"
#include "mozard/visual/map_builder.h"
#include "mozard/visual/map_tracker.h"

namespace mozard::visual {

struct VisualKeypointsOptions {
  double landmark_radius_m = 60.0;  ///< radius of the landmark query around the prior [m]
  double max_pose_gap_s = 0.25;     ///< map building: images farther from a pose are skipped [s]
  FeatureOptions features;          ///< YAML block `features` (used when frames have no keypoints)
  TrackerOptions tracker;           ///< YAML block `tracker`
  MapBuilderOptions mapping;        ///< YAML block `mapping`
  /// YAML block `global`: localization without a pose while the host initializes (global_match.h).
  GlobalMatchOptions global;

  bool IsValid(std::string* error) const;
};
/// Reads the plugin's block: landmark_radius_m, max_pose_gap_s, features{}, tracker{}, mapping{},
/// global{}.
void ReadOptions(config::Section& section, VisualKeypointsOptions* options);

class VisualKeypointsPlugin : public plugin::ModalityPlugin {
 public:
  VisualKeypointsPlugin();
  ~VisualKeypointsPlugin() override;

  std::string name() const override { return "visual_keypoints"; }
  std::vector<plugin::MeasurementType> consumes() const override {
    return {plugin::MeasurementType::kCameraFrames};
  }
  std::vector<plugin::LayerRequest> map_layers() const override {
    return {{layers::kLandmarks, options_.landmark_radius_m}};
  }
  bool Configure(config::Section& options, std::string* error) override;
  bool SetRig(const SensorRig& rig, std::string* error) override;
  plugin::FrameResult Process(const plugin::Measurement& measurement, const plugin::Prior& prior,
                              const plugin::MapAccess& map) override;
  bool BuildMapLayers(const plugin::MapBuildInput& input, plugin::MapLayerSink* sink,
                      std::string* error) override;

  /// Options in use (after Configure).
  const VisualKeypointsOptions& options() const { return options_; }
  /// Sets options directly (tests, tools); false when invalid.
  bool SetOptions(const VisualKeypointsOptions& options, std::string* error);
  /// The tracking summary of the last Process() call (for tools and tests).
  const TrackingSummary& last_summary() const { return last_summary_; }
  /// The summary of the last BuildMapLayers() call.
  const MapBuildSummary& last_build_summary() const { return last_build_; }
  std::string MapBuildReport() const override { return last_build_.BriefReport(); }

 private:
  VisualKeypointsOptions options_;
  SensorRig rig_;
  std::unique_ptr<FeatureExtractor> extractor_;
  std::unique_ptr<MapTracker> tracker_;
  TrackingSummary last_summary_;
  std::optional<Stamp> last_global_attempt_;  ///< GlobalMatchOptions::min_interval_s
  MapBuildSummary last_build_;
};

}  // namespace mozard::visual
