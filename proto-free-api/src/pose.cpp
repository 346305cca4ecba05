#include "mozard/pose.h"

#include <cmath>

namespace mozard {

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

Eigen::Quaterniond ExpSO3(const Eigen::Vector3d& phi) {
  const double theta = phi.norm();
  if (theta < 1e-10) {
    // Second-order Taylor expansion keeps the derivative exact near zero.
    Eigen::Quaterniond q(1.0, 0.5 * phi.x(), 0.5 * phi.y(), 0.5 * phi.z());
    return q.normalized();
  }
  const Eigen::Vector3d axis = phi / theta;
  return Eigen::Quaterniond(Eigen::AngleAxisd(theta, axis)).normalized();
}

Eigen::Vector3d LogSO3(const Eigen::Quaterniond& q_in) {
  Eigen::Quaterniond q = q_in.normalized();
  if (q.w() < 0) q.coeffs() = -q.coeffs();  // shortest rotation
  const Eigen::Vector3d v = q.vec();
  const double s = v.norm();
  if (s < 1e-10) return 2.0 * v / q.w();
  const double theta = 2.0 * std::atan2(s, q.w());
  return theta * v / s;
}

double WrapAngle(double a) {
  a = std::fmod(a + M_PI, 2.0 * M_PI);
  if (a <= 0) a += 2.0 * M_PI;
  return a - M_PI;
}

Pose::Pose(const Eigen::Quaterniond& rotation, const Eigen::Vector3d& translation)
    : q_(rotation.normalized()), t_(translation) {}

Pose::Pose(const Eigen::Isometry3d& iso)
    : q_(Eigen::Quaterniond(iso.rotation()).normalized()), t_(iso.translation()) {}

Pose Pose::FromXYZYaw(double x, double y, double z, double yaw) {
  return Pose(Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ())),
              Eigen::Vector3d(x, y, z));
}

Pose Pose::FromXYZRPY(double x, double y, double z, double roll, double pitch, double yaw) {
  const Eigen::Quaterniond q = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX());
  return Pose(q, Eigen::Vector3d(x, y, z));
}

Eigen::Isometry3d Pose::isometry() const {
  Eigen::Isometry3d iso = Eigen::Isometry3d::Identity();
  iso.linear() = q_.toRotationMatrix();
  iso.translation() = t_;
  return iso;
}

double Pose::yaw() const {
  const Eigen::Vector3d x = q_ * Eigen::Vector3d::UnitX();
  return std::atan2(x.y(), x.x());
}

Pose Pose::inverse() const {
  const Eigen::Quaterniond qi = q_.conjugate();
  return Pose(qi, -(qi * t_));
}

Pose Pose::operator*(const Pose& other) const {
  return Pose(q_ * other.q_, q_ * other.t_ + t_);
}

Pose Pose::Boxplus(const Vector6d& delta) const {
  return Pose(q_ * ExpSO3(delta.tail<3>()), t_ + q_ * delta.head<3>());
}

Vector6d Pose::Boxminus(const Pose& other) const {
  Vector6d d;
  d.head<3>() = other.q_.conjugate() * (t_ - other.t_);
  d.tail<3>() = LogSO3(other.q_.conjugate() * q_);
  return d;
}

bool Pose::isApprox(const Pose& other, double tol) const {
  return Boxminus(other).norm() <= tol;
}

}  // namespace mozard
