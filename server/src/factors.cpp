#include "mozard/server/factors.h"

#include <Eigen/Eigenvalues>

namespace mozard::server {
namespace {

template <int N>
Eigen::Matrix<double, N, N> SqrtOfPsd(const Eigen::Matrix<double, N, N>& information) {
  const Eigen::Matrix<double, N, N> symmetric = 0.5 * (information + information.transpose());
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, N, N>> solver(symmetric);
  const Eigen::Matrix<double, N, 1> roots = solver.eigenvalues().cwiseMax(0.0).cwiseSqrt();
  return roots.asDiagonal() * solver.eigenvectors().transpose();
}

/// Ceres' EigenQuaternionManifold uses q' = [cos|d|, sin|d| d/|d|] * q: a left increment whose
/// rotation vector is 2 d. With R' = R Exp(phi) (pose.h) this gives phi = 2 R^T d, and rho = R^T dp.
Matrix6d TangentToBody(const Eigen::Quaterniond& q_MB) {
  const Eigen::Matrix3d Rt = q_MB.toRotationMatrix().transpose();
  Matrix6d J = Matrix6d::Zero();
  J.topLeftCorner<3, 3>() = Rt;
  J.bottomRightCorner<3, 3>() = 2.0 * Rt;
  return J;
}

}  // namespace

Matrix6d SqrtInformation(const Matrix6d& information) { return SqrtOfPsd<6>(information); }
Eigen::Matrix3d SqrtInformation3(const Eigen::Matrix3d& information) {
  return SqrtOfPsd<3>(information);
}

Matrix6d CeresTangentToBodyCovariance(const Eigen::Quaterniond& q_MB, const Matrix6d& tangent) {
  const Matrix6d J = TangentToBody(q_MB);
  return J * tangent * J.transpose();
}

Matrix6d BodyToCeresTangentCovariance(const Eigen::Quaterniond& q_MB, const Matrix6d& body) {
  const Matrix6d J_inv = TangentToBody(q_MB).inverse();
  return J_inv * body * J_inv.transpose();
}

}  // namespace mozard::server
