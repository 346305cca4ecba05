#pragma once
// The decomposition templates behind mozard/core/linalg.h, instantiated only in core/src/linalg*.cpp
// (split over two files so that a clean build compiles them on both cores).

#include <Eigen/Eigenvalues>

#include "mozard/core/linalg.h"

namespace mozard::linalg::detail {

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

}  // namespace mozard::linalg::detail
