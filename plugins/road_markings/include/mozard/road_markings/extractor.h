#pragma once
/// \file Road-marking points of one LiDAR scan: points on the ground surface whose intensity
/// stands out against the local road intensity (docs/road_markings.md, "Extraction").
///
/// The threshold adapts to the scan: the ground's intensity distribution is histogrammed per
/// `background_cell_m` cell, and a ground point is a marking point when its intensity exceeds the
/// median of the (3 x 3 cell) neighbourhood by `min_contrast_sigmas` robust sigmas and by the
/// factor `min_contrast_ratio`. Both tests are invariant to the sensor's intensity scale (0..1,
/// 0..255) and follow range- and incidence-dependent fall-off, so no number is tuned to one LiDAR.

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/measurements.h"
#include "mozard/pose.h"
#include "mozard/rig.h"

namespace mozard {
namespace config {
class Section;
}
namespace road_markings {

struct MarkingExtractorOptions {
  double min_range_m = 3.0;            ///< [m] horizontal range from the LiDAR, nearer: ignored
  double max_range_m = 30.0;           ///< [m] farther: ignored (grazing rays, sparse rings)
  double ground_cell_m = 0.5;          ///< [m] cell of the lowest-point ground grid
  double ground_tolerance_m = 0.08;    ///< [m] a ground point lies at most this above its cell's lowest
  double max_cell_height_range_m = 0.2;  ///< [m] a cell whose points span more has something
                                         ///< standing in it (wall, car, pole): none is ground
  double ground_plane_tolerance_m = 0.3;  ///< [m] a cell's lowest point this far from the fitted
                                          ///< ground plane is no ground (cars, walls, vegetation)
  double background_cell_m = 2.0;      ///< [m] cells of the intensity background (3 x 3 of them)
  double min_contrast_sigmas = 4.0;    ///< robust sigmas (IQR / 1.349) above the local median
  double min_contrast_ratio = 1.6;     ///< and at least this times the local median
  int min_background_samples = 20;     ///< a median needs this many ground returns (statistics,
                                       ///< not geometry: fewer means no estimate, no markings there)

  bool IsValid(std::string* error) const;
};
void ReadOptions(config::Section& section, MarkingExtractorOptions* options);

/// One marking point in the body frame B.
struct MarkingPoint {
  Eigen::Vector3f p_B = Eigen::Vector3f::Zero();
  float intensity = 0;
  float contrast = 0;  ///< (intensity - local median) / local robust sigma
};

struct MarkingExtraction {
  std::vector<MarkingPoint> points;
  int input_points = 0;
  int in_range = 0;       ///< within [min_range, max_range]
  int ground_points = 0;  ///< of them on the ground surface
  float median_ground_intensity = 0;  ///< over the whole scan (for reports)
  std::string BriefReport() const;
};

/// Checks a scan before it is used: not empty, every coordinate and intensity finite. `what`
/// names the scan in the message ("scan 1776157200000000000: point 17 is not finite").
bool CheckScan(const LidarScan& scan, const std::string& what, std::string* error);

/// T_BL of the rig; without `rig.lidar` the scans are in B (docs/formats.md).
inline Pose LidarInBody(const SensorRig& rig) { return rig.has_lidar ? rig.T_BL : Pose(); }

/// Extracts the marking points of `scan` (LiDAR frame L) into the body frame via T_BL. Reuses
/// its buffers between calls (not thread-safe; one per thread).
class MarkingExtractor {
 public:
  explicit MarkingExtractor(const MarkingExtractorOptions& options = {});
  const MarkingExtractorOptions& options() const { return options_; }
  void Extract(const LidarScan& scan, const Pose& T_BL, MarkingExtraction* out);

 private:
  struct Buffers;
  MarkingExtractorOptions options_;
  std::shared_ptr<Buffers> buffers_;
};

}  // namespace road_markings
}  // namespace mozard
