#include "mozard/curbstones/bspline.h"

#include <algorithm>
#include <cmath>
#include <sstream>

namespace mozard::curbstones {
namespace {

// 5-point Gauss-Legendre nodes and weights on [-1, 1].
constexpr double kGaussNodes[5] = {0.0, -0.5384693101056831, 0.5384693101056831,
                                   -0.9061798459386640, 0.9061798459386640};
constexpr double kGaussWeights[5] = {0.5688888888888889, 0.4786286704993665, 0.4786286704993665,
                                     0.2369268850561891, 0.2369268850561891};

// Speed |dC/du| integrated over [a, b].
double IntegrateSpeed(const CurbSpline& spline, double a, double b) {
  const double half = 0.5 * (b - a), mid = 0.5 * (a + b);
  double sum = 0.0;
  for (int i = 0; i < 5; ++i) {
    sum += kGaussWeights[i] * Derivative(spline, mid + half * kGaussNodes[i], 1).norm();
  }
  return sum * half;
}

bool InsideDisc(const Eigen::Vector3f& p, const Disc& disc) {
  const double dx = p.x() - disc.x, dy = p.y() - disc.y;
  return dx * dx + dy * dy <= disc.radius * disc.radius;
}

bool BoxMeetsDisc(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, const Disc& disc) {
  const double cx = std::clamp(disc.x, lo.x(), hi.x());
  const double cy = std::clamp(disc.y, lo.y(), hi.y());
  const double dx = cx - disc.x, dy = cy - disc.y;
  return dx * dx + dy * dy <= disc.radius * disc.radius;
}

}  // namespace

bool IsValidSpline(const CurbSpline& spline, std::string* error) {
  auto fail = [&](const std::string& message) {
    if (error) *error = message;
    return false;
  };
  const int p = spline.degree;
  const int n = static_cast<int>(spline.control_points.size());
  if (p < 1 || p > 10) return fail("degree: must be in [1, 10], is " + std::to_string(p));
  if (n < p + 1) {
    return fail("control_points: need at least degree + 1 = " + std::to_string(p + 1) + ", have " +
                std::to_string(n));
  }
  if (static_cast<int>(spline.knots.size()) != n + p + 1) {
    return fail("knots: need control_points + degree + 1 = " + std::to_string(n + p + 1) +
                ", have " + std::to_string(spline.knots.size()));
  }
  for (size_t i = 0; i < spline.knots.size(); ++i) {
    if (!std::isfinite(spline.knots[i])) return fail("knots: knot " + std::to_string(i) + " not finite");
    if (i > 0 && spline.knots[i] < spline.knots[i - 1]) {
      return fail("knots: decreasing at index " + std::to_string(i));
    }
  }
  if (!(spline.knots[n] > spline.knots[p])) return fail("knots: empty parameter domain");
  for (int i = 0; i < n; ++i) {
    if (!spline.control_points[i].allFinite()) {
      return fail("control_points: point " + std::to_string(i) + " not finite");
    }
  }
  return true;
}

std::vector<double> ClampedUniformKnots(int control_point_count, int degree) {
  const int n = control_point_count, p = degree;
  std::vector<double> knots(n + p + 1, 0.0);
  const int interior = n - p - 1;
  for (int i = 0; i < interior; ++i) knots[p + 1 + i] = double(i + 1) / double(interior + 1);
  for (int i = n; i < n + p + 1; ++i) knots[i] = 1.0;
  return knots;
}

void SplineDomain(const CurbSpline& spline, double* u_min, double* u_max) {
  const int n = static_cast<int>(spline.control_points.size());
  *u_min = spline.knots[spline.degree];
  *u_max = spline.knots[n];
}

int FindSpan(const std::vector<double>& knots, int degree, int control_point_count, double u) {
  const int n = control_point_count, p = degree;
  if (u >= knots[n]) {
    int k = n - 1;
    while (k > p && knots[k] >= knots[n]) --k;  // last non-empty span
    return k;
  }
  if (u <= knots[p]) {
    int k = p;
    while (k < n - 1 && knots[k + 1] <= knots[p]) ++k;
    return k;
  }
  // knots[k] <= u < knots[k+1], k in [p, n-1].
  const auto it = std::upper_bound(knots.begin() + p, knots.begin() + n + 1, u);
  return static_cast<int>(it - knots.begin()) - 1;
}

void BasisFunctions(const std::vector<double>& knots, int degree, int span, double u,
                    double* values) {
  // The Piegl & Tiller algorithm A2.2 (stable triangular Cox-de Boor).
  const int p = degree;
  double left[11], right[11];
  values[0] = 1.0;
  for (int j = 1; j <= p; ++j) {
    left[j] = u - knots[span + 1 - j];
    right[j] = knots[span + j] - u;
    double saved = 0.0;
    for (int r = 0; r < j; ++r) {
      const double denom = right[r + 1] + left[j - r];
      const double temp = denom != 0.0 ? values[r] / denom : 0.0;
      values[r] = saved + right[r + 1] * temp;
      saved = left[j - r] * temp;
    }
    values[j] = saved;
  }
}

Eigen::Vector3d Evaluate(const CurbSpline& spline, double u) {
  const int p = spline.degree;
  const int n = static_cast<int>(spline.control_points.size());
  double u_min, u_max;
  SplineDomain(spline, &u_min, &u_max);
  u = std::clamp(u, u_min, u_max);
  const int k = FindSpan(spline.knots, p, n, u);
  // de Boor: d_j = P_{k-p+j}, j = 0..p, then p rounds of affine combinations.
  Eigen::Vector3d d[11];
  for (int j = 0; j <= p; ++j) d[j] = spline.control_points[k - p + j];
  for (int r = 1; r <= p; ++r) {
    for (int j = p; j >= r; --j) {
      const int i = k - p + j;
      const double denom = spline.knots[i + p + 1 - r] - spline.knots[i];
      const double alpha = denom != 0.0 ? (u - spline.knots[i]) / denom : 0.0;
      d[j] = (1.0 - alpha) * d[j - 1] + alpha * d[j];
    }
  }
  return d[p];
}

Eigen::Vector3d Derivative(const CurbSpline& spline, double u, int order) {
  if (order <= 0) return Evaluate(spline, u);
  if (order > spline.degree) return Eigen::Vector3d::Zero();
  // The derivative of a B-spline is a B-spline of degree p-1 with control points
  // Q_i = p (P_{i+1} - P_i) / (t_{i+p+1} - t_{i+1}) on the knots without the first and last.
  CurbSpline d;
  d.degree = spline.degree - 1;
  const int p = spline.degree;
  const int n = static_cast<int>(spline.control_points.size());
  d.control_points.resize(n - 1);
  for (int i = 0; i < n - 1; ++i) {
    const double denom = spline.knots[i + p + 1] - spline.knots[i + 1];
    d.control_points[i] = denom > 0.0
                              ? Eigen::Vector3d(p * (spline.control_points[i + 1] -
                                                     spline.control_points[i]) / denom)
                              : Eigen::Vector3d::Zero();
  }
  d.knots.assign(spline.knots.begin() + 1, spline.knots.end() - 1);
  return Derivative(d, u, order - 1);
}

double ArcLength(const CurbSpline& spline) {
  const int p = spline.degree;
  const int n = static_cast<int>(spline.control_points.size());
  double length = 0.0;
  for (int k = p; k < n; ++k) {
    const double a = spline.knots[k], b = spline.knots[k + 1];
    if (b > a) length += IntegrateSpeed(spline, a, b);
  }
  return length;
}

void ControlPointBox(const CurbSpline& spline, Eigen::Vector3d* box_min, Eigen::Vector3d* box_max) {
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d hi = -lo;
  for (const auto& c : spline.control_points) {
    lo = lo.cwiseMin(c);
    hi = hi.cwiseMax(c);
  }
  *box_min = lo;
  *box_max = hi;
}

bool SplineSamplerOptions::IsValid(std::string* error) const {
  auto fail = [&](const char* message) {
    if (error) *error = message;
    return false;
  };
  if (!(spacing_m > 1e-3 && spacing_m < 1e3)) return fail("spacing_m: must be in (0.001, 1000)");
  if (table_steps_per_span < 1 || table_steps_per_span > 1000) {
    return fail("table_steps_per_span: must be in [1, 1000]");
  }
  return true;
}

SplineSampler::SplineSampler(const SplineSamplerOptions& options) : options_(options) {}

int SplineSampler::Sample(const CurbSpline& spline, std::vector<Eigen::Vector3f>* out) const {
  if (!IsValidSpline(spline, nullptr)) return 0;
  const int p = spline.degree;
  const int n = static_cast<int>(spline.control_points.size());
  const int steps = options_.table_steps_per_span;
  // Table of (u, s) at `steps` sub-intervals per non-empty knot span.
  std::vector<double> us{spline.knots[p]}, ss{0.0};
  for (int k = p; k < n; ++k) {
    const double a = spline.knots[k], b = spline.knots[k + 1];
    if (!(b > a)) continue;
    for (int i = 1; i <= steps; ++i) {
      const double u0 = a + (b - a) * (i - 1) / steps, u1 = a + (b - a) * i / steps;
      us.push_back(u1);
      ss.push_back(ss.back() + IntegrateSpeed(spline, u0, u1));
    }
  }
  const double length = ss.back();
  const double spacing = options_.spacing_m;
  const size_t before = out->size();
  size_t j = 0;
  double s = 0.0;
  for (; s <= length + 1e-9; s += spacing) {
    while (j + 2 < ss.size() && ss[j + 1] < s) ++j;
    const double ds = ss[j + 1] - ss[j];
    const double f = ds > 0.0 ? std::clamp((s - ss[j]) / ds, 0.0, 1.0) : 0.0;
    const double u = us[j] + f * (us[j + 1] - us[j]);
    out->push_back(Evaluate(spline, u).cast<float>());
  }
  const double last = s - spacing;
  if (length - last > 0.5 * spacing) out->push_back(Evaluate(spline, us.back()).cast<float>());
  return static_cast<int>(out->size() - before);
}

int SplineSampler::Sample(const CurbSpline& spline, const Disc& disc,
                          std::vector<Eigen::Vector3f>* out) const {
  std::vector<Eigen::Vector3f> all;
  Sample(spline, &all);
  int added = 0;
  for (const auto& q : all) {
    if (InsideDisc(q, disc)) {
      out->push_back(q);
      ++added;
    }
  }
  return added;
}

int SplineSampler::Sample(const std::vector<CurbSpline>& splines, const Disc& disc,
                          std::vector<Eigen::Vector3f>* out, int* invalid) const {
  int added = 0, bad = 0;
  for (const auto& spline : splines) {
    if (!IsValidSpline(spline, nullptr)) {
      ++bad;
      continue;
    }
    Eigen::Vector3d lo, hi;
    ControlPointBox(spline, &lo, &hi);
    if (!BoxMeetsDisc(lo, hi, disc)) continue;
    added += Sample(spline, disc, out);
  }
  if (invalid) *invalid = bad;
  return added;
}

int ClipPoints(const std::vector<CurbPoints>& sets, const Disc& disc,
               std::vector<Eigen::Vector3f>* out) {
  int added = 0;
  for (const auto& set : sets) {
    for (const auto& q : set.points) {
      if (InsideDisc(q, disc)) {
        out->push_back(q);
        ++added;
      }
    }
  }
  return added;
}

}  // namespace mozard::curbstones
