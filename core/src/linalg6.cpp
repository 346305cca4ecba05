#include "mozard/core/linalg.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>

#include "linalg_decompose.h"

namespace mozard::linalg {

SymmetricEigen<6> EigenSymmetric(const Eigen::Matrix<double, 6, 6>& a) { return detail::Decompose<6>(a); }
Eigen::Matrix<double, 6, 1> EigenvaluesSymmetric(const Eigen::Matrix<double, 6, 6>& a) { return detail::Values<6>(a); }

bool IsPositiveDefinite(const Eigen::Matrix<double, 6, 6>& a) {
  return Eigen::LLT<Eigen::Matrix<double, 6, 6>>(a).info() == Eigen::Success;
}

Eigen::Matrix<double, 6, 6> Inverse(const Eigen::Matrix<double, 6, 6>& a) { return a.inverse(); }

}  // namespace mozard::linalg
