// The driven path: the trunk's right lane (with a per-session lateral wander), the roundabout's
// ring, Gaussian-smoothed; a speed profile bounded by lateral acceleration; exact poses on terrain.
#include "drive.h"

#include <algorithm>
#include <cmath>

#include "internal.h"

namespace mozard::sim::internal {
namespace {

constexpr double kStep = 0.5;             // path sample spacing [m]
constexpr double kSmoothSigma = 4.0;      // Gaussian smoothing of the path [m]
constexpr double kLateralAccel = 2.0;     // [m/s^2]
constexpr double kAccel = 1.0, kDecel = 1.5;
constexpr double kRoundaboutSpeed = 7.0;  // [m/s]
constexpr double kStandStart = 3.0, kStandEnd = 2.0;  // [s]

struct PathPoint {
  Eigen::Vector2d p;
  double s;  // trunk arc length
};

struct Path {
  std::vector<Eigen::Vector2d> p;
  std::vector<double> trunk_s, heading, time, speed;
  double duration = 0;  // drive only, without the standstills
};

Eigen::Vector2d LeftNormal(const Eigen::Vector2d& t) { return {-t.y(), t.x()}; }

std::vector<PathPoint> RawPath(const World& world, const SessionPlan& plan, const SegmentPlan& seg) {
  const Roundabout& rb = world.roundabout;
  // A turnaround drives to the roundabout, once around its ring, and back: the trunk part is
  // s_from -> rb.s -> s_to, the direction flips at the ring.
  double dir = seg.turn_around ? (rb.s >= seg.s_from ? 1.0 : -1.0)
                               : (seg.s_to >= seg.s_from ? 1.0 : -1.0);
  const double skip = 22.0;
  std::vector<PathPoint> raw;
  bool arc_done = false;
  const int n = static_cast<int>(std::abs(seg.s_to - seg.s_from) / kStep);
  double base = seg.s_from;  // s = base + dir * kStep * (i - i0)
  int i0 = 0;
  bool turned = false;
  for (int i = 0;; ++i) {
    const double s = base + dir * kStep * (i - i0);
    if (!seg.turn_around && i > n) break;
    if (turned && dir * (s - seg.s_to) > 0) break;
    if (std::abs(s - rb.s) < skip) {
      if (!arc_done) {
        arc_done = true;
        const double delta = std::asin(kLaneOffset / rb.lane_radius);
        const double from = dir > 0 ? M_PI + delta : delta;
        // Counter-clockwise (driving on the right): half the ring to cross, all of it but the
        // entry's gap to turn around.
        const double to = seg.turn_around ? from + 2 * M_PI - 2 * delta
                                          : (dir > 0 ? 2 * M_PI - delta : M_PI - delta);
        const Eigen::Vector2d ax = rb.axis, ay = LeftNormal(rb.axis);
        const int m = static_cast<int>((to - from) * rb.lane_radius / kStep);
        for (int k = 0; k <= m; ++k) {
          const double phi = from + (to - from) * k / m;
          const Eigen::Vector2d q =
              rb.center + rb.lane_radius * (std::cos(phi) * ax + std::sin(phi) * ay);
          raw.push_back({q, rb.s + rb.lane_radius * std::cos(phi)});
        }
        if (seg.turn_around) {  // back out of the ring on the side it came from
          dir = -dir;
          base = rb.s + dir * skip;
          i0 = i + 1;
          turned = true;
        }
      }
      continue;
    }
    Eigen::Vector2d p, t;
    world.trunk.At(s, &p, &t);
    const Eigen::Vector2d h = dir * t;
    const double wander = plan.lateral_wander *
                          std::sin(2 * M_PI * s / plan.wander_wavelength + plan.wander_phase);
    raw.push_back({p - LeftNormal(h) * (kLaneOffset + wander), s});
  }
  return raw;
}

std::vector<PathPoint> Resample(const std::vector<PathPoint>& in) {
  std::vector<PathPoint> out{in.front()};
  double carry = 0;
  for (std::size_t i = 0; i + 1 < in.size(); ++i) {
    const Eigen::Vector2d d = in[i + 1].p - in[i].p;
    const double len = d.norm();
    if (len < 1e-9) continue;
    double at = kStep - carry;
    while (at <= len) {
      const double f = at / len;
      out.push_back({in[i].p + f * d, in[i].s + f * (in[i + 1].s - in[i].s)});
      at += kStep;
    }
    carry = len - (at - kStep);
  }
  return out;
}

Path MakePath(const World& world, const SessionPlan& plan, const SegmentPlan& seg) {
  std::vector<PathPoint> pts = Resample(RawPath(world, plan, seg));
  // Gaussian smoothing with a window that shrinks at the ends (the ends stay put).
  const int half = static_cast<int>(3 * kSmoothSigma / kStep);
  const int n = static_cast<int>(pts.size());
  std::vector<Eigen::Vector2d> smooth(n);
  for (int i = 0; i < n; ++i) {
    const int w = std::min({half, i, n - 1 - i});
    Eigen::Vector2d sum = Eigen::Vector2d::Zero();
    double wsum = 0;
    for (int k = -w; k <= w; ++k) {
      const double d = k * kStep / kSmoothSigma;
      const double g = std::exp(-0.5 * d * d);
      sum += g * pts[i + k].p;
      wsum += g;
    }
    smooth[i] = sum / wsum;
  }
  Path path;
  path.p = smooth;
  path.trunk_s.resize(n);
  for (int i = 0; i < n; ++i) path.trunk_s[i] = pts[i].s;
  // Heading from central differences, unwrapped.
  path.heading.resize(n);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d d = path.p[std::min(n - 1, i + 1)] - path.p[std::max(0, i - 1)];
    path.heading[i] = std::atan2(d.y(), d.x());
    if (i > 0) {
      while (path.heading[i] - path.heading[i - 1] > M_PI) path.heading[i] -= 2 * M_PI;
      while (path.heading[i] - path.heading[i - 1] < -M_PI) path.heading[i] += 2 * M_PI;
    }
  }
  // Speed profile.
  std::vector<double> ds(n, 0.0), vmax(n);
  for (int i = 1; i < n; ++i) ds[i] = (path.p[i] - path.p[i - 1]).norm();
  for (int i = 0; i < n; ++i) {
    const int a = std::max(0, i - 4), b = std::min(n - 1, i + 4);
    double len = 0;
    for (int k = a + 1; k <= b; ++k) len += ds[k];
    const double kappa = len > 0 ? std::abs(path.heading[b] - path.heading[a]) / len : 0.0;
    vmax[i] = std::min(plan.cruise_speed, std::sqrt(kLateralAccel / std::max(kappa, 1e-6)));
    if ((path.p[i] - world.roundabout.center).norm() < world.roundabout.outer_radius + 8)
      vmax[i] = std::min(vmax[i], kRoundaboutSpeed);
  }
  path.speed = vmax;
  path.speed[0] = 0;
  for (int i = 1; i < n; ++i)
    path.speed[i] = std::min(vmax[i], std::sqrt(path.speed[i - 1] * path.speed[i - 1] + 2 * kAccel * ds[i]));
  path.speed[n - 1] = 0;
  for (int i = n - 2; i >= 0; --i)
    path.speed[i] = std::min(path.speed[i], std::sqrt(path.speed[i + 1] * path.speed[i + 1] + 2 * kDecel * ds[i + 1]));
  path.time.assign(n, 0.0);
  for (int i = 1; i < n; ++i) {
    const double v = 0.5 * (path.speed[i - 1] + path.speed[i]);
    path.time[i] = path.time[i - 1] + ds[i] / std::max(v, 0.05);
  }
  path.duration = path.time.back();
  return path;
}

Pose PoseOnTerrain(const World& world, const Eigen::Vector2d& p, double yaw) {
  const Eigen::Vector2d g = world.terrain.Gradient(p.x(), p.y());
  const Eigen::Vector2d f(std::cos(yaw), std::sin(yaw)), l(-std::sin(yaw), std::cos(yaw));
  const double pitch = -std::atan(g.dot(f));
  const double roll = std::atan(g.dot(l));
  return Pose::FromXYZRPY(p.x(), p.y(), world.terrain.Height(p.x(), p.y()), roll, pitch, yaw);
}

}  // namespace

double SegmentDuration(const World& world, const SessionPlan& plan, const SegmentPlan& segment) {
  return MakePath(world, plan, segment).duration + kStandStart + kStandEnd;
}

std::vector<TruthSample> SegmentTruth(const World& world, const SessionPlan& plan,
                                      const SegmentPlan& segment) {
  const Path path = MakePath(world, plan, segment);
  const double total = path.duration + kStandStart + kStandEnd;
  const auto ticks = static_cast<std::int64_t>(std::floor(total / (kTickNs * 1e-9)));
  std::vector<TruthSample> out;
  out.reserve(static_cast<std::size_t>(ticks + 1));
  std::size_t i = 0;
  for (std::int64_t k = 0; k <= ticks; ++k) {
    const double tau = std::clamp(k * kTickNs * 1e-9 - kStandStart, 0.0, path.duration);
    while (i + 2 < path.time.size() && path.time[i + 1] <= tau) ++i;
    const double span = path.time[i + 1] - path.time[i];
    const double f = span > 0 ? std::clamp((tau - path.time[i]) / span, 0.0, 1.0) : 0.0;
    const Eigen::Vector2d p = path.p[i] + f * (path.p[i + 1] - path.p[i]);
    const double yaw = path.heading[i] + f * (path.heading[i + 1] - path.heading[i]);
    TruthSample sample;
    sample.stamp = segment.start + Duration(k * kTickNs);
    sample.T_MB = PoseOnTerrain(world, p, yaw);
    sample.trunk_s = path.trunk_s[i] + f * (path.trunk_s[i + 1] - path.trunk_s[i]);
    const double in_drive = k * kTickNs * 1e-9 - kStandStart;
    sample.speed = in_drive <= 0 || in_drive >= path.duration
                       ? 0.0
                       : path.speed[i] + f * (path.speed[i + 1] - path.speed[i]);
    out.push_back(sample);
  }
  return out;
}

}  // namespace mozard::sim::internal
