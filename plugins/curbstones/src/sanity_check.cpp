#include "mozard/curbstones/sanity_check.h"

#include <cmath>
#include <vector>

#include <Eigen/Eigenvalues>
#include <cstdio>

#include "mozard/core/config.h"

namespace mozard::curbstones {

bool SanityCheckOptions::IsValid(std::string* error) const {
  auto fail = [&](const char* message) { return (*error = message, false); };
  if (min_input_points < 3) return fail("min_input_points: must be >= 3");
  if (min_map_points < 3) return fail("min_map_points: must be >= 3");
  if (!(min_score >= 0.0)) return fail("min_score: must be >= 0");
  if (!(min_overlap >= 0.0 && min_overlap <= 1.0)) return fail("min_overlap: must be in [0, 1]");
  if (!(min_score_partial >= 0.0)) return fail("min_score_partial: must be >= 0");
  if (!(max_correction_m > 0.0)) return fail("max_correction: must be > 0 m");
  if (!(gate_floor_sigma_m >= 0.0)) return fail("gate_floor_sigma_m: must be >= 0 m");
  if (!(gate_floor_sigma_yaw_rad >= 0.0)) return fail("gate_floor_sigma_yaw_deg: must be >= 0");
  if (!(max_correction_yaw_rad > 0.0 && max_correction_yaw_rad <= M_PI)) {
    return fail("max_correction_yaw_deg: must be in (0, 180]");
  }
  return true;
}

void ReadOptions(config::Section& section, SanityCheckOptions* options) {
  section.Get("min_input_points", &options->min_input_points);
  section.Get("min_map_points", &options->min_map_points);
  section.Get("min_score", &options->min_score);
  section.Get("min_overlap", &options->min_overlap);
  section.Get("min_score_partial", &options->min_score_partial);
  section.Get("max_correction", &options->max_correction_m);
  double yaw_deg = options->max_correction_yaw_rad * 180.0 / M_PI;
  section.Get("max_correction_yaw_deg", &yaw_deg);
  options->max_correction_yaw_rad = yaw_deg * M_PI / 180.0;
  section.Get("innovation_gate", &options->innovation_gate);
  section.Get("gate_floor_sigma_m", &options->gate_floor_sigma_m);
  double floor_yaw_deg = options->gate_floor_sigma_yaw_rad * 180.0 / M_PI;
  section.Get("gate_floor_sigma_yaw_deg", &floor_yaw_deg);
  options->gate_floor_sigma_yaw_rad = floor_yaw_deg * M_PI / 180.0;
  section.Validate([&](std::string* e) { return options->IsValid(e); });
}

SanityCheck::SanityCheck(const SanityCheckOptions& options) : options_(options) {}

bool SanityCheck::CheckCounts(int input_points, int map_points, std::string* reason) const {
  if (input_points < options_.min_input_points) {
    *reason = "too few input curb points: " + std::to_string(input_points) + " < " +
              std::to_string(options_.min_input_points);
    return false;
  }
  if (map_points < options_.min_map_points) {
    *reason = "too few map curb points: " + std::to_string(map_points) + " < " +
              std::to_string(options_.min_map_points);
    return false;
  }
  return true;
}

bool SanityCheck::CheckAlignment(double score, const PlanarCorrection& c, std::string* reason,
                                 const Overlap* overlap) const {
  char buffer[320];
  if (!(score >= options_.min_score)) {
    const double fraction =
        overlap && overlap->input > 0 ? static_cast<double>(overlap->covered) / overlap->input : 0;
    const bool partial_ok = overlap && overlap->covered >= options_.min_input_points &&
                            fraction >= options_.min_overlap &&
                            overlap->score >= options_.min_score_partial;
    if (!partial_ok) {
      int n = std::snprintf(buffer, sizeof(buffer), "NDT score %.3f below P_min %.3f", score,
                            options_.min_score);
      if (overlap && n > 0 && n < static_cast<int>(sizeof(buffer))) {
        std::snprintf(buffer + n, sizeof(buffer) - static_cast<std::size_t>(n),
                      " (%.0f %% of the points lie over map curbs, scoring %.3f; a partial map "
                      "needs %.0f %% and %.3f)",
                      100.0 * fraction, overlap->score, 100.0 * options_.min_overlap,
                      options_.min_score_partial);
      }
      *reason = buffer;
      return false;
    }
  }
  const double t = std::hypot(c.x, c.y);
  if (t > options_.max_correction_m) {
    std::snprintf(buffer, sizeof(buffer), "correction %.2f m exceeds max_correction %.2f m", t,
                  options_.max_correction_m);
    *reason = buffer;
    return false;
  }
  if (std::abs(c.yaw) > options_.max_correction_yaw_rad) {
    std::snprintf(buffer, sizeof(buffer), "yaw correction %.2f deg exceeds %.2f deg",
                  std::abs(c.yaw) * 180.0 / M_PI, options_.max_correction_yaw_rad * 180.0 / M_PI);
    *reason = buffer;
    return false;
  }
  return true;
}

bool SanityCheck::CheckConsistency(const PlanarCorrection& c, const Matrix6d& prior_covariance,
                                   const Matrix6d& information, double* mahalanobis2,
                                   std::string* reason) const {
  *mahalanobis2 = 0.0;
  if (!options_.innovation_gate) return true;
  const int idx[3] = {0, 1, 5};  // x, y, yaw of the [rho; phi] convention
  Eigen::Matrix3d P, L;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) P(i, j) = prior_covariance(idx[i], idx[j]), L(i, j) = information(idx[i], idx[j]);
  P(0, 0) += options_.gate_floor_sigma_m * options_.gate_floor_sigma_m;
  P(1, 1) += options_.gate_floor_sigma_m * options_.gate_floor_sigma_m;
  P(2, 2) += options_.gate_floor_sigma_yaw_rad * options_.gate_floor_sigma_yaw_rad;
  // The observed subspace: eigen-directions of the information that carry any.
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(L);
  const double top = eig.eigenvalues().maxCoeff();
  std::vector<int> observed;
  for (int i = 0; i < 3; ++i)
    if (eig.eigenvalues()(i) > 1e-9 * std::max(top, 1e-300)) observed.push_back(i);
  if (observed.empty() || !(top > 0)) return true;
  const int k = static_cast<int>(observed.size());
  Eigen::MatrixXd U(3, k);
  Eigen::MatrixXd R = Eigen::MatrixXd::Zero(k, k);
  for (int j = 0; j < k; ++j) {
    U.col(j) = eig.eigenvectors().col(observed[j]);
    R(j, j) = 1.0 / eig.eigenvalues()(observed[j]);
  }
  const Eigen::VectorXd d = U.transpose() * c.vector();
  const Eigen::MatrixXd S = U.transpose() * P * U + R;
  *mahalanobis2 = d.dot(S.ldlt().solve(d));
  static const double kChi2_999[4] = {0.0, 10.83, 13.82, 16.27};  // 99.9 % quantiles, 1..3 dof
  if (*mahalanobis2 <= kChi2_999[k]) return true;
  char buffer[200];
  std::snprintf(buffer, sizeof(buffer),
                "correction (%.2f m, %.2f m, %.2f deg) disagrees with the prior: Mahalanobis^2 "
                "%.1f > %.1f (%d dof)",
                c.x, c.y, c.yaw * 180.0 / M_PI, *mahalanobis2, kChi2_999[k], k);
  *reason = buffer;
  return false;
}

}  // namespace mozard::curbstones
