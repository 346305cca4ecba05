#include "http_api.h"

#include <thread>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <set>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "map_web.h"
#include "wire.h"

// Last: it includes httplib (without its DNS macros: <arpa/nameser_compat.h> defines T_MB).
#include "limited_server.h"

namespace mozard::daemon {
namespace {

using nlohmann::json;

const char* CodeOf(int status) {
  switch (status) {
    case 200: return "ok";
    case 202: return "accepted";
    case 400: return "bad_request";
    case 401: return "unauthorized";
    case 403: return "forbidden";
    case 404: return "not_found";
    case 405: return "method_not_allowed";
    case 408: return "request_timeout";
    case 409: return "conflict";
    case 411: return "length_required";
    case 413: return "payload_too_large";
    case 414: return "uri_too_long";
    case 415: return "unsupported_media_type";
    case 422: return "unprocessable";
    case 429: return "too_many_requests";
    case 431: return "header_too_large";
    case 503: return "unavailable";
    default: return status >= 500 ? "internal" : (status >= 400 ? "bad_request" : "ok");
  }
}

void Reply(httplib::Response& res, int status, const std::string& message, json extra = {}) {
  json body = extra.is_object() ? std::move(extra) : json::object();
  body["code"] = CodeOf(status);
  body["message"] = message;
  res.status = status;
  // error_handler_t::replace: a message never contains invalid UTF-8 in the output
  res.set_content(body.dump(-1, ' ', false, json::error_handler_t::replace), "application/json");
}

void Reply(httplib::Response& res, const Outcome& outcome, json extra = {}) {
  Reply(res, outcome.status, outcome.message, std::move(extra));
}

/// The media type without parameters, lower case.
std::string MediaType(const httplib::Request& req) {
  std::string t = req.get_header_value("Content-Type");
  t = t.substr(0, t.find(';'));
  while (!t.empty() && t.back() == ' ') t.pop_back();
  for (char& c : t) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return t;
}

/// Constant-time comparison (the token must not leak through timing).
bool SameSecret(const std::string& a, const std::string& b) {
  unsigned char diff = a.size() == b.size() ? 0 : 1;
  for (size_t i = 0; i < a.size(); ++i) {
    diff |= static_cast<unsigned char>(a[i] ^ (i < b.size() ? b[i] : 0));
  }
  return diff == 0;
}

bool ParseDouble(const std::string& text, double* value) {
  if (text.empty()) return false;
  char* end = nullptr;
  *value = std::strtod(text.c_str(), &end);
  return end == text.c_str() + text.size() && std::isfinite(*value);
}

ConnectionLimits LimitsOf(const DaemonOptions& o) {
  ConnectionLimits l;
  l.threads = o.http_threads;
  l.max_connections = o.max_connections;
  l.max_connections_per_client = o.max_connections_per_client;
  l.max_header_bytes = o.max_header_bytes;
  l.request_timeout_ms = o.request_timeout_ms;
  l.idle_timeout_ms = o.idle_timeout_ms;
  l.write_timeout_ms = 10000;
  return l;
}

}  // namespace

struct ApiServer::Impl {
  Impl(LocalizationService* s, std::string t)
      : service(s), token(std::move(t)), http(LimitsOf(s->config().daemon)) {}

  LocalizationService* service;
  std::string token;
  LimitedServer http;  ///< httplib with the connection limits (docs/api.md, "Limits")
  std::atomic<bool> stopping{false};
  std::atomic<int> streams{0};
  std::set<std::string> routes;
  mapdb::web::MapWebRoutes web{/*live=*/true};  ///< the page and its map endpoints
  std::chrono::steady_clock::time_point started = std::chrono::steady_clock::now();

  using Fn = std::function<void(const httplib::Request&, httplib::Response&)>;

  /// Wraps a handler: timing for /metrics and a JSON 500 for anything unexpected.
  Fn Timed(const std::string& route, Fn fn) {
    routes.insert(route);
    return [this, route, fn](const httplib::Request& req, httplib::Response& res) {
      const auto t0 = std::chrono::steady_clock::now();
      fn(req, res);
      const auto ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0);
      service->metrics().RecordLatency(route, ms.count());
    };
  }

  /// Write endpoints: a bearer token. False after answering 401/403.
  bool Authorized(const httplib::Request& req, httplib::Response& res) {
    if (token.empty()) {
      Reply(res, 403, "write endpoints are disabled: no token configured (set daemon.token or "
                      "the environment variable MOZARD_TOKEN)");
      return false;
    }
    const std::string auth = req.get_header_value("Authorization");
    const std::string prefix = "Bearer ";
    if (auth.compare(0, prefix.size(), prefix) != 0 ||
        !SameSecret(auth.substr(prefix.size()), token)) {
      res.set_header("WWW-Authenticate", "Bearer");
      Reply(res, 401, auth.empty() ? "missing 'Authorization: Bearer <token>' header"
                                   : "wrong bearer token");
      return false;
    }
    return true;
  }

  /// Only the listed query parameters are allowed.
  bool KnownParams(const httplib::Request& req, httplib::Response& res,
                   std::initializer_list<const char*> allowed) {
    for (const auto& [key, value] : req.params) {
      bool ok = false;
      for (const char* a : allowed) ok = ok || key == a;
      if (!ok) {
        Reply(res, 400, "unknown query parameter '" + key + "'");
        return false;
      }
    }
    return true;
  }

  /// A JSON body: media type, size, syntax. False after answering.
  bool JsonBody(const httplib::Request& req, httplib::Response& res, json* object) {
    if (MediaType(req) != "application/json") {
      Reply(res, 415, "Content-Type must be application/json");
      return false;
    }
    if (static_cast<std::int64_t>(req.body.size()) > service->config().daemon.max_json_bytes) {
      Reply(res, 413, "JSON body of " + std::to_string(req.body.size()) + " bytes exceeds " +
                          std::to_string(service->config().daemon.max_json_bytes));
      return false;
    }
    std::string error;
    if (!ParseObject(req.body, object, &error)) {
      Reply(res, 400, error);
      return false;
    }
    return true;
  }

  bool StampParam(const httplib::Request& req, httplib::Response& res, Stamp* stamp) {
    std::string error;
    if (!req.has_param("stamp_ns")) {
      Reply(res, 400, "stamp_ns: required query parameter missing");
      return false;
    }
    if (!ParseStampText(req.get_param_value("stamp_ns"), "stamp_ns", stamp, &error)) {
      Reply(res, 400, error);
      return false;
    }
    return true;
  }

  void Ingest(const std::string& stream, httplib::Response& res, server::SensorData data) {
    const Outcome out = service->Ingest(std::move(data));
    const Outcome reply = out.ok() ? Outcome{202, out.message} : out;
    service->metrics().RecordIngest(stream, reply.status);  // the status the client gets
    Reply(res, reply);
  }

  void IngestRejected(const std::string& stream, const httplib::Response& res) {
    service->metrics().RecordIngest(stream, res.status);
  }

  // ---- handlers ----------------------------------------------------------------------------------

  void PostOdometry(const httplib::Request& req, httplib::Response& res) {
    json body;
    WheelOdometry m;
    std::string error;
    if (!Authorized(req, res) || !KnownParams(req, res, {}) || !JsonBody(req, res, &body)) {
      return IngestRejected("odometry", res);
    }
    if (!DecodeOdometry(body, &m, &error)) return Reply(res, 400, error), IngestRejected("odometry", res);
    Ingest("odometry", res, server::SensorData::From(m));
  }

  void PostGnss(const httplib::Request& req, httplib::Response& res) {
    json body;
    GnssFix m;
    std::string error;
    if (!Authorized(req, res) || !KnownParams(req, res, {}) || !JsonBody(req, res, &body)) {
      return IngestRejected("gnss", res);
    }
    if (!DecodeGnss(body, &m, &error)) return Reply(res, 400, error), IngestRejected("gnss", res);
    Ingest("gnss", res, server::SensorData::From(m));
  }

  void PostCurbs(const httplib::Request& req, httplib::Response& res) {
    if (!Authorized(req, res)) return IngestRejected("curbs", res);
    CurbObservation m;
    std::string error;
    const std::string type = MediaType(req);
    if (type == "application/json") {
      json body;
      if (!KnownParams(req, res, {}) || !JsonBody(req, res, &body)) return IngestRejected("curbs", res);
      if (!DecodeCurbsJson(body, &m, &error)) return Reply(res, 400, error), IngestRejected("curbs", res);
    } else if (type == kOctetStream) {
      if (!KnownParams(req, res, {"stamp_ns"}) || !StampParam(req, res, &m.stamp)) {
        return IngestRejected("curbs", res);
      }
      if (!DecodeCurbsBinary(req.body, &m, &error)) return Reply(res, 400, error), IngestRejected("curbs", res);
    } else {
      Reply(res, 415, "Content-Type must be application/json or application/octet-stream");
      return IngestRejected("curbs", res);
    }
    Ingest("curbs", res, server::SensorData::From(std::move(m)));
  }

  void PostLidar(const httplib::Request& req, httplib::Response& res) {
    LidarScan m;
    std::string error;
    if (!Authorized(req, res) || !KnownParams(req, res, {"stamp_ns"})) return IngestRejected("lidar", res);
    if (MediaType(req) != kOctetStream) {
      Reply(res, 415, "Content-Type must be application/octet-stream");
      return IngestRejected("lidar", res);
    }
    if (!StampParam(req, res, &m.stamp)) return IngestRejected("lidar", res);
    if (!DecodeLidarBinary(req.body, &m, &error)) return Reply(res, 400, error), IngestRejected("lidar", res);
    Ingest("lidar", res, server::SensorData::From(std::move(m)));
  }

  void PostCamera(const httplib::Request& req, httplib::Response& res) {
    CameraFrame m;
    std::string error;
    if (!Authorized(req, res) || !KnownParams(req, res, {"stamp_ns", "camera", "width", "height"}) ||
        !StampParam(req, res, &m.stamp)) {
      return IngestRejected("camera", res);
    }
    m.camera = req.get_param_value("camera");
    if (m.camera.empty()) {
      Reply(res, 400, "camera: required query parameter missing");
      return IngestRejected("camera", res);
    }
    const SensorRig& rig = service->config().rig;
    if (!rig.FindCamera(m.camera)) {
      Reply(res, 422, "camera '" + m.camera + "' is not in the sensor rig (daemon.rig)");
      return IngestRejected("camera", res);
    }
    const std::string type = MediaType(req);
    if (type == kKeypointsType) {
      if (req.has_param("width") || req.has_param("height")) {
        Reply(res, 400, "width/height are only for image bodies");
        return IngestRejected("camera", res);
      }
      if (!DecodeKeypoints(req.body, &m, &error)) return Reply(res, 400, error), IngestRejected("camera", res);
    } else if (type == kOctetStream) {
      double w = 0, h = 0;
      if (!ParseDouble(req.get_param_value("width"), &w) ||
          !ParseDouble(req.get_param_value("height"), &h) || w != std::floor(w) || h != std::floor(h)) {
        Reply(res, 400, "width, height: required integer query parameters for a grey image");
        return IngestRejected("camera", res);
      }
      if (!DecodeGrayImage(req.body, static_cast<int>(w), static_cast<int>(h), &m, &error)) {
        return Reply(res, 400, error), IngestRejected("camera", res);
      }
    } else {
      Reply(res, 415, std::string("Content-Type must be ") + kKeypointsType + " (keypoints) or " +
                          kOctetStream + " (grey image)");
      return IngestRejected("camera", res);
    }
    Ingest("camera", res, server::SensorData::From(std::move(m)));
  }

  void PostInitialize(const httplib::Request& req, httplib::Response& res) {
    json body;
    InitializeRequest request;
    std::string error;
    if (!Authorized(req, res) || !KnownParams(req, res, {}) || !JsonBody(req, res, &body)) return;
    if (!DecodeInitialize(body, &request, &error)) return Reply(res, 400, error);
    const Outcome out = request.from_pose ? service->InitializeFromPose(request.stamp, request.T_MB)
                                          : service->InitializeFromGnss(request.gnss);
    Reply(res, out.ok() ? Outcome{202, out.message} : out);
  }

  void PostFlush(const httplib::Request& req, httplib::Response& res) {
    if (!Authorized(req, res) || !KnownParams(req, res, {})) return;
    std::int64_t frames = 0;
    const Outcome out = service->Flush(&frames);
    Reply(res, out, json{{"frames", frames}});
  }

  void PostReload(const httplib::Request& req, httplib::Response& res) {
    if (!Authorized(req, res) || !KnownParams(req, res, {})) return;
    Reply(res, service->Reload());
  }

  static json PoseBody(const PoseSnapshot& snap) {
    json out{{"sequence", snap.sequence}, {"state", server::ToString(snap.state)}};
    if (snap.sequence > 0) {
      out["report"] = EncodeFrameReport(snap.report);
    } else {
      out["report"] = nullptr;
    }
    return out;
  }

  void GetPose(const httplib::Request& req, httplib::Response& res) {
    if (!KnownParams(req, res, {})) return;
    const PoseSnapshot snap = service->Latest();
    const bool has_pose = snap.sequence > 0 && snap.report.has_pose;
    Reply(res, 200, has_pose ? "pose at " + ToString(snap.report.stamp)
                             : std::string("no pose yet (") + server::ToString(snap.state) + ")",
          PoseBody(snap));
  }

  void GetPoseStream(const httplib::Request& req, httplib::Response& res) {
    if (!KnownParams(req, res, {"after"})) return;
    double after = 0;
    if (req.has_param("after") && (!ParseDouble(req.get_param_value("after"), &after) || after < 0)) {
      return Reply(res, 400, "after: must be a non-negative sequence number");
    }
    if (streams.fetch_add(1) >= service->config().daemon.max_streams) {
      streams.fetch_sub(1);
      return Reply(res, 503, "too many pose streams (daemon.max_streams = " +
                                 std::to_string(service->config().daemon.max_streams) + ")");
    }
    auto sequence = std::make_shared<std::int64_t>(
        req.has_param("after") ? static_cast<std::int64_t>(after) : service->Latest().sequence);
    res.set_header("Cache-Control", "no-cache");
    res.set_chunked_content_provider(
        "text/event-stream",
        [this, sequence](size_t, httplib::DataSink& sink) {
          if (stopping || service->stopping()) {
            sink.done();
            return true;
          }
          std::string chunk;
          for (const auto& [seq, report] : service->ReportsAfter(*sequence, 1000)) {
            chunk += "id: " + std::to_string(seq) + "\nevent: pose\ndata: " +
                     EncodeFrameReport(report).dump(-1, ' ', false, json::error_handler_t::replace) +
                     "\n\n";
            *sequence = seq;
          }
          if (chunk.empty()) chunk = ": keep-alive\n\n";
          return sink.write(chunk.data(), chunk.size());
        },
        [this](bool) { streams.fetch_sub(1); });
  }

  void GetTrajectory(const httplib::Request& req, httplib::Response& res) {
    if (!KnownParams(req, res, {"format"})) return;
    const std::string format = req.has_param("format") ? req.get_param_value("format") : "json";
    const auto poses = service->Trajectory();
    if (format == "tum") {
      std::ostringstream out;
      out.precision(9);
      out << std::fixed;
      for (const auto& p : poses) {
        const auto& t = p.T_MB.translation();
        const auto& q = p.T_MB.rotation();
        out << p.stamp.ns / 1000000000 << '.';
        char frac[16];
        std::snprintf(frac, sizeof(frac), "%09lld", static_cast<long long>(p.stamp.ns % 1000000000));
        out << frac << ' ' << t.x() << ' ' << t.y() << ' ' << t.z() << ' ' << q.x() << ' '
            << q.y() << ' ' << q.z() << ' ' << q.w() << '\n';
      }
      res.status = 200;
      res.set_content(out.str(), "text/plain");
      return;
    }
    if (format != "json") return Reply(res, 400, "format: 'json' or 'tum'");
    json list = json::array();
    for (const auto& p : poses) {
      const auto& t = p.T_MB.translation();
      const auto& q = p.T_MB.rotation();
      list.push_back({{"stamp_ns", p.stamp.ns},
                      {"position", {t.x(), t.y(), t.z()}},
                      {"orientation", {q.x(), q.y(), q.z(), q.w()}}});
    }
    Reply(res, 200, std::to_string(poses.size()) + " poses", json{{"poses", std::move(list)}});
  }

  void GetStatus(const httplib::Request& req, httplib::Response& res) {
    if (!KnownParams(req, res, {})) return;
    const server::LocalizerSummary s = service->summary();
    const auto cache = service->tile_cache_stats();
    const DaemonOptions& o = service->config().daemon;
    json body{{"state", server::ToString(service->Latest().state)},
              {"plugins", service->plugin_names()},
              {"consumes", service->consumed_streams()},
              {"frames", s.frames},
              {"localized_frames", s.localized_frames},
              {"odometry_samples", s.odometry_samples},
              {"frames_by_state", s.frames_by_state},
              {"accepted_by_plugin", s.accepted_by_plugin},
              {"rejected_by_plugin", s.rejected_by_plugin},
              {"reinitializations", s.reinitializations},
              {"collator", {{"pushed", s.collator.pushed}, {"released", s.collator.released},
                            {"late", s.collator.late}, {"duplicate", s.collator.duplicate}}},
              {"queue_depth", service->queue_depth()},
              {"limits", {{"max_body_bytes", o.max_body_bytes},
                          {"max_json_bytes", o.max_json_bytes},
                          {"max_header_bytes", o.max_header_bytes},
                          {"request_timeout_ms", o.request_timeout_ms},
                          {"idle_timeout_ms", o.idle_timeout_ms},
                          {"max_connections", o.max_connections},
                          {"max_connections_per_client", o.max_connections_per_client},
                          {"max_streams", o.max_streams},
                          {"http_threads", o.http_threads}}},
              {"tile_cache", {{"hits", cache.hits}, {"misses", cache.misses},
                              {"tiles", cache.tiles}, {"bytes", cache.bytes}}},
              {"summary", s.BriefReport()}};
    Reply(res, 200, s.BriefReport(), std::move(body));
  }

  /// ?x=&y=&radius= (metres, radius in (0, 1000]).
  bool DiscParams(const httplib::Request& req, httplib::Response& res, Disc* disc) {
    if (!KnownParams(req, res, {"x", "y", "radius"})) return false;
    for (const char* key : {"x", "y", "radius"}) {
      double v = 0;
      if (!req.has_param(key) || !ParseDouble(req.get_param_value(key), &v)) {
        Reply(res, 400, std::string(key) + ": required finite number (metres, map frame)");
        return false;
      }
      (key[0] == 'x' ? disc->x : key[0] == 'y' ? disc->y : disc->radius) = v;
    }
    if (!(disc->radius > 0 && disc->radius <= 1000)) {
      Reply(res, 400, "radius: must be in (0, 1000] metres");
      return false;
    }
    return true;
  }

  void GetMapCurbs(const httplib::Request& req, httplib::Response& res) {
    Disc disc;
    if (!DiscParams(req, res, &disc)) return;
    mapdb::ElementQuery q;
    q.disc = disc;
    q.layers = {layers::kCurbSplines, layers::kCurbPoints};
    mapdb::QueryResult r;
    std::string error;
    if (!service->map().Query(q, &r, &error)) return Reply(res, 500, "map query failed: " + error);
    json splines = json::array(), points = json::array();
    for (const auto& s : r.curb_splines) {
      json cps = json::array();
      for (const auto& c : s.control_points) cps.push_back({c.x(), c.y(), c.z()});
      splines.push_back({{"id", s.id.value}, {"session", s.session.value}, {"degree", s.degree},
                         {"knots", s.knots}, {"control_points", std::move(cps)}});
    }
    for (const auto& p : r.curb_points) {
      json pts = json::array();
      for (const auto& c : p.points) pts.push_back({c.x(), c.y(), c.z()});
      points.push_back({{"id", p.id.value}, {"session", p.session.value}, {"points", std::move(pts)}});
    }
    Reply(res, 200,
          std::to_string(r.curb_splines.size()) + " splines, " +
              std::to_string(r.curb_points.size()) + " point sets",
          json{{"curb_splines", std::move(splines)}, {"curb_points", std::move(points)}});
  }

  void GetMapLandmarks(const httplib::Request& req, httplib::Response& res) {
    Disc disc;
    if (!DiscParams(req, res, &disc)) return;
    mapdb::ElementQuery q;
    q.disc = disc;
    q.layers = {layers::kLandmarks};
    mapdb::QueryResult r;
    std::string error;
    if (!service->map().Query(q, &r, &error)) return Reply(res, 500, "map query failed: " + error);
    json list = json::array();
    for (const auto& l : r.landmarks) {
      list.push_back({{"id", l.id.value},
                      {"session", l.session.value},
                      {"position", {l.position.x(), l.position.y(), l.position.z()}},
                      {"observations", l.observation_count},
                      {"descriptors", static_cast<int>(l.descriptor_bytes > 0
                                                           ? l.descriptors.size() / l.descriptor_bytes
                                                           : 0)}});
    }
    Reply(res, 200, std::to_string(r.landmarks.size()) + " landmarks",
          json{{"landmarks", std::move(list)}});
  }

  void GetMapSessions(const httplib::Request& req, httplib::Response& res) {
    if (!KnownParams(req, res, {})) return;
    std::vector<mapdb::SessionRecord> sessions;
    std::string error;
    if (!service->MapSessions(&sessions, &error)) return Reply(res, 500, "map read failed: " + error);
    json list = json::array();
    for (const auto& s : sessions) {
      list.push_back({{"id", s.id.value}, {"name", s.name}, {"date", s.date},
                      {"conditions", s.conditions}, {"added", s.added},
                      {"vertices", s.vertex_count}, {"elements", s.element_count}});
    }
    Reply(res, 200, std::to_string(sessions.size()) + " sessions", json{{"sessions", std::move(list)}});
  }

  void GetMapStats(const httplib::Request& req, httplib::Response& res) {
    if (!KnownParams(req, res, {})) return;
    mapdb::MapStats stats;
    std::string error;
    if (!service->MapStatistics(&stats, &error)) return Reply(res, 500, "map read failed: " + error);
    json layers_json = json::array();
    for (const auto& l : stats.layers) {
      layers_json.push_back({{"layer", l.layer}, {"elements", l.elements}, {"bytes", l.bytes}});
    }
    Reply(res, 200, "map statistics",
          json{{"name", stats.info.name},
               {"schema_version", stats.info.schema_version},
               {"sessions", stats.sessions.size()},
               {"vertices", stats.vertices},
               {"tiles", stats.tiles},
               {"trajectory_km", stats.trajectory_km},
               {"road_km", stats.road_km},
               {"file_bytes", stats.file_bytes},
               {"layers", std::move(layers_json)}});
  }

  // The re-mapping list so far: tiles whose occupancy the localized scans contradict.
  void GetStaleTiles(const httplib::Request& req, httplib::Response& res) {
    if (!KnownParams(req, res, {})) return;
    std::string list;
    std::size_t stale = 0, observed = 0;
    if (!service->StaleTiles(&list, &stale, &observed)) {
      return Reply(res, 404,
                   service->has_occupancy()
                       ? "stale tiles are off (daemon.stale_tiles: false)"
                       : "the map has no occupancy layer (mozard-map add-session MAP SESSION --plugins occupancy)");
    }
    json body = json::parse(list, nullptr, false);
    if (body.is_discarded()) return Reply(res, 500, "stale tile list: not JSON");
    Reply(res, 200, std::to_string(stale) + " of " + std::to_string(observed) + " observed tiles stale",
          std::move(body));
  }

  void GetMetrics(const httplib::Request& req, httplib::Response& res) {
    if (!KnownParams(req, res, {})) return;
    Metrics::Sampled s;
    s.queue_depth = service->queue_depth();
    s.queue_capacity = static_cast<size_t>(service->config().daemon.ingest_queue);
    s.state = static_cast<int>(service->Latest().state);
    const auto cache = service->tile_cache_stats();
    s.tile_hits = cache.hits, s.tile_misses = cache.misses, s.tile_prefetched = cache.prefetched;
    s.tile_evicted = cache.evicted, s.tiles = cache.tiles, s.tile_bytes = cache.bytes;
    const auto summary = service->summary();
    s.collator_late = summary.collator.late, s.collator_duplicate = summary.collator.duplicate;
    s.resident_bytes = ResidentBytes();
    std::string unused;
    s.has_stale_tiles = service->StaleTiles(&unused, &s.stale_tiles, &s.observed_tiles);
    s.uptime_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
    res.status = 200;
    res.set_content(service->metrics().Render(s), "text/plain; version=0.0.4");
  }

  void Install() {
    using R = const httplib::Request&;
    using S = httplib::Response&;
    http.Get("/healthz", Timed("/healthz", [](R, S res) { Reply(res, 200, "alive"); }));
    http.Get("/readyz", Timed("/readyz", [this](R, S res) {
      if (service->ready()) return Reply(res, 200, "ready");
      Reply(res, 503, service->stopping() ? "shutting down" : "not ready");
    }));
    http.Get("/metrics", Timed("/metrics", [this](R q, S s) { GetMetrics(q, s); }));
    http.Get("/v1/pose", Timed("/v1/pose", [this](R q, S s) { GetPose(q, s); }));
    http.Get("/v1/pose/stream", Timed("/v1/pose/stream", [this](R q, S s) { GetPoseStream(q, s); }));
    http.Get("/v1/trajectory", Timed("/v1/trajectory", [this](R q, S s) { GetTrajectory(q, s); }));
    http.Get("/v1/status", Timed("/v1/status", [this](R q, S s) { GetStatus(q, s); }));
    http.Get("/v1/map/curbs", Timed("/v1/map/curbs", [this](R q, S s) { GetMapCurbs(q, s); }));
    http.Get("/v1/map/landmarks",
             Timed("/v1/map/landmarks", [this](R q, S s) { GetMapLandmarks(q, s); }));
    http.Get("/v1/map/sessions", Timed("/v1/map/sessions", [this](R q, S s) { GetMapSessions(q, s); }));
    http.Get("/v1/map/stats", Timed("/v1/map/stats", [this](R q, S s) { GetMapStats(q, s); }));
    http.Get("/v1/map/stale_tiles", Timed("/v1/map/stale_tiles", [this](R q, S s) { GetStaleTiles(q, s); }));
    http.Post("/v1/ingest/odometry",
              Timed("/v1/ingest/odometry", [this](R q, S s) { PostOdometry(q, s); }));
    http.Post("/v1/ingest/gnss", Timed("/v1/ingest/gnss", [this](R q, S s) { PostGnss(q, s); }));
    http.Post("/v1/ingest/curbs", Timed("/v1/ingest/curbs", [this](R q, S s) { PostCurbs(q, s); }));
    http.Post("/v1/ingest/lidar", Timed("/v1/ingest/lidar", [this](R q, S s) { PostLidar(q, s); }));
    http.Post("/v1/ingest/camera", Timed("/v1/ingest/camera", [this](R q, S s) { PostCamera(q, s); }));
    http.Post("/v1/initialize", Timed("/v1/initialize", [this](R q, S s) { PostInitialize(q, s); }));
    http.Post("/v1/flush", Timed("/v1/flush", [this](R q, S s) { PostFlush(q, s); }));
    http.Post("/v1/reload", Timed("/v1/reload", [this](R q, S s) { PostReload(q, s); }));
    // The web view (docs/api.md, "Web view"): the page at /, its files, and the map endpoints it
    // reads, on a read-only connection of its own (the tile cache stays the localizer's).
    std::string web_error;
    if (web.Open(service->config().daemon.map, &web_error)) {
      for (const auto& r : web.Routes()) http.Get(r.path, Timed(r.path, r.handler));
    } else {
      spdlog::error("web view disabled: {}", web_error);
    }

    // Responses httplib makes itself (unknown route, oversized body, bad request line) get the
    // same JSON shape.
    http.set_error_handler(httplib::Server::HandlerWithResponse([](R req, S res) {
      if (!res.body.empty()) return httplib::Server::HandlerResponse::Unhandled;
      std::string message = "error";
      if (res.status == 404) message = "no such endpoint: " + req.method + " " + req.path;
      if (res.status == 413) message = "request body too large";
      if (res.status == 400) message = "malformed HTTP request";
      if (res.status == 405) message = "method not allowed";
      Reply(res, res.status, message);
      return httplib::Server::HandlerResponse::Handled;
    }));
    http.set_exception_handler([](R req, S res, std::exception_ptr ep) {
      std::string what = "unknown exception";
      try {
        if (ep) std::rethrow_exception(ep);
      } catch (const std::exception& e) {
        what = e.what();
      } catch (...) {
      }
      spdlog::error("{} {}: {}", req.method, req.path, what);
      Reply(res, 500, "internal error: " + what);
    });
    http.set_logger([this](R req, const httplib::Response& res) {
      service->metrics().RecordRequest(routes.count(req.path) ? req.path : "unmatched", res.status);
    });
    // A body larger than the limits is refused from its Content-Length, before it is read (so
    // an oversized body costs neither the memory nor the time of reading it); the connection then
    // closes, as the unread body cannot be skipped safely.
    // httplib reads a chunked body, or a POST without a Content-Length until the peer closes,
    // with no bound at all: the daemon wants the length first (411, and the connection closes).
    http.set_pre_routing_handler(httplib::Server::HandlerWithResponse([this](R req, S res) {
      const bool writes = req.method == "POST" || req.method == "PUT" || req.method == "PATCH";
      if (req.has_header("Transfer-Encoding") || (writes && !req.has_header("Content-Length"))) {
        LimitedServer::CloseAfterResponse();
        res.set_header("Connection", "close");
        Reply(res, 411, req.has_header("Transfer-Encoding")
                            ? "Transfer-Encoding is not accepted: send the body with a Content-Length"
                            : "Content-Length required (send an empty body as Content-Length: 0)");
        return httplib::Server::HandlerResponse::Handled;
      }
      if (!req.has_header("Content-Length")) return httplib::Server::HandlerResponse::Unhandled;
      const std::string text = req.get_header_value("Content-Length");
      const auto& o = service->config().daemon;
      const std::int64_t limit = MediaType(req) == "application/json" ? o.max_json_bytes
                                                                       : o.max_body_bytes;
      char* end = nullptr;
      errno = 0;
      const unsigned long long length = std::strtoull(text.c_str(), &end, 10);
      const bool number = !text.empty() && end == text.c_str() + text.size() &&
                          std::isdigit(static_cast<unsigned char>(text[0])) && errno == 0;
      if (number && length <= static_cast<unsigned long long>(limit)) {
        return httplib::Server::HandlerResponse::Unhandled;
      }
      LimitedServer::CloseAfterResponse();
      res.set_header("Connection", "close");
      Reply(res, number ? 413 : 400,
            number ? "body of " + text + " bytes exceeds " + std::to_string(limit) +
                         (limit == o.max_json_bytes && MediaType(req) == "application/json"
                              ? " (daemon.max_json_bytes)" : " (daemon.max_body_bytes)")
                   : "Content-Length: not a byte count: '" + text.substr(0, 64) + "'");
      return httplib::Server::HandlerResponse::Handled;
    }));
    http.set_payload_max_length(static_cast<size_t>(service->config().daemon.max_body_bytes));
    // Many small requests per second on one connection: no Nagle delay, no reconnects.
    http.set_tcp_nodelay(true);
  }
};

ApiServer::ApiServer(LocalizationService* service, std::string token)
    : impl_(new Impl(service, std::move(token))) {
  impl_->Install();
}

ApiServer::~ApiServer() { Stop(); }

int ApiServer::Bind(const std::string& address, int port, std::string* error) {
  const int bound = port == 0 ? impl_->http.bind_to_any_port(address)
                              : (impl_->http.bind_to_port(address, port) ? port : -1);
  if (bound < 0 && error) {
    *error = "cannot listen on " + address + ":" + std::to_string(port) +
             " (address in use, or not an address of this machine)";
  }
  return bound;
}

void ApiServer::Run() { impl_->http.listen_after_bind(); }

void ApiServer::Stop() {
  impl_->stopping = true;
  // A signal may come before Run() entered the accept loop, and httplib's stop() does nothing
  // while the server is not running yet (the daemon then never exited). Wait until it runs, at
  // most 10 s.
  for (int i = 0; i < 1000 && !impl_->http.is_running(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  impl_->http.stop();
}

}  // namespace mozard::daemon
