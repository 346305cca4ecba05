#pragma once
// A small in-memory plugin::MapAccess for the host's unit tests (the real one is mapdb's TileCache).
#include <cmath>
#include <optional>
#include <string>
#include <vector>

#include "mozard/plugin.h"

namespace mozard::server::testing {

class MemoryMap : public plugin::MapAccess {
 public:
  std::vector<MapVertex> vertices;
  std::vector<CurbSpline> splines;
  std::vector<CurbPoints> curb_points;
  std::vector<VisualLandmark> landmarks;
  std::vector<GenericElement> generic;
  std::optional<GeoReference> geo_reference;

  std::vector<MapVertex> Vertices(const Disc& disc) const override {
    std::vector<MapVertex> out;
    for (const auto& v : vertices) {
      if (Inside(disc, v.T_MB.translation().x(), v.T_MB.translation().y())) out.push_back(v);
    }
    return out;
  }
  std::vector<CurbSpline> CurbSplines(const Disc& disc) const override {
    std::vector<CurbSpline> out;
    for (const auto& s : splines) {
      for (const auto& c : s.control_points) {
        if (Inside(disc, c.x(), c.y())) {
          out.push_back(s);
          break;
        }
      }
    }
    return out;
  }
  std::vector<CurbPoints> CurbPointSets(const Disc& disc) const override {
    std::vector<CurbPoints> out;
    for (const auto& s : curb_points) {
      for (const auto& c : s.points) {
        if (Inside(disc, c.x(), c.y())) {
          out.push_back(s);
          break;
        }
      }
    }
    return out;
  }
  std::vector<VisualLandmark> Landmarks(const Disc& disc) const override {
    std::vector<VisualLandmark> out;
    for (const auto& l : landmarks) {
      if (Inside(disc, l.position.x(), l.position.y())) out.push_back(l);
    }
    return out;
  }
  std::vector<GenericElement> Generic(const std::string& layer, const Disc& disc) const override {
    std::vector<GenericElement> out;
    for (const auto& g : generic) {
      const double x = 0.5 * (g.box_min.x() + g.box_max.x()), y = 0.5 * (g.box_min.y() + g.box_max.y());
      if (g.layer == layer && Inside(disc, x, y)) out.push_back(g);
    }
    return out;
  }
  bool GetGeoReference(GeoReference* origin) const override {
    if (!geo_reference) return false;
    *origin = *geo_reference;
    return true;
  }

 private:
  static bool Inside(const Disc& d, double x, double y) {
    return std::hypot(x - d.x, y - d.y) <= d.radius;
  }
};

}  // namespace mozard::server::testing
