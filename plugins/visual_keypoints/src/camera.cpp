#include "mozard/visual/camera.h"

#include <cassert>
#include <cmath>

#include <ceres/jet.h>

#include "camera_projection.h"

namespace mozard::visual {
namespace {

// Largest radius (radtan) / angle (equidistant) from 0 up to `limit` over which the distorted
// radius grows monotonically, found by a fine scan.
double MonotonicRange(const CameraIntrinsics& c, double limit) {
  const int steps = 4000;
  double previous = 0.0;
  for (int i = 1; i <= steps; ++i) {
    const double r = limit * i / steps;
    double distorted;
    if (c.type == CameraModel::Type::kEquidistant) {
      distorted = internal::DistortTheta(c, r);
    } else {
      // Along the diagonal direction, where tangential terms add most; radial part dominates.
      const double radial = 1.0 + r * r * (c.k[0] + r * r * (c.k[1] + r * r * c.k[4]));
      distorted = r * radial;
    }
    if (!(distorted > previous)) return limit * (i - 1) / steps;
    previous = distorted;
  }
  return limit;
}

}  // namespace

Camera::Camera(const CameraModel& model) : model_(model) {
  assert(model.IsValid(nullptr));
  CameraIntrinsics& c = intrinsics_;
  c.type = model.type;
  c.fx = model.fx;
  c.fy = model.fy;
  c.cx = model.cx;
  c.cy = model.cy;
  for (size_t i = 0; i < model.distortion.size() && i < 5; ++i) c.k[i] = model.distortion[i];
  if (c.type == CameraModel::Type::kEquidistant) {
    c.max_radius = MonotonicRange(c, M_PI / 2.0 - 1e-3);
  } else {
    c.max_radius = MonotonicRange(c, 20.0);
  }
}

bool Camera::Project(const Eigen::Vector3d& p_C, Eigen::Vector2d* uv,
                     Eigen::Matrix<double, 2, 3>* J) const {
  if (!J) return internal::ProjectPoint(intrinsics_, p_C.data(), uv->data());
  using Jet = ceres::Jet<double, 3>;
  Jet p[3], out[2];
  for (int i = 0; i < 3; ++i) p[i] = Jet(p_C[i], i);
  if (!internal::ProjectPoint(intrinsics_, p, out)) return false;
  for (int r = 0; r < 2; ++r) {
    (*uv)[r] = out[r].a;
    J->row(r) = out[r].v.transpose();
  }
  return true;
}

bool Camera::Unproject(const Eigen::Vector2d& uv, Eigen::Vector3d* bearing) const {
  const CameraIntrinsics& c = intrinsics_;
  const double xd = (uv.x() - c.cx) / c.fx;
  const double yd = (uv.y() - c.cy) / c.fy;
  if (c.type == CameraModel::Type::kEquidistant) {
    const double theta_d = std::hypot(xd, yd);
    if (theta_d < 1e-12) {
      *bearing = Eigen::Vector3d(xd, yd, 1.0).normalized();
      return true;
    }
    // Newton on theta_d(theta) = theta_d, starting at theta_d.
    double theta = std::min(theta_d, c.max_radius);
    for (int it = 0; it < 30; ++it) {
      const double t2 = theta * theta;
      const double f = internal::DistortTheta(c, theta);
      const double df = 1 + t2 * (3 * c.k[0] + t2 * (5 * c.k[1] + t2 * (7 * c.k[2] + t2 * 9 * c.k[3])));
      if (!(df > 0)) return false;
      const double step = (f - theta_d) / df;
      theta -= step;
      if (std::abs(step) < 1e-14) break;
    }
    if (!(theta >= 0) || theta > c.max_radius + 1e-9) return false;
    if (std::abs(internal::DistortTheta(c, theta) - theta_d) > 1e-9) return false;
    const double s = std::sin(theta) / theta_d;
    *bearing = Eigen::Vector3d(xd * s, yd * s, std::cos(theta));
    return true;
  }
  // Radial-tangential: Gauss-Newton on distort(x, y) = (xd, yd) in normalized coordinates.
  CameraIntrinsics unit = c;
  unit.fx = unit.fy = 1.0;
  unit.cx = unit.cy = 0.0;
  double x = xd, y = yd;
  using Jet = ceres::Jet<double, 2>;
  double residual = 0;
  for (int it = 0; it < 50; ++it) {
    Jet u, v;
    internal::DistortRadTan(unit, Jet(x, 0), Jet(y, 1), &u, &v);
    Eigen::Matrix2d Jd;
    Jd << u.v[0], u.v[1], v.v[0], v.v[1];
    const Eigen::Vector2d r(u.a - xd, v.a - yd);
    residual = r.norm();
    if (residual < 1e-14) break;
    const Eigen::Vector2d step = Jd.lu().solve(r);
    if (!step.allFinite()) return false;
    x -= step.x();
    y -= step.y();
  }
  if (residual > 1e-9 || x * x + y * y > c.max_radius * c.max_radius) return false;
  *bearing = Eigen::Vector3d(x, y, 1.0).normalized();
  return true;
}

bool Camera::InImage(const Eigen::Vector2d& uv, double border) const {
  return uv.x() >= border && uv.y() >= border && uv.x() <= model_.width - 1 - border &&
         uv.y() <= model_.height - 1 - border;
}

}  // namespace mozard::visual
