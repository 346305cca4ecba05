#pragma once
// The reprojection cost of one landmark observation on the body pose T_MB (internal): the
// residual in the graph (CostConstraint) and in the tracker's pose refinement.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <ceres/autodiff_cost_function.h>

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

  static ceres::CostFunction* Create(const CameraIntrinsics& camera, const Pose& T_BC,
                                     const Eigen::Vector3d& p_M, const Eigen::Vector2d& uv,
                                     double sigma_px) {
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
};

}  // namespace mozard::visual::internal
