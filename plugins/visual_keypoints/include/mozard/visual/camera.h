#pragma once
/// \file Camera projection models in OpenCV's conventions: pinhole with radial-tangential
/// distortion (cv::projectPoints) and equidistant fisheye (cv::fisheye::projectPoints).

#include <Eigen/Core>

#include "mozard/rig.h"

namespace mozard::visual {

/// The numbers of a camera model in a flat form that templated code (Ceres cost functors) uses.
struct CameraIntrinsics {
  CameraModel::Type type = CameraModel::Type::kPinholeRadTan;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  double k[5] = {0, 0, 0, 0, 0};  ///< radtan: k1 k2 p1 p2 k3; equidistant: k1 k2 k3 k4 (k[4] = 0)
  /// Largest normalized radius (radtan: |(x, y)| with x = X/Z) or angle to the optical axis
  /// (equidistant: theta in radians) for which the distortion is monotonic. Beyond it a point
  /// would fold back into the image, so projection refuses it.
  double max_radius = 0;
};

/// A calibrated camera: projection of points in the camera frame C to pixels and back.
class Camera {
 public:
  Camera() = default;
  /// `model` must be valid (CameraModel::IsValid).
  explicit Camera(const CameraModel& model);

  const CameraModel& model() const { return model_; }
  const CameraIntrinsics& intrinsics() const { return intrinsics_; }
  const std::string& name() const { return model_.name; }
  const Pose& T_BC() const { return model_.T_BC; }

  /// Projects a point in C to pixels. False when it is behind the camera or outside the range
  /// where the distortion model is valid (the pixel may still lie outside the image: see InImage).
  /// `J` (optional) receives d(uv)/d(p_C).
  bool Project(const Eigen::Vector3d& p_C, Eigen::Vector2d* uv,
               Eigen::Matrix<double, 2, 3>* J = nullptr) const;
  /// The unit bearing in C of a pixel (z > 0). False when the inversion does not converge.
  bool Unproject(const Eigen::Vector2d& uv, Eigen::Vector3d* bearing) const;
  /// True when the pixel lies inside the image with at least `border` pixels to the edge.
  bool InImage(const Eigen::Vector2d& uv, double border = 0.0) const;

 private:
  CameraModel model_;
  CameraIntrinsics intrinsics_;
};

}  // namespace mozard::visual
