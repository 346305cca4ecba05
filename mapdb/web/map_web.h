#pragma once
/// \file The web view of a map (docs/api.md, "Web view"): the page and its files, and the map
/// endpoints it reads, over one map file. Served by mozardd (which adds the live pose stream)
/// and by `mozard-map view` (map only). cpp-httplib stays in the .cpp files: handlers see it only
/// as the forward-declared types below.
///
///   web::MapWebRoutes routes;
///   if (!routes.Open("city.mzmap", &error)) ...
///   for (const auto& r : routes.Routes()) server.Get(r.path, r.handler);

#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "mozard/mapdb/map_store.h"

namespace httplib {
class Server;
struct Request;
struct Response;
}  // namespace httplib

namespace mozard::mapdb::web {

/// Limits of one element or vertex request.
inline constexpr double kMaxBoxEdgeM = 2000.0;  ///< edge of the query box [m]
inline constexpr std::size_t kMaxItems = 20000;  ///< elements or vertices per answer
inline constexpr double kSplineStepM = 0.5;      ///< curb spline sampling [m]

class MapWebRoutes {
 public:
  /// `live`: the server also has the pose endpoints (mozardd); /v1/map/info says so to the page.
  explicit MapWebRoutes(bool live) : live_(live) {}

  using Handler = std::function<void(const httplib::Request&, httplib::Response&)>;
  struct Route {
    std::string path;  ///< exact path, GET only
    Handler handler;
  };

  /// Opens a read-only connection of its own (requests are served one at a time on it); it sees
  /// sessions other processes commit later. On failure `status()` says why (missing, not a map).
  bool Open(const std::string& map_path, std::string* error);
  OpenStatus status() const { return store_.status(); }
  const MapStore& store() const { return store_; }

  /// `/`, `/web/...` (the page, its script, style and the vendored Leaflet) and
  /// `/v1/map/info`, `/v1/map/layers`, `/v1/map/elements`, `/v1/map/vertices`.
  std::vector<Route> Routes();

 private:
  void GetInfo(const httplib::Request& req, httplib::Response& res);
  void GetLayers(const httplib::Request& req, httplib::Response& res);
  void GetElements(const httplib::Request& req, httplib::Response& res);
  void GetVertices(const httplib::Request& req, httplib::Response& res);

  bool live_;
  MapStore store_;
  std::mutex mutex_;  ///< one request at a time on the connection
};

/// `mozard-map view`: the page in map-only mode.
struct ViewOptions {
  std::string map;
  std::string bind = "127.0.0.1";  ///< loopback unless asked otherwise
  int port = 8760;                 ///< 0: any free port (printed)
};

/// Serves until SIGINT/SIGTERM. Returns 0 after a signal; on failure -1 with `*error`, and
/// `*status` the map's open status (kOk when the map opened and listening failed).
int ServeMapView(const ViewOptions& options, OpenStatus* status, std::string* error);

}  // namespace mozard::mapdb::web
