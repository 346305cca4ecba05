#include "export.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>

namespace mozard::mapdb {
namespace {

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

/// The sessions to export (all when no names are given); false when a name is unknown.
bool SelectSessions(const MapStore& store, const std::vector<std::string>& names,
                    std::vector<SessionRecord>* out, std::string* error) {
  std::vector<SessionRecord> all;
  if (!store.Sessions(&all, error)) return false;
  if (names.empty()) {
    *out = all;
    return true;
  }
  out->clear();
  for (const auto& n : names) {
    auto it =
        std::find_if(all.begin(), all.end(), [&](const SessionRecord& s) { return s.name == n; });
    if (it == all.end()) return SetError(error, "no session '" + n + "' in " + store.path());
    out->push_back(*it);
  }
  return true;
}

Eigen::Vector3d DeBoor(const CurbSpline& s, double u) {
  const int p = s.degree;
  const int n = static_cast<int>(s.control_points.size());
  int k = p;  // knot span: knots[k] <= u < knots[k+1]
  while (k < n - 1 && u >= s.knots[static_cast<std::size_t>(k + 1)]) ++k;
  std::vector<Eigen::Vector3d> d(static_cast<std::size_t>(p + 1));
  for (int j = 0; j <= p; ++j)
    d[static_cast<std::size_t>(j)] = s.control_points[static_cast<std::size_t>(j + k - p)];
  for (int r = 1; r <= p; ++r) {
    for (int j = p; j >= r; --j) {
      const double lo = s.knots[static_cast<std::size_t>(j + k - p)];
      const double hi = s.knots[static_cast<std::size_t>(j + 1 + k - r)];
      const double a = hi > lo ? (u - lo) / (hi - lo) : 0.0;
      d[static_cast<std::size_t>(j)] =
          (1 - a) * d[static_cast<std::size_t>(j - 1)] + a * d[static_cast<std::size_t>(j)];
    }
  }
  return d[static_cast<std::size_t>(p)];
}

}  // namespace

std::string ExportSummary::BriefReport() const {
  return "exported " + std::to_string(features) + " items";
}

std::vector<Eigen::Vector3d> SampleSpline(const CurbSpline& s, double step) {
  std::vector<Eigen::Vector3d> out;
  const std::size_t n = s.control_points.size();
  if (s.degree < 1 || n < static_cast<std::size_t>(s.degree) + 1 ||
      s.knots.size() != n + static_cast<std::size_t>(s.degree) + 1) {
    return out;
  }
  double polygon = 0;
  for (std::size_t i = 1; i < n; ++i)
    polygon += (s.control_points[i] - s.control_points[i - 1]).norm();
  const int samples = std::max(2, static_cast<int>(std::ceil(polygon / step)) + 1);
  const double u0 = s.knots[static_cast<std::size_t>(s.degree)], u1 = s.knots[n];
  for (int i = 0; i < samples; ++i) {
    out.push_back(DeBoor(s, u0 + (u1 - u0) * i / (samples - 1)));
  }
  return out;
}

bool ExportGeoJson(const MapStore& store, const ExportOptions& options, const std::string& path,
                   ExportSummary* summary, std::string* error) {
  std::vector<SessionRecord> sessions;
  if (!SelectSessions(store, options.sessions, &sessions, error)) return false;
  const auto& geo = store.info().geo_reference;
  auto coord = [&](const Eigen::Vector3d& p) {
    if (!geo) return nlohmann::json::array({p.x(), p.y(), p.z()});
    double lat, lon, alt;
    EnuToGeodetic(*geo, p, &lat, &lon, &alt);
    return nlohmann::json::array({lon, lat, alt});
  };
  nlohmann::json features = nlohmann::json::array();
  for (const auto& s : sessions) {
    QueryResult r;
    if (!store.SessionElements(s.id, options.layers, &r, error)) return false;
    auto props = [&](const char* layer, std::int64_t id) {
      return nlohmann::json{{"layer", layer}, {"id", id}, {"session", s.name}};
    };
    if (options.with_vertices) {
      std::vector<MapVertex> v;
      if (!store.SessionVertices(s.id, &v, error)) return false;
      if (v.size() >= 2) {
        nlohmann::json line = nlohmann::json::array();
        for (const auto& x : v) line.push_back(coord(x.T_MB.translation()));
        features.push_back(
            {{"type", "Feature"},
             {"geometry", {{"type", "LineString"}, {"coordinates", line}}},
             {"properties",
              {{"layer", "trajectory"}, {"session", s.name}, {"vertices", v.size()}}}});
      }
    }
    for (const auto& c : r.curb_splines) {
      nlohmann::json line = nlohmann::json::array();
      for (const auto& p : SampleSpline(c, options.spline_step_m)) line.push_back(coord(p));
      features.push_back({{"type", "Feature"},
                          {"geometry", {{"type", "LineString"}, {"coordinates", line}}},
                          {"properties", props(layers::kCurbSplines, c.id.value)}});
    }
    for (const auto& c : r.curb_points) {
      nlohmann::json pts = nlohmann::json::array();
      for (const auto& p : c.points) pts.push_back(coord(p.cast<double>()));
      features.push_back({{"type", "Feature"},
                          {"geometry", {{"type", "MultiPoint"}, {"coordinates", pts}}},
                          {"properties", props(layers::kCurbPoints, c.id.value)}});
    }
    for (const auto& l : r.landmarks) {
      auto p = props(layers::kLandmarks, l.id.value);
      p["observations"] = l.observation_count;
      p["descriptors"] =
          l.descriptors.size() / static_cast<std::size_t>(std::max(1, l.descriptor_bytes));
      features.push_back({{"type", "Feature"},
                          {"geometry", {{"type", "Point"}, {"coordinates", coord(l.position)}}},
                          {"properties", p}});
    }
    for (const auto& g : r.generic) {
      const Eigen::Vector3d& a = g.box_min;
      const Eigen::Vector3d& b = g.box_max;
      nlohmann::json ring = nlohmann::json::array(
          {coord({a.x(), a.y(), a.z()}), coord({b.x(), a.y(), a.z()}), coord({b.x(), b.y(), a.z()}),
           coord({a.x(), b.y(), a.z()}), coord({a.x(), a.y(), a.z()})});
      auto p = nlohmann::json{
          {"layer", g.layer}, {"id", g.id.value}, {"session", s.name}, {"bytes", g.data.size()}};
      features.push_back({{"type", "Feature"},
                          {"geometry", {{"type", "Polygon"}, {"coordinates", {ring}}}},
                          {"properties", p}});
    }
  }
  nlohmann::json doc = {{"type", "FeatureCollection"}, {"features", features}};
  if (!geo) doc["mozard:crs"] = "local-enu";
  std::ofstream out(path);
  if (!out) return SetError(error, path + ": cannot write");
  out << doc.dump() << "\n";
  if (!out) return SetError(error, path + ": write failed");
  if (summary) summary->features = static_cast<std::int64_t>(features.size());
  return true;
}

bool ExportPly(const MapStore& store, const ExportOptions& options, const std::string& path,
               ExportSummary* summary, std::string* error) {
  std::vector<SessionRecord> sessions;
  if (!SelectSessions(store, options.sessions, &sessions, error)) return false;
  struct P {
    Eigen::Vector3d p;
    int r, g, b;
  };
  std::vector<P> points;
  for (const auto& s : sessions) {
    QueryResult r;
    if (!store.SessionElements(s.id, options.layers, &r, error)) return false;
    if (options.with_vertices) {
      std::vector<MapVertex> v;
      if (!store.SessionVertices(s.id, &v, error)) return false;
      for (const auto& x : v) points.push_back({x.T_MB.translation(), 255, 255, 255});
    }
    for (const auto& c : r.curb_splines) {
      for (const auto& p : SampleSpline(c, options.spline_step_m))
        points.push_back({p, 255, 64, 0});
    }
    for (const auto& c : r.curb_points) {
      for (const auto& p : c.points) points.push_back({p.cast<double>(), 255, 200, 0});
    }
    for (const auto& l : r.landmarks) points.push_back({l.position, 0, 160, 255});
    for (const auto& g : r.generic) points.push_back({0.5 * (g.box_min + g.box_max), 0, 255, 0});
  }
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (!f) return SetError(error, path + ": cannot write");
  std::fprintf(f,
               "ply\nformat ascii 1.0\ncomment MOZARD map %s\nelement vertex %zu\n"
               "property double x\nproperty double y\nproperty double z\n"
               "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
               store.info().name.c_str(), points.size());
  for (const auto& p : points) {
    std::fprintf(f, "%.4f %.4f %.4f %d %d %d\n", p.p.x(), p.p.y(), p.p.z(), p.r, p.g, p.b);
  }
  const bool ok = std::fclose(f) == 0;
  if (!ok) return SetError(error, path + ": write failed");
  if (summary) summary->features = static_cast<std::int64_t>(points.size());
  return true;
}

}  // namespace mozard::mapdb
