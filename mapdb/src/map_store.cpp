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

#include "store_impl.h"

namespace mozard::mapdb {

using internal::Box;
using internal::Statement;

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

std::set<std::int64_t> SessionSet(const std::vector<SessionId>& sessions) {
  std::set<std::int64_t> s;
  for (SessionId id : sessions) s.insert(id.value);
  return s;
}

MapVertex ReadVertex(const Statement& st, int c) {
  MapVertex v;
  v.id = VertexId(st.Int(c));
  v.session = SessionId(st.Int(c + 1));
  v.stamp = Stamp(st.Int(c + 2));
  const Eigen::Vector3d t(st.Double(c + 3), st.Double(c + 4), st.Double(c + 5));
  const Eigen::Quaterniond q(st.Double(c + 9), st.Double(c + 6), st.Double(c + 7),
                             st.Double(c + 8));
  v.T_MB = Pose(q, t);
  return v;
}

constexpr const char* kVertexColumns =
    "v.id, v.session_id, v.stamp_ns, v.x, v.y, v.z, v.qx, v.qy, v.qz, v.qw";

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

// ---- Impl
// -----------------------------------------------------------------------------------------

MapStore::Impl::~Impl() {
  statements.clear();
  if (db) sqlite3_close_v2(db);
}

internal::Statement* MapStore::Impl::Prepared(const std::string& sql, std::string* error) {
  auto it = statements.find(sql);
  if (it == statements.end()) {
    auto st = std::make_unique<Statement>();
    if (!st->Prepare(db, sql, error)) return nullptr;
    it = statements.emplace(sql, std::move(st)).first;
  }
  it->second->Reset();
  return it->second.get();
}

void MapStore::Impl::SetStatusFromCode(int code) {
  const int primary = code & 0xff;
  if (primary == SQLITE_BUSY || primary == SQLITE_LOCKED) {
    status = OpenStatus::kLocked;
  } else if (primary == SQLITE_NOTADB || primary == SQLITE_CORRUPT) {
    status = OpenStatus::kNotAMap;
  } else if (primary != SQLITE_OK && primary != SQLITE_ROW && primary != SQLITE_DONE) {
    status = OpenStatus::kFailed;
  }
}

bool MapStore::Impl::LoadInfo(std::string* error) {
  if (pg) return internal::pg::LoadInfo(this, error);
  Statement st(db, "SELECT key, value FROM meta", error);
  if (!st.ok()) return false;
  std::map<std::string, std::string> meta;
  int rc;
  while ((rc = st.Step()) == SQLITE_ROW) meta[st.Text(0)] = st.Text(1);
  if (rc != SQLITE_DONE) return SetError(error, internal::SqliteError(db, "reading meta"));
  bool ok = meta.count("format") && meta["format"] == "mozard-map";
  info.tile_size_m = ParseDouble(meta["tile_size_m"], &ok);
  info.origin_x = ParseDouble(meta["origin_x"], &ok);
  info.origin_y = ParseDouble(meta["origin_y"], &ok);
  info.name = meta["name"];
  info.created = meta["created"];
  if (meta.count("geo_latitude_deg")) {
    GeoReference g;
    g.latitude_deg = ParseDouble(meta["geo_latitude_deg"], &ok);
    g.longitude_deg = ParseDouble(meta["geo_longitude_deg"], &ok);
    g.altitude_m = ParseDouble(meta["geo_altitude_m"], &ok);
    info.geo_reference = g;
  }
  if (!ok || !(info.tile_size_m > 0)) {
    status = OpenStatus::kNotAMap;
    return SetError(error, path + ": the meta table is not that of a MOZARD map");
  }
  return true;
}

bool MapStore::Impl::LoadLayers(std::string* error) {
  if (pg) return internal::pg::LoadLayers(this, error);
  layers_by_name.clear();
  layers_by_id.clear();
  Statement st(db, "SELECT id, name, kind FROM layers", error);
  if (!st.ok()) return false;
  int rc;
  while ((rc = st.Step()) == SQLITE_ROW) {
    Layer l{st.Int(0), st.Text(1), static_cast<int>(st.Int(2))};
    layers_by_name[l.name] = l;
    layers_by_id[l.id] = l;
  }
  if (rc != SQLITE_DONE) return SetError(error, internal::SqliteError(db, "reading layers"));
  Statement dv(db, "PRAGMA data_version", error);
  if (!dv.ok()) return false;
  if (dv.Step() == SQLITE_ROW) layers_data_version = dv.Int(0);
  return true;
}

bool MapStore::Impl::RefreshLayers(std::string* error) {
  if (pg) {
    return internal::pg::DataVersion(this) == layers_data_version || LoadLayers(error);
  }
  Statement* st = Prepared("PRAGMA data_version", error);
  if (!st) return false;
  const std::int64_t v = st->Step() == SQLITE_ROW ? st->Int(0) : -1;
  st->Reset();
  if (v == layers_data_version) return true;
  return LoadLayers(error);
}

bool MapStore::Impl::LayerId(const std::string& name, int create_kind, std::int64_t* id,
                             std::string* error) {
  if (pg) return internal::pg::LayerId(this, name, create_kind, id, error);
  auto it = layers_by_name.find(name);
  if (it != layers_by_name.end()) {
    if (create_kind > 0 && it->second.kind != create_kind) {
      return SetError(error, "layer '" + name + "' holds elements of another type");
    }
    *id = it->second.id;
    return true;
  }
  if (create_kind <= 0) return SetError(error, "no layer '" + name + "' in the map");
  Statement* st = Prepared("INSERT INTO layers(name, kind) VALUES (?1, ?2)", error);
  if (!st) return false;
  st->Bind(1, name);
  st->Bind(2, create_kind);
  if (!st->Run(db, "registering layer '" + name + "'", error)) return false;
  Layer l{sqlite3_last_insert_rowid(db), name, create_kind};
  // Its own R*Tree, in the same transaction (a rolled back session takes the layer with it).
  if (!internal::CreateLayerBoxTable(db, l.id, error)) return false;
  layers_by_name[name] = l;
  layers_by_id[l.id] = l;
  *id = l.id;
  return true;
}

TileKey MapStore::Impl::TileOf(double x, double y) const {
  return {static_cast<std::int64_t>(std::floor((x - info.origin_x) / info.tile_size_m)),
          static_cast<std::int64_t>(std::floor((y - info.origin_y) / info.tile_size_m))};
}

bool MapStore::Impl::TileId(TileKey key, std::int64_t* id, std::string* error) {
  auto known = tile_ids.find(key);
  if (known != tile_ids.end()) {
    *id = known->second;
    return true;
  }
  Statement* st = Prepared("SELECT id FROM tiles WHERE ix = ?1 AND iy = ?2", error);
  if (!st) return false;
  st->Bind(1, key.ix);
  st->Bind(2, key.iy);
  const int rc = st->Step();
  if (rc == SQLITE_ROW) {
    *id = st->Int(0);
    st->Reset();
    tile_ids[key] = *id;
    return true;
  }
  st->Reset();
  if (rc != SQLITE_DONE) return SetError(error, internal::SqliteError(db, "reading tiles"));
  Statement* ins = Prepared("INSERT INTO tiles(ix, iy) VALUES (?1, ?2)", error);
  if (!ins) return false;
  ins->Bind(1, key.ix);
  ins->Bind(2, key.iy);
  if (!ins->Run(db, "adding a tile", error)) return false;
  *id = sqlite3_last_insert_rowid(db);
  tile_ids[key] = *id;
  return true;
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
  if (pg) return internal::pg::QueryBox(this, q, layer_ids, sessions, disc, result, boxed, error);
  auto* self = const_cast<Impl*>(this);  // the statement cache is not observable state
  std::vector<const Layer*> wanted;
  if (layer_ids.empty()) {
    for (const auto& kv : layers_by_name) wanted.push_back(&kv.second);
  } else {
    for (std::int64_t id : layer_ids) {
      auto it = layers_by_id.find(id);
      if (it != layers_by_id.end()) wanted.push_back(&it->second);
    }
  }
  for (const Layer* layer : wanted) {
    // One R*Tree per layer (schema 3): a query of one layer visits that layer's boxes only.
    Statement* st = self->Prepared(
        "SELECT e.id, b.session_id, e.vertex_id, e.observations, e.data,"
        " b.min_x, b.min_y, b.max_x, b.max_y FROM " +
            internal::BoxTable(layer->id) +
            " b JOIN elements e ON e.id = b.id"
            " WHERE b.max_x >= ?1 AND b.min_x <= ?3 AND b.max_y >= ?2 AND b.min_y <= ?4",
        error);
    if (!st) return false;
    st->Bind(1, q[0]);
    st->Bind(2, q[1]);
    st->Bind(3, q[2]);
    st->Bind(4, q[3]);
    int rc;
    while ((rc = st->Step()) == SQLITE_ROW) {
      const std::int64_t session_id = st->Int(1);
      if (!sessions.empty() && !sessions.count(session_id)) continue;
      const Box box{st->Double(5), st->Double(6), st->Double(7), st->Double(8)};
      if (disc && !BoxMeetsDisc(box[0], box[1], box[2], box[3], *disc)) continue;
      const ElementId id(st->Int(0));
      const SessionId session(session_id);
      const VertexId vertex(st->IsNull(2) ? -1 : st->Int(2));
      std::size_t size = 0;
      const std::uint8_t* data = st->Blob(4, &size);
      bool ok = false;
      switch (layer->kind) {
        case internal::kSpline: {
          CurbSpline s;
          s.id = id, s.session = session, s.source_vertex = vertex;
          ok = internal::DecodeSpline(data, size, &s);
          if (ok) result->curb_splines.push_back(std::move(s));
          if (ok && boxed) boxed->spline_boxes.push_back(box);
          break;
        }
        case internal::kPoints: {
          CurbPoints p;
          p.id = id, p.session = session, p.source_vertex = vertex;
          ok = internal::DecodePoints(data, size, &p);
          if (ok) result->curb_points.push_back(std::move(p));
          if (ok && boxed) boxed->points_boxes.push_back(box);
          break;
        }
        case internal::kLandmark: {
          VisualLandmark l;
          l.id = LandmarkId(id.value), l.session = session, l.source_vertex = vertex;
          l.observation_count = static_cast<int>(st->Int(3));
          ok = internal::DecodeLandmark(data, size, &l);
          if (ok) result->landmarks.push_back(std::move(l));
          if (ok && boxed) boxed->landmark_boxes.push_back(box);
          break;
        }
        case internal::kGeneric: {
          GenericElement g;
          g.id = id, g.session = session, g.source_vertex = vertex, g.layer = layer->name;
          ok = internal::DecodeGeneric(data, size, &g);
          if (ok) result->generic.push_back(std::move(g));
          if (ok && boxed) {
            boxed->generic_boxes.push_back(box);
            boxed->generic_layer_ids.push_back(layer->id);
          }
          break;
        }
        default:
          break;
      }
      if (!ok) {
        st->Reset();
        return SetError(error, path + ": element " + std::to_string(id.value) + " of layer '" +
                                   layer->name + "': corrupt payload");
      }
    }
    st->Reset();
    if (rc != SQLITE_DONE) {
      self->SetStatusFromCode(rc);
      return SetError(error, internal::SqliteError(db, "querying elements"));
    }
  }
  return true;
}

bool MapStore::Impl::VerticesInBox(const Box& q, const std::set<std::int64_t>& sessions,
                                   std::vector<MapVertex>* vertices, std::string* error) const {
  if (pg) return internal::pg::VerticesInBox(this, q, sessions, vertices, error);
  static const std::string kSql = std::string("SELECT ") + kVertexColumns +
                                  " FROM vertex_box b JOIN vertices v ON v.id = b.id"
                                  " WHERE b.max_x >= ?1 AND b.min_x <= ?3 AND b.max_y >= ?2"
                                  " AND b.min_y <= ?4";
  auto* self = const_cast<Impl*>(this);
  Statement* st = self->Prepared(kSql, error);
  if (!st) return false;
  for (int i = 0; i < 4; ++i) st->Bind(i + 1, q[static_cast<std::size_t>(i)]);
  int rc;
  while ((rc = st->Step()) == SQLITE_ROW) {
    if (!sessions.empty() && !sessions.count(st->Int(1))) continue;
    vertices->push_back(ReadVertex(*st, 0));
  }
  st->Reset();
  if (rc != SQLITE_DONE) return SetError(error, internal::SqliteError(db, "querying vertices"));
  return true;
}

// ---- MapStore
// -------------------------------------------------------------------------------------

MapStore::MapStore() = default;
MapStore::~MapStore() = default;
MapStore::MapStore(MapStore&&) noexcept = default;
MapStore& MapStore::operator=(MapStore&&) noexcept = default;

void MapStore::Close() { impl_.reset(); }
bool MapStore::is_open() const { return impl_ && (impl_->db || impl_->pg); }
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

bool ConfigureConnection(sqlite3* db, const ConnectionOptions& c, bool read_only,
                         std::string* error) {
  sqlite3_busy_timeout(db, c.busy_timeout_ms);
  sqlite3_extended_result_codes(db, 1);
  std::string sql =
      "PRAGMA foreign_keys = ON; PRAGMA cache_size = -" + std::to_string(c.cache_size_kib) + ";";
  if (!read_only)
    sql += c.synchronous_full ? "PRAGMA synchronous = FULL;" : "PRAGMA synchronous = NORMAL;";
  return internal::Exec(db, sql, error);
}

}  // namespace

bool MapStore::Create(const std::string& path, const MapCreateOptions& options, std::string* error,
                      const ConnectionOptions& connection) {
  impl_ = std::make_unique<Impl>();
  impl_->path = path;
  impl_->display = internal::RedactLocation(path);
  impl_->read_only = false;
  std::string why;
  if (!options.IsValid(&why)) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, why);
  }
  if (internal::IsPostgresLocation(path)) {
    return internal::pg::Create(impl_.get(), options, connection, error);
  }
  std::error_code ec;
  if (std::filesystem::exists(path, ec)) {
    impl_->status = OpenStatus::kExists;
    return SetError(error, path + ": a file exists already (remove it or choose another name)");
  }
  const auto parent = std::filesystem::path(path).parent_path();
  if (!parent.empty() && !std::filesystem::is_directory(parent, ec)) {
    impl_->status = OpenStatus::kMissingFile;
    return SetError(error, path + ": directory '" + parent.string() + "' does not exist");
  }
  if (sqlite3_open_v2(path.c_str(), &impl_->db,
                      SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_EXRESCODE,
                      nullptr) != SQLITE_OK) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, internal::SqliteError(impl_->db, path + ": creating"));
  }
  sqlite3* db = impl_->db;
  if (!ConfigureConnection(db, connection, false, &why) ||
      !internal::Exec(db, "PRAGMA journal_mode = WAL", &why)) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, path + ": " + why);
  }
  internal::Transaction tx(db);
  if (!tx.Begin(true, &why) || !internal::Migrate(db, 0, kSchemaVersion, &why)) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, path + ": " + why);
  }
  std::vector<std::pair<std::string, std::string>> meta = {
      {"format", "mozard-map"}, {"name", options.name}, {"created", internal::NowUtc()}};
  char buf[64];
  auto num = [&](double v) {
    std::snprintf(buf, sizeof(buf), "%.17g", v);
    return std::string(buf);
  };
  meta.push_back({"tile_size_m", num(options.tile_size_m)});
  meta.push_back({"origin_x", num(options.origin_x)});
  meta.push_back({"origin_y", num(options.origin_y)});
  if (options.geo_reference) {
    meta.push_back({"geo_latitude_deg", num(options.geo_reference->latitude_deg)});
    meta.push_back({"geo_longitude_deg", num(options.geo_reference->longitude_deg)});
    meta.push_back({"geo_altitude_m", num(options.geo_reference->altitude_m)});
  }
  Statement st(db, "INSERT INTO meta(key, value) VALUES (?1, ?2)", &why);
  for (const auto& kv : meta) {
    st.Bind(1, kv.first);
    st.Bind(2, kv.second);
    if (!st.Run(db, "writing meta", &why)) break;
  }
  if (!why.empty() || !tx.Commit(&why)) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, path + ": " + why);
  }
  impl_->own_commits++;
  impl_->info.schema_version = kSchemaVersion;
  if (!impl_->LoadInfo(&why) || !impl_->LoadLayers(&why)) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, path + ": " + why);
  }
  impl_->status = OpenStatus::kOk;
  return true;
}

bool MapStore::Open(const std::string& path, OpenMode mode, std::string* error,
                    const ConnectionOptions& connection) {
  impl_ = std::make_unique<Impl>();
  impl_->path = path;
  impl_->display = internal::RedactLocation(path);
  impl_->read_only = mode == OpenMode::kReadOnly;
  if (internal::IsPostgresLocation(path)) {
    return internal::pg::Open(impl_.get(), connection, error);
  }
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) {
    impl_->status = OpenStatus::kMissingFile;
    return SetError(error, path + ": no such file");
  }
  if (std::filesystem::is_directory(path, ec)) {
    impl_->status = OpenStatus::kNotAMap;
    return SetError(error, path + ": is a directory, not a map file");
  }
  const int flags =
      (impl_->read_only ? SQLITE_OPEN_READONLY : SQLITE_OPEN_READWRITE) | SQLITE_OPEN_EXRESCODE;
  if (sqlite3_open_v2(path.c_str(), &impl_->db, flags, nullptr) != SQLITE_OK) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, internal::SqliteError(impl_->db, path + ": opening"));
  }
  return FinishOpen(connection, error);
}

bool MapStore::OpenImage(const std::string& bytes, const std::string& name, std::string* error) {
  impl_ = std::make_unique<Impl>();
  impl_->path = name;
  impl_->display = name;
  impl_->read_only = false;
  if (sqlite3_open_v2(":memory:", &impl_->db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_EXRESCODE,
                      nullptr) != SQLITE_OK) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, internal::SqliteError(impl_->db, name + ": opening in memory"));
  }
  // SQLite owns the copy (freed on close) and may grow it (a migration writes).
  const auto size = static_cast<sqlite3_int64>(bytes.size());
  auto* copy = static_cast<unsigned char*>(sqlite3_malloc64(bytes.empty() ? 1 : bytes.size()));
  if (!copy) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, name + ": out of memory");
  }
  if (!bytes.empty()) std::memcpy(copy, bytes.data(), bytes.size());
  // A map file is in WAL mode (header bytes 18 and 19 are 2); an in-memory database has no WAL,
  // so the image is read as a rollback-journal file.
  if (bytes.size() >= 20 && copy[18] == 2 && copy[19] == 2) copy[18] = copy[19] = 1;
  if (sqlite3_deserialize(impl_->db, "main", copy, size, size,
                          SQLITE_DESERIALIZE_FREEONCLOSE | SQLITE_DESERIALIZE_RESIZEABLE) !=
      SQLITE_OK) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, internal::SqliteError(impl_->db, name + ": loading the image"));
  }
  return FinishOpen({}, error);
}

bool MapStore::FinishOpen(const ConnectionOptions& connection, std::string* error) {
  const std::string& path = impl_->path;
  sqlite3* db = impl_->db;
  std::string why;
  if (!ConfigureConnection(db, connection, impl_->read_only, &why)) {
    if (sqlite3_extended_errcode(db) == SQLITE_READONLY_ROLLBACK) {
      // A writer was killed inside a rollback-journal transaction (a migration): only a
      // read-write open can roll it back (found by the migration kill test).
      impl_->status = OpenStatus::kFailed;
      return SetError(error, path + ": a writer stopped inside a transaction (a hot journal); "
                                    "open the map read-write once to roll it back (e.g. "
                                    "mozard-map vacuum)");
    }
    impl_->SetStatusFromCode(sqlite3_extended_errcode(db));
    if (impl_->status == OpenStatus::kNotAMap) {
      return SetError(error, path + ": not a MOZARD map (not an SQLite database)");
    }
    return SetError(error, path + ": " + why);
  }
  // Is it a MOZARD map, and of which version?
  int version = -1;
  {
    Statement st;
    if (!st.Prepare(db, "SELECT version FROM schema_version", &why)) {
      const int code = sqlite3_extended_errcode(db) & 0xff;
      impl_->SetStatusFromCode(code);
      if (code == SQLITE_ERROR || code == SQLITE_NOTADB) impl_->status = OpenStatus::kNotAMap;
      if (impl_->status == OpenStatus::kNotAMap) {
        return SetError(error, path + ": not a MOZARD map (" +
                                   (code == SQLITE_NOTADB ? std::string("not an SQLite database")
                                                          : "no schema_version table") +
                                   ")");
      }
      return SetError(error, path + ": " + why);
    }
    const int rc = st.Step();
    if (rc == SQLITE_ROW) version = static_cast<int>(st.Int(0));
    if (rc != SQLITE_ROW && rc != SQLITE_DONE) {
      impl_->SetStatusFromCode(rc);
      return SetError(error, internal::SqliteError(db, path + ": reading the schema version"));
    }
  }
  if (version < 1) {
    impl_->status = OpenStatus::kNotAMap;
    return SetError(error, path + ": not a MOZARD map (empty schema_version)");
  }
  if (version > kSchemaVersion) {
    impl_->status = OpenStatus::kNewerSchema;
    return SetError(error, path + ": schema version " + std::to_string(version) +
                               " is newer than this build's " + std::to_string(kSchemaVersion) +
                               " (update MOZARD)");
  }
  if (version < kSchemaVersion) {
    if (impl_->read_only) {
      impl_->status = OpenStatus::kFailed;
      return SetError(error, path + ": schema version " + std::to_string(version) +
                                 " needs a migration to " + std::to_string(kSchemaVersion) +
                                 ": open it read-write once (e.g. mozard-map vacuum)");
    }
    internal::Transaction tx(db);
    int code = 0;
    if (!tx.Begin(true, &why, &code) || !internal::Migrate(db, version, kSchemaVersion, &why) ||
        !tx.Commit(&why, &code)) {
      impl_->SetStatusFromCode(code ? code : sqlite3_extended_errcode(db));
      if (impl_->status == OpenStatus::kOk) impl_->status = OpenStatus::kFailed;
      return SetError(error, path + ": " + why);
    }
    impl_->own_commits++;
  }
  if (!impl_->read_only && !internal::Exec(db, "PRAGMA journal_mode = WAL", &why)) {
    impl_->SetStatusFromCode(sqlite3_extended_errcode(db));
    return SetError(error, path + ": " + why);
  }
  impl_->info.schema_version = kSchemaVersion;
  if (!impl_->LoadInfo(&why) || !impl_->LoadLayers(&why)) {
    if (impl_->status == OpenStatus::kOk) impl_->status = OpenStatus::kNotAMap;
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
  if (impl_->pg) return internal::pg::Sessions(impl_.get(), sessions, error);
  Statement* st = impl_->Prepared(
      "SELECT id, name, date, conditions, added, vertex_count, element_count FROM sessions"
      " ORDER BY id",
      error);
  if (!st) return false;
  int rc;
  while ((rc = st->Step()) == SQLITE_ROW) {
    SessionRecord r;
    r.id = SessionId(st->Int(0));
    r.name = st->Text(1);
    r.date = st->Text(2);
    r.conditions = ParseConditions(st->Text(3));
    r.added = st->Text(4);
    r.vertex_count = st->Int(5);
    r.element_count = st->Int(6);
    sessions->push_back(std::move(r));
  }
  st->Reset();
  if (rc != SQLITE_DONE) {
    impl_->SetStatusFromCode(rc);
    return SetError(error, internal::SqliteError(impl_->db, "reading sessions"));
  }
  return true;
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
  if (impl_->pg) return internal::pg::SessionVertices(impl_.get(), session, vertices, error);
  Statement* st =
      impl_->Prepared(std::string("SELECT ") + kVertexColumns +
                          " FROM vertices v WHERE v.session_id = ?1 ORDER BY v.stamp_ns",
                      error);
  if (!st) return false;
  st->Bind(1, session.value);
  int rc;
  while ((rc = st->Step()) == SQLITE_ROW) vertices->push_back(ReadVertex(*st, 0));
  st->Reset();
  if (rc != SQLITE_DONE)
    return SetError(error, internal::SqliteError(impl_->db, "reading vertices"));
  return true;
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
  tiles->clear();
  if (impl_->pg) {
    if (!impl_->RefreshLayers(error)) return false;
    return internal::pg::Tiles(impl_.get(), tiles, error);
  }
  Statement* st = impl_->Prepared(
      "SELECT ix, iy FROM tiles t WHERE EXISTS (SELECT 1 FROM vertices WHERE tile_id = t.id)"
      " OR EXISTS (SELECT 1 FROM elements WHERE tile_id = t.id) ORDER BY ix, iy",
      error);
  if (!st) return false;
  int rc;
  while ((rc = st->Step()) == SQLITE_ROW) tiles->push_back({st->Int(0), st->Int(1)});
  st->Reset();
  if (rc != SQLITE_DONE) return SetError(error, internal::SqliteError(impl_->db, "reading tiles"));
  return true;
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
  if (impl_->pg) return internal::pg::Stats(impl_.get(), stats, error);
  std::vector<SessionRecord> sessions;
  if (!Sessions(&sessions, error)) return false;
  std::map<std::int64_t, SessionStats*> by_id;
  stats->sessions.reserve(sessions.size());
  for (auto& s : sessions) {
    stats->sessions.push_back({});
    stats->sessions.back().session = s;
    by_id[s.id.value] = &stats->sessions.back();
  }
  sqlite3* db = impl_->db;
  // Bytes per row outside the payload, measured from the pages of each b-tree (dbstat): a
  // layer's own R*Tree pages split over its rows, plus per element row a share of the elements
  // table's pages that are not payload and of its indexes; per vertex the vertex table, its
  // indexes and the vertex R*Tree. Without dbstat: fixed estimates.
  std::map<std::int64_t, double> layer_row_bytes;  // R*Tree bytes per row, by layer id
  double element_row_bytes = internal::kElementRowOverhead, vertex_row_bytes = 0;
  stats->bytes_measured = false;
  {
    std::string why;
    Statement pages(db, "SELECT name, pgsize FROM dbstat WHERE aggregate = TRUE", &why);
    std::map<std::string, std::int64_t> by_name;
    int prc = SQLITE_DONE;
    if (pages.ok()) {
      while ((prc = pages.Step()) == SQLITE_ROW) by_name[pages.Text(0)] = pages.Int(1);
    }
    std::int64_t n_elements = 0, payload = 0, n_vertices = 0;
    Statement totals_st(db, "SELECT count(*), coalesce(sum(length(data)), 0) FROM elements", &why);
    Statement vcount(db, "SELECT count(*) FROM vertices", &why);
    if (pages.ok() && prc == SQLITE_DONE && totals_st.ok() && totals_st.Step() == SQLITE_ROW &&
        vcount.ok() && vcount.Step() == SQLITE_ROW) {
      n_elements = totals_st.Int(0);
      payload = totals_st.Int(1);
      n_vertices = vcount.Int(0);
      auto sum_prefix = [&](const std::string& prefix) {
        std::int64_t b = 0;
        for (const auto& kv : by_name) {
          if (kv.first.compare(0, prefix.size(), prefix) == 0) b += kv.second;
        }
        return b;
      };
      std::int64_t element_tables = by_name["elements"];
      for (const char* index : {"elements_by_session", "elements_by_vertex", "elements_by_tile"}) {
        element_tables += by_name[index];
      }
      element_row_bytes =
          n_elements ? static_cast<double>(element_tables - payload) / n_elements : 0.0;
      const std::int64_t vertex_tables = by_name["vertices"] + by_name["vertices_by_session"] +
                                         by_name["vertices_by_tile"] + sum_prefix("vertex_box_");
      vertex_row_bytes = n_vertices ? static_cast<double>(vertex_tables) / n_vertices : 0.0;
      Statement per_layer(db, "SELECT layer_id, count(*) FROM elements GROUP BY layer_id", &why);
      while (per_layer.ok() && per_layer.Step() == SQLITE_ROW) {
        const std::string table = internal::BoxTable(per_layer.Int(0)) + "_";
        layer_row_bytes[per_layer.Int(0)] =
            static_cast<double>(sum_prefix(table)) / static_cast<double>(per_layer.Int(1));
      }
      stats->bytes_measured = true;
    } else {
      vertex_row_bytes = internal::kVertexRowOverhead;
    }
  }
  // Per session and layer: counts and payload bytes.
  Statement st(db,
               "SELECT session_id, layer_id, count(*), sum(length(data)) FROM elements"
               " GROUP BY session_id, layer_id",
               error);
  if (!st.ok()) return false;
  std::map<std::string, LayerStats> totals;
  for (const auto& kv : impl_->layers_by_name) totals[kv.first].layer = kv.first;
  int rc;
  while ((rc = st.Step()) == SQLITE_ROW) {
    auto layer = impl_->layers_by_id.find(st.Int(1));
    auto session = by_id.find(st.Int(0));
    if (layer == impl_->layers_by_id.end() || session == by_id.end()) continue;
    const double per_row = element_row_bytes + layer_row_bytes[st.Int(1)];
    LayerStats ls;
    ls.layer = layer->second.name;
    ls.elements = st.Int(2);
    ls.payload_bytes = st.Int(3);
    ls.bytes = ls.payload_bytes + std::llround(per_row * static_cast<double>(ls.elements));
    session->second->layers.push_back(ls);
    session->second->bytes += ls.bytes;
    totals[ls.layer].elements += ls.elements;
    totals[ls.layer].payload_bytes += ls.payload_bytes;
    totals[ls.layer].bytes += ls.bytes;
  }
  if (rc != SQLITE_DONE) return SetError(error, internal::SqliteError(db, "counting elements"));
  for (auto& kv : totals) stats->layers.push_back(kv.second);
  // Vertices: counts, path length, and the km of road (internal::AccumulatePaths).
  Statement vs(db, "SELECT session_id, x, y FROM vertices ORDER BY session_id, stamp_ns", error);
  if (!vs.ok()) return false;
  std::vector<internal::PathPoint> points;
  while ((rc = vs.Step()) == SQLITE_ROW) points.push_back({vs.Int(0), vs.Double(1), vs.Double(2)});
  if (rc != SQLITE_DONE) return SetError(error, internal::SqliteError(db, "reading vertices"));
  internal::AccumulatePaths(points, by_id, stats);
  for (auto& s : stats->sessions) {
    s.bytes += std::llround(vertex_row_bytes * static_cast<double>(s.vertices));
  }
  Statement ts(db, "SELECT count(*) FROM tiles", error);
  if (!ts.ok()) return false;
  if (ts.Step() == SQLITE_ROW) stats->tiles = ts.Int(0);
  Statement ps(db, "SELECT page_count * page_size FROM pragma_page_count(), pragma_page_size()",
               error);
  if (!ps.ok()) return false;
  if (ps.Step() == SQLITE_ROW) stats->file_bytes = ps.Int(0);
  return true;
}

bool MapStore::Check(CheckReport* report, std::string* error) const {
  if (!is_open()) return SetError(error, "map not open");
  if (!impl_->RefreshLayers(error)) return false;
  *report = CheckReport();
  if (impl_->pg) return internal::pg::Check(impl_.get(), report, error);
  sqlite3* db = impl_->db;
  auto problem = [&](const std::string& p) {
    report->ok = false;
    if (report->problems.size() < 50) report->problems.push_back(p);
  };
  // A consistent snapshot for all the checks.
  internal::Transaction tx(db);
  if (!tx.Begin(false, error)) return false;
  {
    Statement st(db, "PRAGMA integrity_check", error);
    if (!st.ok()) return false;
    int rc, n = 0;
    while ((rc = st.Step()) == SQLITE_ROW) {
      const std::string line = st.Text(0);
      if (line != "ok") problem("integrity_check: " + line);
      ++n;
    }
    if (rc != SQLITE_DONE) {
      impl_->SetStatusFromCode(rc);
      return SetError(error, internal::SqliteError(db, "integrity_check"));
    }
    report->notes.push_back("sqlite integrity_check: " + std::string(report->ok ? "ok" : "FAILED"));
  }
  {
    Statement st(db, "PRAGMA foreign_key_check", error);
    if (!st.ok()) return false;
    int n = 0;
    while (st.Step() == SQLITE_ROW) {
      if (n++ < 10) {
        problem("foreign key: row " + std::to_string(st.Int(1)) + " of " + st.Text(0) +
                " refers to a missing row of " + st.Text(2));
      }
    }
    report->notes.push_back("foreign keys: " + std::to_string(n) + " orphan rows");
  }
  // R*Trees (one per layer, one of vertices): their own consistency, then the same ids as the
  // tables and boxes that contain the exact geometry.
  std::vector<std::string> box_tables = {"vertex_box"};
  for (const auto& kv : impl_->layers_by_id) box_tables.push_back(internal::BoxTable(kv.first));
  for (const std::string& table : box_tables) {
    Statement st(db, "SELECT rtreecheck('" + table + "')", error);
    if (!st.ok()) return false;
    if (st.Step() == SQLITE_ROW && st.Text(0) != "ok") problem(table + ": " + st.Text(0));
  }
  auto count = [&](const std::string& sql, std::int64_t* n) {
    Statement st(db, sql, error);
    if (!st.ok() || st.Step() != SQLITE_ROW) return false;
    *n = st.Int(0);
    return true;
  };
  std::int64_t missing = 0, extra = 0, elements = 0, vertices = 0, vmissing = 0, vextra = 0;
  std::int64_t unknown_layer = 0;
  for (const auto& kv : impl_->layers_by_id) {
    const std::string table = internal::BoxTable(kv.first);
    const std::string layer = std::to_string(kv.first);
    std::int64_t m = 0, x = 0;
    if (!count("SELECT count(*) FROM elements e WHERE e.layer_id = " + layer +
                   " AND NOT EXISTS (SELECT 1 FROM " + table + " b WHERE b.id = e.id)",
               &m) ||
        !count("SELECT count(*) FROM " + table + " b WHERE NOT EXISTS (SELECT 1 FROM elements e" +
                   " WHERE e.id = b.id AND e.layer_id = " + layer + ")",
               &x)) {
      return false;
    }
    missing += m;
    extra += x;
  }
  if (!count("SELECT count(*) FROM elements e WHERE NOT EXISTS"
             " (SELECT 1 FROM layers l WHERE l.id = e.layer_id)",
             &unknown_layer) ||
      !count("SELECT count(*) FROM elements", &elements) ||
      !count("SELECT count(*) FROM vertices", &vertices) ||
      !count("SELECT count(*) FROM vertices v WHERE NOT EXISTS"
             " (SELECT 1 FROM vertex_box b WHERE b.id = v.id)",
             &vmissing) ||
      !count("SELECT count(*) FROM vertex_box b WHERE NOT EXISTS"
             " (SELECT 1 FROM vertices v WHERE v.id = b.id)",
             &vextra)) {
    return false;
  }
  if (missing) problem(std::to_string(missing) + " elements have no R*Tree box");
  if (extra) problem(std::to_string(extra) + " R*Tree boxes have no element (of their layer)");
  if (unknown_layer) problem(std::to_string(unknown_layer) + " elements of an unknown layer");
  if (vmissing) problem(std::to_string(vmissing) + " vertices have no R*Tree box");
  if (vextra) problem(std::to_string(vextra) + " vertex R*Tree boxes have no vertex");
  {
    // Every box must contain its element's exact geometry, and its session must match the row.
    std::int64_t bad = 0, corrupt = 0;
    for (const auto& kv : impl_->layers_by_id) {
      const int kind = kv.second.kind;
      Statement st(db,
                   "SELECT e.id, e.session_id, e.data, b.min_x, b.max_x, b.min_y, b.max_y,"
                   " b.min_z, b.max_z, b.session_id FROM elements e JOIN " +
                       internal::BoxTable(kv.first) + " b ON b.id = e.id",
                   error);
      if (!st.ok()) return false;
      while (st.Step() == SQLITE_ROW) {
        std::size_t size = 0;
        const std::uint8_t* data = st.Blob(2, &size);
        double box[6];
        bool ok = true;
        switch (kind) {
          case internal::kSpline: {
            CurbSpline s;
            ok = internal::DecodeSpline(data, size, &s);
            BoundingBox(s, box);
            break;
          }
          case internal::kPoints: {
            CurbPoints p;
            ok = internal::DecodePoints(data, size, &p);
            BoundingBox(p, box);
            break;
          }
          case internal::kLandmark: {
            VisualLandmark l;
            ok = internal::DecodeLandmark(data, size, &l);
            BoundingBox(l, box);
            break;
          }
          default: {
            GenericElement g;
            ok = internal::DecodeGeneric(data, size, &g);
            for (int i = 0; i < 3; ++i) box[i] = g.box_min[i], box[i + 3] = g.box_max[i];
          }
        }
        if (!ok) {
          if (corrupt++ < 5) problem("element " + std::to_string(st.Int(0)) + ": corrupt payload");
          continue;
        }
        const bool contains = st.Double(3) <= box[0] && st.Double(4) >= box[3] &&
                              st.Double(5) <= box[1] && st.Double(6) >= box[4] &&
                              st.Double(7) <= box[2] && st.Double(8) >= box[5];
        const bool columns = st.Int(9) == st.Int(1);
        if (!contains || !columns) {
          if (bad++ < 5) {
            problem("element " + std::to_string(st.Int(0)) +
                    (contains ? ": R*Tree session differs" : ": R*Tree box does not contain it"));
          }
        }
      }
    }
    if (corrupt > 5) problem(std::to_string(corrupt) + " corrupt elements in all");
    if (bad > 5) problem(std::to_string(bad) + " bad R*Tree boxes in all");
    Statement vs(db,
                 "SELECT v.id FROM vertices v JOIN vertex_box b ON b.id = v.id WHERE"
                 " b.min_x > v.x OR b.max_x < v.x OR b.min_y > v.y OR b.max_y < v.y"
                 " OR b.session_id != v.session_id LIMIT 5",
                 error);
    if (!vs.ok()) return false;
    while (vs.Step() == SQLITE_ROW) {
      problem("vertex " + std::to_string(vs.Int(0)) + ": R*Tree box does not contain it");
    }
    report->notes.push_back("R*Tree: " + std::to_string(elements) + " elements, " +
                            std::to_string(vertices) + " vertices indexed");
  }
  {
    // Sessions are complete: the counts written with the session match its rows.
    Statement st(db,
                 "SELECT s.id, s.name, s.vertex_count, s.element_count,"
                 " (SELECT count(*) FROM vertices v WHERE v.session_id = s.id),"
                 " (SELECT count(*) FROM elements e WHERE e.session_id = s.id) FROM sessions s",
                 error);
    if (!st.ok()) return false;
    std::int64_t n = 0;
    while (st.Step() == SQLITE_ROW) {
      ++n;
      if (st.Int(2) != st.Int(4) || st.Int(3) != st.Int(5)) {
        problem("session '" + st.Text(1) + "': " + std::to_string(st.Int(4)) + " of " +
                std::to_string(st.Int(2)) + " vertices, " + std::to_string(st.Int(5)) + " of " +
                std::to_string(st.Int(3)) + " elements (incomplete)");
      }
    }
    report->notes.push_back("sessions: " + std::to_string(n) + " checked for completeness");
    std::int64_t cross = 0;
    if (!count("SELECT count(*) FROM elements e JOIN vertices v ON v.id = e.vertex_id"
               " WHERE v.session_id != e.session_id",
               &cross)) {
      return false;
    }
    if (cross) problem(std::to_string(cross) + " elements tied to a vertex of another session");
  }
  {
    std::int64_t version = 0;
    if (!count("SELECT version FROM schema_version", &version)) return false;
    if (version != kSchemaVersion) {
      problem("schema version " + std::to_string(version) + ", expected " +
              std::to_string(kSchemaVersion));
    }
    report->notes.push_back("schema version " + std::to_string(version));
  }
  return true;
}

std::int64_t MapStore::DataVersion() const {
  if (!is_open()) return -1;
  if (impl_->pg) return internal::pg::DataVersion(impl_.get());
  Statement* st = impl_->Prepared("PRAGMA data_version", nullptr);
  std::int64_t v = -1;
  if (st && st->Step() == SQLITE_ROW) v = st->Int(0);
  if (st) st->Reset();
  return v + impl_->own_commits * (std::int64_t(1) << 32);
}

bool MapStore::RemoveSession(SessionId session, std::string* error) {
  if (!is_open()) return SetError(error, "map not open");
  if (impl_->read_only) return SetError(error, "map opened read-only");
  if (impl_->pg) return internal::pg::RemoveSession(impl_.get(), session, error);
  sqlite3* db = impl_->db;
  internal::Transaction tx(db);
  int code = 0;
  if (!tx.Begin(true, error, &code)) {
    impl_->SetStatusFromCode(code);
    return false;
  }
  if (!impl_->LoadLayers(error)) return false;  // every layer's R*Tree, as of this transaction
  std::string why;
  Statement exists(db, "SELECT 1 FROM sessions WHERE id = ?1", &why);
  if (!exists.ok()) return SetError(error, why);
  exists.Bind(1, session.value);
  if (exists.Step() != SQLITE_ROW) {
    return SetError(error, "no session with id " + std::to_string(session.value));
  }
  // The R*Trees have no foreign keys: remove their rows first, then let the cascade do the rest.
  std::vector<std::string> steps;
  for (const auto& kv : impl_->layers_by_id) {
    steps.push_back("DELETE FROM " + internal::BoxTable(kv.first) +
                    " WHERE id IN (SELECT id FROM elements WHERE session_id = ?1 AND layer_id = " +
                    std::to_string(kv.first) + ")");
  }
  for (const char* sql : {
      "DELETE FROM vertex_box WHERE id IN (SELECT id FROM vertices WHERE session_id = ?1)",
      "DELETE FROM elements WHERE session_id = ?1",
      "DELETE FROM vertices WHERE session_id = ?1",
      "DELETE FROM sessions WHERE id = ?1",
      "DELETE FROM tiles WHERE NOT EXISTS (SELECT 1 FROM vertices v WHERE v.tile_id = tiles.id)"
      " AND NOT EXISTS (SELECT 1 FROM elements e WHERE e.tile_id = tiles.id) AND ?1 = ?1"}) {
    steps.push_back(sql);
  }
  for (const std::string& sql : steps) {
    Statement st(db, sql, &why);
    if (!st.ok()) return SetError(error, why);
    st.Bind(1, session.value);
    if (!st.Run(db, "removing the session", &why)) {
      impl_->SetStatusFromCode(sqlite3_extended_errcode(db));
      return SetError(error, why);
    }
  }
  impl_->tile_ids.clear();  // orphan tiles were deleted
  if (!tx.Commit(&why, &code)) {
    impl_->SetStatusFromCode(code);
    return SetError(error, why);
  }
  impl_->own_commits++;
  return true;
}

bool MapStore::Vacuum(std::string* error) {
  if (!is_open()) return SetError(error, "map not open");
  if (impl_->read_only) return SetError(error, "map opened read-only");
  if (impl_->pg) return internal::pg::Vacuum(impl_.get(), error);
  impl_->statements.clear();  // VACUUM needs no pending statements
  std::string why;
  if (!internal::Exec(impl_->db, "VACUUM; PRAGMA wal_checkpoint(TRUNCATE);", &why)) {
    impl_->SetStatusFromCode(sqlite3_extended_errcode(impl_->db));
    return SetError(error, impl_->path + ": " + why);
  }
  impl_->own_commits++;
  return true;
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
