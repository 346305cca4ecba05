#pragma once
/// \file The sensor rig: camera models with intrinsics and extrinsics, and the LiDAR extrinsics.

#include <string>
#include <vector>

#include "mozard/pose.h"

namespace mozard {

/// A camera's projection model, in OpenCV's conventions.
struct CameraModel {
  enum class Type {
    kPinholeRadTan,  ///< pinhole + radial-tangential distortion: k1 k2 p1 p2 [k3]
    kEquidistant,    ///< equidistant fisheye (cv::fisheye): k1 k2 k3 k4
  };
  std::string name;
  Type type = Type::kPinholeRadTan;
  int width = 0;
  int height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  std::vector<double> distortion;  ///< as listed for the type
  Pose T_BC;                       ///< camera in body

  /// Checks the numbers against the type; on failure writes why into `error`.
  bool IsValid(std::string* error) const;
};

std::string ToString(CameraModel::Type type);
/// Parses "pinhole-radtan" or "equidistant"; false on anything else.
bool ParseCameraType(const std::string& text, CameraModel::Type* type);

/// Everything about the vehicle's sensors that the estimator needs.
struct SensorRig {
  std::vector<CameraModel> cameras;
  bool has_lidar = false;
  Pose T_BL;  ///< LiDAR in body

  const CameraModel* FindCamera(const std::string& name) const;
  bool IsValid(std::string* error) const;
};

}  // namespace mozard
