#pragma once
// A small ray caster for the pole tests: a ring-scanning LiDAR over flat ground with vertical
// cylinders (poles) and axis-aligned boxes (walls, cars), in the body frame B.
#include <cmath>
#include <limits>
#include <vector>

#include <Eigen/Core>

#include "mozard/measurements.h"
#include "mozard/pose.h"

namespace mozard::poles::testing {

struct Cylinder {
  double x = 0, y = 0, radius = 0.1, height = 5;
};
struct Box {
  Eigen::Vector3d min = Eigen::Vector3d::Zero(), max = Eigen::Vector3d::Zero();
};

struct Scene {
  std::vector<Cylinder> poles;
  std::vector<Box> boxes;
};

inline double HitCylinder(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const Cylinder& c) {
  const double ox = o.x() - c.x, oy = o.y() - c.y;
  const double a = d.x() * d.x() + d.y() * d.y();
  const double b = 2 * (ox * d.x() + oy * d.y());
  const double cc = ox * ox + oy * oy - c.radius * c.radius;
  const double disc = b * b - 4 * a * cc;
  if (a <= 0 || disc < 0) return std::numeric_limits<double>::infinity();
  const double s = (-b - std::sqrt(disc)) / (2 * a);
  if (s <= 0) return std::numeric_limits<double>::infinity();
  const double z = o.z() + s * d.z();
  return z >= 0 && z <= c.height ? s : std::numeric_limits<double>::infinity();
}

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

/// A scan in L of a LiDAR at T_BL (level): `beams` rings from +2 to -24.8 deg, `azimuth_deg`
/// steps, 120 m range. The ground is z = 0 in B.
inline std::vector<LidarPoint> CastScan(const Scene& scene, const Pose& T_BL, int beams = 64,
                                        double azimuth_deg = 0.1728) {
  std::vector<LidarPoint> out;
  const Eigen::Vector3d o = T_BL.translation();
  const int steps = static_cast<int>(std::round(360.0 / azimuth_deg));
  for (int b = 0; b < beams; ++b) {
    const double el = (2.0 - (2.0 + 24.8) * b / (beams - 1)) * M_PI / 180;
    for (int k = 0; k < steps; ++k) {
      const double az = k * azimuth_deg * M_PI / 180;
      const Eigen::Vector3d d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      double best = d.z() < 0 ? -o.z() / d.z() : std::numeric_limits<double>::infinity();
      for (const auto& c : scene.poles) best = std::min(best, HitCylinder(o, d, c));
      for (const auto& x : scene.boxes) best = std::min(best, HitBox(o, d, x));
      if (!(best < 120)) continue;
      const Eigen::Vector3d p_L = T_BL.inverse() * (o + best * d);
      out.push_back({static_cast<float>(p_L.x()), static_cast<float>(p_L.y()), static_cast<float>(p_L.z()), 0.3f});
    }
  }
  return out;
}

}  // namespace mozard::poles::testing
