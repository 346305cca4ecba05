#pragma once
/// \file An in-memory plugin::MapAccess over synthetic curb scenes: splines made from the scene's
/// curb polylines (control points every 2 m along <= 20 m pieces, clamped uniform knots, like the
/// parameterization's output), raw fallback point sets, and vertices along the vehicle's heading.

#include <algorithm>
#include <limits>
#include <string>
#include <vector>

#include "mozard/curbstones/bspline.h"
#include "mozard/plugin.h"
#include "synthetic_curbs.h"

namespace mozard::curbstones::synthetic {

class FakeMap : public plugin::MapAccess {
 public:
  std::vector<MapVertex> vertices;
  std::vector<CurbSpline> splines;
  std::vector<CurbPoints> point_sets;

  /// Vertices every `step` m along the heading of T_MB, from -extent to +extent.
  void AddVertices(const Pose& T_MB, double extent = 24.0, double step = 2.0) {
    for (double d = -extent; d <= extent + 1e-9; d += step) {
      MapVertex v;
      v.id = VertexId(static_cast<std::int64_t>(vertices.size()));
      v.session = SessionId(0);
      v.stamp = Stamp(static_cast<std::int64_t>(vertices.size()) * 100000000);
      v.T_MB = T_MB * Pose::FromXYZYaw(d, 0, 0, 0);
      vertices.push_back(v);
    }
  }

  /// The scene's curbs as splines (pieces of at most 20 m); source vertex = nearest vertex.
  void AddSplines(const Scene& s) {
    for (const Polyline& line : s.curbs) {
      std::vector<Eigen::Vector2d> dense;  // resample every 2 m
      double carry = 0.0;
      for (std::size_t i = 0; i + 1 < line.size(); ++i) {
        const double len = (line[i + 1] - line[i]).norm();
        double t = carry;
        for (; t < len; t += 2.0) dense.push_back(line[i] + (line[i + 1] - line[i]) * (t / len));
        carry = t - len;
      }
      dense.push_back(line.back());
      for (std::size_t start = 0; start + 3 < dense.size(); start += 10) {
        const std::size_t end = std::min(dense.size(), start + 11);  // 10 x 2 m = 20 m
        if (end - start < 4) break;
        CurbSpline sp;
        sp.id = ElementId(static_cast<std::int64_t>(splines.size()));
        sp.session = SessionId(0);
        for (std::size_t k = start; k < end; ++k) {
          sp.control_points.emplace_back(dense[k].x(), dense[k].y(), s.curb_z);
        }
        sp.knots = ClampedUniformKnots(static_cast<int>(sp.control_points.size()), 3);
        sp.source_vertex = Nearest(sp.control_points[sp.control_points.size() / 2]);
        splines.push_back(sp);
        if (end == dense.size()) break;
      }
    }
  }

  /// The scene's curbs as raw fallback points (0.3 m spacing), one set per polyline.
  void AddRawPoints(const Scene& s) {
    std::mt19937 rng(3);
    for (const Polyline& line : s.curbs) {
      CurbPoints set;
      set.id = ElementId(1000000 + static_cast<std::int64_t>(point_sets.size()));
      set.session = SessionId(0);
      set.points = SampleCurbs({line}, 0.3, s.curb_z, 0.0, {0, 0}, 1e9, &rng);
      if (set.points.empty()) continue;
      set.source_vertex = Nearest(set.points[set.points.size() / 2].cast<double>());
      point_sets.push_back(set);
    }
  }

  std::vector<MapVertex> Vertices(const Disc& d) const override {
    std::vector<MapVertex> out;
    for (const MapVertex& v : vertices) {
      if (Inside(v.T_MB.translation(), d, 0.0)) out.push_back(v);
    }
    return out;
  }
  std::vector<CurbSpline> CurbSplines(const Disc& d) const override {
    std::vector<CurbSpline> out;
    for (const CurbSpline& s : splines) {
      Eigen::Vector3d lo, hi;
      ControlPointBox(s, &lo, &hi);
      if (BoxMeetsDisc(lo, hi, d)) out.push_back(s);
    }
    return out;
  }
  std::vector<CurbPoints> CurbPointSets(const Disc& d) const override {
    std::vector<CurbPoints> out;
    for (const CurbPoints& s : point_sets) {
      Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e18), hi = -lo;
      for (const Eigen::Vector3f& p : s.points) {
        lo = lo.cwiseMin(p.cast<double>());
        hi = hi.cwiseMax(p.cast<double>());
      }
      if (BoxMeetsDisc(lo, hi, d)) out.push_back(s);
    }
    return out;
  }
  std::vector<VisualLandmark> Landmarks(const Disc&) const override { return {}; }
  std::vector<GenericElement> Generic(const std::string&, const Disc&) const override { return {}; }
  bool GetGeoReference(GeoReference*) const override { return false; }

 private:
  static bool Inside(const Eigen::Vector3d& p, const Disc& d, double margin) {
    return std::hypot(p.x() - d.x, p.y() - d.y) <= d.radius + margin;
  }
  static bool BoxMeetsDisc(const Eigen::Vector3d& lo, const Eigen::Vector3d& hi, const Disc& d) {
    const double cx = std::clamp(d.x, lo.x(), hi.x()), cy = std::clamp(d.y, lo.y(), hi.y());
    return std::hypot(cx - d.x, cy - d.y) <= d.radius;
  }
  VertexId Nearest(const Eigen::Vector3d& p) const {
    VertexId best;
    double bd = std::numeric_limits<double>::infinity();
    for (const MapVertex& v : vertices) {
      const double d = (v.T_MB.translation() - p).head<2>().norm();
      if (d < bd) bd = d, best = v.id;
    }
    return best;
  }
};

/// A fake map of a scene: its vertex, and its curbs as splines (or as raw points).
inline FakeMap MapOf(const Scene& s, bool raw = false) {
  FakeMap map;
  map.AddVertices(s.T_MB);
  if (raw) {
    map.AddRawPoints(s);
  } else {
    map.AddSplines(s);
  }
  return map;
}

/// A frame's reason and its stats (all of them, or only `keys`), one per line: for failure messages.
inline std::string Report(const plugin::FrameResult& r, const std::vector<std::string>& keys = {}) {
  std::string text = r.reason;
  for (const auto& [k, v] : r.stats) {
    if (keys.empty() || std::find(keys.begin(), keys.end(), k) != keys.end()) {
      text += "\n  " + k + " = " + std::to_string(v);
    }
  }
  return text;
}

}  // namespace mozard::curbstones::synthetic
