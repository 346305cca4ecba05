// ExtractMap: a box of a map into a new SQLite map (docs/mapdb.md, "Extracts").
#include "mozard/mapdb/extract.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <functional>
#include <limits>
#include <unordered_map>

#include "store_impl.h"

namespace mozard::mapdb {
namespace {
bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}
}  // namespace

bool ExtractBox::IsValid(std::string* error) const {
  if (!std::isfinite(min_x) || !std::isfinite(min_y) || !std::isfinite(max_x) ||
      !std::isfinite(max_y)) {
    return SetError(error, "box: the corners must be finite");
  }
  if (!(min_x <= max_x) || !(min_y <= max_y)) {
    return SetError(error, "box: needs min_x <= max_x and min_y <= max_y");
  }
  return true;
}

bool ExtractRoute::IsValid(std::string* error) const {
  if (points.size() < 2) return SetError(error, "route: needs at least 2 points");
  for (const auto& p : points) {
    if (!std::isfinite(p[0]) || !std::isfinite(p[1])) {
      return SetError(error, "route: the points must be finite");
    }
  }
  if (!(corridor_m > 0) || !std::isfinite(corridor_m)) {
    return SetError(error, "corridor: must be a positive number of metres");
  }
  return true;
}

namespace {

using internal::Box;

/// Distance from (x, y) to the segment a-b.
double PointSegment(double x, double y, const std::array<double, 2>& a,
                    const std::array<double, 2>& b) {
  const double dx = b[0] - a[0], dy = b[1] - a[1];
  const double l2 = dx * dx + dy * dy;
  double t = l2 > 0 ? ((x - a[0]) * dx + (y - a[1]) * dy) / l2 : 0.0;
  t = std::clamp(t, 0.0, 1.0);
  return std::hypot(x - (a[0] + t * dx), y - (a[1] + t * dy));
}

bool SegmentsCross(const std::array<double, 2>& p, const std::array<double, 2>& q,
                   const std::array<double, 2>& r, const std::array<double, 2>& s) {
  auto cross = [](const std::array<double, 2>& o, const std::array<double, 2>& a,
                  const std::array<double, 2>& b) {
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
  };
  const double d1 = cross(r, s, p), d2 = cross(r, s, q), d3 = cross(p, q, r), d4 = cross(p, q, s);
  return ((d1 > 0) != (d2 > 0)) && ((d3 > 0) != (d4 > 0));
}

/// Distance from a box (min_x, min_y, max_x, max_y) to the segment a-b (0 when they meet): for
/// two convex polygons apart, the nearest points include a corner of one of them.
double BoxSegment(const Box& box, const std::array<double, 2>& a, const std::array<double, 2>& b) {
  auto inside = [&](const std::array<double, 2>& p) {
    return p[0] >= box[0] && p[0] <= box[2] && p[1] >= box[1] && p[1] <= box[3];
  };
  if (inside(a) || inside(b)) return 0.0;
  const std::array<std::array<double, 2>, 4> c = {
      {{box[0], box[1]}, {box[2], box[1]}, {box[2], box[3]}, {box[0], box[3]}}};
  double d = std::numeric_limits<double>::infinity();
  for (int i = 0; i < 4; ++i) {
    if (SegmentsCross(a, b, c[static_cast<std::size_t>(i)], c[static_cast<std::size_t>((i + 1) % 4)])) {
      return 0.0;
    }
    d = std::min(d, PointSegment(c[static_cast<std::size_t>(i)][0], c[static_cast<std::size_t>(i)][1], a, b));
  }
  for (const auto& p : {a, b}) {
    const double dx = std::max({box[0] - p[0], 0.0, p[0] - box[2]});
    const double dy = std::max({box[1] - p[1], 0.0, p[1] - box[3]});
    d = std::min(d, std::hypot(dx, dy));
  }
  return d;
}

/// The region as candidate boxes for the index and exact tests of element boxes and vertices.
struct Region {
  std::vector<Box> boxes;
  std::function<bool(const Box&)> keeps_box;
  std::function<bool(double, double)> keeps_point;
};

bool Extract(const MapStore& source, const Region& region, const std::string& destination,
             ExtractSummary* summary, OpenStatus* status, std::string* error);

}  // namespace

bool ExtractMap(const MapStore& source, const ExtractBox& box, const std::string& destination,
                ExtractSummary* summary, OpenStatus* status, std::string* error) {
  *summary = ExtractSummary();
  *status = OpenStatus::kFailed;
  if (!box.IsValid(error)) return false;
  Region region;
  region.boxes = {{box.min_x, box.min_y, box.max_x, box.max_y}};
  region.keeps_box = [](const Box&) { return true; };
  region.keeps_point = [](double, double) { return true; };
  return Extract(source, region, destination, summary, status, error);
}

bool ExtractMap(const MapStore& source, const ExtractRoute& route, const std::string& destination,
                ExtractSummary* summary, OpenStatus* status, std::string* error) {
  *summary = ExtractSummary();
  *status = OpenStatus::kFailed;
  if (!route.IsValid(error)) return false;
  Region region;
  const double c = route.corridor_m;
  for (std::size_t i = 0; i + 1 < route.points.size(); ++i) {
    const auto& a = route.points[i];
    const auto& b = route.points[i + 1];
    region.boxes.push_back({std::min(a[0], b[0]) - c, std::min(a[1], b[1]) - c,
                            std::max(a[0], b[0]) + c, std::max(a[1], b[1]) + c});
  }
  region.keeps_box = [&route, c](const Box& box) {
    for (std::size_t i = 0; i + 1 < route.points.size(); ++i) {
      if (BoxSegment(box, route.points[i], route.points[i + 1]) <= c) return true;
    }
    return false;
  };
  region.keeps_point = [&route, c](double x, double y) {
    for (std::size_t i = 0; i + 1 < route.points.size(); ++i) {
      if (PointSegment(x, y, route.points[i], route.points[i + 1]) <= c) return true;
    }
    return false;
  };
  return Extract(source, region, destination, summary, status, error);
}

namespace {

bool Extract(const MapStore& source, const Region& region, const std::string& destination,
             ExtractSummary* summary, OpenStatus* status, std::string* error) {
  if (!source.is_open()) return SetError(error, "map not open");
  if (IsDatabaseUrl(destination)) {
    return SetError(error, PrintableLocation(destination) +
                               ": an extract is an SQLite map file, not a database");
  }
  MapStore::Impl* impl = source.impl();
  if (!impl->RefreshLayers(error)) {
    *status = impl->status;
    return false;
  }
  MapCreateOptions options;
  options.tile_size_m = source.info().tile_size_m;
  options.origin_x = source.info().origin_x;
  options.origin_y = source.info().origin_y;
  options.geo_reference = source.info().geo_reference;
  options.name = source.info().name + " (extract)";
  MapStore out;
  if (!out.Create(destination, options, error)) {
    *status = out.status();
    return false;
  }
  auto fail = [&](const std::string& message) {
    out.Close();
    std::error_code ec;
    for (const char* suffix : {"", "-wal", "-shm"}) {
      std::filesystem::remove(destination + suffix, ec);
    }
    if (error) *error = message;
    return false;
  };
  std::vector<SessionRecord> sessions;
  std::string why;
  if (!source.Sessions(&sessions, &why)) return fail(why);
  for (const SessionRecord& session : sessions) {
    // Candidates from the index per region box; kept when the region keeps their box; each once.
    QueryResult elements;
    std::vector<MapVertex> in_box;
    std::unordered_map<std::int64_t, bool> seen, seen_vertex;
    for (const Box& candidates : region.boxes) {
      QueryResult r;
      internal::BoxedResult boxed;
      std::vector<MapVertex> v;
      if (!impl->QueryBox(candidates, {}, {session.id.value}, nullptr, &r, &boxed, &why) ||
          !impl->VerticesInBox(candidates, {session.id.value}, &v, &why)) {
        return fail(why);
      }
      auto take = [&](auto& from, const std::vector<Box>& boxes, auto& to) {
        for (std::size_t i = 0; i < from.size(); ++i) {
          const std::int64_t id = from[i].id.value;
          if (seen.count(id) || !region.keeps_box(boxes[i])) continue;
          seen[id] = true;
          to.push_back(std::move(from[i]));
        }
      };
      take(r.curb_splines, boxed.spline_boxes, elements.curb_splines);
      take(r.curb_points, boxed.points_boxes, elements.curb_points);
      take(r.landmarks, boxed.landmark_boxes, elements.landmarks);
      take(r.generic, boxed.generic_boxes, elements.generic);
      for (auto& x : v) {
        const Eigen::Vector3d& t = x.T_MB.translation();
        if (seen_vertex.count(x.id.value) || !region.keeps_point(t.x(), t.y())) continue;
        seen_vertex[x.id.value] = true;
        in_box.push_back(std::move(x));
      }
    }
    if (elements.size() == 0 && in_box.empty()) continue;
    // The vertices: those in the box and those the elements refer to, in time order.
    std::vector<MapVertex> all;
    if (!source.SessionVertices(session.id, &all, &why)) return fail(why);
    std::unordered_map<std::int64_t, bool> wanted;
    for (const auto& v : in_box) wanted[v.id.value] = true;
    auto want = [&](VertexId id) {
      if (id.valid()) wanted[id.value] = true;
    };
    for (const auto& e : elements.curb_splines) want(e.source_vertex);
    for (const auto& e : elements.curb_points) want(e.source_vertex);
    for (const auto& e : elements.landmarks) want(e.source_vertex);
    for (const auto& e : elements.generic) want(e.source_vertex);
    std::vector<MapVertex> vertices;
    for (const auto& v : all) {
      if (wanted.count(v.id.value)) vertices.push_back(v);
    }
    SessionWriter w(&out);
    SessionRecord record = session;
    std::vector<VertexId> new_ids;
    if (!w.AddSession(record, vertices, nullptr, &new_ids, &why)) return fail(why);
    std::unordered_map<std::int64_t, VertexId> id_of;
    for (std::size_t i = 0; i < vertices.size(); ++i) id_of[vertices[i].id.value] = new_ids[i];
    auto remap = [&](auto element) {
      element.source_vertex =
          element.source_vertex.valid() ? id_of[element.source_vertex.value] : VertexId();
      return element;
    };
    for (const auto& e : elements.curb_splines) w.AddCurbSpline(remap(e));
    for (const auto& e : elements.curb_points) w.AddCurbPoints(remap(e));
    for (const auto& e : elements.landmarks) w.AddLandmark(remap(e));
    for (const auto& e : elements.generic) w.AddGeneric(remap(e));
    if (!w.Commit(&why)) return fail("session '" + session.name + "': " + why);
    summary->sessions++;
    summary->vertices += static_cast<std::int64_t>(vertices.size());
    summary->elements += static_cast<std::int64_t>(elements.size());
  }
  *status = OpenStatus::kOk;
  return true;
}

}  // namespace
}  // namespace mozard::mapdb
