#pragma once
// The visual pose constraint's cost (internal): the tracker's pose estimate T_est with the
// information H of its inliers (landmarks marginalized), as a plugin cost on the host's p_MB (3)
// and q_MB (4, Eigen order x y z w).

#include <memory>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <ceres/autodiff_cost_function.h>
#include <ceres/rotation.h>

#include "mozard/pose.h"
#include "mozard/core/linalg.h"

namespace mozard::visual::internal {

/// residual = S * delta, delta = [rho; phi] with T_MB = T_est.Boxplus(delta) (pose.h:
/// rho = R_est^T (t - t_est), phi = Log(R_est^T R)), S^T S = H. So |residual|^2 = delta^T H delta,
/// the Gauss-Newton form of the reprojection costs the information came from.
class PoseError {
 public:
  PoseError(const Pose& T_est, const Matrix6d& information)
      : q_est_inverse_(T_est.rotation().conjugate()),
        t_est_(T_est.translation()),
        sqrt_information_(Sqrt(information)) {}

  template <typename T>
  bool operator()(const T* p_MB, const T* q_MB, T* residual) const {
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t(p_MB);
    const Eigen::Map<const Eigen::Quaternion<T>> q(q_MB);
    const Eigen::Quaternion<T> dq = q_est_inverse_.cast<T>() * q;
    const T dq_wxyz[4] = {dq.w(), dq.x(), dq.y(), dq.z()};
    Eigen::Matrix<T, 6, 1> delta;
    ceres::QuaternionToAngleAxis(dq_wxyz, delta.data() + 3);
    delta.template head<3>() = q_est_inverse_.cast<T>() * (t - t_est_.cast<T>());
    Eigen::Map<Eigen::Matrix<T, 6, 1>> r(residual);
    r = sqrt_information_.cast<T>() * delta;
    return true;
  }

  static ceres::CostFunction* Create(const Pose& T_est, const Matrix6d& information) {
    return new ceres::AutoDiffCostFunction<PoseError, 6, 3, 4>(new PoseError(T_est, information));
  }

  /// S with S^T S = H for a symmetric positive semi-definite H (negative eigenvalues from
  /// rounding count as 0): S = D^1/2 V^T of H = V D V^T.
  static Matrix6d Sqrt(const Matrix6d& information) {
    const auto eigen = linalg::EigenSymmetric(Matrix6d(0.5 * (information + information.transpose())));
    return eigen.values.cwiseMax(0.0).cwiseSqrt().asDiagonal() * eigen.vectors.transpose();
  }

 private:
  Eigen::Quaterniond q_est_inverse_;
  Eigen::Vector3d t_est_;
  Matrix6d sqrt_information_;
};

}  // namespace mozard::visual::internal
