#include "mozard/curbstones/height_alignment.h"

#include <algorithm>
#include <cmath>
#include <unordered_set>


#include "mozard/core/config.h"
#include "mozard/core/linalg.h"

namespace mozard::curbstones {

bool HeightAlignmentOptions::IsValid(std::string* error) const {
  auto fail = [&](const char* m) { return (*error = m, false); };
  if (!(cell_m > 0.0 && cell_m <= 5.0)) return fail("cell: must be in (0, 5] m");
  if (!(max_deviation_m > 0.0)) return fail("max_deviation: must be > 0 m");
  if (!(sigma_m > 0.0)) return fail("sigma: must be > 0 m");
  if (min_cells < 3) return fail("min_cells: must be >= 3 (a plane needs three)");
  if (!(degeneracy_ratio >= 0.0 && degeneracy_ratio < 1.0)) {
    return fail("degeneracy_ratio: must be in [0, 1)");
  }
  if (!(degeneracy_length_m > 0.0)) return fail("degeneracy_length: must be > 0 m");
  return true;
}

void ReadOptions(config::Section& section, HeightAlignmentOptions* options) {
  section.Get("enabled", &options->enabled);
  section.Get("cell", &options->cell_m);
  section.Get("max_deviation", &options->max_deviation_m);
  section.Get("sigma", &options->sigma_m);
  section.Get("min_cells", &options->min_cells);
  section.Get("degeneracy_ratio", &options->degeneracy_ratio);
  section.Get("degeneracy_length", &options->degeneracy_length_m);
  section.Validate([&](std::string* e) { return options->IsValid(e); });
}

HeightField::HeightField(const std::vector<Eigen::Vector3f>& points_M, double cell_m)
    : cell_m_(cell_m) {
  std::unordered_map<std::int64_t, std::pair<Eigen::Vector3d, int>> sums;
  for (const Eigen::Vector3f& p : points_M) {
    if (!p.allFinite()) continue;
    const auto ix = static_cast<std::int64_t>(std::floor(p.x() / cell_m_));
    const auto iy = static_cast<std::int64_t>(std::floor(p.y() / cell_m_));
    auto& s = sums.try_emplace(Key(ix, iy), Eigen::Vector3d::Zero(), 0).first->second;
    s.first += p.cast<double>();
    ++s.second;
  }
  cells_.reserve(sums.size());
  for (const auto& [key, s] : sums) cells_[key] = (s.first / s.second).cast<float>();
}

bool HeightField::Lookup(double x, double y, double* z, std::int64_t* cell) const {
  if (!std::isfinite(x) || !std::isfinite(y) || cells_.empty()) return false;
  const auto ix = static_cast<std::int64_t>(std::floor(x / cell_m_));
  const auto iy = static_cast<std::int64_t>(std::floor(y / cell_m_));
  double best = cell_m_ * cell_m_;
  bool found = false;
  for (std::int64_t dx = -1; dx <= 1; ++dx) {
    for (std::int64_t dy = -1; dy <= 1; ++dy) {
      const std::int64_t key = Key(ix + dx, iy + dy);
      const auto it = cells_.find(key);
      if (it == cells_.end()) continue;
      const double d2 = std::pow(it->second.x() - x, 2) + std::pow(it->second.y() - y, 2);
      if (d2 <= best) {
        best = d2;
        *z = it->second.z();
        if (cell) *cell = key;
        found = true;
      }
    }
  }
  return found;
}

Vector6d HeightAlignment::Perturbation() const {
  Vector6d d = Vector6d::Zero();
  d[2] = delta[0];
  d[3] = delta[1];
  d[4] = delta[2];
  return d;
}

namespace {

struct Pair {
  Eigen::Vector3d p_B;
  double z_map = 0.0;
  std::int64_t cell = 0;
};

double Median(std::vector<double> v) {
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

}  // namespace

HeightAlignment AlignHeights(const HeightField& field, const std::vector<Eigen::Vector3f>& points_B,
                             const Pose& T_MB, const HeightAlignmentOptions& o) {
  HeightAlignment out;
  if (!o.enabled) return (out.reason = "height alignment disabled", out);
  if (field.empty()) return (out.reason = "no map heights", out);

  // Pair each input point with the map height of its cell (at the planar alignment).
  std::vector<Pair> pairs;
  pairs.reserve(points_B.size());
  for (const Eigen::Vector3f& pf : points_B) {
    if (!pf.allFinite()) continue;
    const Eigen::Vector3d p_B = pf.cast<double>();
    const Eigen::Vector3d p_M = T_MB * p_B;
    Pair pair;
    pair.p_B = p_B;
    if (field.Lookup(p_M.x(), p_M.y(), &pair.z_map, &pair.cell)) pairs.push_back(pair);
  }
  out.pairs = static_cast<int>(pairs.size());
  {
    std::unordered_set<std::int64_t> cells;
    for (const Pair& q : pairs) cells.insert(q.cell);
    out.pair_cells = static_cast<int>(cells.size());
  }
  if (out.pair_cells < o.min_cells) {
    out.reason = "too few input points over map curbs for the height fit";
    return out;
  }

  // z_M(delta) = z_M(0) + r3 . (phi x p + rho_z e3) to first order, with r3 the M-z row of R.
  const Eigen::Matrix3d R = T_MB.rotationMatrix();
  const Eigen::RowVector3d r3 = R.row(2);
  auto residual = [&](const Pair& q, const Eigen::Vector3d& delta) {
    const Eigen::Vector3d phi(delta[1], delta[2], 0.0);
    const Eigen::Vector3d moved = q.p_B + phi.cross(q.p_B) + Eigen::Vector3d(0, 0, delta[0]);
    return q.z_map - (r3.dot(moved) + T_MB.translation().z());
  };
  auto jacobian = [&](const Pair& q) {
    const Eigen::Vector3d& p = q.p_B;
    return Eigen::RowVector3d(r3[2], -r3[1] * p.z() + r3[2] * p.y(), r3[0] * p.z() - r3[2] * p.x());
  };

  // Outliers: far from the median residual (robust to a wrong level, parked cars, noise).
  std::vector<double> r0(pairs.size());
  for (std::size_t i = 0; i < pairs.size(); ++i) r0[i] = residual(pairs[i], Eigen::Vector3d::Zero());
  const double median = Median(r0);
  std::vector<const Pair*> inliers;
  inliers.reserve(pairs.size());
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    if (std::abs(r0[i] - median) <= o.max_deviation_m) inliers.push_back(&pairs[i]);
  }
  out.inliers = static_cast<int>(inliers.size());
  // One independent measurement per map cell: a point's weight is 1 / (points in its cell).
  std::unordered_map<std::int64_t, int> per_cell;
  for (const Pair* q : inliers) ++per_cell[q->cell];
  out.cells = static_cast<int>(per_cell.size());
  if (out.cells < o.min_cells) {
    out.reason = "too few consistent height cells";
    return out;
  }
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  const double w_sigma = 1.0 / (o.sigma_m * o.sigma_m);
  for (const Pair* q : inliers) {
    const double w = w_sigma / per_cell[q->cell];
    const Eigen::RowVector3d J = jacobian(*q);
    H += w * J.transpose() * J;
    b += w * J.transpose() * residual(*q, Eigen::Vector3d::Zero());
  }

  // Degeneracy on a unit-consistent matrix (angles as displacement at a lever arm L).
  const Eigen::Vector3d d(1.0, 1.0 / o.degeneracy_length_m, 1.0 / o.degeneracy_length_m);
  const Eigen::Matrix3d normalized = d.asDiagonal() * H * d.asDiagonal();
  auto es = linalg::EigenSymmetric(Eigen::Matrix3d(normalized));
  Eigen::Vector3d lambda = es.values;
  const double max_lambda = std::max(lambda[2], 0.0);
  if (!(max_lambda > 0.0)) return (out.reason = "height fit has no information", out);
  Eigen::Vector3d lambda_inv = Eigen::Vector3d::Zero();
  for (int i = 0; i < 3; ++i) {
    if (lambda[i] > o.degeneracy_ratio * max_lambda) {
      lambda_inv[i] = 1.0 / lambda[i];
    } else {
      lambda[i] = 0.0;
      ++out.degenerate_directions;
    }
  }
  const Eigen::Matrix3d V = es.vectors;
  // Minimum-norm solution in the observed subspace; nothing moves along unobserved directions.
  const Eigen::Vector3d bn = d.asDiagonal() * b;
  const Eigen::Vector3d delta_n = V * lambda_inv.asDiagonal() * V.transpose() * bn;
  out.delta = d.asDiagonal() * delta_n;
  const Eigen::Matrix3d clipped_n = V * lambda.asDiagonal() * V.transpose();
  const Eigen::Vector3d d_inv = d.cwiseInverse();
  out.information = d_inv.asDiagonal() * clipped_n * d_inv.asDiagonal();
  out.information = 0.5 * (out.information + out.information.transpose());

  double sq = 0.0;
  for (const Pair* q : inliers) sq += std::pow(residual(*q, out.delta), 2);
  out.rms_m = std::sqrt(sq / inliers.size());
  out.observed = true;
  return out;
}

}  // namespace mozard::curbstones
