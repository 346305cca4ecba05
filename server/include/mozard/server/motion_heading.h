#pragma once
/// \file The heading from the motion: several consecutive GNSS fixes against the odometry path.
///
/// The odometry path (poses of B in an odometry frame O that starts anywhere) has the right
/// shape but an unknown placement; the GNSS fixes have the right placement but are noisy. A
/// weighted 2-D rigid fit (rotation + translation, closed form) of the path positions to the
/// fixes gives the rotation O -> M, so the heading of B in M at every fix, and nothing of it comes
/// from the map. It is *decided* only when
///   - at least `min_fixes` fixes are used,
///   - the 1-sigma of the fitted rotation, s / sqrt(sum w_i |p_i - p_mean|^2) with w_i = 1/sigma_i^2
///     (the path must be long compared with the GNSS noise), combined with the odometry's own
///     heading drift over the window, is at most `max_yaw_sigma_rad`; s scales the fixes'
///     reported sigmas to the noise their residuals show (an upper 95 % bound, at least
///     `min_noise_m`, at most the reported sigma): receivers overstate it, and the slowly varying part of a GNSS error is
///     common to the window (the fitted translation), not noise of the shape; and
///   - the fixes agree with the path: after dropping at most a third of them as outliers
///     (normalized residual > `outlier_sigmas`), every used fix lies within that bound and the
///     newest fix is among them (a fresh jump is not explained away by older fixes).
/// The reversed heading (the runner-up of a symmetric street) is then many sigmas worse.
/// Otherwise the caller keeps collecting fixes; `reason` says what is missing.

#include <deque>
#include <string>

#include <Eigen/Core>

#include "mozard/pose.h"
#include "mozard/stamp.h"

namespace mozard::server {

struct MotionHeadingOptions {
  int min_fixes = 4;                ///< fixes needed at least
  double max_yaw_sigma_rad = 0.05;  ///< [rad] the fitted heading's 1-sigma must be below this
  double window_m = 150.0;          ///< [m] odometry path length kept (older fixes dropped)
  int max_fixes = 60;               ///< fixes kept at most
  double outlier_sigmas = 3.5;      ///< normalized residual beyond which a fix is an outlier
  double min_noise_m = 0.3;         ///< [m] floor of the fixes' noise about the fitted path
  double odometry_yaw_sigma_per_sqrt_m = 0.002;  ///< [rad/sqrt(m)] heading drift of the path

  bool IsValid(std::string* error) const;
};

/// The fit's result.
struct MotionFit {
  bool decided = false;
  /// The fixes agree with the path (enough of them, no outlier among the newest): only the
  /// heading's sigma may still be too large. yaw_MO and yaw_sigma_rad are then meaningful.
  bool consistent = false;
  double yaw_MO = 0.0;                                  ///< rotation of O in M [rad]
  Eigen::Vector2d t_MO = Eigen::Vector2d::Zero();       ///< translation of O in M [m]
  double yaw_sigma_rad = 0.0;                           ///< 1-sigma of yaw_MO (with odometry drift)
  int fixes = 0;                                        ///< fixes in the window
  int used = 0;                                         ///< of those, not outliers
  double path_m = 0.0;                                  ///< odometry path length of the window
  double rms_m = 0.0;                                   ///< residual RMS of the used fixes
  double noise_scale = 1.0;  ///< the residuals' noise / the reported sigmas (upper bound, floored)
  Pose T_OB_newest;                                     ///< odometry pose at the newest fix
  Stamp newest;                                         ///< stamp of the newest fix
  std::string kind;    ///< short cause when not decided ("too few fixes", ...), for de-duplication
  std::string reason;  ///< the cause with numbers, or a summary when decided

  /// The heading of B in M at the newest fix.
  double NewestYaw() const { return WrapAngle(yaw_MO + T_OB_newest.yaw()); }
  /// The position of B in M at the newest fix (the fitted path, not the single fix).
  Eigen::Vector2d NewestPosition() const;
};

class MotionHeading {
 public:
  explicit MotionHeading(const MotionHeadingOptions& options = {});
  const MotionHeadingOptions& options() const { return options_; }

  void Reset();
  /// Adds a fix at `stamp`: its position in M (xy), its horizontal 1-sigma, and the odometry pose
  /// of B in O at that stamp with the path length driven since O's start. Stamps increase.
  void Add(Stamp stamp, const Eigen::Vector2d& fix_M, double sigma_m, const Pose& T_OB,
           double distance_m);
  int size() const { return static_cast<int>(entries_.size()); }

  MotionFit Fit() const;

 private:
  struct Entry {
    Stamp stamp;
    Eigen::Vector2d fix_M;
    double sigma_m;
    Pose T_OB;
    double distance_m;
  };
  MotionHeadingOptions options_;
  std::deque<Entry> entries_;
};

}  // namespace mozard::server
