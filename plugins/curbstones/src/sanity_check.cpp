#include "mozard/curbstones/sanity_check.h"

#include <cmath>
#include <cstdint>
#include <unordered_map>
#include <vector>

#include <cstdio>

#include "mozard/core/config.h"
#include "mozard/core/linalg.h"

namespace mozard::curbstones {

namespace {

/// A 2-D cell key; indices beyond +-2^31 wrap, which only merges far-apart cells.
std::uint64_t CellKey(std::int64_t ix, std::int64_t iy) {
  return (static_cast<std::uint64_t>(static_cast<std::uint32_t>(ix)) << 32) |
         static_cast<std::uint32_t>(iy);
}

}  // namespace

double ObservedCurbLength(const std::vector<Eigen::Vector3f>& points, double cell_m,
                          double max_gap_m) {
  if (!(cell_m > 0.0) || !(max_gap_m > 0.0)) return 0.0;
  // 1. Thinning (Poisson disc): keep a point only when no kept point lies within cell_m. A
  //    dense cloud becomes one point every cell_m..2 cell_m along its curbs, a sparse one stays
  //    as it is. A grid of cell_m / sqrt(2) holds at most one kept point per cell.
  const double g = cell_m / std::sqrt(2.0);
  const double r2 = cell_m * cell_m;
  std::unordered_map<std::uint64_t, Eigen::Vector2d> grid;
  grid.reserve(points.size());
  std::vector<Eigen::Vector2d> kept;
  kept.reserve(points.size());
  for (const Eigen::Vector3f& p : points) {
    if (!p.allFinite()) continue;
    const Eigen::Vector2d q(p.x(), p.y());
    const auto gx = static_cast<std::int64_t>(std::floor(q.x() / g));
    const auto gy = static_cast<std::int64_t>(std::floor(q.y() / g));
    bool near = false;
    for (std::int64_t dx = -2; dx <= 2 && !near; ++dx) {
      for (std::int64_t dy = -2; dy <= 2 && !near; ++dy) {
        const auto it = grid.find(CellKey(gx + dx, gy + dy));
        near = it != grid.end() && (it->second - q).squaredNorm() < r2;
      }
    }
    if (near) continue;
    grid.emplace(CellKey(gx, gy), q);
    kept.push_back(q);
  }
  // 2. Each kept point stands for half the way to each of its two nearest neighbours within
  //    max_gap_m: along a curb sampled at least every max_gap_m the sum is its length (an end
  //    point has one neighbour); an isolated false detection adds nothing.
  std::unordered_map<std::uint64_t, std::vector<int>> buckets;
  buckets.reserve(kept.size());
  auto bucket_of = [&](const Eigen::Vector2d& q) {
    return std::make_pair(static_cast<std::int64_t>(std::floor(q.x() / max_gap_m)),
                          static_cast<std::int64_t>(std::floor(q.y() / max_gap_m)));
  };
  for (int i = 0; i < static_cast<int>(kept.size()); ++i) {
    const auto [bx, by] = bucket_of(kept[i]);
    buckets[CellKey(bx, by)].push_back(i);
  }
  double length = 0.0;
  const double max_gap2 = max_gap_m * max_gap_m;
  for (int i = 0; i < static_cast<int>(kept.size()); ++i) {
    const auto [bx, by] = bucket_of(kept[i]);
    double first = max_gap2, second = max_gap2;  // squared distances
    int first_j = -1, second_j = -1;
    for (std::int64_t dx = -1; dx <= 1; ++dx) {
      for (std::int64_t dy = -1; dy <= 1; ++dy) {
        const auto it = buckets.find(CellKey(bx + dx, by + dy));
        if (it == buckets.end()) continue;
        for (int j : it->second) {
          if (j == i) continue;
          const double d2 = (kept[j] - kept[i]).squaredNorm();
          if (d2 > max_gap2) continue;
          if (d2 < first) {
            second = first, second_j = first_j;
            first = d2, first_j = j;
          } else if (d2 < second) {
            second = d2, second_j = j;
          }
        }
      }
    }
    if (first_j < 0) continue;
    length += 0.5 * std::sqrt(first);
    // The second neighbour counts only on the other side (a point inside a chain). A false
    // detection beside a curb has both nearest neighbours on the curb, on the same side.
    if (second_j >= 0 && (kept[first_j] - kept[i]).dot(kept[second_j] - kept[i]) < 0.0) {
      length += 0.5 * std::sqrt(second);
    }
  }
  return length;
}

bool SanityCheckOptions::IsValid(std::string* error) const {
  auto fail = [&](const char* message) { return (*error = message, false); };
  if (!(min_input_curb_m >= 0.0)) return fail("min_input_curb_m: must be >= 0 m");
  if (!(min_map_curb_m >= 0.0)) return fail("min_map_curb_m: must be >= 0 m");
  if (!(length_cell_m >= 0.05 && length_cell_m <= 10.0)) {
    return fail("length_cell_m: must be in [0.05, 10] m");
  }
  if (!(length_max_gap_m >= length_cell_m && length_max_gap_m <= 50.0)) {
    return fail("length_max_gap_m: must be in [length_cell_m, 50] m");
  }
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
  section.Get("min_input_curb_m", &options->min_input_curb_m);
  section.Get("min_map_curb_m", &options->min_map_curb_m);
  section.Get("length_cell_m", &options->length_cell_m);
  section.Get("length_max_gap_m", &options->length_max_gap_m);
  section.Get("min_score", &options->min_score);
  section.Get("min_overlap", &options->min_overlap);
  section.Get("min_score_partial", &options->min_score_partial);
  section.Get("max_correction", &options->max_correction_m);
  section.GetDegrees("max_correction_yaw_deg", &options->max_correction_yaw_rad);
  section.Get("innovation_gate", &options->innovation_gate);
  section.Get("gate_floor_sigma_m", &options->gate_floor_sigma_m);
  section.GetDegrees("gate_floor_sigma_yaw_deg", &options->gate_floor_sigma_yaw_rad);
  section.Validate([&](std::string* e) { return options->IsValid(e); });
}

SanityCheck::SanityCheck(const SanityCheckOptions& options) : options_(options) {}

bool SanityCheck::CheckExtent(double input_curb_m, double map_curb_m, std::string* reason) const {
  char buffer[160];
  if (!(input_curb_m >= options_.min_input_curb_m)) {
    std::snprintf(buffer, sizeof(buffer), "too little curb observed: %.1f m < %.1f m",
                  input_curb_m, options_.min_input_curb_m);
    *reason = buffer;
    return false;
  }
  if (!(map_curb_m >= options_.min_map_curb_m)) {
    std::snprintf(buffer, sizeof(buffer), "too little curb in the map cloud: %.1f m < %.1f m",
                  map_curb_m, options_.min_map_curb_m);
    *reason = buffer;
    return false;
  }
  return true;
}

bool SanityCheck::CheckAlignment(double score, const PlanarCorrection& c, std::string* reason,
                                 const Overlap* overlap, double max_correction_m) const {
  char buffer[320];
  if (!(score >= options_.min_score)) {
    const double fraction =
        overlap && overlap->input > 0 ? static_cast<double>(overlap->covered) / overlap->input : 0;
    const bool partial_ok = overlap && overlap->covered_m >= options_.min_input_curb_m &&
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
  const double max_t = max_correction_m > 0.0 ? max_correction_m : options_.max_correction_m;
  if (t > max_t) {
    std::snprintf(buffer, sizeof(buffer), "correction %.2f m exceeds max_correction %.2f m", t,
                  max_t);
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
  const auto eig = linalg::EigenSymmetric(Eigen::Matrix3d(L));
  const double top = eig.values.maxCoeff();
  std::vector<int> observed;
  for (int i = 0; i < 3; ++i)
    if (eig.values(i) > 1e-9 * std::max(top, 1e-300)) observed.push_back(i);
  if (observed.empty() || !(top > 0)) return true;
  const int k = static_cast<int>(observed.size());
  Eigen::MatrixXd U(3, k);
  Eigen::MatrixXd R = Eigen::MatrixXd::Zero(k, k);
  for (int j = 0; j < k; ++j) {
    U.col(j) = eig.vectors.col(observed[j]);
    R(j, j) = 1.0 / eig.values(observed[j]);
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
