#pragma once
/// \file Sensor measurements as they enter MOZARD, independent of any middleware (hence
/// "proto-free"): plain structs over Eigen and the standard library.

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/stamp.h"

namespace mozard {

/// Wheel odometry: the body twist measured by the wheels (and yaw-rate sensor) at `stamp`.
/// Integrating it between two stamps gives the relative motion of B.
struct WheelOdometry {
  Stamp stamp;
  Eigen::Vector3d linear_velocity_B = Eigen::Vector3d::Zero();   ///< [m/s], body frame
  Eigen::Vector3d angular_velocity_B = Eigen::Vector3d::Zero();  ///< [rad/s], body frame
};

/// A consumer GNSS fix in WGS84.
struct GnssFix {
  Stamp stamp;
  double latitude_deg = 0.0;
  double longitude_deg = 0.0;
  double altitude_m = 0.0;
  double horizontal_sigma_m = 5.0;  ///< 1-sigma horizontal position uncertainty the receiver reports
  double vertical_sigma_m = 10.0;   ///< 1-sigma vertical uncertainty
};

/// Curb points detected in one LiDAR frame, in the body frame B.
struct CurbObservation {
  Stamp stamp;
  std::vector<Eigen::Vector3f> points_B;
};

/// One LiDAR point: position in the LiDAR frame L and the return intensity.
struct LidarPoint {
  float x = 0, y = 0, z = 0, intensity = 0;
};

/// A raw LiDAR scan in the LiDAR frame L (KITTI .bin layout: float32 x y z intensity).
struct LidarScan {
  Stamp stamp;
  std::vector<LidarPoint> points_L;
};

/// One image keypoint (OpenCV conventions: pixel coordinates, size in pixels, angle in degrees).
struct Keypoint {
  float x = 0, y = 0;
  float size = 0;
  float angle = -1;
  float response = 0;
  std::int32_t octave = 0;
};

/// A grey image, row-major, 8 bit.
struct GrayImage {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> pixels;  ///< width * height bytes
  bool empty() const { return pixels.empty(); }
};

/// Which extractor described a set of binary descriptors. Descriptors of two different known kinds
/// never match (the same bytes mean different tests); kUnknown (keypoints given with the frame,
/// maps made before the kind was stored) is comparable with any kind of the same size.
enum class DescriptorKind : std::uint8_t { kUnknown = 0, kOrb = 1, kBrisk = 2, kFastBrief = 3 };

/// The detector name of a kind ("orb", "brisk", "fast_brief", "unknown").
inline const char* DescriptorKindName(DescriptorKind k) {
  switch (k) {
    case DescriptorKind::kOrb: return "orb";
    case DescriptorKind::kBrisk: return "brisk";
    case DescriptorKind::kFastBrief: return "fast_brief";
    default: return "unknown";
  }
}

/// Whether descriptors of kinds `a` and `b` can be compared (see DescriptorKind).
inline bool DescriptorKindsComparable(DescriptorKind a, DescriptorKind b) {
  return a == DescriptorKind::kUnknown || b == DescriptorKind::kUnknown || a == b;
}

/// One camera's frame: an image, or keypoints with binary descriptors (or both).
struct CameraFrame {
  Stamp stamp;
  std::string camera;  ///< camera name as in the sensor rig
  GrayImage image;     ///< may be empty when keypoints are given
  std::vector<Keypoint> keypoints;
  int descriptor_bytes = 0;              ///< bytes per binary descriptor (32 for ORB)
  std::vector<std::uint8_t> descriptors;  ///< keypoints.size() * descriptor_bytes, row-major
  DescriptorKind descriptor_kind = DescriptorKind::kUnknown;  ///< set by the extractor that made them
};

}  // namespace mozard
