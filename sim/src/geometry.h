#pragma once
// Exact 2D geometry for visibility (ray casting against footprints, boxes and circles) and a
// uniform hash grid for neighbourhood queries.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <unordered_map>
#include <vector>

#include <Eigen/Core>

namespace mozard::sim::internal {

/// Clips the segment a + t (b - a), t in [0, 1], by a convex counter-clockwise polygon
/// (Cyrus-Beck). Returns false when it misses; otherwise the parameter interval inside.
template <std::size_t N>
bool ClipSegment(const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                 const std::array<Eigen::Vector2d, N>& polygon, double* t_in, double* t_out) {
  double lo = 0, hi = 1;
  const Eigen::Vector2d d = b - a;
  for (std::size_t i = 0; i < N; ++i) {
    const Eigen::Vector2d& p0 = polygon[i];
    const Eigen::Vector2d& p1 = polygon[(i + 1) % N];
    const Eigen::Vector2d e = p1 - p0;
    // Inside is left of the edge: cross(e, x - p0) >= 0.
    const double num = e.x() * (a.y() - p0.y()) - e.y() * (a.x() - p0.x());
    const double den = e.x() * d.y() - e.y() * d.x();
    if (std::abs(den) < 1e-15) {
      if (num < 0) return false;
      continue;
    }
    const double t = -num / den;
    if (den > 0) {
      lo = std::max(lo, t);
    } else {
      hi = std::min(hi, t);
    }
    if (lo > hi) return false;
  }
  *t_in = lo;
  *t_out = hi;
  return true;
}

/// Clips a segment by a disc.
inline bool ClipSegmentCircle(const Eigen::Vector2d& a, const Eigen::Vector2d& b,
                              const Eigen::Vector2d& c, double r, double* t_in, double* t_out) {
  const Eigen::Vector2d d = b - a;
  const Eigen::Vector2d f = a - c;
  const double qa = d.squaredNorm();
  if (qa < 1e-18) return false;
  const double qb = 2 * f.dot(d);
  const double qc = f.squaredNorm() - r * r;
  const double disc = qb * qb - 4 * qa * qc;
  if (disc <= 0) return false;
  const double sq = std::sqrt(disc);
  const double t0 = (-qb - sq) / (2 * qa), t1 = (-qb + sq) / (2 * qa);
  *t_in = std::max(0.0, t0);
  *t_out = std::min(1.0, t1);
  return *t_in < *t_out;
}

/// True when the 3D segment from z0 (t=0) to z1 (t=1) is, somewhere in [t_in, t_out], inside the
/// height interval [bottom, top].
inline bool HeightOverlap(double z0, double z1, double t_in, double t_out, double bottom,
                          double top) {
  const double za = z0 + t_in * (z1 - z0), zb = z0 + t_out * (z1 - z0);
  return std::min(za, zb) < top && std::max(za, zb) > bottom;
}

/// Corners (counter-clockwise) of an oriented box.
inline std::array<Eigen::Vector2d, 4> BoxCorners(const Eigen::Vector2d& c, double yaw,
                                                 double length, double width) {
  const Eigen::Vector2d u(std::cos(yaw), std::sin(yaw)), v(-std::sin(yaw), std::cos(yaw));
  const double hl = length / 2, hw = width / 2;
  return {c - hl * u - hw * v, c + hl * u - hw * v, c + hl * u + hw * v, c - hl * u + hw * v};
}

/// Separating-axis overlap test of two convex quadrilaterals.
inline bool QuadsOverlap(const std::array<Eigen::Vector2d, 4>& a,
                         const std::array<Eigen::Vector2d, 4>& b, double margin = 0) {
  auto separated = [margin](const std::array<Eigen::Vector2d, 4>& p,
                            const std::array<Eigen::Vector2d, 4>& q) {
    for (int i = 0; i < 4; ++i) {
      const Eigen::Vector2d e = p[(i + 1) % 4] - p[i];
      const Eigen::Vector2d n = Eigen::Vector2d(-e.y(), e.x()).normalized();
      double pmin = 1e300, pmax = -1e300, qmin = 1e300, qmax = -1e300;
      for (int k = 0; k < 4; ++k) {
        pmin = std::min(pmin, n.dot(p[k]));
        pmax = std::max(pmax, n.dot(p[k]));
        qmin = std::min(qmin, n.dot(q[k]));
        qmax = std::max(qmax, n.dot(q[k]));
      }
      if (pmax + margin < qmin || qmax + margin < pmin) return true;
    }
    return false;
  };
  return !separated(a, b) && !separated(b, a);
}

/// A uniform 2D hash grid of item indices; an item may be in several cells (its bounding box).
class Grid {
 public:
  explicit Grid(double cell = 20) : cell_(cell) {}

  void Insert(int item, const Eigen::Vector2d& lo, const Eigen::Vector2d& hi) {
    const auto [x0, y0] = CellOf(lo);
    const auto [x1, y1] = CellOf(hi);
    for (std::int64_t x = x0; x <= x1; ++x)
      for (std::int64_t y = y0; y <= y1; ++y) cells_[Key(x, y)].push_back(item);
  }
  void Insert(int item, const Eigen::Vector2d& p) { Insert(item, p, p); }

  /// Items in the cells meeting the box [lo, hi] (may repeat when items span cells).
  void Query(const Eigen::Vector2d& lo, const Eigen::Vector2d& hi, std::vector<int>* out) const {
    out->clear();
    const auto [x0, y0] = CellOf(lo);
    const auto [x1, y1] = CellOf(hi);
    for (std::int64_t x = x0; x <= x1; ++x)
      for (std::int64_t y = y0; y <= y1; ++y) {
        auto it = cells_.find(Key(x, y));
        if (it != cells_.end()) out->insert(out->end(), it->second.begin(), it->second.end());
      }
  }
  /// As Query, each item once, sorted.
  void QueryUnique(const Eigen::Vector2d& lo, const Eigen::Vector2d& hi,
                   std::vector<int>* out) const {
    Query(lo, hi, out);
    std::sort(out->begin(), out->end());
    out->erase(std::unique(out->begin(), out->end()), out->end());
  }

 private:
  std::pair<std::int64_t, std::int64_t> CellOf(const Eigen::Vector2d& p) const {
    return {static_cast<std::int64_t>(std::floor(p.x() / cell_)),
            static_cast<std::int64_t>(std::floor(p.y() / cell_))};
  }
  static std::uint64_t Key(std::int64_t x, std::int64_t y) {
    return (static_cast<std::uint64_t>(x + (1 << 30)) << 32) ^ static_cast<std::uint64_t>(y + (1 << 30));
  }
  double cell_;
  std::unordered_map<std::uint64_t, std::vector<int>> cells_;
};

}  // namespace mozard::sim::internal
