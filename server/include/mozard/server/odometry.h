#pragma once
/// \file Wheel-odometry integration between pose-graph nodes, with its noise model.
///
/// Odometry samples are body twists (v, w) at stamps; each holds until the next sample
/// (zero-order hold), and the last one is extrapolated for at most `max_extrapolation_s`.
/// A step of duration dt moves B by S = (R = Exp(w dt), t = Exp(w dt / 2) v dt), and the
/// relative pose accumulates T <- T * S. Its covariance (pose.h convention: right perturbation, so
/// expressed in B at the end of the interval) propagates as
///   Sigma <- Ad(S^-1) Sigma Ad(S^-1)^T + Q,
/// with the diagonal step noise Q of a random walk in distance, rotation and time:
///   var(rho_x, rho_y) = translation_sigma_per_sqrt_m^2 * d + translation_sigma_per_sqrt_s^2 * dt
///   var(rho_z)        = 4 * (the same)            (wheels do not see the vertical)
///   var(phi_i)        = rotation_sigma_per_sqrt_rad^2 * a + rotation_sigma_per_sqrt_m^2 * d
///                       + rotation_sigma_per_sqrt_s^2 * dt
/// where d = |v| dt (metres) and a = |w| dt (radians). So standard deviations grow with the square
/// root of the distance driven; the time terms keep the information finite at standstill.

#include <deque>
#include <string>

#include "mozard/measurements.h"
#include "mozard/pose.h"
#include "mozard/stamp.h"

namespace mozard::config {
class Section;
}

namespace mozard::server {

struct OdometryOptions {
  double translation_sigma_per_sqrt_m = 0.03;   ///< [m/sqrt(m)] xy random walk per distance
  double translation_sigma_per_sqrt_s = 0.002;  ///< [m/sqrt(s)] floor at standstill
  double rotation_sigma_per_sqrt_rad = 0.03;    ///< [rad/sqrt(rad)] yaw-rate scale error
  double rotation_sigma_per_sqrt_m = 0.002;     ///< [rad/sqrt(m)] heading drift per distance
  double rotation_sigma_per_sqrt_s = 0.0005;    ///< [rad/sqrt(s)] floor at standstill
  double max_step_s = 0.05;                     ///< [s] integration step (sub-steps if longer)
  double max_extrapolation_s = 0.5;  ///< [s] how long the last twist may be held past its stamp
  int max_samples = 10000;           ///< samples kept (older ones are dropped)

  bool IsValid(std::string* error) const;
};
void ReadOptions(config::Section& section, OdometryOptions* options);

/// The relative motion of B between two stamps and its covariance.
struct RelativeMotion {
  Pose T_ij;                                            ///< B at the end in B at the start
  Covariance6d covariance = Covariance6d::Zero();       ///< pose.h convention
  double distance_m = 0.0;                              ///< path length driven
  bool extrapolated = false;  ///< the end lies more than max_extrapolation_s past the last sample
};

/// Holds the recent odometry samples and integrates them between any two stamps.
class OdometryIntegrator {
 public:
  explicit OdometryIntegrator(const OdometryOptions& options = {});

  /// Adds a sample; samples must come in stamp order (older or equal ones are ignored, false).
  bool Add(const WheelOdometry& sample);
  /// Integrates from `from` to `to` (to >= from). Before the first sample the vehicle stands still
  /// (with the standstill noise).
  RelativeMotion Integrate(Stamp from, Stamp to) const;
  /// Drops samples no longer needed for integrating from `stamp` on.
  void DropBefore(Stamp stamp);
  void Reset() { samples_.clear(); }
  bool empty() const { return samples_.empty(); }
  /// The latest sample (undefined when empty).
  const WheelOdometry& latest() const { return samples_.back(); }

 private:
  OdometryOptions options_;
  std::deque<WheelOdometry> samples_;
};

/// The adjoint of T in the [rho; phi] ordering: Ad(T) delta, for T Exp(delta) = Exp(Ad(T) delta) T.
Matrix6d Adjoint(const Pose& T);

}  // namespace mozard::server
