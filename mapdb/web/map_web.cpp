#include "map_web.h"

#include <pthread.h>
#include <signal.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <set>
#include <thread>
#include <unordered_map>

#include <nlohmann/json.hpp>

#include "../tools/export.h"
#include "web_assets.h"

// Last, and without its DNS macros: <arpa/nameser_compat.h> (pulled in by httplib) defines T_MB.
#include <httplib.h>
#undef T_MB

namespace mozard::mapdb::web {
namespace {

using nlohmann::json;

/// The API's answer shape (docs/api.md, "Conventions"): `code`, `message` and the fields.
void Reply(httplib::Response& res, int status, const std::string& message, json fields = {}) {
  json body = fields.is_object() ? std::move(fields) : json::object();
  body["code"] = status == 200   ? "ok"
                 : status == 400 ? "bad_request"
                 : status == 404 ? "not_found"
                 : status == 503 ? "unavailable"
                                 : "internal";
  body["message"] = message;
  res.status = status;
  res.set_content(body.dump(-1, ' ', false, json::error_handler_t::replace), "application/json");
}

std::string MediaTypeOf(const std::string& path) {
  auto ends = [&](const char* ext) {
    const std::size_t n = std::strlen(ext);
    return path.size() >= n && path.compare(path.size() - n, n, ext) == 0;
  };
  if (ends(".html")) return "text/html; charset=utf-8";
  if (ends(".js")) return "text/javascript; charset=utf-8";
  if (ends(".css")) return "text/css; charset=utf-8";
  return "text/plain; charset=utf-8";
}

/// Millimetres are plenty for a picture and keep the answers short.
double Mm(double v) { return std::round(v * 1000.0) / 1000.0; }

/// An axis-aligned box of the map's xy plane.
struct Box {
  double min_x = 0, min_y = 0, max_x = 0, max_y = 0;
  bool Meets(double x0, double y0, double x1, double y1) const {
    return x0 <= max_x && x1 >= min_x && y0 <= max_y && y1 >= min_y;
  }
  bool Contains(double x, double y) const { return Meets(x, y, x, y); }
  /// The smallest disc around the box: the store's queries are discs.
  Disc Enclosing() const {
    return Disc{(min_x + max_x) / 2, (min_y + max_y) / 2,
                std::hypot(max_x - min_x, max_y - min_y) / 2 + 1e-6};
  }
};

/// Thinning for drawing: one point per `resolution` x `resolution` cell (per key, e.g. a session),
/// the first one met, which stands for (weighs) all the cell's points. Resolution 0 keeps all.
class Thinning {
 public:
  explicit Thinning(double resolution) : resolution_(resolution) {}
  bool active() const { return resolution_ > 0; }

  /// True when the point is the first of its cell; `*slot` is the cell's number.
  bool Keep(double x, double y, std::int64_t key = 0, std::size_t* slot = nullptr) {
    if (!active()) return true;
    const Cell cell{static_cast<std::int64_t>(std::floor(x / resolution_)),
                    static_cast<std::int64_t>(std::floor(y / resolution_)), key};
    const auto [it, added] = slots_.emplace(cell, weights_.size());
    if (added) weights_.push_back(0);
    ++weights_[it->second];
    if (slot) *slot = it->second;
    return added;
  }
  /// How many points the cell's kept point stands for.
  int Weight(std::size_t slot) const { return weights_[slot]; }

 private:
  struct Cell {
    std::int64_t ix, iy, key;
    bool operator==(const Cell& o) const { return ix == o.ix && iy == o.iy && key == o.key; }
  };
  struct CellHash {
    std::size_t operator()(const Cell& c) const {
      const auto u = [](std::int64_t v) { return static_cast<std::uint64_t>(v); };
      return std::hash<std::uint64_t>()(u(c.ix) * 73856093u ^ u(c.iy) * 19349663u ^ u(c.key) * 83492791u);
    }
  };
  double resolution_;
  std::unordered_map<Cell, std::size_t, CellHash> slots_;
  std::vector<int> weights_;  ///< per slot
};

/// Query parameters: only the allowed ones, numbers finite. False after answering 400.
class Params {
 public:
  Params(const httplib::Request& req, httplib::Response& res) : req_(req), res_(res) {}

  bool OnlyKnown(std::initializer_list<const char*> allowed) {
    for (const auto& [key, value] : req_.params) {
      bool known = false;
      for (const char* a : allowed) known = known || key == a;
      if (!known) return Refuse("unknown query parameter '" + key + "'");
    }
    return true;
  }

  bool Number(const char* key, double* value) {
    const std::string text = req_.has_param(key) ? req_.get_param_value(key) : "";
    char* end = nullptr;
    *value = std::strtod(text.c_str(), &end);
    if (text.empty() || end != text.c_str() + text.size() || !std::isfinite(*value)) {
      return Refuse(std::string(key) + ": required finite number (metres, map frame)" +
                    (text.empty() ? "" : ", got '" + text + "'"));
    }
    return true;
  }

  /// min_x, min_y, max_x, max_y: min < max, edges at most kMaxBoxEdgeM.
  bool ReadBox(Box* box) {
    if (!Number("min_x", &box->min_x) || !Number("min_y", &box->min_y) ||
        !Number("max_x", &box->max_x) || !Number("max_y", &box->max_y)) {
      return false;
    }
    if (!(box->min_x < box->max_x && box->min_y < box->max_y)) {
      return Refuse("the box is empty: min_x < max_x and min_y < max_y are required");
    }
    if (box->max_x - box->min_x > kMaxBoxEdgeM || box->max_y - box->min_y > kMaxBoxEdgeM) {
      return Refuse("the box is larger than " + std::to_string(static_cast<int>(kMaxBoxEdgeM)) +
                    " m on an edge: ask for a smaller box");
    }
    return true;
  }

  /// Optional `resolution` [m], in [0, 100]; 0 when absent.
  bool Resolution(double* resolution) {
    *resolution = 0;
    if (!req_.has_param("resolution")) return true;
    if (!Number("resolution", resolution)) return false;
    if (*resolution < 0 || *resolution > 100) return Refuse("resolution: must be in [0, 100] metres");
    return true;
  }

  bool Refuse(const std::string& message) {
    Reply(res_, 400, message);
    return false;
  }

 private:
  const httplib::Request& req_;
  httplib::Response& res_;
};

/// What the page draws for an element layer: the built-in kinds, and boxes for plugin layers
/// (their payloads are the plugin's; every generic element has a bounding box).
const char* KindOf(const std::string& layer) {
  if (layer == layers::kCurbSplines) return "curb_spline";
  if (layer == layers::kCurbPoints) return "curb_points";
  if (layer == layers::kLandmarks) return "landmark";
  return "generic";
}

json Xy(const Eigen::Vector3d& p) { return json::array({Mm(p.x()), Mm(p.y())}); }

json Polyline(const std::vector<Eigen::Vector3d>& points) {
  json out = json::array();
  for (const auto& p : points) out.push_back(Xy(p));
  return out;
}

/// Elements of `r` (one layer) whose bounding box meets `box`, at most kMaxItems; raw curb points
/// thinned across the answer (an element left without points is left out).
json ElementsInBox(const QueryResult& r, const Box& box, double resolution, bool* truncated) {
  Thinning thinning(resolution);
  json list = json::array();
  auto keep = [&](const double b[6]) {
    if (!box.Meets(b[0], b[1], b[3], b[4])) return false;
    if (list.size() >= kMaxItems) return *truncated = true, false;
    return true;
  };
  double b[6];
  for (const auto& s : r.curb_splines) {
    if (BoundingBox(s, b), keep(b)) {
      list.push_back({{"id", s.id.value},
                      {"session", s.session.value},
                      {"points", Polyline(SampleSpline(s, kSplineStepM))}});
    }
  }
  std::vector<std::pair<std::size_t, std::vector<std::size_t>>> slots;  // list index, per point
  for (const auto& p : r.curb_points) {
    if (BoundingBox(p, b), keep(b)) {
      json points = json::array();
      std::vector<std::size_t> point_slots;
      for (const auto& q : p.points) {
        std::size_t slot = 0;
        if (!thinning.Keep(q.x(), q.y(), 0, &slot)) continue;
        points.push_back(Xy(q.cast<double>()));
        point_slots.push_back(slot);
      }
      if (points.empty()) continue;
      slots.emplace_back(list.size(), std::move(point_slots));
      list.push_back({{"id", p.id.value}, {"session", p.session.value}, {"points", points}});
    }
  }
  // Weights are final once every point was met.
  for (const auto& [index, point_slots] : slots) {
    if (!thinning.active()) break;
    json weights = json::array();
    for (std::size_t s : point_slots) weights.push_back(thinning.Weight(s));
    list[index]["weights"] = std::move(weights);
  }
  for (const auto& l : r.landmarks) {
    if (BoundingBox(l, b), keep(b)) {
      list.push_back({{"id", l.id.value},
                      {"session", l.session.value},
                      {"position", {Mm(l.position.x()), Mm(l.position.y()), Mm(l.position.z())}},
                      {"observations", l.observation_count}});
    }
  }
  for (const auto& g : r.generic) {
    const double gb[6] = {g.box_min.x(), g.box_min.y(), g.box_min.z(),
                          g.box_max.x(), g.box_max.y(), g.box_max.z()};
    if (keep(gb)) {
      list.push_back({{"id", g.id.value},
                      {"session", g.session.value},
                      {"box_min", {Mm(gb[0]), Mm(gb[1]), Mm(gb[2])}},
                      {"box_max", {Mm(gb[3]), Mm(gb[4]), Mm(gb[5])}},
                      {"bytes", g.data.size()}});
    }
  }
  return list;
}

std::string CountMessage(std::size_t n, const char* what, bool truncated) {
  return std::to_string(n) + " " + what +
         (truncated ? " (truncated at " + std::to_string(kMaxItems) + ": ask for a smaller box)"
                    : "");
}

}  // namespace

bool MapWebRoutes::Open(const std::string& map_path, std::string* error) {
  return store_.Open(map_path, OpenMode::kReadOnly, error);
}

void MapWebRoutes::GetInfo(const httplib::Request& req, httplib::Response& res) {
  if (!Params(req, res).OnlyKnown({})) return;
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<TileKey> tiles;
  std::vector<SessionRecord> sessions;
  std::string error;
  if (!store_.Tiles(&tiles, &error) || !store_.Sessions(&sessions, &error)) {
    return Reply(res, 500, "map read failed: " + error);
  }
  const MapInfo& info = store_.info();
  json extent = nullptr;
  if (!tiles.empty()) {
    const double inf = std::numeric_limits<double>::infinity();
    double lo_x = inf, lo_y = inf, hi_x = -inf, hi_y = -inf;
    for (const TileKey& t : tiles) {
      double x0, y0, x1, y1;
      store_.TileBounds(t, &x0, &y0, &x1, &y1);
      lo_x = std::min(lo_x, x0), lo_y = std::min(lo_y, y0);
      hi_x = std::max(hi_x, x1), hi_y = std::max(hi_y, y1);
    }
    extent = {{"min", {lo_x, lo_y}}, {"max", {hi_x, hi_y}}};
  }
  json session_list = json::array();
  for (const auto& s : sessions) {
    session_list.push_back({{"id", s.id.value}, {"name", s.name}, {"date", s.date},
                            {"vertices", s.vertex_count}, {"elements", s.element_count}});
  }
  json geo = nullptr;
  if (info.geo_reference) {
    geo = {{"latitude_deg", info.geo_reference->latitude_deg},
           {"longitude_deg", info.geo_reference->longitude_deg},
           {"altitude_m", info.geo_reference->altitude_m}};
  }
  Reply(res, 200, "map '" + info.name + "', " + std::to_string(sessions.size()) + " sessions",
        json{{"live", live_},
             {"name", info.name},
             {"created", info.created},
             {"schema_version", info.schema_version},
             {"tile_size_m", info.tile_size_m},
             {"geo_reference", geo},
             {"extent", extent},
             {"sessions", session_list},
             {"limits", {{"max_box_edge_m", kMaxBoxEdgeM}, {"max_items", kMaxItems}}}});
}

void MapWebRoutes::GetLayers(const httplib::Request& req, httplib::Response& res) {
  if (!Params(req, res).OnlyKnown({})) return;
  std::vector<std::string> names;
  std::string error;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!store_.Layers(&names, &error)) return Reply(res, 500, "map read failed: " + error);
  }
  json list = json::array();
  for (const auto& n : names) list.push_back({{"name", n}, {"kind", KindOf(n)}});
  Reply(res, 200, std::to_string(names.size()) + " layers", json{{"layers", list}});
}

void MapWebRoutes::GetElements(const httplib::Request& req, httplib::Response& res) {
  Params params(req, res);
  Box box;
  double resolution = 0;
  if (!params.OnlyKnown({"layer", "min_x", "min_y", "max_x", "max_y", "resolution"})) return;
  const std::string layer = req.has_param("layer") ? req.get_param_value("layer") : "";
  if (layer.empty()) return (void)params.Refuse("layer: required (one of GET /v1/map/layers)");
  if (!params.ReadBox(&box) || !params.Resolution(&resolution)) return;
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<std::string> names;
  std::string error;
  if (!store_.Layers(&names, &error)) return Reply(res, 500, "map read failed: " + error);
  if (std::find(names.begin(), names.end(), layer) == names.end()) {
    std::string known;
    for (const auto& n : names) known += (known.empty() ? "" : ", ") + n;
    return Reply(res, 404, "no layer '" + layer + "' in the map (layers: " + known + ")");
  }
  ElementQuery query;
  query.disc = box.Enclosing();
  query.layers = {layer};
  QueryResult result;
  if (!store_.Query(query, &result, &error)) return Reply(res, 500, "map query failed: " + error);
  bool truncated = false;
  json list = ElementsInBox(result, box, resolution, &truncated);
  const std::size_t n = list.size();
  Reply(res, 200, CountMessage(n, "elements", truncated),
        json{{"layer", layer}, {"kind", KindOf(layer)}, {"truncated", truncated},
             {"elements", std::move(list)}});
}

void MapWebRoutes::GetVertices(const httplib::Request& req, httplib::Response& res) {
  Params params(req, res);
  Box box;
  double resolution = 0;
  if (!params.OnlyKnown({"min_x", "min_y", "max_x", "max_y", "resolution"}) ||
      !params.ReadBox(&box) || !params.Resolution(&resolution)) {
    return;
  }
  Thinning thinning(resolution);
  std::vector<MapVertex> vertices;
  std::string error;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!store_.VerticesInDisc(box.Enclosing(), {}, &vertices, &error)) {
      return Reply(res, 500, "map query failed: " + error);
    }
  }
  json list = json::array();
  bool truncated = false;
  for (const auto& v : vertices) {
    const Eigen::Vector3d& t = v.T_MB.translation();
    if (!box.Contains(t.x(), t.y()) || !thinning.Keep(t.x(), t.y(), v.session.value)) continue;
    if (list.size() >= kMaxItems) {
      truncated = true;
      break;
    }
    list.push_back({{"session", v.session.value}, {"stamp_ns", v.stamp.ns}, {"position", Xy(t)},
                    {"yaw_rad", std::round(v.T_MB.yaw() * 1e4) / 1e4}});
  }
  const std::size_t n = list.size();
  Reply(res, 200, CountMessage(n, "vertices", truncated),
        json{{"truncated", truncated}, {"vertices", std::move(list)}});
}

std::vector<MapWebRoutes::Route> MapWebRoutes::Routes() {
  using R = const httplib::Request&;
  using S = httplib::Response&;
  std::vector<Route> routes;
  for (const Asset& asset : Assets()) {
    const std::string path = asset.path;
    const std::string type = MediaTypeOf(path);
    Handler serve = [asset, type, path](R, S res) {
      res.status = 200;
      res.set_content(reinterpret_cast<const char*>(asset.data), asset.size, type);
      // The vendored library's path carries its version; the page's own files may change.
      res.set_header("Cache-Control", path.find("/vendor/") != std::string::npos
                                          ? "public, max-age=86400"
                                          : "no-cache");
      if (type.rfind("text/html", 0) == 0) {
        res.set_header("Content-Security-Policy",
                       "default-src 'self'; img-src 'self' data:");
      }
    };
    routes.push_back({path, serve});
    if (path == "/web/index.html") routes.push_back({"/", serve});
  }
  routes.push_back({"/v1/map/info", [this](R q, S s) { GetInfo(q, s); }});
  routes.push_back({"/v1/map/layers", [this](R q, S s) { GetLayers(q, s); }});
  routes.push_back({"/v1/map/elements", [this](R q, S s) { GetElements(q, s); }});
  routes.push_back({"/v1/map/vertices", [this](R q, S s) { GetVertices(q, s); }});
  return routes;
}

int ServeMapView(const ViewOptions& options, OpenStatus* status, std::string* error) {
  // Signals are taken by one thread with sigwait: block them before any thread starts.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  MapWebRoutes routes(/*live=*/false);
  if (!routes.Open(options.map, error)) {
    *status = routes.status();
    return -1;
  }
  *status = OpenStatus::kOk;
  httplib::Server http;
  for (auto& r : routes.Routes()) http.Get(r.path, r.handler);
  http.set_error_handler(httplib::Server::HandlerWithResponse(
      [](const httplib::Request& req, httplib::Response& res) {
        if (!res.body.empty()) return httplib::Server::HandlerResponse::Unhandled;
        Reply(res, res.status,
              res.status == 404 ? "no such endpoint: " + req.method + " " + req.path +
                                      " (mozard-map view serves the map only; the live pose is "
                                      "mozardd's)"
                                : "request refused");
        return httplib::Server::HandlerResponse::Handled;
      }));
  // A browser keeps up to 6 connections open, each holding a thread while it is kept alive.
  http.new_task_queue = [] { return new httplib::ThreadPool(16); };

  errno = 0;
  const int port = options.port == 0 ? http.bind_to_any_port(options.bind)
                                     : (http.bind_to_port(options.bind, options.port) ? options.port : -1);
  if (port < 0) {
    const int why = errno;
    *error = "cannot listen on " + options.bind + ":" + std::to_string(options.port) + ": " +
             (why == EADDRINUSE ? std::string("the port is in use (choose another with --port, "
                                              "or --port 0 for any free port)")
              : why != 0        ? std::string(std::strerror(why))
                                : std::string("not an address of this machine"));
    return -1;
  }
  std::printf("mozard-map view: %s on http://%s:%d/ (Ctrl-C stops)\n",
              PrintableLocation(options.map).c_str(),
              options.bind.c_str(), port);
  std::fflush(stdout);
  std::atomic<bool> listening_done{false};
  std::thread signal_thread([&] {
    int sig = 0;
    while (sigwait(&signals, &sig) != 0) {
    }
    if (listening_done) return;
    // stop() does nothing before the accept loop runs: wait for it (at most 10 s).
    for (int i = 0; i < 1000 && !http.is_running(); ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    http.stop();
  });
  http.listen_after_bind();
  // The accept loop ended without a signal (a socket error): wake the signal thread.
  listening_done = true;
  pthread_kill(signal_thread.native_handle(), SIGTERM);
  signal_thread.join();
  return 0;
}

}  // namespace mozard::mapdb::web
