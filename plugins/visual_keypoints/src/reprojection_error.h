#pragma once
// The reprojection cost of one landmark observation on the body pose T_MB (internal): the
// residual in the graph (CostConstraint) and in the tracker's pose refinement.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <ceres/autodiff_cost_function.h>
#include <ceres/jet.h>
#include <ceres/sized_cost_function.h>

#include "camera_projection.h"
#include "mozard/pose.h"

namespace mozard::visual::internal {

/// residual = (project(T_CB * T_MB^-1 * p_M) - uv) / sigma_px, on the parameter blocks
/// p_MB (3) and q_MB (4, Eigen order x y z w). Evaluates everywhere (ProjectPointTotal): a
/// graph solve never fails because one landmark left a camera's field of view.
class ReprojectionError {
 public:
  ReprojectionError(const CameraIntrinsics& camera, const Pose& T_BC, const Eigen::Vector3d& p_M,
                    const Eigen::Vector2d& uv, double sigma_px)
      : camera_(camera),
        q_CB_(T_BC.rotation().conjugate()),
        t_CB_(-(T_BC.rotation().conjugate() * T_BC.translation())),
        p_M_(p_M),
        uv_(uv),
        inv_sigma_(1.0 / sigma_px) {}

  template <typename T>
  bool operator()(const T* p_MB, const T* q_MB, T* residual) const {
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t(p_MB);
    const Eigen::Map<const Eigen::Quaternion<T>> q(q_MB);
    const Eigen::Matrix<T, 3, 1> p_B = q.conjugate() * (p_M_.cast<T>() - t);
    const Eigen::Matrix<T, 3, 1> p_C = q_CB_.cast<T>() * p_B + t_CB_.cast<T>();
    T uv[2];
    ProjectPointTotal(camera_, p_C.data(), uv);
    residual[0] = (uv[0] - T(uv_.x())) * T(inv_sigma_);
    residual[1] = (uv[1] - T(uv_.y())) * T(inv_sigma_);
    return true;
  }

  /// The cost with analytic Jacobians (ReprojectionCost, below): what the graph gets.
  static ceres::CostFunction* Create(const CameraIntrinsics& camera, const Pose& T_BC,
                                     const Eigen::Vector3d& p_M, const Eigen::Vector2d& uv,
                                     double sigma_px);

  /// The same function differentiated by ceres::AutoDiff (the reference of the tests and the
  /// baseline of bench/visual_tracking/reprojection_cost_bench).
  static ceres::CostFunction* CreateAutoDiff(const CameraIntrinsics& camera, const Pose& T_BC,
                                             const Eigen::Vector3d& p_M,
                                             const Eigen::Vector2d& uv, double sigma_px) {
    return new ceres::AutoDiffCostFunction<ReprojectionError, 2, 3, 4>(
        new ReprojectionError(camera, T_BC, p_M, uv, sigma_px));
  }

 private:
  CameraIntrinsics camera_;
  Eigen::Quaterniond q_CB_;
  Eigen::Vector3d t_CB_;
  Eigen::Vector3d p_M_;
  Eigen::Vector2d uv_;
  double inv_sigma_;
  friend class ReprojectionCost;
};

/// ReprojectionError with analytic Jacobians: the rotation part by hand (the derivative of
/// Eigen's quaternion-vector product, as autodiff sees it, so also exact for a quaternion that is
/// not quite unit), the projection's 2x3 Jacobian by a 3-wide Jet through ProjectPointTotal (the
/// same function, clamp included). Same residual, Jacobians equal to the autodiff ones to
/// rounding (tests/map_tracker_test.cpp); an evaluation with Jacobians takes about half the time
/// (bench/visual_tracking/reprojection_cost_bench, docs/benchmarks.md).
class ReprojectionCost : public ceres::SizedCostFunction<2, 3, 4> {
 public:
  ReprojectionCost(const CameraIntrinsics& camera, const Pose& T_BC, const Eigen::Vector3d& p_M,
                   const Eigen::Vector2d& uv, double sigma_px)
      : e_(camera, T_BC, p_M, uv, sigma_px), R_CB_(e_.q_CB_.toRotationMatrix()) {}

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    if (!jacobians || (!jacobians[0] && !jacobians[1])) {  // residuals only: the plain functor
      return e_(parameters[0], parameters[1], residuals);
    }
    const Eigen::Map<const Eigen::Vector3d> t(parameters[0]);
    const double* q = parameters[1];  // x y z w
    // p_B = conj(q) * d with Eigen's formula: c = u x d, p_B = d + 2 w c + 2 u x c, u = -q.vec().
    const Eigen::Vector3d u(-q[0], -q[1], -q[2]);
    const double w = q[3];
    const Eigen::Vector3d d = e_.p_M_ - t;
    const Eigen::Vector3d c = u.cross(d);
    const Eigen::Vector3d p_B = d + 2.0 * w * c + 2.0 * u.cross(c);
    const Eigen::Vector3d p_C = R_CB_ * p_B + e_.t_CB_;
    using Jet3 = ceres::Jet<double, 3>;
    const Jet3 pc[3] = {Jet3(p_C.x(), 0), Jet3(p_C.y(), 1), Jet3(p_C.z(), 2)};
    Jet3 uv[2];
    ProjectPointTotal(e_.camera_, pc, uv);
    residuals[0] = (uv[0].a - e_.uv_.x()) * e_.inv_sigma_;
    residuals[1] = (uv[1].a - e_.uv_.y()) * e_.inv_sigma_;
    Eigen::Matrix<double, 2, 3> J_uv;  // d(residual)/d(p_C)
    J_uv.row(0) = uv[0].v.transpose() * e_.inv_sigma_;
    J_uv.row(1) = uv[1].v.transpose() * e_.inv_sigma_;
    const Eigen::Matrix<double, 2, 3> J_B = J_uv * R_CB_;  // d(residual)/d(p_B)
    const Eigen::Matrix3d ux = Skew(u);
    if (jacobians[0]) {  // d(p_B)/d(t) = -(I + 2 w [u]x + 2 [u]x [u]x)
      const Eigen::Matrix3d dB_dd = Eigen::Matrix3d::Identity() + 2.0 * w * ux + 2.0 * ux * ux;
      Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> J_t(jacobians[0]);
      J_t = -J_B * dB_dd;
    }
    if (jacobians[1]) {
      // d(p_B)/d(u) = -2 w [d]x - 2 [c]x - 2 [u]x [d]x, and u = -q.vec(); d(p_B)/d(w) = 2 c.
      const Eigen::Matrix3d dx = Skew(d);
      const Eigen::Matrix3d dB_du = -2.0 * w * dx - 2.0 * Skew(c) - 2.0 * ux * dx;
      Eigen::Map<Eigen::Matrix<double, 2, 4, Eigen::RowMajor>> J_q(jacobians[1]);
      J_q.leftCols<3>() = -J_B * dB_du;
      J_q.col(3) = J_B * (2.0 * c);
    }
    return true;
  }

 private:
  static Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
    Eigen::Matrix3d m;
    m << 0.0, -v.z(), v.y(), v.z(), 0.0, -v.x(), -v.y(), v.x(), 0.0;
    return m;
  }
  ReprojectionError e_;
  Eigen::Matrix3d R_CB_;
};

inline ceres::CostFunction* ReprojectionError::Create(const CameraIntrinsics& camera,
                                                      const Pose& T_BC, const Eigen::Vector3d& p_M,
                                                      const Eigen::Vector2d& uv, double sigma_px) {
  return new ReprojectionCost(camera, T_BC, p_M, uv, sigma_px);
}

}  // namespace mozard::visual::internal
