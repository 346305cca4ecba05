#pragma once
/// \file The road-marking map layer: compact strokes and polylines per painted marking, built from
/// the marking points of a session's scans (docs/road_markings.md, "Map"), stored as generic
/// elements of the layer `road_markings` (payload: docs/formats.md, "Road-marking elements").

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/map_elements.h"
#include "mozard/plugin.h"
#include "mozard/road_markings/extractor.h"

namespace mozard {
namespace config {
class Section;
}
namespace road_markings {

inline constexpr const char* kLayer = "road_markings";

/// One marking: a strip of `width` along `vertices` (the centre line, in M). A `patch` is a short
/// painted stroke (lane dash, stop line, crossing bar, part of an arrow: two vertices); a `line`
/// a longer one, possibly bent (edge lines: two or more vertices).
struct MarkingElement {
  enum class Kind : std::uint8_t { kPatch = 1, kLine = 2 };
  Kind kind = Kind::kPatch;
  float width_m = 0.15f;
  int observations = 0;  ///< scans that saw it when it was built (the most of its cells)
  /// A line cut into map elements of at most `max_element_length_m` continues beyond an open
  /// end in the next element: the tracker takes along-road information only from closed ends.
  bool open_start = false, open_end = false;
  std::vector<Eigen::Vector3d> vertices;
  double Length() const;
};
const char* ToString(MarkingElement::Kind kind);

/// Payload bytes of an element (docs/formats.md) and back. Decode refuses truncated or
/// inconsistent payloads with a message.
std::vector<std::uint8_t> EncodeMarking(const MarkingElement& element);
bool DecodeMarking(const std::vector<std::uint8_t>& data, MarkingElement* element, std::string* error);
/// The generic element of the layer (bounding box = vertices +- width/2, conservatively).
GenericElement ToGeneric(const MarkingElement& element, SessionId session, VertexId source_vertex);

struct MarkingMapOptions {
  double max_time_offset_s = 0.1;  ///< [s] a scan farther from every vertex (no interpolation) is dropped
  double max_interpolation_gap_s = 0.5;  ///< [s] scans between two vertices this close are interpolated
  double cell_m = 0.1;             ///< [m] accumulation grid in M
  int min_observations = 2;        ///< cells whose surroundings (observation_cell_m) fewer scans
                                   ///< saw bright are dropped (frames, not points)
  double observation_cell_m = 0.5;  ///< [m] where the scans are counted (rings sample the paint sparsely)
  double cluster_gap_m = 0.3;      ///< [m] cells this close belong to one group (< the 0.5 m between zebra bars)
  double stroke_inlier_m = 0.2;    ///< [m] half width of a straight stroke's band (RANSAC inliers)
  double stroke_gap_m = 0.4;       ///< [m] a gap along a stroke this long ends it (< the 0.5 m between zebra bars)
  double min_stroke_length_m = 0.3;   ///< [m] shorter remainders are dropped
  double max_stroke_width_m = 1.0;    ///< [m] strokes are at most this wide
  double min_fill = 0.2;           ///< share of a stroke's rectangle with cells, below: dropped
  double line_length_m = 6.0;      ///< [m] strokes at least this long are lines, shorter ones patches
  double chain_distance_m = 0.5;   ///< [m] line pieces whose ends are this close ...
  double chain_angle_deg = 15.0;   ///< ... and turn by at most this are one polyline
  double simplify_m = 0.05;        ///< [m] polyline simplification tolerance (Douglas-Peucker)
  double max_element_length_m = 20.0;  ///< [m] longer lines are stored as several elements
  double block_m = 16.0;           ///< [m] processing blocks (bounds a stroke's RANSAC)
  int ransac_iterations = 200;
  bool merge = true;               ///< leave out what the map already has (multi-session merge)
  double merge_distance_m = 0.2;   ///< [m] a cell within this of an existing element is already mapped
  /// [m] a new patch (dash, bar) the map's patches miss this much of is stored whole: the
  /// sessions before saw it split or cut short (MergeWithMap)
  double recover_min_m = 0.3;
  int seed = 1;

  bool IsValid(std::string* error) const;
};
void ReadOptions(config::Section& section, MarkingMapOptions* options);

struct MarkingMapSummary {
  int scans = 0, scans_used = 0, scans_far_in_time = 0;
  std::int64_t marking_points = 0;  ///< extracted over all used scans
  std::int64_t cells = 0, cells_kept = 0, cells_merged = 0;
  /// Multi-session merge of patches: left out (the map has them whole), stored whole because the
  /// map had them only in part (split or cut short), new (the map had nothing there).
  int patches_merged = 0, patches_recovered = 0;
  int clusters = 0, patches = 0, lines = 0;
  double line_length_m = 0, patch_length_m = 0;
  std::int64_t stored_bytes = 0;  ///< payload bytes written (as the map store encodes them)
  std::string BriefReport() const;
};

/// Cells of painted road: the grid of marking points in M, with the scans that saw each.
struct MarkingCell {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  int observations = 0;
};

/// Map building from cells (the deterministic core of BuildMarkingLayer): clusters, strokes,
/// polylines.
std::vector<MarkingElement> ParameterizeMarkings(const std::vector<MarkingCell>& cells,
                                                 const MarkingMapOptions& options,
                                                 MarkingMapSummary* summary);

/// The multi-session merge: what a session with these cells adds to a map that already has
/// `existing` (the map's elements near the cells). Cells within merge_distance_m of an existing
/// line are left out (what remains of a line joins as more line). The rest is parameterized; a
/// new patch the existing patches cover to within `recover_min_m` of its length is left out, one
/// they cover less (a dash split in two, or cut short, by the sessions before) is stored whole.
/// The tracker's mask is the union (the maximum) of the strips, so the dash is whole again
/// without rewriting what the earlier sessions stored.
std::vector<MarkingElement> MergeWithMap(const std::vector<MarkingCell>& cells,
                                         const std::vector<MarkingElement>& existing,
                                         const MarkingMapOptions& options, MarkingMapSummary* summary);

/// The plugin's map building: every scan of the session, its marking points moved into M with the
/// (interpolated) vertex pose, accumulated, merged with `input.existing`, parameterized.
bool BuildMarkingLayer(const plugin::MapBuildInput& input, const SensorRig& rig,
                       const MarkingExtractorOptions& extractor, const MarkingMapOptions& options,
                       plugin::MapLayerSink* sink, MarkingMapSummary* summary, std::string* error);

}  // namespace road_markings
}  // namespace mozard
