#pragma once
/// \file Synthetic curb geometry for the tracking tests and the curb_tracking benchmark: curb lines
/// of typical urban scenes (straight road, curve, intersection, roundabout) as polylines in the map
/// frame, sampled into map clouds and into noisy body-frame "detections".

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/pose.h"

namespace mozard::curbstones::synthetic {

inline constexpr double kDeg = M_PI / 180.0;

using Polyline = std::vector<Eigen::Vector2d>;

/// A scene: curb polylines in M (z = curb_z) and the vehicle pose T_MB inside it.
struct Scene {
  std::string name;
  std::vector<Polyline> curbs;
  Pose T_MB;
  double curb_z = 0.0;
};

inline Polyline Segment(Eigen::Vector2d a, Eigen::Vector2d b, double step = 0.5) {
  Polyline p;
  const int n = std::max(1, static_cast<int>(std::ceil((b - a).norm() / step)));
  for (int i = 0; i <= n; ++i) p.push_back(a + (b - a) * (static_cast<double>(i) / n));
  return p;
}

inline Polyline Arc(Eigen::Vector2d centre, double radius, double from, double to,
                    double step = 0.25) {
  Polyline p;
  const int n = std::max(2, static_cast<int>(std::ceil(std::abs(to - from) * radius / step)));
  for (int i = 0; i <= n; ++i) {
    const double a = from + (to - from) * i / n;
    p.push_back(centre + radius * Eigen::Vector2d(std::cos(a), std::sin(a)));
  }
  return p;
}

/// A straight road along x, curbs at y = +-half_width, vehicle at the origin heading +x.
inline Scene StraightRoad(double half_width = 3.5) {
  Scene s{"straight", {}, Pose::FromXYZYaw(0, 0, 0, 0)};
  s.curbs.push_back(Segment({-80, half_width}, {80, half_width}));
  s.curbs.push_back(Segment({-80, -half_width}, {80, -half_width}));
  return s;
}

/// A left bend: a straight road along +x, a 90 degree arc of centre-line radius 20 m, a straight
/// road along +y; the vehicle 15 degrees into the arc. (A constant-radius arc alone is invariant
/// under rotation about its centre; real bends end in straights, which fix the along-road part.)
inline Scene Curve() {
  Scene s{"curve", {}, Pose()};
  const double R = 20.0, w = 3.5, L = 60.0;
  for (double r : {R - w, R + w}) {
    const double y = R - r;  // the curb's offset from the first straight's centre line
    s.curbs.push_back(Segment({-L, y}, {0, y}));
    s.curbs.push_back(Arc({0, R}, r, -0.5 * M_PI, 0.0));
    s.curbs.push_back(Segment({r, R}, {r, R + L}));
  }
  const double a = 15.0 * M_PI / 180.0;
  s.T_MB = Pose::FromXYZYaw(R * std::sin(a), R - R * std::cos(a), 0, a);
  return s;
}

/// A four-way intersection of two roads (half width 3.5 m) with 2 m corner radii; the vehicle
/// approaches it, 8 m before the centre.
inline Scene Intersection() {
  Scene s{"intersection", {}, Pose::FromXYZYaw(-8, 0, 0, 0)};
  const double w = 3.5, r = 2.0, L = 60.0, c = w + r;
  for (int sx : {-1, 1}) {
    for (int sy : {-1, 1}) {
      s.curbs.push_back(Segment({sx * c, sy * w}, {sx * L, sy * w}));  // along x
      s.curbs.push_back(Segment({sx * w, sy * c}, {sx * w, sy * L}));  // along y
      const double base = std::atan2(-sy, -sx);  // corner arc facing the intersection centre
      s.curbs.push_back(Arc({sx * c, sy * c}, r, base - 0.25 * M_PI, base + 0.25 * M_PI));
    }
  }
  return s;
}

/// A roundabout: central island radius 8 m, outer curb radius 15 m broken by four entries; the
/// vehicle circulates at radius 11.5 m.
inline Scene Roundabout() {
  Scene s{"roundabout", {}, Pose()};
  const double island = 8.0, outer = 15.0, w = 3.5, L = 60.0;
  s.curbs.push_back(Arc({0, 0}, island, 0, 2 * M_PI));
  const double gap = std::asin(w / outer);
  for (int k = 0; k < 4; ++k) {
    const double a = k * 0.5 * M_PI;
    s.curbs.push_back(Arc({0, 0}, outer, a + gap, a + 0.5 * M_PI - gap));
    const Eigen::Vector2d dir(std::cos(a), std::sin(a)), nor(-std::sin(a), std::cos(a));
    const double start = std::sqrt(outer * outer - w * w);
    for (int side : {-1, 1}) {
      s.curbs.push_back(Segment(dir * start + side * w * nor, dir * L + side * w * nor));
    }
  }
  const double a = 0.3;
  s.T_MB = Pose::FromXYZYaw(11.5 * std::cos(a), 11.5 * std::sin(a), 0, a + 0.5 * M_PI);
  return s;
}

/// Points along the polylines every `spacing` metres (uniform in arc length), at height z, with
/// isotropic Gaussian noise `sigma` and only within `radius` of `centre` (xy).
inline std::vector<Eigen::Vector3f> SampleCurbs(const std::vector<Polyline>& curbs, double spacing,
                                                double z, double sigma, Eigen::Vector2d centre,
                                                double radius, std::mt19937* rng) {
  std::normal_distribution<double> noise(0.0, sigma > 0 ? sigma : 1.0);
  std::vector<Eigen::Vector3f> out;
  for (const Polyline& line : curbs) {
    double carry = 0.0;
    for (std::size_t i = 0; i + 1 < line.size(); ++i) {
      const Eigen::Vector2d a = line[i], b = line[i + 1];
      const double len = (b - a).norm();
      double t = carry;
      for (; t < len; t += spacing) {
        Eigen::Vector2d p = a + (b - a) * (t / len);
        if ((p - centre).norm() > radius) continue;
        double pz = z;
        if (sigma > 0) {
          p += Eigen::Vector2d(noise(*rng), noise(*rng)) * 1.0;
          pz += noise(*rng);
        }
        out.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()),
                         static_cast<float>(pz));
      }
      carry = t - len;
    }
  }
  return out;
}

/// Total curb length inside the disc (for choosing a spacing that gives a point count).
inline double CurbLength(const std::vector<Polyline>& curbs, Eigen::Vector2d centre, double radius) {
  double total = 0.0;
  for (const Polyline& line : curbs) {
    for (std::size_t i = 0; i + 1 < line.size(); ++i) {
      if ((0.5 * (line[i] + line[i + 1]) - centre).norm() <= radius) {
        total += (line[i + 1] - line[i]).norm();
      }
    }
  }
  return total;
}

/// Map points of a scene (noise-free, like spline samples) within `radius` of the vehicle.
inline std::vector<Eigen::Vector3f> MapCloud(const Scene& s, double radius, double spacing = 0.3) {
  std::mt19937 rng(1);
  return SampleCurbs(s.curbs, spacing, s.curb_z, 0.0, s.T_MB.translation().head<2>(), radius,
                     &rng);
}

/// A detection: about `count` noisy curb points within `range` of the vehicle, in the body frame
/// (the vehicle at T_MB).
inline std::vector<Eigen::Vector3f> Detection(const Scene& s, const Pose& T_MB, int count,
                                              double range, double sigma, std::uint32_t seed,
                                              const std::vector<Polyline>* curbs = nullptr) {
  const std::vector<Polyline>& lines = curbs ? *curbs : s.curbs;
  const Eigen::Vector2d c = T_MB.translation().head<2>();
  const double length = CurbLength(lines, c, range);
  const double spacing = length > 0 && count > 0 ? length / count : 1.0;
  std::mt19937 rng(seed);
  const std::vector<Eigen::Vector3f> M =
      SampleCurbs(lines, spacing, s.curb_z, sigma, c, range, &rng);
  const Pose T_BM = T_MB.inverse();
  std::vector<Eigen::Vector3f> B;
  B.reserve(M.size());
  for (const Eigen::Vector3f& p : M) B.push_back((T_BM * p.cast<double>()).cast<float>());
  return B;
}

/// The prior that is off from the truth by a body-frame offset (x along, y lateral, yaw):
/// T_prior = T_true * Offset^-1, so the correct alignment is A = Offset.
inline Pose OffsetPrior(const Pose& T_true, double x, double y, double yaw) {
  return T_true * Pose::FromXYZYaw(x, y, 0, yaw).inverse();
}

/// Body-frame error (x, y, yaw) of an estimate.
inline Eigen::Vector3d PlanarError(const Pose& T_true, const Pose& T_est) {
  const Pose d = T_true.inverse() * T_est;
  return {d.translation().x(), d.translation().y(), d.yaw()};
}

}  // namespace mozard::curbstones::synthetic
