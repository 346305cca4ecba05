#pragma once
/// \file The simulated ring-scanning LiDAR of `mozard sim --lidar` (docs/simulation.md, "LiDAR
/// scans"): its settings, the two presets and how they are read from YAML.
///
/// The scans are ray cast against the world (ground, pavements and curb faces, buildings, parked
/// cars, vegetation, poles, road markings) and written as `lidar/<stamp>.bin` (KITTI layout,
/// LiDAR frame L, T_BL of the rig in session.yaml).

#include <string>

namespace mozard::config {
class Section;
}

namespace mozard::sim {

/// A spinning multi-beam LiDAR. The defaults are a Velodyne HDL-64E at 10 Hz (beams spaced
/// uniformly over the vertical field, which the real sensor does not quite do).
struct LidarOptions {
  std::string preset = "hdl64";         ///< the preset the values started from (reported only)
  int beams = 64;                       ///< rings, 1..256
  double elevation_max_deg = 2.0;       ///< the highest beam [deg], up is positive
  double elevation_min_deg = -24.8;     ///< the lowest beam [deg]
  double azimuth_resolution_deg = 0.1728;  ///< between two firings of a beam [deg]
  double max_range_m = 120;             ///< no return beyond [m]
  double min_range_m = 0.9;             ///< no return closer [m]
  double range_sigma_m = 0.02;          ///< range noise along the ray (1 sigma) [m]
  double intensity_sigma = 0.03;        ///< noise on the intensity (0..1)
  double dropout_probability = 0.0;     ///< a return is lost with this probability
  /// Scans written per second: the LiDAR ticks are at 10 Hz, so 10 / n for an integer n
  /// (10, 5, 2, 1, 0.5, ...). Curbs (when written) stay at 10 Hz.
  double scan_rate_hz = 2;

  bool IsValid(std::string* error) const;
  /// Every how many 10 Hz LiDAR ticks a scan is written.
  int EveryLidarTicks() const;
  /// Rays per scan (beams x azimuth steps).
  int RaysPerScan() const;
};

/// "hdl64" (Velodyne HDL-64E) or "vlp32" (Velodyne VLP-32C: 32 beams, +15 to -25 deg, 0.2 deg at
/// 10 Hz, 200 m, 3 cm). False for another name (options untouched).
bool LidarPreset(const std::string& name, LidarOptions* options);

/// Reads a LiDAR section: an optional `preset:` first (the values start from it), then any
/// LidarOptions key by its field name; validated (the error names the key).
void ReadOptions(config::Section& section, LidarOptions* options);

/// `--lidar ARG`: a preset name, or a YAML file with the keys of ReadOptions at its top level
/// (or in a `lidar:` block, as in a --sensors file). False with "<file>:<line>: ..." messages.
bool LoadLidarOptions(const std::string& preset_or_file, LidarOptions* options, std::string* error);

/// The settings as YAML lines, each indented by `indent` spaces (ReadOptions reads them back).
std::string LidarOptionsYaml(const LidarOptions& options, int indent);

}  // namespace mozard::sim
