#include "mozard/core/linalg.h"

#include <cmath>

#include "linalg_decompose.h"

namespace mozard::linalg {

SymmetricEigen<2> EigenSymmetric(const Eigen::Matrix2d& a) { return detail::Decompose<2>(a); }
SymmetricEigen<3> EigenSymmetric(const Eigen::Matrix3d& a) { return detail::Decompose<3>(a); }

Eigen::Vector2d EigenvaluesSymmetric(const Eigen::Matrix2d& a) { return detail::Values<2>(a); }

Eigen::Matrix3d NearestRotation(const Eigen::Matrix3d& m) {
  // m = R P with P = (m^T m)^(1/2); through the eigen-decomposition of m^T m, not an SVD (one
  // solver less to instantiate).
  const SymmetricEigen<3> e = detail::Decompose<3>(Eigen::Matrix3d(m.transpose() * m));
  const Eigen::Vector3d inv_sqrt = e.values.cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
  return m * e.vectors * inv_sqrt.asDiagonal() * e.vectors.transpose();
}

Eigen::Quaterniond RotationBetween(const Eigen::Vector3d& from, const Eigen::Vector3d& to) {
  const Eigen::Vector3d a = from.normalized(), b = to.normalized();
  const double c = a.dot(b);
  if (c < -1.0 + 1e-12) {  // opposite: a half turn about any axis normal to `from`
    return Eigen::Quaterniond(Eigen::AngleAxisd(EIGEN_PI, a.unitOrthogonal()));
  }
  const Eigen::Vector3d axis = a.cross(b);  // |axis| = sin(angle)
  const double s = std::sqrt(2.0 * (1.0 + c));  // = 2 cos(angle / 2)
  return Eigen::Quaterniond(0.5 * s, axis.x() / s, axis.y() / s, axis.z() / s).normalized();
}

}  // namespace mozard::linalg
