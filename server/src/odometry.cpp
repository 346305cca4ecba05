#include "mozard/server/odometry.h"

#include <algorithm>
#include <cmath>

#include "mozard/core/config.h"

namespace mozard::server {

bool OdometryOptions::IsValid(std::string* error) const {
  auto fail = [error](const std::string& message) {
    if (error) *error = message;
    return false;
  };
  if (!(translation_sigma_per_sqrt_m >= 0)) return fail("translation_sigma_per_sqrt_m: must be >= 0");
  if (!(translation_sigma_per_sqrt_s > 0)) return fail("translation_sigma_per_sqrt_s: must be > 0");
  if (!(rotation_sigma_per_sqrt_rad >= 0)) return fail("rotation_sigma_per_sqrt_rad: must be >= 0");
  if (!(rotation_sigma_per_sqrt_m >= 0)) return fail("rotation_sigma_per_sqrt_m: must be >= 0");
  if (!(rotation_sigma_per_sqrt_s > 0)) return fail("rotation_sigma_per_sqrt_s: must be > 0");
  if (!(max_step_s > 0 && max_step_s <= 1.0)) return fail("max_step_s: must be in (0, 1]");
  if (!(max_extrapolation_s >= 0)) return fail("max_extrapolation_s: must be >= 0");
  if (max_samples < 2) return fail("max_samples: must be >= 2");
  return true;
}

void ReadOptions(config::Section& section, OdometryOptions* o) {
  section.Get("translation_sigma_per_sqrt_m", &o->translation_sigma_per_sqrt_m);
  section.Get("translation_sigma_per_sqrt_s", &o->translation_sigma_per_sqrt_s);
  section.Get("rotation_sigma_per_sqrt_rad", &o->rotation_sigma_per_sqrt_rad);
  section.Get("rotation_sigma_per_sqrt_m", &o->rotation_sigma_per_sqrt_m);
  section.Get("rotation_sigma_per_sqrt_s", &o->rotation_sigma_per_sqrt_s);
  section.Get("max_step_s", &o->max_step_s);
  section.Get("max_extrapolation_s", &o->max_extrapolation_s);
  section.Get("max_samples", &o->max_samples);
  section.Validate([o](std::string* e) { return o->IsValid(e); });
}

Matrix6d Adjoint(const Pose& T) {
  const Eigen::Matrix3d R = T.rotationMatrix();
  Matrix6d ad = Matrix6d::Zero();
  ad.topLeftCorner<3, 3>() = R;
  ad.topRightCorner<3, 3>() = Skew(T.translation()) * R;
  ad.bottomRightCorner<3, 3>() = R;
  return ad;
}

OdometryIntegrator::OdometryIntegrator(const OdometryOptions& options) : options_(options) {}

bool OdometryIntegrator::Add(const WheelOdometry& sample) {
  if (!samples_.empty() && sample.stamp <= samples_.back().stamp) return false;
  samples_.push_back(sample);
  while (static_cast<int>(samples_.size()) > options_.max_samples) samples_.pop_front();
  return true;
}

void OdometryIntegrator::DropBefore(Stamp stamp) {
  // Keep the last sample at or before `stamp`: it holds for the interval starting there.
  while (samples_.size() >= 2 && samples_[1].stamp <= stamp) samples_.pop_front();
}

RelativeMotion OdometryIntegrator::Integrate(Stamp from, Stamp to) const {
  RelativeMotion motion;
  if (to <= from) return motion;
  const OdometryOptions& o = options_;
  Pose T;
  Covariance6d sigma = Covariance6d::Zero();
  auto step = [&](const Eigen::Vector3d& v, const Eigen::Vector3d& w, double dt) {
    const Eigen::Quaterniond dq = ExpSO3(w * dt);
    const Eigen::Vector3d dt_B = ExpSO3(0.5 * w * dt) * (v * dt);
    const Pose S(dq, dt_B);
    const double d = v.norm() * dt, a = w.norm() * dt;
    const double var_xy = o.translation_sigma_per_sqrt_m * o.translation_sigma_per_sqrt_m * d +
                          o.translation_sigma_per_sqrt_s * o.translation_sigma_per_sqrt_s * dt;
    const double var_rot = o.rotation_sigma_per_sqrt_rad * o.rotation_sigma_per_sqrt_rad * a +
                           o.rotation_sigma_per_sqrt_m * o.rotation_sigma_per_sqrt_m * d +
                           o.rotation_sigma_per_sqrt_s * o.rotation_sigma_per_sqrt_s * dt;
    Vector6d q;
    q << var_xy, var_xy, 4.0 * var_xy, var_rot, var_rot, var_rot;
    const Matrix6d ad = Adjoint(S.inverse());
    sigma = ad * sigma * ad.transpose();
    sigma.diagonal() += q;
    T = T * S;
    motion.distance_m += d;
  };
  auto segment = [&](const Eigen::Vector3d& v, const Eigen::Vector3d& w, Stamp a, Stamp b) {
    double remaining = (b - a).ToSeconds();
    const int n = std::max(1, static_cast<int>(std::ceil(remaining / o.max_step_s - 1e-9)));
    for (int i = 0; i < n; ++i) step(v, w, remaining / n);
  };

  // The sample that holds at `from`: the last one with stamp <= from.
  auto it = std::upper_bound(samples_.begin(), samples_.end(), from,
                             [](Stamp s, const WheelOdometry& m) { return s < m.stamp; });
  Stamp t = from;
  if (it == samples_.begin()) {  // before the first sample: standing still
    const Stamp end = samples_.empty() ? to : std::min(to, samples_.front().stamp);
    segment(Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero(), t, end);
    t = end;
  } else {
    --it;
  }
  while (t < to && it != samples_.end()) {
    const auto next = std::next(it);
    const Stamp end = next == samples_.end() ? to : std::min(to, next->stamp);
    if (end > t) segment(it->linear_velocity_B, it->angular_velocity_B, t, end);
    t = std::max(t, end);
    it = next;
  }
  if (samples_.empty() ||
      (to - samples_.back().stamp).ToSeconds() > o.max_extrapolation_s) {
    motion.extrapolated = true;
  }
  motion.T_ij = T;
  motion.covariance = sigma;
  return motion;
}

}  // namespace mozard::server
