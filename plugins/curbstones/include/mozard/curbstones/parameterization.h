#pragma once
/// \file Curbstone parameterization (paper §III-C, "Map Extension"): a session's curb cloud in the
/// map frame M becomes open cubic B-splines, with raw voxelized points where no spline fits.
///
///   1. voxel grid (leaf 0.30 m), keeping the mean of each voxel;
///   2. Euclidean clustering (tolerance 2.0 m) into large segments;
///   3. sub-clusters of at most 20 m extent, each validated by SVD (length / width ratio);
///   4. per sub-cluster, an open cubic B-spline (0.25 control points per metre, at least 4; 20 for
///      wide segments) fitted by squared-distance minimization (Wang et al. 2006) started from
///      point-distance minimization, in a RANSAC-like loop over random thirds of the points that
///      keeps the spline with the best goodness score GS;
///   5. the raw voxelized points when the ratio test or the fit fails.
///
/// Also here: attaching curb observations (body frame) to the map vertex nearest in time, and the
/// whole map-building step of the plugin (session -> MapLayerSink).

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/map_elements.h"
#include "mozard/measurements.h"
#include "mozard/plugin.h"
#include "mozard/curbstones/session_merge.h"

namespace mozard::config {
class Section;
}

namespace mozard::curbstones {

/// Options of the parameterization; defaults are the paper's values where it gives one.
struct ParameterizationOptions {
  // 1. subsampling
  double voxel_leaf_m = 0.30;  ///< voxel grid leaf; the mean of each voxel is kept [m]
  /// Voxels whose points come from fewer distinct observations (frames) are dropped as noise
  /// before clustering (ours: a curb is detected in many frames of a drive, a false detection in
  /// one; isolated false detections otherwise join curbs into wide clusters that fail the SVD
  /// test). Counted in frames, not points: a sparse detector puts one point per frame into a
  /// curb voxel, a dense one tens, a stray detection one either way. 1 = keep every voxel, the
  /// paper's pipeline.
  int min_voxel_observations = 3;
  /// ... or, where fewer frames could have seen the voxel (a map from scans far apart: KITTI's
  /// 10 scans 10 m apart), this fraction of the frames whose vehicle was within
  /// `visibility_range_m` of it (at least 1). A stray detection is 1 of the ~40 frames that pass
  /// a spot of a simulated street, a curb seen by 1 of 3 scans is kept.
  double min_voxel_fraction = 0.1;
  double visibility_range_m = 30.0;  ///< frames farther from a voxel could not have seen it [m]
  // 2. clustering
  double cluster_tolerance_m = 2.0;  ///< Euclidean clustering distance [m]
  int min_cluster_voxels = 3;        ///< smaller clusters are dropped as noise
  // 3. sub-clusters and the SVD ratio test
  double max_subcluster_extent_m = 20.0;  ///< split until the extent along the main axis fits [m]
  /// SVD test: ratio of the singular values (spread along the major / the minor axis).
  double min_length_width_ratio = 2.0;
  /// A sub-cluster that fails the ratio test but is longer than this is split once more in two
  /// (a closed roundabout ring becomes two arcs) before it falls back to raw points [m].
  double resplit_min_extent_m = 8.0;
  /// Width (sqrt(12) * standard deviation along the minor axis, the extent of a uniform
  /// spread) above which a segment is "wide" (intersection, curve, roundabout) and gets
  /// `wide_control_points` [m].
  double wide_segment_width_m = 1.0;
  int min_fit_voxels = 8;  ///< fewer voxels: raw points
  // 4. spline fit
  double control_points_per_m = 0.25;  ///< along the approximate (geodesic) length
  int min_control_points = 4;
  int wide_control_points = 20;
  int ransac_iterations = 10;           ///< random subsets tried per sub-cluster
  double ransac_subset_fraction = 1.0 / 3.0;  ///< the paper's "one third of the points"
  int pdm_iterations = 3;               ///< point-distance steps (foot point + least squares)
  int sdm_iterations = 10;              ///< squared-distance steps after PDM
  double smoothing_weight = 1e-3;       ///< bending energy weight (keeps sparse fits well posed)
  double inlier_distance_m = 0.30;      ///< "near" in the goodness score [m]
  double score_sample_spacing_m = 0.30; ///< spline samples used by the goodness score [m]
  double min_goodness = 0.5;            ///< GS below this: the fit failed, raw points are kept
  /// A segment fitted with the length-based count whose GS is below this is refitted with
  /// `wide_control_points` (a bend inside a sub-cluster that the SVD width misses); the wide
  /// fit is kept when its GS is at least `refit_min_gain` higher. 0 disables (paper's rule only).
  double refit_below_goodness = 0.98;
  double refit_min_gain = 0.03;
  std::uint64_t seed = 1;               ///< random subsets are reproducible

  bool IsValid(std::string* error) const;
};

/// Reads the `map:` block of config/curbstones.yaml (keys as the field names above).
void ReadOptions(config::Section& section, ParameterizationOptions* options);

/// A curb point in M with the map vertex whose pose placed it there and the observation
/// (frame) it came from.
struct TaggedPoint {
  Eigen::Vector3d p_M = Eigen::Vector3d::Zero();
  VertexId vertex;
  std::int64_t observation = 0;  ///< the frame's stamp [ns] (AttachObservations); any frame id
  /// Where the vehicle was for that frame (xy in M); without it (has_origin false) a voxel needs
  /// min_voxel_observations frames.
  Eigen::Vector2d origin_M = Eigen::Vector2d::Zero();
  bool has_origin = false;
};

/// What happened to one sub-cluster.
struct SegmentReport {
  int voxels = 0;
  Eigen::Vector2d centre_M = Eigen::Vector2d::Zero();  ///< centroid of the voxel means (xy)
  double length_m = 0.0;       ///< extent along the major axis
  double width_m = 0.0;        ///< sqrt(12) * standard deviation along the minor axis
  bool wide = false;
  bool spline = false;         ///< false: stored as raw points
  std::string fallback_reason; ///< "ratio", "too few points", "fit", "score" when !spline
  int control_points = 0;
  double goodness = 0.0;       ///< GS of the kept spline (0 when none)
  double rms_m = 0.0;          ///< RMS distance of the sub-cluster's voxel means to the spline
  std::int64_t bytes = 0;      ///< what is stored for it (spline or raw points), mapdb encoding
  std::int64_t voxel_bytes = 0;  ///< its voxel means stored as raw points, mapdb encoding
};

/// Report of one parameterization run.
struct ParameterizationSummary {
  int input_points = 0;
  int voxels = 0;
  int clusters = 0;
  int sparse_voxels = 0;   ///< voxels below min_voxel_observations (dropped before clustering)
  int dropped_voxels = 0;  ///< in clusters below min_cluster_voxels
  int segments = 0;        ///< sub-clusters
  int splines = 0;
  int fallbacks = 0;       ///< sub-clusters stored as raw points
  int fallback_points = 0;
  double rms_m = 0.0;      ///< RMS distance of all spline-covered voxel means to their spline
  double goodness_min = 0.0, goodness_median = 0.0, goodness_mean = 0.0;
  /// Payload sizes as the map store encodes them (mapdb::EncodedSize, mozard/mapdb/codec.h).
  std::int64_t spline_bytes = 0;
  std::int64_t fallback_bytes = 0;
  /// The baseline: every segment's voxel means stored as raw points (the sum of the segments'
  /// voxel_bytes; sparse voxels and small clusters, which are not stored, not counted).
  std::int64_t voxel_bytes = 0;
  std::int64_t raw_bytes = 0;    ///< all input points stored as one raw point set
  std::vector<SegmentReport> segment_reports;

  /// voxel_bytes / (spline_bytes + fallback_bytes): both sides in the store's compact encoding,
  /// like for like (0 when nothing is stored).
  double CompressionVsVoxels() const;
  /// The segments' voxel means as an uncompressed cloud (float x, y, z: kFloatPointBytes per
  /// point, the layout of a binary PCD) / what the store keeps (0 when nothing is stored).
  double CompressionVsFloatVoxels() const;
  static constexpr int kFloatPointBytes = 12;
  std::string BriefReport() const;
  std::string FullReport() const;
};

/// The map elements of a parameterization (ids and session left for the caller).
struct CurbLayers {
  std::vector<CurbSpline> splines;
  std::vector<CurbPoints> point_sets;
};

/// The parameterization of a curb cloud in M. Deterministic for a given options.seed.
class CurbParameterization {
 public:
  explicit CurbParameterization(const ParameterizationOptions& options = {});

  /// Parameterizes `points` into `layers` (appended). Each element's source_vertex is the vertex
  /// most of its points came from. Returns false only on invalid options (message in `error`).
  /// `frame_origins`: where the vehicle was in every frame of the session (xy in M), for
  /// min_voxel_fraction; null = the origins of the points' frames (the same unless points were
  /// left out before, e.g. by map.merge).
  bool Run(const std::vector<TaggedPoint>& points, CurbLayers* layers,
           ParameterizationSummary* summary, std::string* error,
           const std::vector<Eigen::Vector2d>* frame_origins = nullptr) const;

  const ParameterizationOptions& options() const { return options_; }

 private:
  ParameterizationOptions options_;
};

/// Goodness score of a spline against points: (#spline samples within `inlier_distance` of a
/// point / #samples) * (#points within `inlier_distance` of a sample / #points), samples every
/// `sample_spacing` in arc length. In [0, 1].
double GoodnessScore(const CurbSpline& spline, const std::vector<Eigen::Vector3d>& points,
                     double inlier_distance, double sample_spacing);

/// GoodnessScore, also giving its second factor (#points near a sample / #points).
double GoodnessFactors(const CurbSpline& spline, const std::vector<Eigen::Vector3d>& points,
                       double inlier_distance, double sample_spacing, double* point_fraction);

/// RMS of the distances of `points` to the curve (closest point by projection).
double RmsDistance(const CurbSpline& spline, const std::vector<Eigen::Vector3d>& points);

// ---- attaching observations ------------------------------------------------------------------

struct AttachOptions {
  double max_time_offset_s = 0.5;  ///< observations farther in time from every vertex are dropped
  bool IsValid(std::string* error) const;
};

struct AttachSummary {
  int observations = 0;
  int attached = 0;
  int dropped_far_in_time = 0;
  int points = 0;
};

/// Attaches each observation to the vertex nearest in stamp (vertices sorted by stamp) and
/// transforms its points into M with the pose at the observation's stamp: interpolated between
/// the two vertices around it when they are at most 2 max_time_offset_s apart, else the nearest
/// vertex's T_MB. Appends to `out`.
void AttachObservations(const std::vector<MapVertex>& vertices,
                        const std::vector<CurbObservation>& observations,
                        const AttachOptions& options, std::vector<TaggedPoint>* out,
                        AttachSummary* summary);

// ---- the plugin's map-building step ----------------------------------------------------------

struct CurbMapOptions {
  AttachOptions attach;
  ParameterizationOptions parameterization;
  CurbMergeOptions merge;  ///< session_merge.h (off by default)
  bool IsValid(std::string* error) const;
};

/// Reads the `map:` block: `max_time_offset_s`, the parameterization keys and `merge:`.
void ReadOptions(config::Section& section, CurbMapOptions* options);

struct CurbMapSummary {
  AttachSummary attach;
  ParameterizationSummary parameterization;
  CurbMergeSummary merge;  ///< elements not stored because the map had them
  std::string BriefReport() const;
};

/// Builds the curb layers of `input.session` (its curbs/ read through SessionReader) against the
/// vertex poses of `input.vertices`, and writes splines (layers::kCurbSplines) and fallback point
/// sets (layers::kCurbPoints) to `sink`, tagged with `input.session_id` and their source vertex;
/// with options.merge.enabled and `input.existing`, minus the repeats of existing curbs.
/// A session without curbs gives no elements and returns true. False (with a message naming the
/// file) when a curb file cannot be read, or the input or options are invalid.
bool BuildCurbLayers(const plugin::MapBuildInput& input, const CurbMapOptions& options,
                     plugin::MapLayerSink* sink, CurbMapSummary* summary, std::string* error);

}  // namespace mozard::curbstones
