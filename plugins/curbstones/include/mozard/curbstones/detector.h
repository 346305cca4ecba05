#pragma once
/// \file A geometric LiDAR curb detector (stands in for the paper's CNN + LiDAR fusion detector of
/// Goga et al., which is not available) for spinning multi-beam LiDARs (16 to 128 beams; tuned on
/// KITTI's Velodyne HDL-64E). Two methods (`method`, docs/curbstones.md "Detector"):
///
/// `lines` (default):
///   1. rings from the point order (a ring ends where the azimuth wraps; the ring count comes
///      from the data) or, when the order is lost, by binning the elevation angle;
///   2. ground: the lowest point per grid cell, a least-squares plane through those minima with
///      outliers rejected, and per cell the lowest minimum of its 3x3 neighbourhood (clamped to
///      the plane): every point gets its height above ground;
///   3. along each ring: a curb step is a flat window followed, within a short horizontal distance,
///      by another flat window at a curb-like height difference, the low side on the ground and the
///      high side not an obstacle; each step gives one candidate (the middle of its face);
///   4. curb lines: on each side of the vehicle (body frame), RANSAC lines through the candidates,
///      kept when their inliers cover enough metres along the line;
///   5. weak steps on a line extend it;
///   6. tracking along the road (`track_along_road`): each line is followed slab by slab in
///      cross-sections of the ground across it (the lowest point per bin of offset; a rise of curb
///      height, low side road, high side no obstacle), which also sees a curb the rings run along
///      and one that bends; the output points are sampled along the followed curb (or, without
///      tracking, along each straight line within its supported extent): a line, no scatter.
///
/// `step`: the previous detector, kept as the baseline (PCL RANSAC ground plane, the same ring
/// steps, output = the raw step points).
///
/// Output points are in the body frame B (p_B = T_BL * p_L).

#include <Eigen/Core>
#include <string>
#include <vector>

#include "mozard/measurements.h"
#include "mozard/pose.h"

namespace mozard::config {
class Section;
}

namespace mozard::curbstones {

struct CurbDetectorOptions {
  std::string method = "lines";  ///< "lines" (curb lines) or "step" (the previous detector)
  // rings
  std::string ring_mode = "auto";    ///< "order", "elevation" or "auto" (order, else elevation)
  int min_rings = 8;                 ///< auto: the point order is used when it gives a ring count
  int max_rings = 256;               ///<   in [min_rings, max_rings]
  int expected_rings = 64;           ///< elevation binning only (the order gives the count itself)
  double min_elevation_deg = -24.9;  ///< elevation binning range (HDL-64E)
  double max_elevation_deg = 2.0;
  // region of interest (LiDAR frame, horizontal range)
  double min_range_m = 2.5;
  double max_range_m = 30.0;
  // ground
  double ground_cell_m = 2.0;             ///< step: grid cell of the local ground height
  double ground_plane_distance_m = 0.15;  ///< step: RANSAC inlier distance of the ground plane
  double ground_grid_cell_m = 1.0;        ///< lines: cell of the lowest-point ground grid
  double ground_max_height_m = 0.25;      ///< a point higher than this above ground is not ground
  // the step along a ring
  double window_m = 0.40;   ///< horizontal length of the flat side windows
  double max_gap_m = 0.30;  ///< a larger gap between neighbours of a ring breaks the ring
  double ring_spacing_m =
      0.015;                  ///< lines: ring points closer than this to the previous are skipped
  int min_window_points = 3;  ///< points needed in each side window
  double min_step_m = 0.04;   ///< curb height range
  double max_step_m = 0.30;
  double max_side_sigma_m = 0.02;  ///< flatness of each side (z standard deviation)
  /// Horizontal extent of the step along the ring: a curb beside the car is crossed obliquely
  /// by the rings, so its face spans tens of cm of the ring's trace (up to ~1 m; longer faces
  /// also admit more false steps on KITTI, see docs/curbstones.md).
  double max_face_width_m = 0.6;
  double max_side_slope = 0.15;          ///< dz/ds of each flat side (ramps are not flat sides)
  double max_low_side_height_m = 0.20;   ///< low side above ground (it must be road)
  double max_high_side_height_m = 0.45;  ///< high side above ground (pavement, not an obstacle)
  // curb lines (method lines), in the body frame B
  double line_inlier_m = 0.15;       ///< candidate-to-line distance of an inlier
  double line_min_support_m = 3.0;   ///< metres along the line covered by inliers (gaps bridged)
  double line_max_gap_m = 12.0;      ///< a larger gap between inliers ends a line's extent
  double line_max_angle_deg = 25.0;  ///< angle to the vehicle's x axis (curbs along the road)
  double line_min_lateral_m = 1.0;   ///< |y| range of the candidates (the car's own body inside)
  double line_max_lateral_m = 15.0;
  int line_max_per_side = 2;     ///< lines searched on each side of the vehicle
  int line_iterations = 300;     ///< RANSAC hypotheses per line
  double line_spacing_m = 0.10;  ///< output points along a line
  /// Weak steps (at least this high, or min_step_m high but next to an obstacle) do not start
  /// lines but extend the stretches of a line they lie on (0: off).
  double line_extend_min_step_m = 0.025;
  // tracking along the road (method lines): cross-sections across each line, slab by slab
  /// Follow each line along the road in cross-sections (off: the straight line is the output).
  bool track_along_road = true;
  double track_max_gap_m = 8.0;    ///< tracking ends after this without a rise
  double track_slab_m = 0.5;       ///< slab length along the curb (a cross-section per slab)
  double track_window_m = 2.5;     ///< cross-section length where a slab alone shows no rise
  double track_bin_m = 0.1;        ///< lowest point per bin of offset across the curb
  double track_corridor_m = 1.5;   ///< half width of the cross-sections around the line
  double track_max_face_m = 0.3;   ///< a rise climbs within this offset
  double track_tolerance_m = 0.3;  ///< rise-to-prediction distance per slab

  bool IsValid(std::string* error) const;
};

/// Reads the `detector:` block of config/curbstones.yaml.
void ReadOptions(config::Section& section, CurbDetectorOptions* options);

struct CurbDetectionSummary {
  std::string method;
  int input_points = 0;
  int rings = 0;
  std::string ring_mode;  ///< the mode that was used ("order" or "elevation")
  int ground_points = 0;
  int curb_points = 0;
  int steps = 0;             ///< ring steps found (lines: the candidates, weak ones included)
  int lines = 0;             ///< curb lines (method lines)
  double line_length_m = 0;  ///< their total supported length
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

  /// Curb points of one scan (LiDAR frame), appended in the body frame: p_B = T_BL * p_L.
  /// Returns false with a message on invalid options, an empty scan or a non-finite point
  /// (the message names the first such point); a scan without ground gives no curbs (true).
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
