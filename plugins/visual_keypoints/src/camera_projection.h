#pragma once
// Templated projection of the camera models (internal): used by Camera and by the Ceres
// reprojection cost functors, so both compute exactly the same function.

#include <cmath>

#include <ceres/jet.h>

#include "mozard/visual/camera.h"

namespace mozard::visual::internal {

/// Normalized image point (x, y) = (X/Z, Y/Z) -> pixel, radial-tangential distortion.
template <typename T>
void DistortRadTan(const CameraIntrinsics& c, const T& x, const T& y, T* u, T* v) {
  const T r2 = x * x + y * y;
  const T radial = T(1.0) + r2 * (T(c.k[0]) + r2 * (T(c.k[1]) + r2 * T(c.k[4])));
  const T xd = x * radial + T(2.0 * c.k[2]) * x * y + T(c.k[3]) * (r2 + T(2.0) * x * x);
  const T yd = y * radial + T(c.k[2]) * (r2 + T(2.0) * y * y) + T(2.0 * c.k[3]) * x * y;
  *u = T(c.fx) * xd + T(c.cx);
  *v = T(c.fy) * yd + T(c.cy);
}

/// Equidistant (cv::fisheye) distortion of the angle theta to the optical axis.
template <typename T>
T DistortTheta(const CameraIntrinsics& c, const T& theta) {
  const T t2 = theta * theta;
  return theta * (T(1.0) + t2 * (T(c.k[0]) + t2 * (T(c.k[1]) + t2 * (T(c.k[2]) + t2 * T(c.k[3])))));
}

/// Projects p_C (3 values) to a pixel (2 values). False when the point is behind the camera or
/// outside the valid range of the distortion model.
template <typename T>
bool ProjectPoint(const CameraIntrinsics& c, const T* p_C, T* uv) {
  using std::atan2;
  using std::sqrt;
  const T& X = p_C[0];
  const T& Y = p_C[1];
  const T& Z = p_C[2];
  if (!(Z > T(1e-6))) return false;
  if (c.type == CameraModel::Type::kPinholeRadTan) {
    const T x = X / Z, y = Y / Z;
    const T r2 = x * x + y * y;
    if (r2 > T(c.max_radius * c.max_radius)) return false;
    DistortRadTan(c, x, y, &uv[0], &uv[1]);
    return true;
  }
  const T rho2 = X * X + Y * Y;
  if (!(rho2 > T(1e-24))) {  // on the optical axis: the limit theta_d / r -> 1
    uv[0] = T(c.fx) * X / Z + T(c.cx);
    uv[1] = T(c.fy) * Y / Z + T(c.cy);
    return true;
  }
  const T rho = sqrt(rho2);
  const T theta = atan2(rho, Z);
  if (theta > T(c.max_radius)) return false;
  const T scale = DistortTheta(c, theta) / rho;
  uv[0] = T(c.fx) * X * scale + T(c.cx);
  uv[1] = T(c.fy) * Y * scale + T(c.cy);
  return true;
}

/// Like ProjectPoint but total (for cost functions, which must evaluate everywhere the solver
/// may step): the distortion range is not checked and the depth is clamped to a small positive
/// value, so a point that moves behind the camera gets a large residual the robust loss bounds,
/// instead of failing the whole evaluation.
template <typename T>
void ProjectPointTotal(const CameraIntrinsics& c, const T* p_C, T* uv) {
  using std::atan2;
  using std::sqrt;
  const T X = p_C[0], Y = p_C[1];
  const T Z = p_C[2] > T(1e-3) ? p_C[2] : T(1e-3);
  if (c.type == CameraModel::Type::kPinholeRadTan) {
    DistortRadTan(c, X / Z, Y / Z, &uv[0], &uv[1]);
    return;
  }
  const T rho2 = X * X + Y * Y;
  if (!(rho2 > T(1e-24))) {
    uv[0] = T(c.fx) * X / Z + T(c.cx);
    uv[1] = T(c.fy) * Y / Z + T(c.cy);
    return;
  }
  const T rho = sqrt(rho2);
  const T scale = DistortTheta(c, atan2(rho, p_C[2])) / rho;
  uv[0] = T(c.fx) * X * scale + T(c.cx);
  uv[1] = T(c.fy) * Y * scale + T(c.cy);
}

}  // namespace mozard::visual::internal
