#include "mozard/curbstones/ndt.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>


#include "mozard/core/config.h"
#include "mozard/core/linalg.h"

namespace mozard::curbstones {

namespace {

/// A source point prepared for the planar model q = A (R(yaw) p_xy + t_xy) + b.
struct PreparedPoint {
  Eigen::Vector2d xy;
  Eigen::Vector2d offset;  ///< b: the z part of the point and the prior's translation, in M's xy
};

struct Prepared {
  Eigen::Matrix2d A;  ///< top-left 2x2 of the prior's rotation
  std::vector<PreparedPoint> points;
};

Prepared Prepare(const std::vector<Eigen::Vector3f>& points_S, const Pose& T_MS) {
  Prepared p;
  const Eigen::Matrix3d R = T_MS.rotationMatrix();
  p.A = R.topLeftCorner<2, 2>();
  const Eigen::Vector2d rz = R.topRightCorner<2, 1>();
  const Eigen::Vector2d t = T_MS.translation().head<2>();
  p.points.reserve(points_S.size());
  for (const Eigen::Vector3f& s : points_S) {
    p.points.push_back({Eigen::Vector2d(s.x(), s.y()), rz * static_cast<double>(s.z()) + t});
  }
  return p;
}

struct Evaluation {
  double cost = 0.0;  ///< sum of d1 * exp(-d2/2 m) (negative; lower is better)
  Eigen::Vector3d gradient = Eigen::Vector3d::Zero();
  Eigen::Matrix3d hessian = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d information = Eigen::Matrix3d::Zero();
  int points_with_cells = 0;
};

/// The NDT cost at `c`; with gradient and Hessian when kDerivatives is set, and with the
/// information matrix as well when kInformation is set (only needed once, at the end).
template <bool kDerivatives, bool kInformation = false>
Evaluation EvaluateCost(const NdtMap& map, const Prepared& prep, const PlanarCorrection& c, double d1,
                        double d2, std::vector<double>* point_scores = nullptr,
                        std::vector<char>* cells = nullptr) {
  Evaluation ev;
  const double cy = std::cos(c.yaw), sy = std::sin(c.yaw);
  Eigen::Matrix2d Rz;
  Rz << cy, -sy, sy, cy;
  const Eigen::Matrix2d AR = prep.A * Rz;
  const Eigen::Vector2d At = prep.A * Eigen::Vector2d(c.x, c.y);
  // J = dq / d(x, y, yaw) = [A_col0, A_col1, j_yaw]; the first two columns are constant.
  const double a00 = prep.A(0, 0), a10 = prep.A(1, 0), a01 = prep.A(0, 1), a11 = prep.A(1, 1);
  const double half_d2 = 0.5 * d2;
  // Sums (upper triangle of the symmetric matrices), in scalars: the compiler keeps them in
  // registers across the loop.
  double cost = 0.0, g0 = 0.0, g1 = 0.0, g2 = 0.0;
  double h00 = 0.0, h01 = 0.0, h02 = 0.0, h11 = 0.0, h12 = 0.0, h22 = 0.0;
  if (point_scores) point_scores->assign(prep.points.size(), 0.0);
  for (std::size_t i = 0; i < prep.points.size(); ++i) {
    const PreparedPoint& pp = prep.points[i];
    const Eigen::Vector2d arp = AR * pp.xy;
    const Eigen::Vector2d q = arp + At + pp.offset;
    double jx = 0.0, jy = 0.0;  // d q / d yaw = A * (d Rz / d yaw) p;  d^2 q / d yaw^2 = -A Rz p
    if constexpr (kDerivatives) {
      const Eigen::Vector2d r = Rz * pp.xy;
      jx = -a00 * r.y() + a01 * r.x();
      jy = -a10 * r.y() + a11 * r.x();
    }
    bool any = false;
    double point_cost = 0.0;
    map.ForEachNeighbour(q, [&](int index, const NdtMap::Cell& cell) {
      const double ex = q.x() - cell.mean.x(), ey = q.y() - cell.mean.y();
      const double ia = cell.information(0, 0), ib = cell.information(0, 1),
                   ic = cell.information(1, 1);
      const double cex = ia * ex + ib * ey, cey = ib * ex + ic * ey;  // C e
      const double E = std::exp(-half_d2 * (ex * cex + ey * cey));
      point_cost += E;
      any = true;
      if (cells) (*cells)[index] = 1;
      if constexpr (kDerivatives) {
        // Gradient factor a = J^T C e; Hessian factor J^T C J - d2 a a^T (+ e^T C d2q/dyaw2).
        const double ga = cex * a00 + cey * a10, gb = cex * a01 + cey * a11,
                     gc = cex * jx + cey * jy;
        const double c0x = ia * a00 + ib * a10, c0y = ib * a00 + ic * a10;  // C A_col0
        const double c1x = ia * a01 + ib * a11, c1y = ib * a01 + ic * a11;  // C A_col1
        const double cjx = ia * jx + ib * jy, cjy = ib * jx + ic * jy;      // C j_yaw
        const double w = E;  // times -d1 d2 below
        g0 += w * ga, g1 += w * gb, g2 += w * gc;
        h00 += w * (a00 * c0x + a10 * c0y - d2 * ga * ga);
        h01 += w * (a00 * c1x + a10 * c1y - d2 * ga * gb);
        h02 += w * (a00 * cjx + a10 * cjy - d2 * ga * gc);
        h11 += w * (a01 * c1x + a11 * c1y - d2 * gb * gb);
        h12 += w * (a01 * cjx + a11 * cjy - d2 * gb * gc);
        h22 += w * (jx * cjx + jy * cjy - d2 * gc * gc - (cex * arp.x() + cey * arp.y()));
        if constexpr (kInformation) {
          Eigen::Matrix<double, 2, 3> J;
          J << a00, a01, jx, a10, a11, jy;
          ev.information += E * (J.transpose() * (cell.normal_information * J));
        }
      }
    });
    cost += point_cost;
    if (any) ++ev.points_with_cells;
    if (point_scores) (*point_scores)[i] = -d1 * point_cost;
  }
  ev.cost = d1 * cost;
  if constexpr (kDerivatives) {
    const double w = -d1 * d2;  // > 0
    ev.gradient = w * Eigen::Vector3d(g0, g1, g2);
    ev.hessian << h00, h01, h02, h01, h11, h12, h02, h12, h22;
    ev.hessian *= w;
  }
  return ev;
}

/// Makes a symmetric matrix positive definite by taking absolute eigenvalues with a floor
/// (saddle-free Newton), so the step is always a descent direction.
Eigen::Matrix3d MakePositiveDefinite(const Eigen::Matrix3d& H) {
  auto es = linalg::EigenSymmetric(Eigen::Matrix3d(H));
  Eigen::Vector3d lambda = es.values.cwiseAbs();
  const double floor = std::max(1e-9, 1e-6 * lambda.maxCoeff());
  lambda = lambda.cwiseMax(floor);
  return es.vectors * lambda.asDiagonal() * es.vectors.transpose();
}

}  // namespace

bool NdtOptions::IsValid(std::string* error) const {
  auto fail = [&](const char* message) { return (*error = message, false); };
  if (!(resolution_m > 0.0)) return fail("resolution: must be > 0 m");
  if (min_points_per_cell < 3) return fail("min_points_per_cell: must be >= 3 (2D covariance)");
  if (!(eigen_ratio > 0.0 && eigen_ratio <= 1.0)) return fail("eigen_ratio: must be in (0, 1]");
  if (!(min_sigma_m > 0.0)) return fail("min_sigma: must be > 0 m");
  if (!(line_ratio >= 0.0 && line_ratio <= 1.0)) return fail("line_ratio: must be in [0, 1]");
  if (!(outlier_ratio > 0.0 && outlier_ratio < 1.0)) return fail("outlier_ratio: must be in (0, 1)");
  if (max_iterations < 1) return fail("max_iterations: must be >= 1");
  if (!(transformation_epsilon > 0.0)) return fail("transformation_epsilon: must be > 0");
  if (!(max_step_m > 0.0)) return fail("max_step: must be > 0 m");
  if (!(max_step_yaw_rad > 0.0)) return fail("max_step_yaw: must be > 0 rad");
  if (max_grid_cells < 1) return fail("max_grid_cells: must be >= 1");
  return true;
}

void ReadOptions(config::Section& section, NdtOptions* options) {
  section.Get("resolution", &options->resolution_m);
  section.Get("min_points_per_cell", &options->min_points_per_cell);
  section.Get("eigen_ratio", &options->eigen_ratio);
  section.Get("min_sigma", &options->min_sigma_m);
  section.Get("line_ratio", &options->line_ratio);
  section.Get("outlier_ratio", &options->outlier_ratio);
  section.Get("max_iterations", &options->max_iterations);
  section.Get("transformation_epsilon", &options->transformation_epsilon);
  section.Get("max_step", &options->max_step_m);
  section.Get("max_step_yaw", &options->max_step_yaw_rad);
  section.Get("max_grid_cells", &options->max_grid_cells);
  section.Validate([&](std::string* e) { return options->IsValid(e); });
}

Pose PlanarCorrection::ToPose() const { return Pose::FromXYZYaw(x, y, 0.0, yaw); }

bool NdtMap::Build(const std::vector<Eigen::Vector3f>& points_M, const NdtOptions& options,
                   std::string* error) {
  *this = NdtMap();
  resolution_ = options.resolution_m;
  inv_resolution_ = 1.0 / resolution_;
  if (points_M.empty()) return (*error = "NDT map: no map points", false);
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector2d hi = -lo;
  for (const Eigen::Vector3f& p : points_M) {
    if (!std::isfinite(p.x()) || !std::isfinite(p.y())) continue;
    lo = lo.cwiseMin(Eigen::Vector2d(p.x(), p.y()));
    hi = hi.cwiseMax(Eigen::Vector2d(p.x(), p.y()));
  }
  if (!(lo.x() <= hi.x())) return (*error = "NDT map: no finite map points", false);
  origin_ = lo;
  const double ex = std::floor((hi.x() - lo.x()) * inv_resolution_) + 1.0;
  const double ey = std::floor((hi.y() - lo.y()) * inv_resolution_) + 1.0;
  if (ex * ey > options.max_grid_cells) {
    *error = "NDT map: extent " + std::to_string(hi.x() - lo.x()) + " x " +
             std::to_string(hi.y() - lo.y()) + " m needs more than max_grid_cells cells";
    return false;
  }
  nx_ = static_cast<int>(ex);
  ny_ = static_cast<int>(ey);

  // Accumulate sums per occupied cell.
  struct Accumulator {
    Eigen::Vector2d sum = Eigen::Vector2d::Zero();
    Eigen::Matrix2d sum_sq = Eigen::Matrix2d::Zero();
    int count = 0;
  };
  std::vector<std::int32_t> slot(static_cast<std::size_t>(nx_) * ny_, -1);
  std::vector<Accumulator> acc;
  for (const Eigen::Vector3f& p : points_M) {
    if (!std::isfinite(p.x()) || !std::isfinite(p.y())) continue;
    const Eigen::Vector2d q(p.x(), p.y());
    const int ix = std::min(nx_ - 1, static_cast<int>((q.x() - origin_.x()) * inv_resolution_));
    const int iy = std::min(ny_ - 1, static_cast<int>((q.y() - origin_.y()) * inv_resolution_));
    std::int32_t& s = slot[static_cast<std::size_t>(iy) * nx_ + ix];
    if (s < 0) {
      s = static_cast<std::int32_t>(acc.size());
      acc.emplace_back();
    }
    Accumulator& a = acc[s];
    const Eigen::Vector2d d = q - origin_;  // relative coordinates keep the sums well conditioned
    a.sum += d;
    a.sum_sq += d * d.transpose();
    ++a.count;
    ++num_points_;
  }

  // Distributions with Magnusson's covariance regularization.
  std::vector<std::int32_t> grid(slot.size(), -1);  // cell index per grid cell or -1
  const double min_var = options.min_sigma_m * options.min_sigma_m;
  for (std::size_t g = 0; g < slot.size(); ++g) {
    if (slot[g] < 0) continue;
    const Accumulator& a = acc[slot[g]];
    if (a.count < options.min_points_per_cell) continue;
    const Eigen::Vector2d mean = a.sum / a.count;
    Eigen::Matrix2d cov = (a.sum_sq - a.count * mean * mean.transpose()) / (a.count - 1);
    auto es = linalg::EigenSymmetric(Eigen::Matrix2d(cov));
    const Eigen::Vector2d raw = es.values;  // ascending
    const Eigen::Vector2d lambda =
        raw.cwiseMax(std::max(min_var, options.eigen_ratio * raw.maxCoeff()));
    Cell cell;
    cell.mean = mean + origin_;
    const Eigen::Matrix2d& V = es.vectors;
    cell.information = V * lambda.cwiseInverse().asDiagonal() * V.transpose();
    if (raw[0] < options.line_ratio * raw[1]) {
      cell.normal_information = V.col(0) * V.col(0).transpose() / lambda[0];
    } else {
      cell.normal_information = cell.information;
    }
    cell.count = a.count;
    grid[g] = static_cast<std::int32_t>(cells_.size());
    cells_.push_back(cell);
  }
  if (cells_.empty()) {
    *error = "NDT map: no cell holds min_points_per_cell (" +
             std::to_string(options.min_points_per_cell) + ") of the " +
             std::to_string(num_points_) + " map points";
    return false;
  }
  // Candidate lists of the padded grid: padded cell (px, py) is grid cell (px - 1, py - 1).
  // A cell of the 3x3 block whose mean is farther than the gate (one resolution) from every
  // point of the grid cell is left out: it can never pass the gate.
  const int px_n = nx_ + 2, py_n = ny_ + 2;
  const double gate2 = resolution_ * resolution_;
  begin_.assign(static_cast<std::size_t>(px_n) * py_n + 1, 0);
  candidates_.clear();
  for (int py = 0; py < py_n; ++py) {
    for (int px = 0; px < px_n; ++px) {
      begin_[static_cast<std::size_t>(py) * px_n + px] = static_cast<std::int32_t>(candidates_.size());
      for (int y = py - 2; y <= py; ++y) {
        if (y < 0 || y >= ny_) continue;
        for (int x = px - 2; x <= px; ++x) {
          if (x < 0 || x >= nx_) continue;
          const std::int32_t index = grid[static_cast<std::size_t>(y) * nx_ + x];
          if (index < 0) continue;
          // Distance of the mean to the rectangle of grid cell (px - 1, py - 1).
          const Eigen::Vector2d lo_corner =
              origin_ + resolution_ * Eigen::Vector2d(px - 1.0, py - 1.0);
          const Eigen::Vector2d m = cells_[index].mean;
          const Eigen::Vector2d gap =
              (lo_corner - m).cwiseMax(m - (lo_corner + Eigen::Vector2d::Constant(resolution_)))
                  .cwiseMax(0.0);
          if (gap.squaredNorm() <= gate2) candidates_.push_back(index);
        }
      }
    }
  }
  begin_.back() = static_cast<std::int32_t>(candidates_.size());
  return true;
}

std::string NdtSummary::BriefReport() const {
  char buffer[256];
  std::snprintf(buffer, sizeof(buffer),
                "NDT %s after %d iterations: x %.3f m, y %.3f m, yaw %.3f deg, score %.3f "
                "(initial %.3f), %d/%d points matched, %d cells",
                converged ? "converged" : "stopped", iterations, correction.x, correction.y,
                correction.yaw * 180.0 / M_PI, score, initial_score, points_with_cells, points,
                cells_matched);
  return buffer;
}

Ndt::Ndt(const NdtOptions& options) : options_(options) {
  // Magnusson (2009) eq. 6.8, as in PCL, with the uniform outlier density of a 2D cell.
  const double c1 = 10.0 * (1.0 - options_.outlier_ratio);
  const double c2 = options_.outlier_ratio / (options_.resolution_m * options_.resolution_m);
  const double d3 = -std::log(c2);
  d1_ = -std::log(c1 + c2) - d3;
  d2_ = -2.0 * std::log((-std::log(c1 * std::exp(-0.5) + c2) - d3) / d1_);
}

NdtSummary Ndt::Align(const NdtMap& map, const std::vector<Eigen::Vector3f>& points_S,
                      const Pose& T_MS, const PlanarCorrection& initial,
                      bool evaluate_at_end) const {
  NdtSummary summary;
  summary.points = static_cast<int>(points_S.size());
  summary.correction = initial;
  if (points_S.empty() || map.empty()) return summary;
  const Prepared prep = Prepare(points_S, T_MS);
  const double n = static_cast<double>(points_S.size());

  PlanarCorrection c = initial;
  Evaluation ev = EvaluateCost<true>(map, prep, c, d1_, d2_);
  summary.initial_score = -ev.cost / n;
  for (int it = 0; it < options_.max_iterations; ++it) {
    summary.iterations = it + 1;
    if (ev.points_with_cells == 0) break;
    // Newton step on the (made positive definite) Hessian, clamped.
    Eigen::Vector3d step = -MakePositiveDefinite(ev.hessian).ldlt().solve(ev.gradient);
    const double t_norm = step.head<2>().norm();
    double scale = 1.0;
    if (t_norm > options_.max_step_m) scale = options_.max_step_m / t_norm;
    if (std::abs(step.z()) * scale > options_.max_step_yaw_rad) {
      scale = options_.max_step_yaw_rad / std::abs(step.z());
    }
    step *= scale;
    if (step.norm() < options_.transformation_epsilon) {
      // Converged: the Newton step is below the tolerance; take it without another pass.
      c = {c.x + step.x(), c.y + step.y(), c.yaw + step.z()};
      summary.converged = true;
      break;
    }
    // Backtracking line search (sufficient decrease along the descent direction). The full step
    // is evaluated with derivatives: accepted (the common case), they serve the next iteration.
    const double slope = ev.gradient.dot(step);  // < 0
    double alpha = 1.0;
    PlanarCorrection next = {c.x + step.x(), c.y + step.y(), c.yaw + step.z()};
    Evaluation trial = EvaluateCost<true>(map, prep, next, d1_, d2_);
    bool trial_has_derivatives = true;
    for (int ls = 1; ls < 8 && trial.cost > ev.cost + 1e-4 * alpha * slope; ++ls) {
      alpha *= 0.5;
      next = {c.x + alpha * step.x(), c.y + alpha * step.y(), c.yaw + alpha * step.z()};
      trial = EvaluateCost<false>(map, prep, next, d1_, d2_);
      trial_has_derivatives = false;
    }
    if (trial.cost > ev.cost) {  // no decrease at all: at the optimum within precision
      summary.converged = true;
      break;
    }
    c = next;
    ev = trial_has_derivatives ? trial : EvaluateCost<true>(map, prep, c, d1_, d2_);
    if (alpha * step.norm() < options_.transformation_epsilon) {
      summary.converged = true;
      break;
    }
  }
  if (!evaluate_at_end) {
    summary.correction = c;
    summary.correction.yaw = WrapAngle(c.yaw);
    summary.score = -ev.cost / n;
    summary.points_with_cells = ev.points_with_cells;
    summary.hessian = ev.hessian;
    return summary;
  }
  const NdtSummary at = Evaluate(map, points_S, T_MS, c);
  summary.correction = at.correction;
  summary.score = at.score;
  summary.points_with_cells = at.points_with_cells;
  summary.cells_matched = at.cells_matched;
  summary.hessian = at.hessian;
  summary.information = at.information;
  return summary;
}

NdtSummary Ndt::Evaluate(const NdtMap& map, const std::vector<Eigen::Vector3f>& points_S,
                         const Pose& T_MS, const PlanarCorrection& correction) const {
  NdtSummary summary;
  summary.points = static_cast<int>(points_S.size());
  summary.correction = correction;
  summary.correction.yaw = WrapAngle(correction.yaw);
  if (points_S.empty() || map.empty()) return summary;
  const Prepared prep = Prepare(points_S, T_MS);
  std::vector<char> cells(static_cast<std::size_t>(map.num_cells()), 0);
  const Evaluation ev =
      EvaluateCost<true, true>(map, prep, correction, d1_, d2_, nullptr, &cells);
  summary.score = -ev.cost / static_cast<double>(points_S.size());
  summary.initial_score = summary.score;
  summary.points_with_cells = ev.points_with_cells;
  summary.cells_matched = static_cast<int>(std::count(cells.begin(), cells.end(), 1));
  summary.hessian = ev.hessian;
  summary.information = ev.information;
  return summary;
}

double Ndt::Cost(const NdtMap& map, const std::vector<Eigen::Vector3f>& points_S,
                 const Pose& T_MS, const PlanarCorrection& correction, Eigen::Vector3d* gradient,
                 Eigen::Matrix3d* hessian) const {
  const Prepared prep = Prepare(points_S, T_MS);
  const Evaluation ev = EvaluateCost<true>(map, prep, correction, d1_, d2_);
  if (gradient) *gradient = ev.gradient;
  if (hessian) *hessian = ev.hessian;
  return ev.cost;
}

std::vector<double> Ndt::PointScores(const NdtMap& map, const std::vector<Eigen::Vector3f>& points_S,
                                     const Pose& T_MS, const PlanarCorrection& correction) const {
  std::vector<double> scores;
  if (map.empty()) return std::vector<double>(points_S.size(), 0.0);
  const Prepared prep = Prepare(points_S, T_MS);
  EvaluateCost<false>(map, prep, correction, d1_, d2_, &scores);
  return scores;
}

}  // namespace mozard::curbstones
