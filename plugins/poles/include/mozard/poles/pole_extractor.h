#pragma once
/// \file Pole extraction from one LiDAR scan (docs/poles.md, "Extraction"): street lamps, sign
/// posts, traffic lights, bollards and tree trunks as vertical cylinders.
///
/// The recipe, all thresholds in metres:
///   1. points to the frame B (T_BL), those within `max_range_m` (horizontal) and beyond
///      `min_range_m` (the vehicle itself);
///   2. the ground: the lowest point of each `ground_cell_m` cell (and its 8 neighbours, so a cell
///      with only a pole's points in it still finds the road beside it); a point's height is
///      its z above that;
///   3. a grid of `cell_m` cells, each with the heights it holds as 0.25 m bins up to 8 m;
///   4. isolation per height layer: from `slab_min_m` to `slab_max_m` in layers of `layer_m`,
///      the 8-connected components of the cells occupied in each layer; a *segment* is one that
///      fits in `max_diameter_m` with no other cell of the layer within `isolation_m` of its box.
///      A pole beside a hedge, a parked car or a low wall is not isolated in the low layers but
///      is above them; segments stack into a candidate when their boxes touch, across at most
///      `max_gap_m` of layers without one;
///   5. a candidate is a pole when its segments span at least `min_isolated_m` of height and its
///      column (every point over its footprint, isolated or not) rises at least `min_height_m`
///      from at most `max_base_m` above ground with no vertical gap over `max_gap_m`; the height
///      is where the column's continuous run ends;
///   6. position and radius from the candidate's points at its isolated heights: a cylinder seen
///      from one side shows its near half, so the centre is the points' centroid moved away from
///      the sensor by 2r/pi, r = half their extent across the line of sight.

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/measurements.h"
#include "mozard/pose.h"

namespace mozard {
namespace config {
class Section;
}

namespace poles {

struct PoleExtractorOptions {
  double max_range_m = 40.0;     ///< horizontal range of the points used [m]
  double min_range_m = 2.5;      ///< points closer are the vehicle [m]
  double ground_cell_m = 2.0;    ///< cell of the ground's lowest point [m]
  double cell_m = 0.2;           ///< occupancy grid cell [m]
  double slab_min_m = 0.3;       ///< isolation is judged from this above ground: above curbs [m]
  double slab_max_m = 3.25;      ///< ... up to this (above car roofs and hedges) [m]
  double layer_m = 0.5;          ///< ... in layers this high (rounded to 0.25 m bins) [m]
  double min_isolated_m = 0.7;   ///< a pole is isolated over at least this much height [m]
  double max_diameter_m = 0.8;   ///< a pole's footprint fits in this (component box) [m]
  double isolation_m = 0.6;      ///< the ring this wide around the box must be (nearly) free in a layer [m]
  /// Share of that ring's cells that something else may occupy (a hedge's twig, a sign's plate).
  double max_neighbour_share = 0.0;
  double min_height_m = 0.7;     ///< a pole's column rises at least this high above ground [m]
  double max_base_m = 0.6;       ///< ... from at most this above ground [m]
  double max_gap_m = 0.8;        ///< largest vertical gap in its column [m]
  double min_confidence = 0.3;   ///< detections below are dropped (0..1)

  bool IsValid(std::string* error) const;
};

/// Reads the keys of PoleExtractorOptions by field name (without units: `max_range_m`...).
void ReadOptions(config::Section& section, PoleExtractorOptions* options);

/// One detected pole, in the body frame B (position at the ground under it).
struct PoleDetection {
  Eigen::Vector3d position_B = Eigen::Vector3d::Zero();  ///< xy of the axis, z of the ground
  double radius_m = 0;
  double height_m = 0;     ///< above ground (where the column's continuous run ends)
  double range_m = 0;      ///< horizontal distance from the sensor [m]
  /// 0..1: how well the column is covered (vertical extent covered by returns / extent) times how
  /// clear its surroundings are.
  double confidence = 0;
};

struct PoleExtractionSummary {
  std::size_t input_points = 0, used_points = 0, non_finite_points = 0;
  std::size_t components = 0, candidates = 0, poles = 0;
  /// `components`: of all layers; `candidates`: stacks of segments. Dropped by each test: too
  /// wide, not isolated (components in their layer; stacks over too little height), too short /
  /// gappy, low confidence.
  std::size_t too_wide = 0, not_isolated = 0, too_short = 0, low_confidence = 0;
  std::size_t edge_on = 0;  ///< stacks with their line of sight occupied just in front (a surface seen edge-on)
  std::string BriefReport() const;
};

/// A stack of segments that was not taken for a pole, and why (to look at: `mozard extract-poles
/// --png` draws them).
struct RejectedPole {
  Eigen::Vector2d xy_B = Eigen::Vector2d::Zero();  ///< the footprint's centre
  const char* reason = "";  ///< "too wide", "isolated too briefly", "edge-on surface", "no base", ...
};

/// The extractor keeps its grids between calls (no allocation per scan once warm). Not thread
/// safe: one per thread.
class PoleExtractor {
 public:
  explicit PoleExtractor(const PoleExtractorOptions& options = {});
  ~PoleExtractor();
  PoleExtractor(const PoleExtractor&) = delete;
  PoleExtractor& operator=(const PoleExtractor&) = delete;

  const PoleExtractorOptions& options() const { return options_; }

  /// Poles in `points_L` (LiDAR frame) with the LiDAR at `T_BL`; detections in B. Points that
  /// are not finite are skipped and counted (readers refuse such files; this is the last line).
  /// `rejected`, when given, receives the stacks dropped.
  std::vector<PoleDetection> Extract(const std::vector<LidarPoint>& points_L, const Pose& T_BL,
                                     PoleExtractionSummary* summary = nullptr,
                                     std::vector<RejectedPole>* rejected = nullptr);

 private:
  struct Grids;
  PoleExtractorOptions options_;
  std::unique_ptr<Grids> grids_;
};

}  // namespace poles
}  // namespace mozard
