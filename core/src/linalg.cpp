#include "mozard/core/linalg.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/SVD>

namespace mozard::linalg {
namespace {

template <int N>
SymmetricEigen<N> Decompose(const Eigen::Matrix<double, N, N>& a) {
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, N, N>> solver(a);
  SymmetricEigen<N> out;
  out.ok = solver.info() == Eigen::Success;
  out.values = solver.eigenvalues();
  out.vectors = solver.eigenvectors();
  return out;
}

template <int N>
Eigen::Matrix<double, N, 1> Values(const Eigen::Matrix<double, N, N>& a) {
  return Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, N, N>>(a, Eigen::EigenvaluesOnly).eigenvalues();
}

}  // namespace

SymmetricEigen<2> EigenSymmetric(const Eigen::Matrix2d& a) { return Decompose<2>(a); }
SymmetricEigen<3> EigenSymmetric(const Eigen::Matrix3d& a) { return Decompose<3>(a); }
SymmetricEigen<6> EigenSymmetric(const Eigen::Matrix<double, 6, 6>& a) { return Decompose<6>(a); }

Eigen::Vector2d EigenvaluesSymmetric(const Eigen::Matrix2d& a) { return Values<2>(a); }
Eigen::Matrix<double, 6, 1> EigenvaluesSymmetric(const Eigen::Matrix<double, 6, 6>& a) { return Values<6>(a); }

bool IsPositiveDefinite(const Eigen::Matrix<double, 6, 6>& a) {
  return Eigen::LLT<Eigen::Matrix<double, 6, 6>>(a).info() == Eigen::Success;
}

Eigen::Matrix<double, 6, 6> Inverse(const Eigen::Matrix<double, 6, 6>& a) { return a.inverse(); }

Svd3 Svd(const Eigen::Matrix3d& a) {
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(a, Eigen::ComputeFullU | Eigen::ComputeFullV);
  return Svd3{svd.matrixU(), svd.matrixV(), svd.singularValues()};
}

Eigen::Quaterniond RotationBetween(const Eigen::Vector3d& from, const Eigen::Vector3d& to) {
  return Eigen::Quaterniond::FromTwoVectors(from, to);
}

}  // namespace mozard::linalg
