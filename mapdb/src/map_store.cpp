// MapStore: opening, creating, reading, checking and removing from a map file.
#include "mozard/mapdb/map_store.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <unordered_map>
#include <unordered_set>

#include "pg.h"
#include "store_impl.h"

namespace mozard::mapdb {

using internal::Box;

/// The current time as ISO 8601 UTC (store_impl.h).
std::string internal::NowUtc() {
  std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

namespace {

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

double ParseDouble(const std::string& s, bool* ok) {
  try {
    std::size_t pos = 0;
    const double v = std::stod(s, &pos);
    if (pos != s.size()) *ok = false;
    return v;
  } catch (...) {
    *ok = false;
    return 0.0;
  }
}

std::set<std::int64_t> SessionSet(const std::vector<SessionId>& sessions) {
  std::set<std::int64_t> s;
  for (SessionId id : sessions) s.insert(id.value);
  return s;
}

}  // namespace

const char* ToString(OpenStatus status) {
  switch (status) {
    case OpenStatus::kOk:
      return "ok";
    case OpenStatus::kMissingFile:
      return "missing file";
    case OpenStatus::kNotAMap:
      return "not a map";
    case OpenStatus::kNewerSchema:
      return "newer schema";
    case OpenStatus::kLocked:
      return "locked";
    case OpenStatus::kExists:
      return "exists";
    case OpenStatus::kFailed:
      return "failed";
  }
  return "?";
}

bool IsDatabaseUrl(const std::string& location) {
  return internal::IsPostgresLocation(location);
}
std::string PrintableLocation(const std::string& location) {
  return internal::RedactLocation(location);
}

bool MapCreateOptions::IsValid(std::string* error) const {
  if (!(tile_size_m > 0.0) || !std::isfinite(tile_size_m)) {
    return SetError(error, "tile_size_m: must be a positive number of metres");
  }
  if (!std::isfinite(origin_x) || !std::isfinite(origin_y)) {
    return SetError(error, "origin: must be finite");
  }
  if (geo_reference && (std::abs(geo_reference->latitude_deg) > 90.0 ||
                        std::abs(geo_reference->longitude_deg) > 180.0)) {
    return SetError(error,
                    "geo_reference: latitude must be in [-90, 90], longitude in [-180, 180]");
  }
  return true;
}

void QueryResult::clear() {
  curb_splines.clear();
  curb_points.clear();
  landmarks.clear();
  generic.clear();
}

bool BoxMeetsDisc(double min_x, double min_y, double max_x, double max_y, const Disc& disc) {
  const double dx = std::max({min_x - disc.x, 0.0, disc.x - max_x});
  const double dy = std::max({min_y - disc.y, 0.0, disc.y - max_y});
  return dx * dx + dy * dy <= disc.radius * disc.radius;
}

namespace {
template <typename Points>
void BoxOf(const Points& points, double box[6]) {
  for (int i = 0; i < 3; ++i) {
    box[i] = std::numeric_limits<double>::infinity();
    box[i + 3] = -std::numeric_limits<double>::infinity();
  }
  for (const auto& p : points) {
    for (int i = 0; i < 3; ++i) {
      box[i] = std::min(box[i], static_cast<double>(p[i]));
      box[i + 3] = std::max(box[i + 3], static_cast<double>(p[i]));
    }
  }
}
}  // namespace

// The convex hull property of B-splines: the curve lies inside the control points' box.
void BoundingBox(const CurbSpline& spline, double box[6]) { BoxOf(spline.control_points, box); }
void BoundingBox(const CurbPoints& points, double box[6]) { BoxOf(points.points, box); }
void BoundingBox(const VisualLandmark& landmark, double box[6]) {
  for (int i = 0; i < 3; ++i) box[i] = box[i + 3] = landmark.position[i];
}

// ---- shared by the backends (store_backend.h)
// -------------------------------------------------------------------------------

namespace internal {

std::string FormatDouble(double v) {
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%.17g", v);
  return buf;
}

std::vector<std::pair<std::string, std::string>> CreationMeta(const MapCreateOptions& options) {
  std::vector<std::pair<std::string, std::string>> meta = {
      {"format", "mozard-map"}, {"name", options.name}, {"created", NowUtc()},
      {"tile_size_m", FormatDouble(options.tile_size_m)},
      {"origin_x", FormatDouble(options.origin_x)}, {"origin_y", FormatDouble(options.origin_y)}};
  if (options.geo_reference) {
    meta.push_back({"geo_latitude_deg", FormatDouble(options.geo_reference->latitude_deg)});
    meta.push_back({"geo_longitude_deg", FormatDouble(options.geo_reference->longitude_deg)});
    meta.push_back({"geo_altitude_m", FormatDouble(options.geo_reference->altitude_m)});
  }
  return meta;
}

bool CheckSchemaVersion(MapStore::Impl* impl, int version, std::string* error) {
  if (version < 1) {
    impl->status = OpenStatus::kNotAMap;
    return SetError(error, impl->display + ": not a MOZARD map (empty schema_version)");
  }
  if (version > kSchemaVersion) {
    impl->status = OpenStatus::kNewerSchema;
    return SetError(error, impl->display + ": schema version " + std::to_string(version) +
                               " is newer than this build's " + std::to_string(kSchemaVersion) +
                               " (update MOZARD)");
  }
  return true;
}

std::string ConditionsText(const std::vector<std::string>& conditions) {
  return nlohmann::json(conditions).dump();
}

std::vector<std::string> ParseConditions(const std::string& text) {
  std::vector<std::string> out;
  const auto j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_array()) {
    for (const auto& c : j) {
      if (c.is_string()) out.push_back(c.get<std::string>());
    }
  }
  return out;
}

bool DecodeElement(int kind, const std::string& layer_name, std::int64_t layer_id,
                   const ElementRow& row, QueryResult* result, BoxedResult* boxed) {
  const ElementId id(row.id);
  const SessionId session(row.session);
  const VertexId vertex(row.vertex);
  switch (kind) {
    case kSpline: {
      CurbSpline s;
      s.id = id, s.session = session, s.source_vertex = vertex;
      if (!DecodeSpline(row.data, row.size, &s)) return false;
      result->curb_splines.push_back(std::move(s));
      if (boxed) boxed->spline_boxes.push_back(row.box);
      return true;
    }
    case kPoints: {
      CurbPoints p;
      p.id = id, p.session = session, p.source_vertex = vertex;
      if (!DecodePoints(row.data, row.size, &p)) return false;
      result->curb_points.push_back(std::move(p));
      if (boxed) boxed->points_boxes.push_back(row.box);
      return true;
    }
    case kLandmark: {
      VisualLandmark l;
      l.id = LandmarkId(id.value), l.session = session, l.source_vertex = vertex;
      l.observation_count = row.observations;
      if (!DecodeLandmark(row.data, row.size, &l)) return false;
      result->landmarks.push_back(std::move(l));
      if (boxed) boxed->landmark_boxes.push_back(row.box);
      return true;
    }
    case kGeneric: {
      GenericElement g;
      g.id = id, g.session = session, g.source_vertex = vertex, g.layer = layer_name;
      if (!DecodeGeneric(row.data, row.size, &g)) return false;
      result->generic.push_back(std::move(g));
      if (boxed) {
        boxed->generic_boxes.push_back(row.box);
        boxed->generic_layer_ids.push_back(layer_id);
      }
      return true;
    }
    default:
      return false;
  }
}

bool GeometryBox(int kind, const std::uint8_t* data, std::size_t size, double box[6]) {
  switch (kind) {
    case kSpline: {
      CurbSpline s;
      if (!DecodeSpline(data, size, &s)) return false;
      BoundingBox(s, box);
      return true;
    }
    case kPoints: {
      CurbPoints p;
      if (!DecodePoints(data, size, &p)) return false;
      BoundingBox(p, box);
      return true;
    }
    case kLandmark: {
      VisualLandmark l;
      if (!DecodeLandmark(data, size, &l)) return false;
      BoundingBox(l, box);
      return true;
    }
    default: {
      GenericElement g;
      if (!DecodeGeneric(data, size, &g)) return false;
      for (int i = 0; i < 3; ++i) box[i] = g.box_min[i], box[i + 3] = g.box_max[i];
      return true;
    }
  }
}

void AddLayerStats(const std::string& layer, std::int64_t elements, std::int64_t payload_bytes,
                   double row_bytes, SessionStats* session,
                   std::map<std::string, LayerStats>* totals) {
  LayerStats ls;
  ls.layer = layer;
  ls.elements = elements;
  ls.payload_bytes = payload_bytes;
  ls.bytes = payload_bytes + std::llround(row_bytes * static_cast<double>(elements));
  session->layers.push_back(ls);
  session->bytes += ls.bytes;
  LayerStats& total = (*totals)[layer];
  total.layer = layer;
  total.elements += ls.elements;
  total.payload_bytes += ls.payload_bytes;
  total.bytes += ls.bytes;
}

void AddProblem(CheckReport* report, const std::string& problem) {
  report->ok = false;
  if (report->problems.size() < 50) report->problems.push_back(problem);
}

void FinishCheck(CheckReport* report, std::int64_t cross_session_elements, std::int64_t version) {
  if (cross_session_elements) {
    AddProblem(report, std::to_string(cross_session_elements) +
                           " elements tied to a vertex of another session");
  }
  if (version != kSchemaVersion) {
    AddProblem(report, "schema version " + std::to_string(version) + ", expected " +
                           std::to_string(kSchemaVersion));
  }
  report->notes.push_back("schema version " + std::to_string(version));
}

std::string IncompleteSession(const std::string& name, std::int64_t stored_vertices,
                              std::int64_t stored_elements, std::int64_t vertices,
                              std::int64_t elements) {
  if (stored_vertices == vertices && stored_elements == elements) return "";
  return "session '" + name + "': " + std::to_string(vertices) + " of " +
         std::to_string(stored_vertices) + " vertices, " + std::to_string(elements) + " of " +
         std::to_string(stored_elements) + " elements (incomplete)";
}

}  // namespace internal

// ---- Impl
// -----------------------------------------------------------------------------------------

bool MapStore::Impl::LoadInfo(std::string* error) {
  std::map<std::string, std::string> meta;
  if (!backend->ReadMeta(&meta, error)) return false;
  bool ok = meta.count("format") && meta["format"] == "mozard-map";
  info.tile_size_m = ParseDouble(meta["tile_size_m"], &ok);
  info.origin_x = ParseDouble(meta["origin_x"], &ok);
  info.origin_y = ParseDouble(meta["origin_y"], &ok);
  info.name = meta["name"];
  info.created = meta["created"];
  info.geo_reference.reset();
  if (meta.count("geo_latitude_deg")) {
    GeoReference g;
    g.latitude_deg = ParseDouble(meta["geo_latitude_deg"], &ok);
    g.longitude_deg = ParseDouble(meta["geo_longitude_deg"], &ok);
    g.altitude_m = ParseDouble(meta["geo_altitude_m"], &ok);
    info.geo_reference = g;
  }
  if (!ok || !(info.tile_size_m > 0)) {
    status = OpenStatus::kNotAMap;
    return SetError(error, display + ": the meta table is not that of a MOZARD map");
  }
  return true;
}

bool MapStore::Impl::LoadLayers(std::string* error) {
  const std::int64_t version = backend->DataVersion();
  std::vector<Layer> rows;
  if (!backend->ReadLayers(&rows, error)) return false;
  layers_by_name.clear();
  layers_by_id.clear();
  for (const Layer& l : rows) {
    layers_by_name[l.name] = l;
    layers_by_id[l.id] = l;
  }
  layers_data_version = version;
  return true;
}

bool MapStore::Impl::RefreshLayers(std::string* error) {
  return backend->DataVersion() == layers_data_version || LoadLayers(error);
}

bool MapStore::Impl::LayerId(const std::string& name, int create_kind, std::int64_t* id,
                             std::string* error) {
  auto it = layers_by_name.find(name);
  if (it == layers_by_name.end() && create_kind > 0) {
    // The backend registers it, or finds it registered by another writer meanwhile.
    Layer l{0, name, create_kind};
    if (!backend->RegisterLayer(name, create_kind, &l, error)) return false;
    it = layers_by_name.emplace(name, l).first;
    layers_by_id[l.id] = l;
  }
  if (it == layers_by_name.end()) return SetError(error, "no layer '" + name + "' in the map");
  if (create_kind > 0 && it->second.kind != create_kind) {
    return SetError(error, "layer '" + name + "' holds elements of another type");
  }
  *id = it->second.id;
  return true;
}

TileKey MapStore::Impl::TileOf(double x, double y) const {
  return {static_cast<std::int64_t>(std::floor((x - info.origin_x) / info.tile_size_m)),
          static_cast<std::int64_t>(std::floor((y - info.origin_y) / info.tile_size_m))};
}

void MapStore::Impl::ResolveLayers(const std::vector<std::string>& names,
                                   std::set<std::int64_t>* ids, bool* none_known) const {
  ids->clear();
  *none_known = false;
  if (names.empty()) return;
  for (const auto& n : names) {
    auto it = layers_by_name.find(n);
    if (it != layers_by_name.end()) ids->insert(it->second.id);
  }
  *none_known = ids->empty();
}

bool MapStore::Impl::QueryBox(const Box& q, const std::set<std::int64_t>& layer_ids,
                              const std::set<std::int64_t>& sessions, const Disc* disc,
                              QueryResult* result, internal::BoxedResult* boxed,
                              std::string* error) const {
  std::vector<const Layer*> wanted;
  if (layer_ids.empty()) {
    for (const auto& kv : layers_by_name) wanted.push_back(&kv.second);
  } else {
    for (std::int64_t id : layer_ids) {
      auto it = layers_by_id.find(id);
      if (it != layers_by_id.end()) wanted.push_back(&it->second);
    }
  }
  // Only SessionElements asks for the whole plane, always for one session.
  const std::int64_t session = sessions.size() == 1 ? *sessions.begin() : -1;
  for (const Layer* layer : wanted) {
    // The backend's index finds the elements whose stored box meets the box; the same filters
    // here make the results identical on both backends.
    const bool ok = backend->ReadLayer(
        *layer, q, session,
        [&](const internal::ElementRow& row) {
          if (!sessions.empty() && !sessions.count(row.session)) return true;
          if (disc && !BoxMeetsDisc(row.box[0], row.box[1], row.box[2], row.box[3], *disc)) {
            return true;
          }
          if (!internal::DecodeElement(layer->kind, layer->name, layer->id, row, result, boxed)) {
            return SetError(error, display + ": element " + std::to_string(row.id) +
                                       " of layer '" + layer->name + "': corrupt payload");
          }
          return true;
        },
        error);
    if (!ok) return false;
  }
  return true;
}

bool MapStore::Impl::VerticesInBox(const Box& q, const std::set<std::int64_t>& sessions,
                                   std::vector<MapVertex>* vertices, std::string* error) const {
  return backend->VerticesInBox(q, sessions, vertices, error);
}

// ---- MapStore
// -------------------------------------------------------------------------------------

MapStore::MapStore() = default;
MapStore::~MapStore() = default;
MapStore::MapStore(MapStore&&) noexcept = default;
MapStore& MapStore::operator=(MapStore&&) noexcept = default;

void MapStore::Close() { impl_.reset(); }
bool MapStore::is_open() const { return impl_ && impl_->backend; }
bool MapStore::read_only() const { return !impl_ || impl_->read_only; }
OpenStatus MapStore::status() const { return impl_ ? impl_->status : OpenStatus::kFailed; }
const std::string& MapStore::path() const {
  static const std::string kNone;
  return impl_ ? impl_->path : kNone;
}
const MapInfo& MapStore::info() const {
  static const MapInfo kNone;
  return impl_ ? impl_->info : kNone;
}

namespace {

/// A new Impl for `path` with its backend (by the location: a postgresql:// URL or a file).
std::unique_ptr<MapStore::Impl> NewImpl(const std::string& path, bool read_only) {
  auto impl = std::make_unique<MapStore::Impl>();
  impl->path = path;
  impl->display = internal::RedactLocation(path);
  impl->read_only = read_only;
  impl->backend = internal::IsPostgresLocation(path) ? internal::MakePgBackend(impl.get())
                                                     : internal::MakeSqliteBackend(impl.get());
  return impl;
}

}  // namespace

bool MapStore::Create(const std::string& path, const MapCreateOptions& options, std::string* error,
                      const ConnectionOptions& connection) {
  impl_ = NewImpl(path, false);
  std::string why;
  if (!options.IsValid(&why)) {
    impl_->status = OpenStatus::kFailed;
    impl_->backend.reset();
    return SetError(error, why);
  }
  if (!impl_->backend->Create(internal::CreationMeta(options), connection, error)) {
    impl_->backend.reset();
    return false;
  }
  impl_->info.schema_version = kSchemaVersion;
  if (!impl_->LoadInfo(&why) || !impl_->LoadLayers(&why)) {
    impl_->status = OpenStatus::kFailed;
    impl_->backend.reset();
    return SetError(error, why);
  }
  impl_->status = OpenStatus::kOk;
  return true;
}

bool MapStore::Open(const std::string& path, OpenMode mode, std::string* error,
                    const ConnectionOptions& connection) {
  impl_ = NewImpl(path, mode == OpenMode::kReadOnly);
  return FinishOpen(connection, error);
}

bool MapStore::OpenImage(const std::string& bytes, const std::string& name, std::string* error) {
  impl_ = std::make_unique<Impl>();
  impl_->path = name;
  impl_->display = name;
  impl_->read_only = false;
  impl_->backend = internal::MakeSqliteImageBackend(impl_.get(), bytes);
  return FinishOpen({}, error);
}

bool MapStore::FinishOpen(const ConnectionOptions& connection, std::string* error) {
  std::string why;
  if (!impl_->backend->Open(connection, error)) {
    impl_->backend.reset();
    return false;
  }
  impl_->info.schema_version = kSchemaVersion;
  if (!impl_->LoadInfo(&why) || !impl_->LoadLayers(&why)) {
    if (impl_->status == OpenStatus::kOk) impl_->status = OpenStatus::kNotAMap;
    impl_->backend.reset();
    return SetError(error, why);
  }
  impl_->status = OpenStatus::kOk;
  return true;
}

TileKey MapStore::TileOf(double x, double y) const { return impl_->TileOf(x, y); }

void MapStore::TileBounds(TileKey tile, double* min_x, double* min_y, double* max_x,
                          double* max_y) const {
  const double s = impl_->info.tile_size_m;
  *min_x = impl_->info.origin_x + static_cast<double>(tile.ix) * s;
  *min_y = impl_->info.origin_y + static_cast<double>(tile.iy) * s;
  *max_x = *min_x + s;
  *max_y = *min_y + s;
}

bool MapStore::Sessions(std::vector<SessionRecord>* sessions, std::string* error) const {
  if (!is_open()) return SetError(error, "map not open");
  sessions->clear();
  return impl_->backend->Sessions(sessions, error);
}

bool MapStore::FindSession(const std::string& name, SessionRecord* session,
                           std::string* error) const {
  std::vector<SessionRecord> all;
  if (!Sessions(&all, error)) return false;
  if (error) error->clear();
  for (auto& s : all) {
    if (s.name == name) {
      *session = std::move(s);
      return true;
    }
  }
  return false;
}

bool MapStore::Layers(std::vector<std::string>* layers, std::string* error) const {
  if (!is_open()) return SetError(error, "map not open");
  if (!impl_->RefreshLayers(error)) return false;
  layers->clear();
  for (const auto& kv : impl_->layers_by_name) layers->push_back(kv.first);
  return true;
}

bool MapStore::Query(const ElementQuery& query, QueryResult* result, std::string* error) const {
  if (!is_open()) return SetError(error, "map not open");
  if (!impl_->RefreshLayers(error)) return false;
  result->clear();
  if (!(query.disc.radius >= 0)) return SetError(error, "query radius must be >= 0");
  std::set<std::int64_t> layer_ids;
  bool none = false;
  impl_->ResolveLayers(query.layers, &layer_ids, &none);
  if (none) return true;
  const Disc& d = query.disc;
  return impl_->QueryBox({d.x - d.radius, d.y - d.radius, d.x + d.radius, d.y + d.radius},
                         layer_ids, SessionSet(query.sessions), &d, result, nullptr, error);
}

bool MapStore::QueryTile(TileKey tile, const std::vector<std::string>& layers, QueryResult* result,
                         std::string* error) const {
  if (!is_open()) return SetError(error, "map not open");
  if (!impl_->RefreshLayers(error)) return false;
  result->clear();
  std::set<std::int64_t> layer_ids;
  bool none = false;
  impl_->ResolveLayers(layers, &layer_ids, &none);
  if (none) return true;
  Box box;
  TileBounds(tile, &box[0], &box[1], &box[2], &box[3]);
  return impl_->QueryBox(box, layer_ids, {}, nullptr, result, nullptr, error);
}

bool MapStore::VerticesInDisc(const Disc& disc, const std::vector<SessionId>& sessions,
                              std::vector<MapVertex>* vertices, std::string* error) const {
  if (!is_open()) return SetError(error, "map not open");
  vertices->clear();
  std::vector<MapVertex> candidates;
  if (!impl_->VerticesInBox(
          {disc.x - disc.radius, disc.y - disc.radius, disc.x + disc.radius, disc.y + disc.radius},
          SessionSet(sessions), &candidates, error)) {
    return false;
  }
  for (auto& v : candidates) {
    const Eigen::Vector3d& t = v.T_MB.translation();
    if (std::hypot(t.x() - disc.x, t.y() - disc.y) <= disc.radius)
      vertices->push_back(std::move(v));
  }
  return true;
}

bool MapStore::NearVertices(const VertexQuery& q, std::vector<MapVertex>* vertices,
                            std::string* error) const {
  std::vector<MapVertex> in_disc;
  if (!VerticesInDisc({q.x, q.y, q.radius}, q.sessions, &in_disc, error)) return false;
  std::vector<std::pair<double, MapVertex>> scored;
  for (auto& v : in_disc) {
    if (std::abs(WrapAngle(v.T_MB.yaw() - q.yaw)) > q.max_yaw_difference) continue;
    const Eigen::Vector3d& t = v.T_MB.translation();
    scored.emplace_back(std::hypot(t.x() - q.x, t.y() - q.y), std::move(v));
  }
  std::sort(scored.begin(), scored.end(), [](const auto& a, const auto& b) {
    return a.first != b.first ? a.first < b.first : a.second.id < b.second.id;
  });
  vertices->clear();
  for (auto& s : scored) {
    if (q.max_results && vertices->size() >= q.max_results) break;
    vertices->push_back(std::move(s.second));
  }
  return true;
}

bool MapStore::SessionVertices(SessionId session, std::vector<MapVertex>* vertices,
                               std::string* error) const {
  if (!is_open()) return SetError(error, "map not open");
  vertices->clear();
  return impl_->backend->SessionVertices(session, vertices, error);
}

bool MapStore::SessionElements(SessionId session, const std::vector<std::string>& layers,
                               QueryResult* result, std::string* error) const {
  if (!is_open()) return SetError(error, "map not open");
  if (!impl_->RefreshLayers(error)) return false;
  result->clear();
  std::set<std::int64_t> layer_ids;
  bool none = false;
  impl_->ResolveLayers(layers, &layer_ids, &none);
  if (none) return true;
  const double inf = std::numeric_limits<double>::infinity();
  return impl_->QueryBox({-inf, -inf, inf, inf}, layer_ids, {session.value}, nullptr, result,
                         nullptr, error);
}

bool MapStore::Tiles(std::vector<TileKey>* tiles, std::string* error) const {
  if (!is_open()) return SetError(error, "map not open");
  if (!impl_->RefreshLayers(error)) return false;
  tiles->clear();
  return impl_->backend->Tiles(tiles, error);
}

namespace internal {

// The km of road: the union of all paths, sampled every metre, where a sample within kRoadWidth
// of a counted one (of another session, or of the same session more than kRevisit metres of
// driving earlier) is the same road.
void AccumulatePaths(const std::vector<PathPoint>& points,
                     const std::map<std::int64_t, SessionStats*>& by_id, MapStats* stats) {
  constexpr double kRoadWidth = 5.0, kStep = 1.0, kRevisit = 20.0;
  struct Sample {
    float x, y, s;
    std::int64_t session;
  };
  /// The samples counted as road so far, in a grid of kRoadWidth cells.
  struct RoadCounter {
    std::unordered_map<std::uint64_t, std::vector<Sample>> grid;
    std::int64_t samples = 0;
    static std::uint64_t Key(std::int64_t cx, std::int64_t cy) {
      return static_cast<std::uint64_t>(cx) * 0x9E3779B97F4A7C15ull ^
             static_cast<std::uint64_t>(cy);
    }
    void Add(double px, double py, double s, std::int64_t sid) {
      const auto cx = static_cast<std::int64_t>(std::floor(px / kRoadWidth));
      const auto cy = static_cast<std::int64_t>(std::floor(py / kRoadWidth));
      for (std::int64_t dx = -1; dx <= 1; ++dx) {
        for (std::int64_t dy = -1; dy <= 1; ++dy) {
          auto it = grid.find(Key(cx + dx, cy + dy));
          if (it == grid.end()) continue;
          for (const Sample& q : it->second) {
            if (std::hypot(q.x - px, q.y - py) <= kRoadWidth &&
                (q.session != sid || std::abs(q.s - s) > kRevisit)) {
              return;  // road counted already
            }
          }
        }
      }
      grid[Key(cx, cy)].push_back(
          {static_cast<float>(px), static_cast<float>(py), static_cast<float>(s), sid});
      ++samples;
    }
  };
  RoadCounter all_roads, session_roads;  // the map's union; the current session's own
  auto sample = [&](double px, double py, double s, std::int64_t sid) {
    all_roads.Add(px, py, s, sid);
    session_roads.Add(px, py, s, sid);
  };
  SessionStats* current = nullptr;
  auto finish_session = [&] {
    if (current) current->road_km = static_cast<double>(session_roads.samples) * kStep / 1000.0;
    session_roads = RoadCounter();
  };
  std::int64_t last_session = -1;
  double lx = 0, ly = 0, driven = 0, next_sample = 0;
  for (const PathPoint& p : points) {
    const std::int64_t sid = p.session;
    const double x = p.x, y = p.y;
    auto session = by_id.find(sid);
    if (session == by_id.end()) continue;
    SessionStats& ss = *session->second;
    ss.vertices++;
    if (sid != last_session) {
      finish_session();
      current = &ss;
      driven = 0;
      next_sample = kStep;
      sample(x, y, 0.0, sid);
    } else {
      const double seg = std::hypot(x - lx, y - ly);
      ss.trajectory_km += seg / 1000.0;
      for (; next_sample <= driven + seg; next_sample += kStep) {
        const double f = seg > 0 ? (next_sample - driven) / seg : 1.0;
        sample(lx + f * (x - lx), ly + f * (y - ly), next_sample, sid);
      }
      driven += seg;
    }
    last_session = sid;
    lx = x, ly = y;
  }
  finish_session();
  for (auto& s : stats->sessions) {
    stats->vertices += s.vertices;
    stats->trajectory_km += s.trajectory_km;
  }
  stats->road_km = static_cast<double>(all_roads.samples) * kStep / 1000.0;
}

}  // namespace internal

bool MapStore::Stats(MapStats* stats, std::string* error) const {
  if (!is_open()) return SetError(error, "map not open");
  if (!impl_->RefreshLayers(error)) return false;
  *stats = MapStats();
  stats->info = impl_->info;
  std::vector<SessionRecord> sessions;
  if (!Sessions(&sessions, error)) return false;
  std::map<std::int64_t, SessionStats*> by_id;
  stats->sessions.reserve(sessions.size());
  for (auto& s : sessions) {
    stats->sessions.push_back({});
    stats->sessions.back().session = s;
    by_id[s.id.value] = &stats->sessions.back();
  }
  return impl_->backend->Stats(stats, by_id, error);
}

bool MapStore::Check(CheckReport* report, std::string* error) const {
  if (!is_open()) return SetError(error, "map not open");
  if (!impl_->RefreshLayers(error)) return false;
  *report = CheckReport();
  return impl_->backend->Check(report, error);
}

std::int64_t MapStore::DataVersion() const {
  if (!is_open()) return -1;
  return impl_->backend->DataVersion();
}

bool MapStore::RemoveSession(SessionId session, std::string* error) {
  if (!is_open()) return SetError(error, "map not open");
  if (impl_->read_only) return SetError(error, "map opened read-only");
  return impl_->backend->RemoveSession(session, error);
}

bool MapStore::Vacuum(std::string* error) {
  if (!is_open()) return SetError(error, "map not open");
  if (impl_->read_only) return SetError(error, "map opened read-only");
  return impl_->backend->Vacuum(error);
}

// ---- StoreMapAccess
// -------------------------------------------------------------------------------

StoreMapAccess::StoreMapAccess(const MapStore* store, SessionId exclude)
    : store_(store), exclude_(exclude) {}

QueryResult StoreMapAccess::Run(const std::string& layer, const Disc& disc) const {
  QueryResult r;
  std::string error;
  ElementQuery q;
  q.disc = disc;
  q.layers = {layer};
  if (!store_->Query(q, &r, &error)) {
    std::fprintf(stderr, "mapdb: query of layer '%s' failed: %s\n", layer.c_str(), error.c_str());
    r.clear();
  }
  if (exclude_.valid()) {
    auto drop = [this](const auto& e) { return e.session == exclude_; };
    r.curb_splines.erase(std::remove_if(r.curb_splines.begin(), r.curb_splines.end(), drop),
                         r.curb_splines.end());
    r.curb_points.erase(std::remove_if(r.curb_points.begin(), r.curb_points.end(), drop),
                        r.curb_points.end());
    r.landmarks.erase(std::remove_if(r.landmarks.begin(), r.landmarks.end(), drop),
                      r.landmarks.end());
    r.generic.erase(std::remove_if(r.generic.begin(), r.generic.end(), drop), r.generic.end());
  }
  return r;
}

std::vector<MapVertex> StoreMapAccess::Vertices(const Disc& disc) const {
  std::vector<MapVertex> v;
  std::string error;
  if (!store_->VerticesInDisc(disc, {}, &v, &error)) {
    std::fprintf(stderr, "mapdb: vertex query failed: %s\n", error.c_str());
    v.clear();
  }
  if (exclude_.valid()) {
    v.erase(std::remove_if(v.begin(), v.end(),
                           [this](const MapVertex& x) { return x.session == exclude_; }),
            v.end());
  }
  return v;
}
std::vector<CurbSpline> StoreMapAccess::CurbSplines(const Disc& disc) const {
  return Run(layers::kCurbSplines, disc).curb_splines;
}
std::vector<CurbPoints> StoreMapAccess::CurbPointSets(const Disc& disc) const {
  return Run(layers::kCurbPoints, disc).curb_points;
}
std::vector<VisualLandmark> StoreMapAccess::Landmarks(const Disc& disc) const {
  return Run(layers::kLandmarks, disc).landmarks;
}
std::vector<GenericElement> StoreMapAccess::Generic(const std::string& layer,
                                                    const Disc& disc) const {
  return Run(layer, disc).generic;
}
bool StoreMapAccess::GetGeoReference(GeoReference* origin) const {
  if (!store_->info().geo_reference) return false;
  *origin = *store_->info().geo_reference;
  return true;
}

}  // namespace mozard::mapdb
