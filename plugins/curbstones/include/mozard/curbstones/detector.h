#pragma once
/// \file A geometric LiDAR curb detector (stands in for the paper's CNN + LiDAR fusion detector of
/// Goga et al., which is not available): ground segmentation, then the elevation step and slope
/// of curb faces along the scan rings of a spinning multi-beam LiDAR (Velodyne HDL-64 in KITTI).
///
///   1. rings: reconstructed from the point order (KITTI: one ring after the other, the azimuth
///      wraps at the end of each ring) or, when that does not give a plausible ring count, by
///      binning the elevation angle;
///   2. ground: a RANSAC plane through the low points near the vehicle, refined per cell of a
///      grid (lowest points of the cell near the plane), giving each point its height above ground;
///   3. along each ring, in azimuth order: a point is a curb point when the ring's height rises
///      (or falls) by a curb-like step [min_step, max_step] within a short horizontal distance,
///      both sides are flat (road and pavement), the low side is ground and the high side is not
///      an obstacle. The points of the step (the curb face and its edge) are kept.
///
/// Output points are in the body frame B (p_B = T_BL * p_L).

#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/measurements.h"
#include "mozard/pose.h"

namespace mozard::config {
class Section;
}

namespace mozard::curbstones {

struct CurbDetectorOptions {
  // rings
  std::string ring_mode = "auto";  ///< "order", "elevation" or "auto" (order, else elevation)
  int expected_rings = 64;         ///< HDL-64
  double min_elevation_deg = -24.9;  ///< elevation binning range (HDL-64E)
  double max_elevation_deg = 2.0;
  // region of interest (LiDAR frame, horizontal range)
  double min_range_m = 2.5;
  double max_range_m = 30.0;
  // ground
  double ground_cell_m = 2.0;           ///< grid cell of the local ground height
  double ground_plane_distance_m = 0.15;  ///< RANSAC inlier distance of the ground plane
  double ground_max_height_m = 0.25;    ///< a point higher than this above ground is not ground
  // the step along a ring
  double window_m = 0.40;     ///< horizontal length of the flat side windows
  double max_gap_m = 0.30;    ///< a larger gap between neighbours of a ring breaks the ring
  int min_window_points = 3;  ///< points needed in each side window
  double min_step_m = 0.06;   ///< curb height range
  double max_step_m = 0.30;
  double max_side_sigma_m = 0.02;   ///< flatness of each side (z standard deviation)
  /// Horizontal extent of the step along the ring: a curb beside the car is crossed obliquely
  /// by the rings, so its face spans tens of cm of the ring's trace (up to ~1 m; longer faces
  /// also admit more false steps on KITTI, see docs/curbstones.md).
  double max_face_width_m = 0.6;
  double max_side_slope = 0.08;     ///< dz/ds of each flat side (ramps are not flat sides)
  double max_low_side_height_m = 0.20;   ///< low side above ground (it must be road)
  double max_high_side_height_m = 0.45;  ///< high side above ground (pavement, not an obstacle)

  bool IsValid(std::string* error) const;
};

/// Reads the `detector:` block of config/curbstones.yaml.
void ReadOptions(config::Section& section, CurbDetectorOptions* options);

struct CurbDetectionSummary {
  int input_points = 0;
  int rings = 0;
  std::string ring_mode;  ///< the mode that was used ("order" or "elevation")
  int ground_points = 0;
  int curb_points = 0;
  int steps = 0;  ///< curb crossings found (one per ring and curb)
  bool ground_found = false;
  std::string BriefReport() const;
};

/// Ring index per point (-1 for points not assigned), by the options' ring_mode.
/// Returns the number of rings; `mode_used` (optional) receives "order" or "elevation".
int ReconstructRings(const std::vector<LidarPoint>& points, const CurbDetectorOptions& options,
                     std::vector<int>* ring, std::string* mode_used = nullptr);

class CurbDetector {
 public:
  explicit CurbDetector(const CurbDetectorOptions& options = {});

  /// Curb points of one scan (LiDAR frame), returned in the body frame: p_B = T_BL * p_L.
  /// Returns false only on invalid options.
  bool Detect(const std::vector<LidarPoint>& scan_L, const Pose& T_BL,
              std::vector<Eigen::Vector3f>* curbs_B, CurbDetectionSummary* summary,
              std::string* error) const;

  const CurbDetectorOptions& options() const { return options_; }

 private:
  CurbDetectorOptions options_;
};

/// Fills `<session>/curbs/` from `<session>/lidar/` (one PCD per scan, same stamp), using the
/// rig's T_BL from session.yaml (identity when the rig has no LiDAR entry). Existing curb files
/// of the same stamps are refused unless `overwrite`. False with a message naming the file.
struct SessionDetectionSummary {
  int scans = 0;
  int written = 0;
  long long curb_points = 0;
  std::string BriefReport() const;
};
bool DetectSessionCurbs(const std::string& session_dir, const CurbDetectorOptions& options,
                        bool overwrite, SessionDetectionSummary* summary, std::string* error);

}  // namespace mozard::curbstones
