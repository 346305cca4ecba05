// Road-marking tracking (marking_tracker.h): a blurred painted mask of the map's strips, the
// frame's marking points aligned to it (planar x, y, yaw in B), Fisher information with the
// degenerate directions removed, a sanity check, an innovation gate and rival starts along the road.
#include "mozard/road_markings/marking_tracker.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <unordered_set>

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <fmt/format.h>

#include "mozard/core/config.h"

namespace mozard::road_markings {
namespace {

bool Fail(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

/// The standard normal CDF and density, tabulated on [-8, 8] (linear interpolation; the
/// tracker evaluates millions per second).
class NormalTable {
 public:
  NormalTable() {
    for (int i = 0; i < kSize; ++i) {
      const double x = -kRange + i / kScale;
      cdf_[i] = 0.5 * std::erfc(-x / std::sqrt(2.0));
      pdf_[i] = std::exp(-0.5 * x * x) / std::sqrt(2 * M_PI);
    }
  }
  double Cdf(double x) const { return Lookup(cdf_, x, 0.0, 1.0); }
  double Pdf(double x) const { return Lookup(pdf_, x, 0.0, 0.0); }

 private:
  static constexpr double kRange = 8.0, kScale = 128.0;
  static constexpr int kSize = static_cast<int>(2 * kRange * kScale) + 1;
  double Lookup(const std::array<double, kSize>& t, double x, double low, double high) const {
    const double f = (x + kRange) * kScale;
    if (f <= 0) return low;
    if (f >= kSize - 1) return high;
    const int i = static_cast<int>(f);
    const double w = f - i;
    return t[i] + w * (t[i + 1] - t[i]);
  }
  std::array<double, kSize> cdf_{}, pdf_{};
};

const NormalTable& Normal() {
  static const NormalTable table;
  return table;
}

/// Chi-square 99.9 % quantiles for 1..3 degrees of freedom.
double Chi2_999(int dof) { return dof <= 1 ? 10.83 : dof == 2 ? 13.82 : 16.27; }

/// p_M (xy) of a body point under T, and its Jacobian with respect to the right perturbation
/// (rho_x, rho_y, phi_z).
Eigen::Vector2d Transform(const Eigen::Matrix3d& R, const Eigen::Vector3d& t, const Eigen::Vector3d& p,
                          Eigen::Matrix<double, 2, 3>* J) {
  const Eigen::Vector3d q = R * p + t;
  if (J) {
    J->col(0) = R.col(0).head<2>();
    J->col(1) = R.col(1).head<2>();
    J->col(2) = (R * Eigen::Vector3d(-p.y(), p.x(), 0)).head<2>();
  }
  return q.head<2>();
}

Pose Apply(const Pose& T, const Eigen::Vector3d& d) {
  Vector6d delta = Vector6d::Zero();
  delta[0] = d[0], delta[1] = d[1], delta[5] = d[2];
  return T.Boxplus(delta);
}

}  // namespace

bool MarkingTrackerOptions::IsValid(std::string* error) const {
  if (!(map_radius_m > 0)) return Fail(error, "map_radius_m: must be > 0");
  if (!(downsample_m > 0)) return Fail(error, "downsample_m: must be > 0");
  if (blur_m.empty()) return Fail(error, "blur_m: needs at least one level");
  for (double b : blur_m)
    if (!(b > 0.01 && b <= 5)) return Fail(error, "blur_m: every level must be in (0.01, 5] m");
  if (max_iterations < 1) return Fail(error, "max_iterations: must be >= 1");
  if (!(outlier_weight > 0 && outlier_weight < 1)) return Fail(error, "outlier_weight: must be in (0, 1)");
  if (!(information_scale > 0)) return Fail(error, "information_scale: must be > 0");
  if (!(degeneracy_ratio >= 0 && degeneracy_ratio < 1)) return Fail(error, "degeneracy_ratio: must be in [0, 1)");
  if (!(degeneracy_length_m > 0)) return Fail(error, "degeneracy_length_m: must be > 0");
  if (!(length_cell_m > 0)) return Fail(error, "length_cell_m: must be > 0");
  if (!(min_input_marking_m >= 0)) return Fail(error, "min_input_marking_m: must be >= 0");
  if (!(min_map_marking_m >= 0)) return Fail(error, "min_map_marking_m: must be >= 0");
  if (!(min_explained >= 0 && min_explained <= 1)) return Fail(error, "min_explained: must be in [0, 1]");
  if (!(max_correction_m > 0)) return Fail(error, "max_correction_m: must be > 0");
  if (!(max_correction_yaw_deg > 0)) return Fail(error, "max_correction_yaw_deg: must be > 0");
  if (!(gate_floor_sigma_m >= 0)) return Fail(error, "gate_floor_sigma_m: must be >= 0");
  if (!(gate_floor_sigma_yaw_deg >= 0)) return Fail(error, "gate_floor_sigma_yaw_deg: must be >= 0");
  for (double r : rival_offsets_m)
    if (!(r > 0)) return Fail(error, "rival_offsets_m: every offset must be > 0 (both signs are tried)");
  if (!(rival_ratio > 0 && rival_ratio <= 1)) return Fail(error, "rival_ratio: must be in (0, 1]");
  if (!(same_solution_m > 0)) return Fail(error, "same_solution_m: must be > 0");
  return true;
}

void ReadOptions(config::Section& s, MarkingTrackerOptions* o) {
  s.Get("map_radius_m", &o->map_radius_m);
  s.Get("downsample_m", &o->downsample_m);
  s.Get("blur_m", &o->blur_m);
  s.Get("max_iterations", &o->max_iterations);
  s.Get("outlier_weight", &o->outlier_weight);
  s.Get("information_scale", &o->information_scale);
  s.Get("degeneracy_ratio", &o->degeneracy_ratio);
  s.Get("degeneracy_length_m", &o->degeneracy_length_m);
  s.Get("length_cell_m", &o->length_cell_m);
  s.Get("min_input_marking_m", &o->min_input_marking_m);
  s.Get("min_map_marking_m", &o->min_map_marking_m);
  s.Get("min_explained", &o->min_explained);
  s.Get("max_correction_m", &o->max_correction_m);
  s.Get("max_correction_yaw_deg", &o->max_correction_yaw_deg);
  s.Get("innovation_gate", &o->innovation_gate);
  s.Get("gate_floor_sigma_m", &o->gate_floor_sigma_m);
  s.Get("gate_floor_sigma_yaw_deg", &o->gate_floor_sigma_yaw_deg);
  s.Get("rival_offsets_m", &o->rival_offsets_m);
  s.Get("rival_ratio", &o->rival_ratio);
  s.Get("same_solution_m", &o->same_solution_m);
  s.Validate([o](std::string* e) { return o->IsValid(e); });
}

// ---- the mask ---------------------------------------------------------------------------------

void MarkingMask::Build(const std::vector<const MarkingElement*>& elements, double reach_m) {
  segments_.clear();
  for (const MarkingElement* e : elements) {
    const std::size_t n = e->vertices.size();
    for (std::size_t i = 1; i < n; ++i) {
      MaskSegment s;
      s.a = e->vertices[i - 1].head<2>();
      s.b = e->vertices[i].head<2>();
      s.length = (s.b - s.a).norm();
      if (s.length < 1e-6) continue;
      s.u = (s.b - s.a) / s.length;
      s.half_width = 0.5 * e->width_m;
      s.cap_a = i == 1 && !e->open_start;
      s.cap_b = i == n - 1 && !e->open_end;
      segments_.push_back(s);
    }
  }
  nx_ = ny_ = 0;
  start_.assign(1, 0);
  items_.clear();
  if (segments_.empty()) return;
  Eigen::Vector2d lo = segments_[0].a, hi = segments_[0].a;
  for (const MaskSegment& s : segments_) lo = lo.cwiseMin(s.a).cwiseMin(s.b), hi = hi.cwiseMax(s.a).cwiseMax(s.b);
  origin_ = lo - Eigen::Vector2d::Constant(reach_m + 1.0);
  nx_ = static_cast<int>((hi.x() - origin_.x() + reach_m + 1.0) / cell_) + 1;
  ny_ = static_cast<int>((hi.y() - origin_.y() + reach_m + 1.0) / cell_) + 1;
  std::vector<int> count(static_cast<std::size_t>(nx_) * ny_, 0);
  auto cells_of = [&](const MaskSegment& s, auto&& visit) {
    const double r = reach_m + s.half_width;
    const Eigen::Vector2d a = s.a.cwiseMin(s.b) - Eigen::Vector2d::Constant(r) - origin_;
    const Eigen::Vector2d b = s.a.cwiseMax(s.b) + Eigen::Vector2d::Constant(r) - origin_;
    for (int y = std::max(0, static_cast<int>(a.y() / cell_)); y <= std::min(ny_ - 1, static_cast<int>(b.y() / cell_)); ++y)
      for (int x = std::max(0, static_cast<int>(a.x() / cell_)); x <= std::min(nx_ - 1, static_cast<int>(b.x() / cell_)); ++x) {
        // Only cells whose centre lies within reach of the segment (plus the cell's half diagonal).
        const Eigen::Vector2d c = origin_ + Eigen::Vector2d((x + 0.5) * cell_, (y + 0.5) * cell_);
        const double along = std::clamp((c - s.a).dot(s.u), 0.0, s.length);
        if ((s.a + along * s.u - c).norm() <= r + 0.75 * cell_) visit(y * nx_ + x);
      }
  };
  for (const MaskSegment& s : segments_) cells_of(s, [&](int c) { ++count[c]; });
  start_.assign(count.size() + 1, 0);
  for (std::size_t c = 0; c < count.size(); ++c) start_[c + 1] = start_[c] + count[c];
  items_.assign(start_.back(), 0);
  std::vector<int> fill(start_.begin(), start_.end() - 1);
  for (std::size_t k = 0; k < segments_.size(); ++k) cells_of(segments_[k], [&](int c) { items_[fill[c]++] = static_cast<int>(k); });
}

double MarkingMask::Value(const Eigen::Vector2d& p, double sigma, Eigen::Vector2d* gradient) const {
  if (gradient) gradient->setZero();
  if (nx_ == 0) return 0.0;
  const int x = static_cast<int>(std::floor((p.x() - origin_.x()) / cell_));
  const int y = static_cast<int>(std::floor((p.y() - origin_.y()) / cell_));
  if (x < 0 || y < 0 || x >= nx_ || y >= ny_) return 0.0;
  const NormalTable& N = Normal();
  const double inv = 1.0 / sigma;
  const double reach = 5.0 * sigma;
  double best = 0.0;
  const int cell = y * nx_ + x;
  for (int k = start_[cell]; k < start_[cell + 1]; ++k) {
    const MaskSegment& s = segments_[items_[k]];
    const Eigen::Vector2d d = p - s.a;
    const double along = d.dot(s.u);
    const double across = s.u.x() * d.y() - s.u.y() * d.x();  // n = (-u.y, u.x)
    if (std::abs(across) > s.half_width + reach) continue;
    // Along: a Gaussian edge at a closed end; an open end continues in the next piece.
    double A = 1.0, dA = 0.0;
    if (s.cap_a) {
      if (along < -reach) continue;
      const double c = N.Cdf(along * inv), f = N.Pdf(along * inv) * inv;
      dA = dA * c + A * f;
      A *= c;
    } else if (along < -0.5 * s.half_width - 0.3) {
      continue;
    }
    if (s.cap_b) {
      const double r = s.length - along;
      if (r < -reach) continue;
      const double c = N.Cdf(r * inv), f = -N.Pdf(r * inv) * inv;
      dA = dA * c + A * f;
      A *= c;
    } else if (along > s.length + 0.5 * s.half_width + 0.3) {
      continue;
    }
    // Across: the strip of width 2h blurred, normalized to 1 on the centre line.
    const double h = s.half_width;
    const double peak = 2.0 * N.Cdf(h * inv) - 1.0;
    const double C = (N.Cdf((h - across) * inv) - N.Cdf((-h - across) * inv)) / peak;
    const double dC = (-N.Pdf((h - across) * inv) + N.Pdf((-h - across) * inv)) * inv / peak;
    const double value = A * C;
    if (value > best) {
      best = value;
      if (gradient) {
        const Eigen::Vector2d n(-s.u.y(), s.u.x());
        *gradient = dA * C * s.u + A * dC * n;
      }
    }
  }
  return best;
}

// ---- the tracker --------------------------------------------------------------------------------

struct MarkingTracker::Alignment {
  Pose T_MB;
  Eigen::Matrix3d information = Eigen::Matrix3d::Zero();  ///< cost Hessian, (rho_x, rho_y, phi_z)
  double explained = 0;  ///< mean mask value at the finest level
  int iterations = 0;
};

MarkingTracker::MarkingTracker(const MarkingTrackerOptions& options) : options_(options) {}

MarkingTracker::Alignment MarkingTracker::Align(const std::vector<Eigen::Vector3d>& points,
                                                const Pose& start,
                                                const std::vector<double>& levels) const {
  const double eps = options_.outlier_weight;
  Alignment out;
  Pose T = start;
  // Cost, gradient and Fisher information at T for blur sigma.
  auto evaluate = [&](const Pose& pose, double sigma, Eigen::Vector3d* g, Eigen::Matrix3d* H, double* mean) {
    const Eigen::Matrix3d R = pose.rotationMatrix();
    const Eigen::Vector3d t = pose.translation();
    double cost = 0, sum = 0;
    if (g) g->setZero();
    if (H) H->setZero();
    Eigen::Matrix<double, 2, 3> J;
    Eigen::Vector2d grad;
    for (const Eigen::Vector3d& p : points) {
      const Eigen::Vector2d q = Transform(R, t, p, g ? &J : nullptr);
      const double m = mask_.Value(q, sigma, g ? &grad : nullptr);
      sum += m;
      cost -= std::log(eps + m);
      if (g) {
        const Eigen::Vector3d gi = -(J.transpose() * grad) / (eps + m);
        *g += gi;
        if (H) *H += gi * gi.transpose();
      }
    }
    if (mean) *mean = points.empty() ? 0.0 : sum / static_cast<double>(points.size());
    return cost;
  };
  // Newton on the cost with its Hessian from differences of the analytic gradient, made
  // positive definite (absolute eigenvalues: saddle-free), damped, with a decrease test.
  auto hessian = [&](const Pose& pose, double sigma, const Eigen::Vector3d& g0) {
    Eigen::Matrix3d H;
    const double h[3] = {0.05 * sigma, 0.05 * sigma, 0.05 * sigma / options_.degeneracy_length_m};
    for (int k = 0; k < 3; ++k) {
      Eigen::Vector3d d = Eigen::Vector3d::Zero();
      d[k] = h[k];
      Eigen::Vector3d gk;
      evaluate(Apply(pose, d), sigma, &gk, nullptr, nullptr);
      H.col(k) = (gk - g0) / h[k];
    }
    H = 0.5 * (H + H.transpose()).eval();
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(H);
    const Eigen::Vector3d lambda = eig.eigenvalues().cwiseAbs();
    const double floor = 1e-6 * std::max(1e-12, lambda.maxCoeff());
    return Eigen::Matrix3d(eig.eigenvectors() * lambda.cwiseMax(floor).asDiagonal() * eig.eigenvectors().transpose());
  };
  for (double sigma : levels) {
    double mu = 1e-4;
    Eigen::Vector3d g;
    double cost = evaluate(T, sigma, &g, nullptr, nullptr);
    for (int it = 0; it < options_.max_iterations; ++it) {
      ++out.iterations;
      const Eigen::Matrix3d H = hessian(T, sigma, g);
      bool improved = false;
      for (int attempt = 0; attempt < 5 && !improved; ++attempt) {
        const double scale = mu * H.diagonal().maxCoeff();
        Eigen::Vector3d step = -(H + scale * Eigen::Matrix3d::Identity()).ldlt().solve(g);
        if (!step.allFinite()) break;
        // At most a blur width (and a tenth of a radian) per step: the cost is shaped at that scale.
        const double limit = std::max(step.head<2>().norm() / (1.5 * sigma), std::abs(step[2]) / 0.1);
        if (limit > 1) step /= limit;
        const Pose candidate = Apply(T, step);
        Eigen::Vector3d g2;
        const double c2 = evaluate(candidate, sigma, &g2, nullptr, nullptr);
        if (c2 < cost) {
          improved = true;
          T = candidate, cost = c2, g = g2;
          mu = std::max(1e-6, mu / 4);
          if (step.head<2>().norm() < 1e-3 && std::abs(step[2]) < 1e-4) it = options_.max_iterations;
        } else {
          mu = std::max(mu * 10, 1e-3);
        }
      }
      if (!improved) break;
    }
  }
  // The information is the cost's Hessian at the solution (the observed information): a point on
  // a strip's centre line has no gradient but curvature across the strip.
  out.T_MB = T;
  Eigen::Vector3d g;
  evaluate(T, levels.back(), &g, nullptr, &out.explained);
  out.information = hessian(T, levels.back(), g);
  return out;
}

plugin::FrameResult MarkingTracker::Track(const std::vector<MarkingPoint>& points_B, Stamp stamp,
                                          const Pose& prior, const Matrix6d* prior_covariance,
                                          const plugin::MapAccess& map) {
  const MarkingTrackerOptions& o = options_;
  plugin::FrameResult r;
  r.stats["input_points"] = static_cast<double>(points_B.size());
  // 1. Input: one point per downsampling cell (their mean); metres of marking observed.
  std::unordered_map<std::int64_t, std::pair<Eigen::Vector3d, int>> cells;
  std::unordered_set<std::int64_t> length_cells;
  auto key = [](double x, double y, double c) {
    return (static_cast<std::int64_t>(std::floor(x / c)) << 32) ^
           (static_cast<std::int64_t>(std::floor(y / c)) & 0xffffffffLL);
  };
  for (const MarkingPoint& m : points_B) {
    const Eigen::Vector3d p = m.p_B.cast<double>();
    auto& c = cells.try_emplace(key(p.x(), p.y(), o.downsample_m), Eigen::Vector3d::Zero(), 0).first->second;
    c.first += p, ++c.second;
    length_cells.insert(key(p.x(), p.y(), o.length_cell_m));
  }
  std::vector<Eigen::Vector3d> points;
  points.reserve(cells.size());
  for (const auto& [k, c] : cells) points.push_back(c.first / c.second);
  std::sort(points.begin(), points.end(), [](const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
    return a.x() != b.x() ? a.x() < b.x() : a.y() < b.y();
  });  // the hash order must not change the result
  const double input_m = static_cast<double>(length_cells.size()) * o.length_cell_m;
  r.stats["input_cells"] = static_cast<double>(points.size());
  r.stats["input_marking_m"] = input_m;
  if (input_m < o.min_input_marking_m) {
    r.reason = fmt::format("too little marking observed: {:.1f} m < {:.1f} m", input_m, o.min_input_marking_m);
    return r;
  }
  // 2. The map's markings around the prior (decoded once per element id).
  const Disc disc{prior.translation().x(), prior.translation().y(), o.map_radius_m};
  std::vector<const MarkingElement*> elements;
  double map_m = 0;
  if (cache_.size() > 50000) cache_.clear();
  for (const GenericElement& g : map.Generic(kLayer, disc)) {
    auto it = cache_.find(g.id.value);
    if (it == cache_.end()) {
      MarkingElement e;
      std::string why;
      if (!DecodeMarking(g.data, &e, &why)) {
        r.reason = fmt::format("map element {} of layer {}: {}", g.id.value, kLayer, why);
        return r;
      }
      it = cache_.emplace(g.id.value, std::move(e)).first;
    }
    elements.push_back(&it->second);
    map_m += it->second.Length();
  }
  r.stats["map_elements"] = static_cast<double>(elements.size());
  r.stats["map_marking_m"] = map_m;
  if (map_m < o.min_map_marking_m) {
    r.reason = fmt::format("too little marking in the map here: {:.1f} m < {:.1f} m", map_m, o.min_map_marking_m);
    return r;
  }
  const double widest = *std::max_element(o.blur_m.begin(), o.blur_m.end());
  mask_.Build(elements, 5.0 * widest);
  // 3. Alignment from the prior.
  Alignment best = Align(points, prior, o.blur_m);
  r.stats["iterations"] = best.iterations;
  r.stats["explained"] = best.explained;
  const Vector6d correction6 = best.T_MB.Boxminus(prior);
  const Eigen::Vector3d correction(correction6[0], correction6[1], correction6[5]);
  r.stats["correction_x"] = correction[0];
  r.stats["correction_y"] = correction[1];
  r.stats["correction_yaw_deg"] = correction[2] * 180.0 / M_PI;
  // 4. Degeneracy: eigen-directions of the information with yaw scaled to metres.
  const double L = o.degeneracy_length_m;
  const Eigen::Vector3d D(1.0, 1.0, L);  // scaled coordinates: (x, y, L * yaw)
  Eigen::Matrix3d Hs = D.cwiseInverse().asDiagonal() * best.information * D.cwiseInverse().asDiagonal();
  Hs *= o.information_scale;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(Hs);
  const double top = std::max(0.0, eig.eigenvalues()[2]);
  std::vector<int> kept;
  std::string degenerate;
  static const char* kAxis[] = {"body x (along)", "body y (lateral)", "yaw"};
  for (int k = 0; k < 3; ++k) {
    if (top > 0 && eig.eigenvalues()[k] > o.degeneracy_ratio * top) {
      kept.push_back(k);
    } else {
      int axis;
      eig.eigenvectors().col(k).cwiseAbs().maxCoeff(&axis);
      degenerate += std::string(degenerate.empty() ? "" : ", ") + kAxis[axis];
    }
  }
  auto observed_along = [&](const std::vector<int>& dirs) {
    for (int k : dirs)
      if (std::abs(eig.eigenvectors()(0, k)) > 0.5) return true;
    return false;
  };
  // 5. Rival starts along the road, where the prior admits them: repeated dashes.
  std::string ambiguity;
  if (observed_along(kept) && prior_covariance) {
    const double sx = std::max(o.gate_floor_sigma_m, std::sqrt(std::max(0.0, (*prior_covariance)(0, 0))));
    const std::vector<double> fine(o.blur_m.begin() + (o.blur_m.size() > 1 ? 1 : 0), o.blur_m.end());
    for (double offset : o.rival_offsets_m) {
      if (!ambiguity.empty()) break;
      if (offset * offset / (sx * sx) > Chi2_999(1)) continue;
      for (double sign : {1.0, -1.0}) {
        const Alignment rival = Align(points, Apply(best.T_MB, {sign * offset, 0, 0}), fine);
        const Vector6d d = rival.T_MB.Boxminus(best.T_MB);
        if (d.head<2>().norm() < o.same_solution_m) continue;
        if (rival.explained >= o.rival_ratio * best.explained) {
          ambiguity = fmt::format("along-track ambiguous: a rival {:+.1f} m along explains {:.0f} % "
                                  "(the solution {:.0f} %)", d[0], 100 * rival.explained, 100 * best.explained);
          break;
        }
      }
    }
    r.stats["rivals_tried"] = 1;
  }
  if (!ambiguity.empty()) {
    std::vector<int> lateral;
    for (int k : kept)
      if (std::abs(eig.eigenvectors()(0, k)) <= 0.5) lateral.push_back(k);
    kept = lateral;
    degenerate += std::string(degenerate.empty() ? "" : ", ") + "body x (ambiguous)";
  }
  // The information kept, back in (rho_x, rho_y, phi_z).
  Eigen::Matrix3d info_s = Eigen::Matrix3d::Zero();
  for (int k : kept) info_s += eig.eigenvalues()[k] * eig.eigenvectors().col(k) * eig.eigenvectors().col(k).transpose();
  const Eigen::Matrix3d info = D.asDiagonal() * info_s * D.asDiagonal();
  r.stats["observed_directions"] = static_cast<double>(kept.size());
  r.stats["along_observed"] = observed_along(kept) ? 1.0 : 0.0;
  // 6. Sanity check.
  if (best.explained < o.min_explained) {
    r.reason = fmt::format("markings do not match the map: {:.0f} % of the points on map paint < {:.0f} %",
                           100 * best.explained, 100 * o.min_explained);
    return r;
  }
  if (kept.empty()) {
    r.reason = "no direction observed";
    return r;
  }
  if (correction.head<2>().norm() > o.max_correction_m ||
      std::abs(correction[2]) > o.max_correction_yaw_deg * M_PI / 180.0) {
    r.reason = fmt::format("correction too large: {:.2f} m, {:.2f} deg", correction.head<2>().norm(),
                           correction[2] * 180.0 / M_PI);
    return r;
  }
  if (o.innovation_gate && prior_covariance) {
    Eigen::Matrix3d P;
    const int idx[3] = {0, 1, 5};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) P(i, j) = (*prior_covariance)(idx[i], idx[j]);
    const double floor_yaw = o.gate_floor_sigma_yaw_deg * M_PI / 180.0;
    P(0, 0) = std::max(P(0, 0), o.gate_floor_sigma_m * o.gate_floor_sigma_m);
    P(1, 1) = std::max(P(1, 1), o.gate_floor_sigma_m * o.gate_floor_sigma_m);
    P(2, 2) = std::max(P(2, 2), floor_yaw * floor_yaw);
    const Eigen::Matrix3d Ps = D.asDiagonal() * P * D.asDiagonal();
    const Eigen::Vector3d ds = D.cwiseProduct(correction);
    const int k = static_cast<int>(kept.size());
    Eigen::MatrixXd U(3, k);
    Eigen::VectorXd lambda_inv(k);
    for (int i = 0; i < k; ++i) U.col(i) = eig.eigenvectors().col(kept[i]), lambda_inv[i] = 1.0 / eig.eigenvalues()[kept[i]];
    const Eigen::MatrixXd C = U.transpose() * Ps * U + Eigen::MatrixXd(lambda_inv.asDiagonal());
    const Eigen::VectorXd d = U.transpose() * ds;
    const double m2 = d.dot(C.ldlt().solve(d));
    r.stats["gate_chi2"] = m2;
    if (m2 > Chi2_999(k)) {
      r.reason = fmt::format("correction disagrees with the prior: chi2 {:.1f} > {:.1f} ({} dof)", m2, Chi2_999(k), k);
      r.stats["prior_disagreement"] = 1;
      return r;
    }
  }
  // 7. The constraint.
  plugin::PoseConstraint c;
  c.stamp = stamp;
  c.T_MB = best.T_MB;
  c.information = Matrix6d::Zero();
  const int idx[3] = {0, 1, 5};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) c.information(idx[i], idx[j]) = info(i, j);
  r.constraints.poses.push_back(c);
  r.accepted = true;
  r.reason = fmt::format("{:.0f} % on map paint, correction {:.2f} m {:+.2f} deg{}{}", 100 * best.explained,
                         correction.head<2>().norm(), correction[2] * 180.0 / M_PI,
                         degenerate.empty() ? "" : "; degenerate along " + degenerate,
                         ambiguity.empty() ? "" : "; " + ambiguity);
  return r;
}

}  // namespace mozard::road_markings
