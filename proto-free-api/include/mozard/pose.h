#pragma once
/// \file Rigid transforms (SE(3)) and their uncertainty.
///
/// Frame convention: `T_AB` maps coordinates of a point in frame B to frame A (B expressed in A):
/// `p_A = T_AB * p_B`, and `T_AC = T_AB * T_BC`. M is the map frame (local ENU), B the vehicle body
/// (x forward, y left, z up), C a camera, L a LiDAR.
///
/// Uncertainty convention: a 6-vector perturbation `delta = [rho; phi]` (translation first, in metres;
/// rotation second, in radians) acts on the right, in the body frame of the pose:
///   `R' = R * Exp(phi)`,  `t' = t + R * rho`.
/// So a 6x6 covariance of `T_MB` is expressed in B: entry (1,1) is the lateral (y) variance, which is
/// what curb constraints bound well.

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace mozard {

using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;
/// A 6x6 covariance in the `[rho; phi]` convention above.
using Covariance6d = Matrix6d;

/// Rotation vector -> rotation (exponential map of SO(3)).
Eigen::Quaterniond ExpSO3(const Eigen::Vector3d& phi);
/// Rotation -> rotation vector with norm in [0, pi] (logarithm of SO(3)).
Eigen::Vector3d LogSO3(const Eigen::Quaterniond& q);
/// Skew-symmetric matrix of v: Skew(v) * w == v.cross(w).
Eigen::Matrix3d Skew(const Eigen::Vector3d& v);

/// A rigid transform, stored as a unit quaternion and a translation (double precision).
class Pose {
 public:
  Pose() = default;
  Pose(const Eigen::Quaterniond& rotation, const Eigen::Vector3d& translation);
  explicit Pose(const Eigen::Isometry3d& iso);

  static Pose Identity() { return Pose(); }
  /// A planar pose: position (x, y, z) and heading yaw (radians, about z).
  static Pose FromXYZYaw(double x, double y, double z, double yaw);
  /// From roll, pitch, yaw (intrinsic z-y'-x'', i.e. R = Rz(yaw) * Ry(pitch) * Rx(roll)).
  static Pose FromXYZRPY(double x, double y, double z, double roll, double pitch, double yaw);

  const Eigen::Quaterniond& rotation() const { return q_; }
  const Eigen::Vector3d& translation() const { return t_; }
  Eigen::Matrix3d rotationMatrix() const { return q_.toRotationMatrix(); }
  Eigen::Isometry3d isometry() const;
  Eigen::Matrix4d matrix() const { return isometry().matrix(); }

  /// Heading of the x axis in the xy plane of the parent frame (radians, (-pi, pi]).
  double yaw() const;

  Pose inverse() const;
  Pose operator*(const Pose& other) const;
  Eigen::Vector3d operator*(const Eigen::Vector3d& p) const { return q_ * p + t_; }

  /// `this (+) delta` with the right, body-frame perturbation of this file's header.
  Pose Boxplus(const Vector6d& delta) const;
  /// The delta with `other.Boxplus(delta) == *this`.
  Vector6d Boxminus(const Pose& other) const;

  bool isApprox(const Pose& other, double tol = 1e-9) const;

 private:
  Eigen::Quaterniond q_ = Eigen::Quaterniond::Identity();
  Eigen::Vector3d t_ = Eigen::Vector3d::Zero();
};

/// A pose with its covariance (in the convention of this file).
struct PoseWithCovariance {
  Pose pose;
  Covariance6d covariance = Covariance6d::Identity();
};

/// Wraps an angle to (-pi, pi].
double WrapAngle(double a);

}  // namespace mozard
