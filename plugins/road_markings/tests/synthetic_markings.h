#pragma once
// Test fixtures of the road-marking tests: painted strips on a flat road, a ring-scanning LiDAR
// over them, marking points sampled from them, and a map in memory.
#include <cmath>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Core>

#include <unistd.h>

#include "mozard/core/session.h"
#include "mozard/plugin.h"
#include "mozard/road_markings/marking_map.h"

namespace mozard::road_markings::testing {

/// A painted strip on the road z = 0 of frame M: centre segment a -> b and width.
struct Strip {
  Eigen::Vector2d a, b;
  double width = 0.15;
  bool Contains(const Eigen::Vector2d& p) const {
    const Eigen::Vector2d u = (b - a).normalized();
    const double s = (p - a).dot(u), t = u.x() * (p - a).y() - u.y() * (p - a).x();
    return s >= 0 && s <= (b - a).norm() && std::abs(t) <= 0.5 * width;
  }
};

/// A street along M's x axis from x0 to x1: edge lines at y = +-3.5 (solid), a dashed centre line
/// (3 m dashes, 9 m period starting at x0), and a stop line across the right lane at `stop_x`.
inline std::vector<Strip> Street(double x0, double x1, double stop_x = 1e9) {
  std::vector<Strip> s = {{{x0, 3.5}, {x1, 3.5}, 0.15}, {{x0, -3.5}, {x1, -3.5}, 0.15}};
  for (double x = x0; x + 3 <= x1; x += 9) s.push_back({{x, 0.0}, {x + 3, 0.0}, 0.15});
  if (stop_x < x1) s.push_back({{stop_x, -0.2}, {stop_x, -3.4}, 0.4});
  return s;
}

/// Only the two solid edge lines (a street without dashes: along the road unobservable).
inline std::vector<Strip> EdgeLinesOnly(double x0, double x1) {
  return {{{x0, 3.5}, {x1, 3.5}, 0.15}, {{x0, -3.5}, {x1, -3.5}, 0.15}};
}

struct ScanOptions {
  int beams = 64;
  double elevation_max_deg = 2.0, elevation_min_deg = -24.8;
  double azimuth_resolution_deg = 0.4;
  double max_range_m = 80;
  double road = 0.25, paint = 0.8, noise = 0.03;
  double range_sigma = 0.02;
  double intensity_scale = 1.0;   ///< all intensities times this (a 0..255 sensor: 255)
  double falloff_per_m = 0.0;     ///< intensity x exp(-falloff * range)
  double wall_y = 8.0;            ///< a bright wall (intensity 0.9) at y = wall_y in B, height 4 m
  unsigned seed = 1;
};

/// A scan in the LiDAR frame L of a sensor at T_ML = T_MB * T_BL over the road z = 0 of M
/// (T_MB level), painted with `strips`.
inline LidarScan SyntheticScan(const std::vector<Strip>& strips, const Pose& T_MB, const Pose& T_BL,
                               const ScanOptions& o = {}) {
  LidarScan scan;
  std::mt19937 rng(o.seed);
  std::normal_distribution<double> noise(0.0, 1.0);
  const Pose T_ML = T_MB * T_BL;
  const Eigen::Vector3d c = T_ML.translation();
  const int firings = static_cast<int>(360.0 / o.azimuth_resolution_deg);
  for (int beam = 0; beam < o.beams; ++beam) {
    const double elevation = (o.elevation_max_deg + (o.elevation_min_deg - o.elevation_max_deg) * beam /
                              std::max(1, o.beams - 1)) * M_PI / 180.0;
    for (int k = 0; k < firings; ++k) {
      const double azimuth = k * o.azimuth_resolution_deg * M_PI / 180.0;
      const Eigen::Vector3d dir_L(std::cos(elevation) * std::cos(azimuth),
                                  std::cos(elevation) * std::sin(azimuth), std::sin(elevation));
      const Eigen::Vector3d dir_M = T_ML.rotation() * dir_L;
      double range = 1e9;
      double intensity = 0;
      if (dir_M.z() < -1e-6) {
        range = -c.z() / dir_M.z();
        const Eigen::Vector3d hit = c + range * dir_M;
        bool painted = false;
        for (const Strip& s : strips) painted = painted || s.Contains(hit.head<2>());
        intensity = painted ? o.paint : o.road;
      }
      // The wall, in the body frame's y (T_MB level: its normal is B's y axis).
      const Eigen::Vector3d dir_B = T_BL.rotation() * dir_L;
      if (dir_B.y() > 1e-6) {
        const double to_wall = (o.wall_y - T_BL.translation().y()) / dir_B.y();
        const double z = T_BL.translation().z() + to_wall * dir_B.z();
        if (to_wall < range && z >= 0 && z <= 4) range = to_wall, intensity = 0.9;
      }
      if (range > o.max_range_m || range < 1.0) continue;
      const double r = range + o.range_sigma * noise(rng);
      const double i = (intensity + o.noise * noise(rng)) * std::exp(-o.falloff_per_m * range);
      const Eigen::Vector3d p = r * dir_L;
      scan.points_L.push_back({static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()),
                               static_cast<float>(std::max(0.0, i) * o.intensity_scale)});
    }
  }
  return scan;
}

/// Marking points in B: the strips' area sampled every `step` metres, within `range` of B.
inline std::vector<MarkingPoint> PaintedPoints(const std::vector<Strip>& strips, const Pose& T_MB,
                                               double range = 30.0, double step = 0.05) {
  std::vector<MarkingPoint> out;
  const Pose T_BM = T_MB.inverse();
  for (const Strip& s : strips) {
    const Eigen::Vector2d u = (s.b - s.a).normalized(), n(-u.y(), u.x());
    const double length = (s.b - s.a).norm();
    for (double a = 0; a <= length; a += step) {
      for (double t = -0.5 * s.width + 0.5 * step; t <= 0.5 * s.width; t += step) {
        const Eigen::Vector2d p = s.a + a * u + t * n;
        const Eigen::Vector3d p_B = T_BM * Eigen::Vector3d(p.x(), p.y(), 0.0);
        if (p_B.head<2>().norm() > range) continue;
        MarkingPoint m;
        m.p_B = p_B.cast<float>();
        m.intensity = 0.8f;
        out.push_back(m);
      }
    }
  }
  return out;
}

/// Map elements of the strips themselves (the true map).
inline std::vector<GenericElement> TrueMap(const std::vector<Strip>& strips) {
  std::vector<GenericElement> out;
  std::int64_t id = 1;
  for (const Strip& s : strips) {
    MarkingElement e;
    e.kind = (s.b - s.a).norm() >= 6 ? MarkingElement::Kind::kLine : MarkingElement::Kind::kPatch;
    e.width_m = static_cast<float>(s.width);
    e.vertices = {Eigen::Vector3d(s.a.x(), s.a.y(), 0), Eigen::Vector3d(s.b.x(), s.b.y(), 0)};
    GenericElement g = ToGeneric(e, SessionId(1), VertexId());
    g.id = ElementId(id++);
    out.push_back(g);
  }
  return out;
}

/// A map of generic elements in memory (no vertices, no other layers).
class MemoryMap : public plugin::MapAccess {
 public:
  explicit MemoryMap(std::vector<GenericElement> elements = {}) : elements_(std::move(elements)) {}
  std::vector<GenericElement>& elements() { return elements_; }
  std::vector<MapVertex> Vertices(const Disc&) const override { return {}; }
  std::vector<CurbSpline> CurbSplines(const Disc&) const override { return {}; }
  std::vector<CurbPoints> CurbPointSets(const Disc&) const override { return {}; }
  std::vector<VisualLandmark> Landmarks(const Disc&) const override { return {}; }
  std::vector<GenericElement> Generic(const std::string& layer, const Disc& d) const override {
    std::vector<GenericElement> out;
    for (const GenericElement& g : elements_) {
      if (g.layer != layer) continue;
      const double cx = std::clamp(d.x, g.box_min.x(), g.box_max.x());
      const double cy = std::clamp(d.y, g.box_min.y(), g.box_max.y());
      if (std::hypot(cx - d.x, cy - d.y) <= d.radius) out.push_back(g);
    }
    return out;
  }
  bool GetGeoReference(GeoReference*) const override { return false; }

 private:
  std::vector<GenericElement> elements_;
};

/// Collects what map building writes (ids given in order).
struct RecordingSink : plugin::MapLayerSink {
  std::vector<GenericElement> generic;
  void AddCurbSpline(const CurbSpline&) override {}
  void AddCurbPoints(const CurbPoints&) override {}
  void AddLandmark(const VisualLandmark&) override {}
  void UpdateLandmark(LandmarkId, int, const std::vector<std::uint8_t>&) override {}
  void AddGeneric(const GenericElement& g) override {
    generic.push_back(g);
    generic.back().id = ElementId(1000 + static_cast<std::int64_t>(generic.size()));
  }
};

struct SessionFixture {
  std::filesystem::path dir;
  std::vector<MapVertex> vertices;
  SensorRig rig;
  std::string error;  ///< empty when the session was written
};

/// A session driving along x over `strips` at 10 m/s: a vertex every 0.1 s, a scan every 0.5 s.
inline SessionFixture WriteSession(const std::string& name, const std::vector<Strip>& strips, double x0, double x1,
                            double lateral = -1.75) {
  SessionFixture f;
  f.dir = std::filesystem::temp_directory_path() / ("mozard_markings_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::remove_all(f.dir);
  f.rig.has_lidar = true;
  f.rig.T_BL = Pose::FromXYZYaw(1.2, 0, 1.9, 0);
  session::SessionInfo info;
  info.name = name;
  info.date = "2026-12-21";
  info.rig = f.rig;
  session::SessionWriter w;
  std::string error;
  if (!w.Create(f.dir.string(), info, &error)) f.error = error;
  const Stamp t0(1'800'000'000'000'000'000);
  int k = 0;
  testing::ScanOptions scan_options;
  scan_options.azimuth_resolution_deg = 0.3;
  for (double x = x0; x <= x1; x += 1.0, ++k) {
    MapVertex v;
    v.id = VertexId(k);
    v.stamp = t0 + Duration::FromSeconds(0.1 * k);
    v.T_MB = Pose::FromXYZYaw(x, lateral, 0, 0);
    f.vertices.push_back(v);
    if (k % 5 == 0) {
      scan_options.seed = static_cast<unsigned>(k + 1);
      LidarScan scan = testing::SyntheticScan(strips, v.T_MB, f.rig.T_BL, scan_options);
      scan.stamp = v.stamp;
      if (!w.WriteLidar(scan, &error)) f.error = error;
    }
  }
  return f;
}

}  // namespace mozard::road_markings::testing
