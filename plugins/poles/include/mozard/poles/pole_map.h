#pragma once
/// \file The pole map layer (docs/poles.md, "Map"): pole landmarks with observation counts,
/// stored as a generic layer of the map (one element per pole, its payload in docs/formats.md),
/// merged over sessions without rewriting what earlier sessions stored.
///
/// Multi-session merge: a session that sees a pole the map already has does not add a second
/// pole; it stores a *re-observation* element (same layer, payload with the pole's `root`, the
/// element id of the first session's pole) with its own position estimate and observation count.
/// Readers merge a root and its re-observations into one landmark (positions weighted by
/// observations, counts summed). So every session's contribution stays its own (removing a
/// session removes exactly what it added) and the map's R*Tree stays the store's.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/map_elements.h"
#include "mozard/plugin.h"
#include "mozard/poles/pole_extractor.h"

namespace mozard {
namespace config {
class Section;
}

namespace poles {

/// The generic layer's name.
inline constexpr const char* kPoleLayer = "poles";

/// A pole landmark in M: one stored element, or (MergeLandmarks) a root with its re-observations.
struct PoleLandmark {
  ElementId id;              ///< the element (for merged landmarks: the root's)
  ElementId root;            ///< invalid for a root; else the root this re-observes
  SessionId session;
  Eigen::Vector3d position_M = Eigen::Vector3d::Zero();  ///< axis at the ground
  double radius_m = 0, height_m = 0;
  std::int32_t observations = 0;  ///< scans that detected it (merged: summed)
  std::int32_t sessions = 1;      ///< sessions that saw it (merged: the root and re-observations)
};

/// The element of a landmark (box: the cylinder, conservative) and back. Decode refuses a
/// payload of the wrong size or version, or with values that are not finite or out of range.
GenericElement ToElement(const PoleLandmark& pole);
bool FromElement(const GenericElement& element, PoleLandmark* pole, std::string* error);

/// One landmark per root: re-observations are folded into their root (when the root is among the
/// elements; orphaned ones count as roots). Elements that do not decode are skipped and counted.
std::vector<PoleLandmark> MergeLandmarks(const std::vector<GenericElement>& elements,
                                         std::size_t* malformed = nullptr);

struct PoleMapOptions {
  PoleExtractorOptions extractor;    ///< the same as tracking's
  double cluster_radius_m = 0.5;     ///< a detection joins the session's pole this close [m]
  /// A session's pole is kept when detected in at least this share of the scans taken within
  /// `extractor.max_range_m` of it, and in at least 2 scans (both robust to the scan rate).
  double min_detection_ratio = 0.2;
  double merge_radius_m = 0.7;       ///< a session's pole re-observes a map pole this close [m]
  double max_time_offset_s = 0.2;    ///< scans farther in time from a vertex are not used [s]
  bool IsValid(std::string* error) const;
};

/// The keys by field name (`extractor` is not read here: the plugin's `extractor:` block fills
/// it, shared with tracking).
void ReadOptions(config::Section& section, PoleMapOptions* options);

struct PoleMapSummary {
  std::size_t scans = 0, scans_used = 0, detections = 0;
  std::size_t clusters = 0, kept = 0;    ///< the session's poles, and those kept
  std::size_t added = 0, reobserved = 0;  ///< new roots, re-observations of map poles
  double seconds = 0;
  std::string BriefReport() const;
};

/// The map-building step: extracts poles from every scan of `input.session` with its pose
/// (interpolated between the vertices around the scan's stamp), clusters them, keeps those seen
/// often enough, and writes roots and re-observations (against `input.existing`) to `sink`.
bool BuildPoleLayer(const plugin::MapBuildInput& input, const SensorRig& rig, const PoleMapOptions& options,
                    plugin::MapLayerSink* sink, PoleMapSummary* summary, std::string* error);

/// The pose at `stamp` between the vertices around it (linear / slerp), or false when the
/// nearest vertex is farther than `max_offset_s` in time. `vertices` sorted by stamp.
bool PoseAt(const std::vector<MapVertex>& vertices, Stamp stamp, double max_offset_s, Pose* T_MB,
            VertexId* nearest);

}  // namespace poles
}  // namespace mozard
