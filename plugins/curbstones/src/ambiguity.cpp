#include "mozard/curbstones/ambiguity.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <Eigen/Cholesky>

#include "mozard/core/config.h"
#include "mozard/core/linalg.h"

namespace mozard::curbstones {

bool AmbiguityOptions::IsValid(std::string* error) const {
  auto fail = [&](const char* message) { return (*error = message, false); };
  for (double o : lateral_offsets_m) {
    if (!(o > 0.0 && o < 50.0)) return fail("lateral_offsets: each must be in (0, 50) m");
  }
  if (!(score_ratio > 0.0 && score_ratio <= 1.0)) return fail("score_ratio: must be in (0, 1]");
  if (!(same_solution_m > 0.0)) return fail("same_solution: must be > 0 m");
  if (!(same_solution_yaw_rad > 0.0 && same_solution_yaw_rad < M_PI)) {
    return fail("same_solution_yaw_deg: must be in (0, 180)");
  }
  if (!(prior_gate_chi2 > 0.0)) return fail("prior_gate_chi2: must be > 0");
  if (!(loose_prior_sigma_m > 0.0)) return fail("loose_prior_sigma: must be > 0 m");
  if (!(loose_prior_scale >= 1.0 && loose_prior_scale <= 10.0)) {
    return fail("loose_prior_scale: must be in [1, 10]");
  }
  return true;
}

void ReadOptions(config::Section& section, AmbiguityOptions* options) {
  section.Get("enabled", &options->enabled);
  section.Get("lateral_offsets", &options->lateral_offsets_m);
  section.Get("reversed", &options->reversed);
  section.Get("score_ratio", &options->score_ratio);
  section.Get("same_solution", &options->same_solution_m);
  section.GetDegrees("same_solution_yaw_deg", &options->same_solution_yaw_rad);
  section.Get("prior_gate_chi2", &options->prior_gate_chi2);
  section.Get("loose_prior_sigma", &options->loose_prior_sigma_m);
  section.Get("loose_prior_scale", &options->loose_prior_scale);
  section.Validate([&](std::string* e) { return options->IsValid(e); });
}

namespace {

/// Mahalanobis^2 of a planar start under the prior's (x, y, yaw) covariance, floored.
double PriorDistance2(const PlanarCorrection& start, const Matrix6d& covariance, double floor_m,
                      double floor_yaw) {
  const int index[3] = {0, 1, 5};
  Eigen::Matrix3d c;
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) c(r, k) = covariance(index[r], index[k]);
  }
  c(0, 0) = std::max(c(0, 0), floor_m * floor_m);
  c(1, 1) = std::max(c(1, 1), floor_m * floor_m);
  c(2, 2) = std::max(c(2, 2), floor_yaw * floor_yaw);
  const Eigen::Vector3d d(start.x, start.y, WrapAngle(start.yaw));
  const Eigen::LDLT<Eigen::Matrix3d> ldlt(0.5 * (c + c.transpose()));
  if (ldlt.info() != Eigen::Success) return 0.0;  // no usable covariance: try it
  return d.dot(ldlt.solve(d));
}

}  // namespace

bool IsLoosePrior(const AmbiguityOptions& options, const Matrix6d& covariance) {
  const Eigen::Matrix2d xy = 0.5 * (covariance.topLeftCorner<2, 2>() +
                                    covariance.topLeftCorner<2, 2>().transpose());
  const double largest = linalg::EigenvaluesSymmetric(Eigen::Matrix2d(xy))
                             .maxCoeff();
  return largest > options.loose_prior_sigma_m * options.loose_prior_sigma_m;
}

Matrix6d SearchCovariance(const AmbiguityOptions& options, const Matrix6d& covariance) {
  if (!options.enabled || !IsLoosePrior(options, covariance)) return covariance;
  return covariance * (options.loose_prior_scale * options.loose_prior_scale);
}

AmbiguityResult CheckAmbiguity(const AmbiguityOptions& options, const PlanarCorrection& solution,
                               double score, const bool unobserved[3],
                               const Matrix6d* prior_covariance, double floor_sigma_m,
                               double floor_sigma_yaw_rad, const RivalAligner& align) {
  AmbiguityResult result;
  if (!options.enabled) return result;
  // Without a prior covariance the prior counts as well tracked (the gate floors).
  Matrix6d floors = Matrix6d::Zero();
  if (!prior_covariance) prior_covariance = &floors;
  struct Start {
    PlanarCorrection c;
    std::string name;
  };
  std::vector<Start> starts;
  char name[64];
  for (int rev = 0; rev < (options.reversed ? 2 : 1); ++rev) {
    const double yaw = rev ? M_PI : 0.0;
    if (rev) starts.push_back({{0.0, 0.0, yaw}, "reversed"});
    for (double o : options.lateral_offsets_m) {
      for (int side : {1, -1}) {
        std::snprintf(name, sizeof(name), "%slateral %+.1f m", rev ? "reversed, " : "", side * o);
        starts.push_back({{0.0, side * o, yaw}, name});
      }
    }
  }
  // The hypotheses: the solution from the prior first, then each rival start's.
  struct Candidate {
    PlanarCorrection c;
    double score;
    std::string start;
  };
  std::vector<Candidate> candidates = {{solution, std::max(0.0, score), "the prior"}};
  for (const Start& start : starts) {
    if (PriorDistance2(start.c, *prior_covariance, floor_sigma_m, floor_sigma_yaw_rad) >
            options.prior_gate_chi2) {
      ++result.starts_skipped;
      continue;
    }
    ++result.starts_tried;
    Candidate rival{{}, 0.0, start.name};
    align(start.c, &rival.c, &rival.score);
    if (std::isfinite(rival.score) && rival.score > 0.0) candidates.push_back(rival);
  }
  // The winner; the solution from the prior unless a rival beats it.
  std::size_t winner = 0;
  for (std::size_t k = 1; k < candidates.size(); ++k) {
    if (candidates[k].score > candidates[winner].score) winner = k;
  }
  const Candidate& w = candidates[winner];
  if (!(w.score > 0.0)) return result;
  for (std::size_t k = 0; k < candidates.size(); ++k) {
    if (k == winner) continue;
    const Candidate& other = candidates[k];
    // The same solution, up to the directions the curbs do not fix?
    const Eigen::Vector3d d(unobserved[0] ? 0.0 : other.c.x - w.c.x,
                            unobserved[1] ? 0.0 : other.c.y - w.c.y,
                            unobserved[2] ? 0.0 : WrapAngle(other.c.yaw - w.c.yaw));
    const double ratio = other.score / w.score;
    if (d.head<2>().norm() < options.same_solution_m) {
      // The same position: the same solution, or (turned) one whose heading the curbs cannot
      // tell — the centre of a symmetric street. The position stays fixed; the heading does not.
      if (std::abs(d.z()) >= options.same_solution_yaw_rad && ratio >= options.score_ratio) {
        result.yaw_unresolved = true;
      }
      continue;
    }
    if (ratio > result.best_rival_ratio) {
      result.best_rival_ratio = ratio;
      if (winner == 0) {
        result.rival = other.c;
        result.rival_start = other.start;
      }
    }
  }
  char text[240];
  if (result.best_rival_ratio >= options.score_ratio) {
    result.ambiguous = true;
    if (winner != 0) {
      // A rival beat the solution, but not clearly: report it as the rival.
      result.rival = w.c;
      result.rival_start = w.start;
      result.best_rival_ratio = candidates[0].score > 0.0 ? w.score / candidates[0].score : 0.0;
      std::snprintf(text, sizeof(text),
                    "ambiguous: rival alignments (the best from %s, at x %.2f y %.2f m yaw %.1f "
                    "deg, scoring %.2f) beat the prior's (%.2f) and each other by less than "
                    "1/%.2f",
                    w.start.c_str(), w.c.x, w.c.y, w.c.yaw * 180.0 / M_PI, w.score,
                    candidates[0].score, options.score_ratio);
    } else {
      std::snprintf(text, sizeof(text),
                    "ambiguous: a rival alignment (from %s) at x %.2f y %.2f m yaw %.1f deg scores "
                    "%.0f %% of the solution's (>= %.0f %%)",
                    result.rival_start.c_str(), result.rival.x, result.rival.y,
                    result.rival.yaw * 180.0 / M_PI, 100.0 * result.best_rival_ratio,
                    100.0 * options.score_ratio);
    }
    result.reason = text;
  } else if (winner != 0) {
    result.better_rival = true;
    result.rival = w.c;
    result.rival_score = w.score;
    result.rival_start = w.start;
    std::snprintf(text, sizeof(text),
                  "adopted the alignment from %s (x %.2f y %.2f m yaw %.1f deg): score %.2f, the "
                  "prior's %.2f, the next best %.0f %% of it",
                  w.start.c_str(), w.c.x, w.c.y, w.c.yaw * 180.0 / M_PI, w.score,
                  candidates[0].score, 100.0 * result.best_rival_ratio);
    result.reason = text;
  }
  return result;
}

}  // namespace mozard::curbstones
