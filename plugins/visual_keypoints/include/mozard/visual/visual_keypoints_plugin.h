#pragma once
/// \file The visual keypoint modality plugin (the VIZARD baseline): consumes camera frames (all
/// cameras of the rig at one stamp), tracks them against the map's landmarks (MapTracker) and
/// returns constraints on T_MB for the host's graph (GraphCostOptions); builds the landmark layer from sessions with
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
namespace internal {
class WorkerPool;
}

/// What a localized camera frame puts into the host's pose graph (docs/visual.md, "Graph cost").
struct GraphCostOptions {
  /// "pose": one pose constraint per frame, the tracker's estimate with the information of all
  ///   its inliers (landmarks marginalized; the graph cost does not grow with the inliers), for
  ///   frames with at least `pose_min_inliers` inliers; a frame with fewer gets one reprojection
  ///   factor per inlier (fewer than pose_min_inliers: the cost stays bounded), because a pose
  ///   from few points is a poor point to linearize at;
  /// "reprojection_subset": at most `factors_per_camera` reprojection factors per camera,
  ///   spread over the image; "reprojection": one reprojection factor per inlier.
  std::string cost = "pose";
  int pose_min_inliers = 80;    ///< "pose": fewer inliers give reprojection factors; 0: never
  int factors_per_camera = 40;  ///< "reprojection_subset": factors per camera image, >= 4

  bool IsValid(std::string* error) const;
};
void ReadOptions(config::Section& section, GraphCostOptions* options);

/// At most `per_camera` of `matches` per camera, spread over its image: the image is cut into
/// about `per_camera` square cells, and each cell gives its best match (smallest descriptor
/// distance), then its second best, ... `frame_of_camera[c]` holds the keypoints of camera c.
std::vector<LandmarkMatch> SpreadSubset(const std::vector<LandmarkMatch>& matches,
                                        const std::vector<const CameraFrame*>& frame_of_camera,
                                        const std::vector<Camera>& cameras, int per_camera);

struct VisualKeypointsOptions {
  double landmark_radius_m = 60.0;  ///< radius of the landmark query around the prior [m]
  double max_pose_gap_s = 0.25;     ///< map building: images farther from a pose are skipped [s]
  /// Threads that extract features of one frame's images in parallel (one image per thread),
  /// the calling thread included; 1: one after the other in the calling thread.
  int extraction_threads = 2;
  /// Landmarks the host's occupancy layer says are hidden from the cameras (a building, a wall
  /// between them: plugin::MapAccess::Visible) are dropped before matching. Off by default
  /// (docs/evaluation.md, "Visibility"); a host without the service hides nothing.
  bool drop_occluded = false;
  GraphCostOptions graph;           ///< YAML block `graph`
  FeatureOptions features;          ///< YAML block `features` (used when frames have no keypoints)
  TrackerOptions tracker;           ///< YAML block `tracker`
  MapBuilderOptions mapping;        ///< YAML block `mapping`
  /// YAML block `global`: localization without a pose while the host initializes (global_match.h).
  GlobalMatchOptions global;

  bool IsValid(std::string* error) const;
};
/// Reads the plugin's block: landmark_radius_m, max_pose_gap_s, extraction_threads, drop_occluded, graph{},
/// features{}, tracker{}, mapping{}, global{}.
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
  std::unique_ptr<FeatureExtractor> extractor_;  ///< map building
  std::vector<std::unique_ptr<FeatureExtractor>> frame_extractors_;  ///< one per image of a frame
  std::unique_ptr<internal::WorkerPool> pool_;
  std::unique_ptr<MapTracker> tracker_;
  TrackingSummary last_summary_;
  std::optional<Stamp> last_global_attempt_;  ///< GlobalMatchOptions::min_interval_s
  MapBuildSummary last_build_;
};

}  // namespace mozard::visual
