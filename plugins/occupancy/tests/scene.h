#pragma once
// A small ray caster for the occupancy tests: flat ground (z = 0) and axis-aligned boxes
// (buildings, walls) seen by a ring-scanning LiDAR, everything in M.
#include <cmath>
#include <limits>
#include <vector>

#include <Eigen/Core>

#include "mozard/occupancy/occupancy_layer.h"

namespace mozard::occupancy::testing {

struct Box {
  Eigen::Vector3d min = Eigen::Vector3d::Zero(), max = Eigen::Vector3d::Zero();
};

inline double HitBox(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const Box& b) {
  double t0 = 0, t1 = std::numeric_limits<double>::infinity();
  for (int k = 0; k < 3; ++k) {
    if (std::abs(d(k)) < 1e-12) {
      if (o(k) < b.min(k) || o(k) > b.max(k)) return std::numeric_limits<double>::infinity();
      continue;
    }
    double a = (b.min(k) - o(k)) / d(k), c = (b.max(k) - o(k)) / d(k);
    if (a > c) std::swap(a, c);
    t0 = std::max(t0, a), t1 = std::min(t1, c);
  }
  return t0 <= t1 && t0 > 0 ? t0 : std::numeric_limits<double>::infinity();
}

/// A scan from `origin`: 32 rings from +10 to -25 deg, 0.8 deg azimuth steps, 60 m range.
inline ScanInMap CastScan(const Eigen::Vector3d& origin, const std::vector<Box>& boxes) {
  ScanInMap scan;
  scan.origin_M = origin;
  for (int b = 0; b < 32; ++b) {
    const double el = (10.0 - 35.0 * b / 31) * M_PI / 180;
    for (int k = 0; k < 450; ++k) {
      const double az = k * 0.8 * M_PI / 180;
      const Eigen::Vector3d d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      double best = d.z() < 0 ? -origin.z() / d.z() : std::numeric_limits<double>::infinity();
      for (const Box& x : boxes) best = std::min(best, HitBox(origin, d, x));
      if (!(best < 60)) continue;
      scan.points_M.push_back((origin + best * d).cast<float>());
    }
  }
  return scan;
}

/// Scans every 4 m along y = 0 from x0 to x1 at 1.8 m height.
inline std::vector<ScanInMap> Drive(double x0, double x1, const std::vector<Box>& boxes) {
  std::vector<ScanInMap> scans;
  for (double x = x0; x <= x1 + 1e-9; x += 4.0) scans.push_back(CastScan(Eigen::Vector3d(x, 0, 1.8), boxes));
  return scans;
}

}  // namespace mozard::occupancy::testing
