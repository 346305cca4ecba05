#include "mozard/server/motion_heading.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include <Eigen/Geometry>

namespace mozard::server {

bool MotionHeadingOptions::IsValid(std::string* error) const {
  auto fail = [error](const char* message) {
    if (error) *error = message;
    return false;
  };
  if (min_fixes < 3) return fail("motion_min_fixes: must be >= 3");
  if (!(max_yaw_sigma_rad > 0 && max_yaw_sigma_rad < 1.0)) {
    return fail("motion_max_yaw_sigma_deg: must be in (0, 57)");
  }
  if (!(window_m > 0)) return fail("motion_window_m: must be > 0");
  if (max_fixes < min_fixes) return fail("motion_max_fixes: must be >= motion_min_fixes");
  if (!(outlier_sigmas > 1.0)) return fail("motion_outlier_sigmas: must be > 1");
  if (!(min_noise_m > 0)) return fail("motion_min_noise_m: must be > 0");
  if (!(odometry_yaw_sigma_per_sqrt_m >= 0)) {
    return fail("odometry yaw sigma per sqrt(m): must be >= 0");
  }
  return true;
}

Eigen::Vector2d MotionFit::NewestPosition() const {
  return Eigen::Rotation2Dd(yaw_MO) * T_OB_newest.translation().head<2>() + t_MO;
}

MotionHeading::MotionHeading(const MotionHeadingOptions& options) : options_(options) {}

void MotionHeading::Reset() { entries_.clear(); }

void MotionHeading::Add(Stamp stamp, const Eigen::Vector2d& fix_M, double sigma_m, const Pose& T_OB,
                        double distance_m) {
  entries_.push_back({stamp, fix_M, std::max(sigma_m, 0.01), T_OB, distance_m});
  while (static_cast<int>(entries_.size()) > options_.max_fixes ||
         (entries_.size() > 1 &&
          entries_.back().distance_m - entries_[1].distance_m >= options_.window_m)) {
    entries_.pop_front();
  }
}

MotionFit MotionHeading::Fit() const {
  MotionFit fit;
  fit.fixes = size();
  if (entries_.empty()) {
    fit.kind = "no GNSS fix yet";
    fit.reason = fit.kind;
    return fit;
  }
  fit.T_OB_newest = entries_.back().T_OB;
  fit.newest = entries_.back().stamp;
  fit.path_m = entries_.back().distance_m - entries_.front().distance_m;
  const int n = size();
  std::vector<bool> used(n, true);
  std::vector<double> normalized(n, 0.0);
  double information = 0.0;
  for (;;) {
    // Weighted centroids and the closed-form rotation (2-D Kabsch).
    double w_sum = 0.0;
    Eigen::Vector2d p_mean = Eigen::Vector2d::Zero(), g_mean = Eigen::Vector2d::Zero();
    for (int i = 0; i < n; ++i) {
      if (!used[i]) continue;
      const double w = 1.0 / (entries_[i].sigma_m * entries_[i].sigma_m);
      w_sum += w;
      p_mean += w * entries_[i].T_OB.translation().head<2>();
      g_mean += w * entries_[i].fix_M;
    }
    p_mean /= w_sum;
    g_mean /= w_sum;
    double c = 0.0, s = 0.0;
    information = 0.0;
    for (int i = 0; i < n; ++i) {
      if (!used[i]) continue;
      const double w = 1.0 / (entries_[i].sigma_m * entries_[i].sigma_m);
      const Eigen::Vector2d p = entries_[i].T_OB.translation().head<2>() - p_mean;
      const Eigen::Vector2d g = entries_[i].fix_M - g_mean;
      c += w * p.dot(g);
      s += w * (p.x() * g.y() - p.y() * g.x());
      information += w * p.squaredNorm();
    }
    fit.yaw_MO = std::atan2(s, c);
    fit.t_MO = g_mean - Eigen::Rotation2Dd(fit.yaw_MO) * p_mean;
    // Residuals; drop the worst outlier and refit, at most a third of the fixes.
    int worst = -1, count = 0;
    double sum2 = 0.0;
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector2d r = entries_[i].fix_M -
                                (Eigen::Rotation2Dd(fit.yaw_MO) *
                                     entries_[i].T_OB.translation().head<2>() +
                                 fit.t_MO);
      normalized[i] = r.norm() / entries_[i].sigma_m;
      if (!used[i]) continue;
      ++count;
      sum2 += r.squaredNorm();
      if (worst < 0 || normalized[i] > normalized[worst]) worst = i;
    }
    fit.used = count;
    fit.rms_m = std::sqrt(sum2 / std::max(1, count));
    if (worst < 0 || normalized[worst] <= options_.outlier_sigmas) break;
    if (count - 1 < options_.min_fixes || 3 * (n - count + 1) > n) break;
    used[worst] = false;
  }
  // The noise the fixes actually have about the path: receivers overstate it, and the part of
  // a GNSS error common to the window (its slowly varying bias) is the fitted translation, not
  // noise. The rotation's sigma scales with it, by an upper 95 % bound of the residuals'
  // chi-square (2 n - 3 degrees of freedom; Wilson-Hilferty), floored at min_noise_m and at most
  // the reported sigmas.
  double rss = 0.0, sigma_sum = 0.0;
  for (int i = 0; i < n; ++i) {
    if (!used[i]) continue;
    rss += normalized[i] * normalized[i];
    sigma_sum += entries_[i].sigma_m;
  }
  const int dof = 2 * fit.used - 3;
  double scale = 1.0;
  if (dof >= 3) {
    const double k = dof, z = -1.6449;
    const double q05 = k * std::pow(1.0 - 2.0 / (9.0 * k) + z * std::sqrt(2.0 / (9.0 * k)), 3);
    const double floor_scale = options_.min_noise_m / (sigma_sum / std::max(1, fit.used));
    // At most 1: the reported sigmas bound the noise (gross disagreement is the outlier test's).
    scale = std::min(1.0, std::max(std::sqrt(rss / std::max(q05, 1e-6)), floor_scale));
  }
  fit.noise_scale = scale;
  const double fit_sigma = information > 0 ? scale / std::sqrt(information) : M_PI;
  const double drift = options_.odometry_yaw_sigma_per_sqrt_m * std::sqrt(std::max(0.0, fit.path_m));
  fit.yaw_sigma_rad = std::min(M_PI, std::hypot(fit_sigma, drift));

  char text[200];
  double worst_used = 0.0;
  for (int i = 0; i < n; ++i) {
    if (used[i]) worst_used = std::max(worst_used, normalized[i]);
  }
  if (fit.used < options_.min_fixes) {
    fit.kind = "too few GNSS fixes";
    std::snprintf(text, sizeof(text), "heading from motion: %d of %d GNSS fixes", fit.used,
                  options_.min_fixes);
  } else if (worst_used > options_.outlier_sigmas) {
    fit.kind = "GNSS fixes disagree with the odometry path";
    std::snprintf(text, sizeof(text),
                  "heading from motion: %d GNSS fixes disagree with the odometry path (worst "
                  "residual %.1f sigma, rms %.2f m)",
                  fit.used, worst_used, fit.rms_m);
  } else if (!used[n - 1]) {
    fit.kind = "the newest GNSS fix is an outlier";
    std::snprintf(text, sizeof(text),
                  "heading from motion: the newest GNSS fix is %.1f sigma off the fitted path",
                  normalized[n - 1]);
  } else if (fit.yaw_sigma_rad > options_.max_yaw_sigma_rad) {
    fit.consistent = true;
    fit.kind = "not moved far enough";
    std::snprintf(text, sizeof(text),
                  "heading from motion: %d fixes over %.1f m give a heading sigma of %.1f deg > "
                  "%.1f deg (keep driving)",
                  fit.used, fit.path_m, fit.yaw_sigma_rad * 180.0 / M_PI,
                  options_.max_yaw_sigma_rad * 180.0 / M_PI);
  } else {
    fit.decided = true;
    fit.consistent = true;
    std::snprintf(text, sizeof(text),
                  "%d of %d GNSS fixes over %.1f m of odometry path: heading %.1f deg +- %.1f "
                  "deg, rms %.2f m",
                  fit.used, fit.fixes, fit.path_m, fit.NewestYaw() * 180.0 / M_PI,
                  fit.yaw_sigma_rad * 180.0 / M_PI, fit.rms_m);
  }
  fit.reason = text;
  return fit;
}

}  // namespace mozard::server
