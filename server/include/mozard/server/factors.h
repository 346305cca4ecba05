#pragma once
/// \file The cost functions of the shared pose graph. Each is a small functor (templated, the
/// reference definition of its residual) with a static `Create()` that returns an analytic-
/// Jacobian cost function (the graph's hot path) and `CreateAutoDiff()` that returns the
/// automatically differentiated functor (the reference the tests and the benchmark's baseline
/// use). All act on the contract's parameter blocks p_MB (3: x y z) and q_MB (4: Eigen order
/// x y z w, with ceres::EigenQuaternionManifold). Residuals are whitened errors in the body-frame
/// `[rho; phi]` convention of mozard/pose.h.
///
/// The analytic Jacobians are derived in Ceres' tangent space (EigenQuaternionManifold: q' =
/// Exp(2 d) q, a world-frame rotation by 2 d) and returned in ambient form as J_tangent * M^T,
/// with M the manifold's PlusJacobian (orthonormal columns at a unit quaternion), so Ceres'
/// J_ambient * M gives back J_tangent exactly.

#include <memory>

#include <ceres/autodiff_cost_function.h>
#include <ceres/rotation.h>
#include <Eigen/Core>
#include <Eigen/Geometry>

#include "mozard/core/linalg.h"
#include "mozard/pose.h"

namespace mozard::server {

/// A square root of an information matrix: S with S^T S == information. Rank-deficient (and
/// slightly indefinite, from rounding) information is accepted: negative eigenvalues become 0.
Matrix6d SqrtInformation(const Matrix6d& information);
Eigen::Matrix3d SqrtInformation3(const Eigen::Matrix3d& information);

namespace internal {
/// Log of SO(3) for a unit quaternion (Eigen order), differentiable by Jets.
template <typename T>
Eigen::Matrix<T, 3, 1> LogQuaternion(const Eigen::Quaternion<T>& q) {
  const T wxyz[4] = {q.w(), q.x(), q.y(), q.z()};
  Eigen::Matrix<T, 3, 1> phi;
  ceres::QuaternionToAngleAxis(wxyz, phi.data());
  return phi;
}

/// `Boxminus(a, b)` of pose.h: the body-frame delta with b (+) delta == a.
template <typename T>
Eigen::Matrix<T, 6, 1> PoseError(const Eigen::Matrix<T, 3, 1>& t_a, const Eigen::Quaternion<T>& q_a,
                                 const Eigen::Matrix<T, 3, 1>& t_b, const Eigen::Quaternion<T>& q_b) {
  Eigen::Matrix<T, 6, 1> e;
  e.template head<3>() = q_b.conjugate() * (t_a - t_b);
  e.template tail<3>() = LogQuaternion<T>(q_b.conjugate() * q_a);
  return e;
}
}  // namespace internal

/// Absolute pose measurement of T_MB (curbs, priors): residual = S * Boxminus(T_MB, measured).
/// Blocks: p_MB, q_MB.
struct PoseFactor {
  PoseFactor(const Pose& measured, const Matrix6d& sqrt_information)
      : measured_(measured), sqrt_information_(sqrt_information) {}

  template <typename T>
  bool operator()(const T* p, const T* q, T* residual) const {
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t_MB(p);
    const Eigen::Map<const Eigen::Quaternion<T>> q_MB(q);
    const Eigen::Matrix<T, 6, 1> e = internal::PoseError<T>(
        t_MB, q_MB, measured_.translation().cast<T>(), measured_.rotation().cast<T>());
    Eigen::Map<Eigen::Matrix<T, 6, 1>> r(residual);
    r = sqrt_information_.cast<T>() * e;
    return true;
  }

  /// `information` in the pose.h convention; may be rank deficient. Analytic Jacobians.
  static std::unique_ptr<ceres::CostFunction> Create(const Pose& measured,
                                                     const Matrix6d& information);
  /// The same residual differentiated by ceres::AutoDiffCostFunction (reference).
  static std::unique_ptr<ceres::CostFunction> CreateAutoDiff(const Pose& measured,
                                                             const Matrix6d& information) {
    return std::make_unique<ceres::AutoDiffCostFunction<PoseFactor, 6, 3, 4>>(
        new PoseFactor(measured, SqrtInformation(information)));
  }

 private:
  Pose measured_;
  Matrix6d sqrt_information_;
};

/// Relative motion T_BiBj measured by wheel odometry between two consecutive poses i and j:
/// residual = S * Boxminus(T_MBi^-1 T_MBj, measured). Blocks: p_i, q_i, p_j, q_j.
struct RelativePoseFactor {
  RelativePoseFactor(const Pose& measured_ij, const Matrix6d& sqrt_information)
      : measured_(measured_ij), sqrt_information_(sqrt_information) {}

  template <typename T>
  bool operator()(const T* p_i, const T* q_i, const T* p_j, const T* q_j, T* residual) const {
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t_i(p_i), t_j(p_j);
    const Eigen::Map<const Eigen::Quaternion<T>> r_i(q_i), r_j(q_j);
    const Eigen::Quaternion<T> r_ij = r_i.conjugate() * r_j;
    const Eigen::Matrix<T, 3, 1> t_ij = r_i.conjugate() * (t_j - t_i);
    const Eigen::Matrix<T, 6, 1> e = internal::PoseError<T>(
        t_ij, r_ij, measured_.translation().cast<T>(), measured_.rotation().cast<T>());
    Eigen::Map<Eigen::Matrix<T, 6, 1>> r(residual);
    r = sqrt_information_.cast<T>() * e;
    return true;
  }

  /// `covariance` of the relative motion in the pose.h convention (full rank). Analytic Jacobians.
  static std::unique_ptr<ceres::CostFunction> Create(const Pose& measured_ij,
                                                     const Matrix6d& covariance);
  /// The same residual differentiated by ceres::AutoDiffCostFunction (reference).
  static std::unique_ptr<ceres::CostFunction> CreateAutoDiff(const Pose& measured_ij,
                                                             const Matrix6d& covariance) {
    return std::make_unique<ceres::AutoDiffCostFunction<RelativePoseFactor, 6, 3, 4, 3, 4>>(
        new RelativePoseFactor(measured_ij, SqrtInformation(linalg::Inverse(covariance))));
  }

 private:
  Pose measured_;
  Matrix6d sqrt_information_;
};

/// Position of B's origin in M (GNSS): residual = S * (p_MB - measured). Block: p_MB.
struct PositionFactor {
  PositionFactor(const Eigen::Vector3d& measured, const Eigen::Matrix3d& sqrt_information)
      : measured_(measured), sqrt_information_(sqrt_information) {}

  template <typename T>
  bool operator()(const T* p, T* residual) const {
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t_MB(p);
    Eigen::Map<Eigen::Matrix<T, 3, 1>> r(residual);
    r = sqrt_information_.cast<T>() * (t_MB - measured_.cast<T>());
    return true;
  }

  /// `information` may be rank deficient. Analytic Jacobian (the residual is linear).
  static std::unique_ptr<ceres::CostFunction> Create(const Eigen::Vector3d& measured,
                                                     const Eigen::Matrix3d& information);
  /// The same residual differentiated by ceres::AutoDiffCostFunction (reference).
  static std::unique_ptr<ceres::CostFunction> CreateAutoDiff(const Eigen::Vector3d& measured,
                                                             const Eigen::Matrix3d& information) {
    return std::make_unique<ceres::AutoDiffCostFunction<PositionFactor, 3, 3>>(
        new PositionFactor(measured, SqrtInformation3(information)));
  }

 private:
  Eigen::Vector3d measured_;
  Eigen::Matrix3d sqrt_information_;
};

/// The inverse of the right Jacobian of SO(3) at `phi`: Log(Exp(phi) Exp(d)) = phi + J_r^-1 d + O(d^2).
Eigen::Matrix3d RightJacobianInverse(const Eigen::Vector3d& phi);

/// Converts a 6x6 covariance of (p_MB, q_MB) in Ceres' tangent space (world-frame position and
/// left rotation increment of EigenQuaternionManifold) to the body-frame pose.h convention.
Matrix6d CeresTangentToBodyCovariance(const Eigen::Quaterniond& q_MB, const Matrix6d& tangent);
/// The inverse of CeresTangentToBodyCovariance.
Matrix6d BodyToCeresTangentCovariance(const Eigen::Quaterniond& q_MB, const Matrix6d& body);

}  // namespace mozard::server
