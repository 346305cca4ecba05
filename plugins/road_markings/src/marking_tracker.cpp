// Road-marking tracking (marking_tracker.h): a blurred painted mask of the map's strips, the
// frame's marking points aligned to it (planar x, y, yaw in B), Fisher information with the
// degenerate directions removed, a sanity check, an innovation gate and rival starts along the road.
#include "mozard/road_markings/marking_tracker.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <ctime>

#include <Eigen/Geometry>
#include <fmt/format.h>

#include "mozard/core/config.h"
#include "mozard/core/linalg.h"

namespace mozard::road_markings {
namespace {

/// floor() as an integer without a libm call (x86-64 without SSE4.1 has no rounding instruction).
inline std::int64_t FloorInt(double x) {
  const auto i = static_cast<std::int64_t>(x);
  return i - (x < static_cast<double>(i) ? 1 : 0);
}

/// CPU time of the calling thread [ms], for the per-stage stats.
double ThreadCpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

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
  /// Both at once (one index computation).
  void CdfPdf(double x, double* cdf, double* pdf) const {
    const double f = (x + kRange) * kScale;
    if (f <= 0) {
      *cdf = 0, *pdf = 0;
    } else if (f >= kSize - 1) {
      *cdf = 1, *pdf = 0;
    } else {
      const int i = static_cast<int>(f);
      const double w = f - i;
      *cdf = cdf_[i] + w * (cdf_[i + 1] - cdf_[i]);
      *pdf = pdf_[i] + w * (pdf_[i + 1] - pdf_[i]);
    }
  }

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

/// The mean of the points of each planar cell of size `cell` and how many points it merges, in
/// row-major cell order (deterministic). A dense grid over the points' box when it is small
/// (the usual case: one frame's markings), a hash of the cells otherwise.
template <typename Point, typename Get>
void CellMeans(const std::vector<Point>& in, double cell, Get get, std::vector<Eigen::Vector3d>* means,
               std::vector<double>* counts) {
  means->clear(), counts->clear();
  if (in.empty()) return;
  double x0 = get(in[0]).x(), y0 = get(in[0]).y(), x1 = x0, y1 = y0;
  for (const Point& q : in) {
    const Eigen::Vector3d p = get(q);
    x0 = std::min(x0, p.x()), x1 = std::max(x1, p.x()), y0 = std::min(y0, p.y()), y1 = std::max(y1, p.y());
  }
  const double fx0 = static_cast<double>(FloorInt(x0 / cell)), fy0 = static_cast<double>(FloorInt(y0 / cell));
  const double w = static_cast<double>(FloorInt(x1 / cell)) - fx0 + 1, h = static_cast<double>(FloorInt(y1 / cell)) - fy0 + 1;
  const double inv = 1.0 / cell;
  const auto ix0 = static_cast<std::int64_t>(fx0), iy0 = static_cast<std::int64_t>(fy0);
  std::vector<std::pair<std::int64_t, int>> keyed;  // (cell, slot)
  std::vector<std::pair<Eigen::Vector3d, int>> sums;
  if (w * h <= 4e6) {
    const auto nx = static_cast<std::int64_t>(w);
    std::vector<int> slot(static_cast<std::size_t>(w * h), -1);
    for (const Point& q : in) {
      const Eigen::Vector3d p = get(q);
      const std::int64_t k = (FloorInt(p.y() * inv) - iy0) * nx + (FloorInt(p.x() * inv) - ix0);
      int& i = slot[static_cast<std::size_t>(k)];
      if (i < 0) i = static_cast<int>(sums.size()), sums.emplace_back(Eigen::Vector3d::Zero(), 0), keyed.emplace_back(k, i);
      sums[i].first += p, ++sums[i].second;
    }
  } else {
    std::unordered_map<std::int64_t, int> slot;
    slot.reserve(in.size());
    for (const Point& q : in) {
      const Eigen::Vector3d p = get(q);
      const std::int64_t k = ((FloorInt(p.y() * inv) - iy0) << 32) + (FloorInt(p.x() * inv) - ix0);
      auto [it, fresh] = slot.try_emplace(k, static_cast<int>(sums.size()));
      if (fresh) sums.emplace_back(Eigen::Vector3d::Zero(), 0), keyed.emplace_back(k, it->second);
      sums[it->second].first += p, ++sums[it->second].second;
    }
  }
  std::sort(keyed.begin(), keyed.end());
  means->reserve(keyed.size()), counts->reserve(keyed.size());
  for (const auto& [k, i] : keyed) means->push_back(sums[i].first / sums[i].second), counts->push_back(sums[i].second);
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

double MarkingMask::Value(const Eigen::Vector2d& p, double sigma, Eigen::Vector2d* gradient,
                          Eigen::Matrix2d* hessian) const {
  if (gradient) gradient->setZero();
  if (hessian) hessian->setZero();
  if (nx_ == 0) return 0.0;
  const double fx = (p.x() - origin_.x()) / cell_, fy = (p.y() - origin_.y()) / cell_;
  if (!(fx >= 0 && fy >= 0 && fx < nx_ && fy < ny_)) return 0.0;
  const int x = static_cast<int>(fx), y = static_cast<int>(fy);
  const NormalTable& N = Normal();
  const double inv = 1.0 / sigma;
  const double reach = 5.0 * sigma;
  double best = 0.0;
  const int cell = y * nx_ + x;
  // Along s and across c of a strip, the value is A(s) C(c); derivatives in (s, c) by the chain
  // rule of the normal CDF (Phi' = phi, phi'(x) = -x phi(x)).
  for (int k = start_[cell]; k < start_[cell + 1]; ++k) {
    const MaskSegment& seg = segments_[items_[k]];
    const Eigen::Vector2d d = p - seg.a;
    const double along = d.dot(seg.u);
    const double across = seg.u.x() * d.y() - seg.u.y() * d.x();  // n = (-u.y, u.x)
    if (std::abs(across) > seg.half_width + reach) continue;
    // Along: a Gaussian edge at a closed end; an open end continues in the next piece.
    double A = 1.0, dA = 0.0, ddA = 0.0;
    if (seg.cap_a) {
      if (along < -reach) continue;
      const double z = along * inv;
      double c, pz;
      N.CdfPdf(z, &c, &pz);
      const double f = pz * inv, df = -z * pz * inv * inv;
      ddA = ddA * c + 2 * dA * f + A * df;
      dA = dA * c + A * f;
      A *= c;
    } else if (along < -0.5 * seg.half_width - 0.3) {
      continue;
    }
    if (seg.cap_b) {
      const double r = seg.length - along;
      if (r < -reach) continue;
      const double z = r * inv;
      double c, pz;
      N.CdfPdf(z, &c, &pz);
      const double f = -pz * inv, df = -z * pz * inv * inv;
      ddA = ddA * c + 2 * dA * f + A * df;
      dA = dA * c + A * f;
      A *= c;
    } else if (along > seg.length + 0.5 * seg.half_width + 0.3) {
      continue;
    }
    // Across: the strip of width 2h blurred, normalized to 1 on the centre line.
    const double h = seg.half_width;
    const double peak = 2.0 * N.Cdf(h * inv) - 1.0;
    const double za = (h - across) * inv, zb = (-h - across) * inv;
    double ca, pa, cb, pb;
    N.CdfPdf(za, &ca, &pa);
    N.CdfPdf(zb, &cb, &pb);
    const double C = (ca - cb) / peak;
    const double value = A * C;
    if (value > best) {
      best = value;
      if (gradient) {
        const double dC = (-pa + pb) * inv / peak;
        const Eigen::Vector2d n(-seg.u.y(), seg.u.x());
        *gradient = dA * C * seg.u + A * dC * n;
        if (hessian) {
          const double ddC = (-za * pa + zb * pb) * inv * inv / peak;
          const double hss = ddA * C, hsc = dA * dC, hcc = A * ddC;
          *hessian = hss * seg.u * seg.u.transpose() + hcc * n * n.transpose() +
                     hsc * (seg.u * n.transpose() + n * seg.u.transpose());
        }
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
  // A level blurred wider than the input cells sees no more in them than in cells of its blur:
  // it runs on the cell means of blur-sized cells (weighted by the points they merge).
  std::vector<Eigen::Vector3d> coarse;
  std::vector<double> coarse_weight;
  auto rebin = [&](double cell) {
    CellMeans(points, cell, [](const Eigen::Vector3d& p) { return p; }, &coarse, &coarse_weight);
  };
  const std::vector<Eigen::Vector3d>* level_points = &points;
  const std::vector<double>* level_weight = nullptr;
  // Cost, gradient and Hessian at a pose for blur sigma, in one pass over the points. The Hessian
  // is Newton's (the mask's own curvature included: a point on a strip's centre line has no
  // gradient but curvature across the strip), made positive definite (absolute eigenvalues:
  // saddle-free).
  auto evaluate = [&](const Pose& pose, double sigma, Eigen::Vector3d* g, Eigen::Matrix3d* H, double* mean) {
    const Eigen::Matrix3d R = pose.rotationMatrix();
    const Eigen::Vector3d t = pose.translation();
    double cost = 0, sum = 0;
    if (g) g->setZero();
    if (H) H->setZero();
    Eigen::Matrix<double, 2, 3> J;
    Eigen::Vector2d grad;
    Eigen::Matrix2d hm;
    const std::vector<Eigen::Vector3d>& pts = *level_points;
    double total_weight = 0;
    for (std::size_t i = 0; i < pts.size(); ++i) {
      const Eigen::Vector3d& p = pts[i];
      const double n = level_weight ? (*level_weight)[i] : 1.0;
      const Eigen::Vector2d q = Transform(R, t, p, g ? &J : nullptr);
      const double m = mask_.Value(q, sigma, g ? &grad : nullptr, H ? &hm : nullptr);
      sum += n * m;
      total_weight += n;
      const double w = 1.0 / (eps + m);
      cost -= n * std::log(eps + m);
      if (g) {
        const Eigen::Vector3d Jg = J.transpose() * grad;
        *g -= n * w * Jg;
        if (H) {
          *H += n * (w * w * Jg * Jg.transpose() - w * J.transpose() * hm * J);
          // q's own curvature in yaw: d2q/dphi2 = R (-p.x, -p.y, 0).
          const Eigen::Vector2d d2q = (R * Eigen::Vector3d(-p.x(), -p.y(), 0)).head<2>();
          (*H)(2, 2) -= n * w * grad.dot(d2q);
        }
      }
    }
    if (mean) *mean = total_weight > 0 ? sum / total_weight : 0.0;
    if (H) {
      *H = 0.5 * (*H + H->transpose()).eval();
      auto eig = linalg::EigenSymmetric(Eigen::Matrix3d(*H));
      const Eigen::Vector3d lambda = eig.values.cwiseAbs();
      const double floor = 1e-6 * std::max(1e-12, lambda.maxCoeff());
      *H = eig.vectors * lambda.cwiseMax(floor).asDiagonal() * eig.vectors.transpose();
    }
    return cost;
  };
  for (double sigma : levels) {
    if (sigma > 1.5 * options_.downsample_m) {
      rebin(sigma);
      level_points = &coarse, level_weight = &coarse_weight;
    } else {
      level_points = &points, level_weight = nullptr;
    }
    double mu = 1e-4;
    Eigen::Vector3d g;
    Eigen::Matrix3d H;
    double cost = evaluate(T, sigma, &g, &H, nullptr);
    for (int it = 0; it < options_.max_iterations; ++it) {
      ++out.iterations;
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
        Eigen::Matrix3d H2;
        const double c2 = evaluate(candidate, sigma, &g2, &H2, nullptr);
        if (c2 < cost) {
          improved = true;
          T = candidate, cost = c2, g = g2, H = H2;
          mu = std::max(1e-6, mu / 4);
          // Converged at this level: a step below 1 % of its blur (below a millimetre at the finest).
          const double tol = std::min(1e-2 * sigma, 1e-3 * std::max(1.0, sigma / levels.back()));
          if (step.head<2>().norm() < tol && std::abs(step[2]) * options_.degeneracy_length_m < tol)
            it = options_.max_iterations;
        } else {
          mu = std::max(mu * 10, 1e-3);
        }
      }
      if (!improved) break;
    }
  }
  // The information is the cost's Hessian at the solution (the observed information).
  out.T_MB = T;
  level_points = &points, level_weight = nullptr;
  Eigen::Vector3d g;
  evaluate(T, levels.back(), &g, &out.information, &out.explained);
  return out;
}

plugin::FrameResult MarkingTracker::Track(const std::vector<MarkingPoint>& points_B, Stamp stamp,
                                          const Pose& prior, const Matrix6d* prior_covariance,
                                          const plugin::MapAccess& map) {
  const MarkingTrackerOptions& o = options_;
  plugin::FrameResult r;
  double clock = ThreadCpuMs();
  auto stage = [&](const char* name) {
    const double now = ThreadCpuMs();
    r.stats[name] = now - clock;
    clock = now;
  };
  r.stats["input_points"] = static_cast<double>(points_B.size());
  // 1. Input: one point per downsampling cell (their mean); metres of marking observed.
  const auto body = [](const MarkingPoint& m) { return Eigen::Vector3d(m.p_B.cast<double>()); };
  std::vector<Eigen::Vector3d> points, length_cells;
  std::vector<double> unused;
  CellMeans(points_B, o.downsample_m, body, &points, &unused);
  CellMeans(points_B, o.length_cell_m, body, &length_cells, &unused);
  const double input_m = static_cast<double>(length_cells.size()) * o.length_cell_m;
  r.stats["input_cells"] = static_cast<double>(points.size());
  stage("input_cpu_ms");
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
  stage("map_cpu_ms");
  // 3. Alignment from the prior.
  Alignment best = Align(points, prior, o.blur_m);
  stage("align_cpu_ms");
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
  auto eig = linalg::EigenSymmetric(Eigen::Matrix3d(Hs));
  const double top = std::max(0.0, eig.values[2]);
  std::vector<int> kept;
  std::string degenerate;
  static const char* kAxis[] = {"body x (along)", "body y (lateral)", "yaw"};
  for (int k = 0; k < 3; ++k) {
    if (top > 0 && eig.values[k] > o.degeneracy_ratio * top) {
      kept.push_back(k);
    } else {
      int axis;
      eig.vectors.col(k).cwiseAbs().maxCoeff(&axis);
      degenerate += std::string(degenerate.empty() ? "" : ", ") + kAxis[axis];
    }
  }
  auto observed_along = [&](const std::vector<int>& dirs) {
    for (int k : dirs)
      if (std::abs(eig.vectors(0, k)) > 0.5) return true;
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
      if (std::abs(eig.vectors(0, k)) <= 0.5) lateral.push_back(k);
    kept = lateral;
    degenerate += std::string(degenerate.empty() ? "" : ", ") + "body x (ambiguous)";
  }
  // The information kept, back in (rho_x, rho_y, phi_z).
  Eigen::Matrix3d info_s = Eigen::Matrix3d::Zero();
  for (int k : kept) info_s += eig.values[k] * eig.vectors.col(k) * eig.vectors.col(k).transpose();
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
    for (int i = 0; i < k; ++i) U.col(i) = eig.vectors.col(kept[i]), lambda_inv[i] = 1.0 / eig.values[kept[i]];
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
