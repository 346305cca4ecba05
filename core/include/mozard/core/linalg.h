#pragma once
/// \file Small dense decompositions, compiled once (core/src/linalg.cpp).
///
/// Eigen's solvers are templates: every translation unit that constructs a
/// `SelfAdjointEigenSolver<Matrix3d>`, a `JacobiSVD` or calls `Quaternion::FromTwoVectors`
/// instantiates and optimizes the whole algorithm again, 2-7 s of compile time each (measured with
/// clang's -ftime-trace, docs/benchmarks.md "Clean build"). Code outside core calls these instead;
/// the results are Eigen's own (same algorithm, same ordering).

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace mozard::linalg {

/// Eigen-decomposition of a symmetric matrix: `values` ascending, `vectors` the matching unit
/// eigenvectors in columns (A = V diag(values) V^T). `ok` is false when the iteration did not
/// converge (non-finite input); then the other members are unspecified.
template <int N>
struct SymmetricEigen {
  Eigen::Matrix<double, N, 1> values;
  Eigen::Matrix<double, N, N> vectors;
  bool ok = false;
};

/// Only the lower triangle of `a` is read (as Eigen's solver does).
SymmetricEigen<2> EigenSymmetric(const Eigen::Matrix2d& a);
SymmetricEigen<3> EigenSymmetric(const Eigen::Matrix3d& a);
SymmetricEigen<6> EigenSymmetric(const Eigen::Matrix<double, 6, 6>& a);

/// Only the eigenvalues, ascending (cheaper).
Eigen::Vector2d EigenvaluesSymmetric(const Eigen::Matrix2d& a);
Eigen::Matrix<double, 6, 1> EigenvaluesSymmetric(const Eigen::Matrix<double, 6, 6>& a);

/// True when the Cholesky factorization A = L L^T exists (A symmetric positive definite; only the
/// lower triangle is read).
bool IsPositiveDefinite(const Eigen::Matrix<double, 6, 6>& a);

/// Inverse of a 6x6 matrix (LU with partial pivoting, as Matrix::inverse()).
Eigen::Matrix<double, 6, 6> Inverse(const Eigen::Matrix<double, 6, 6>& a);

/// The rotation nearest to `m` (Frobenius norm): the orthogonal factor of its polar decomposition,
/// U V^T of its SVD, for a matrix with positive determinant (re-orthonormalizes a rotation matrix
/// read with few digits).
Eigen::Matrix3d NearestRotation(const Eigen::Matrix3d& m);

/// The rotation taking the direction of `from` to the direction of `to` about the axis normal to
/// both (the shortest rotation), as Quaternion::FromTwoVectors; opposite directions give a half
/// turn about some axis normal to `from`.
Eigen::Quaterniond RotationBetween(const Eigen::Vector3d& from, const Eigen::Vector3d& to);

}  // namespace mozard::linalg
