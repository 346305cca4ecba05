// The PostgreSQL/PostGIS backend of MapStore (docs/mapdb.md, "PostgreSQL/PostGIS"): the same
// schema version, meta, sessions, vertices and layers as the SQLite file, one table per layer
// holding the element payloads (the same encodings, codec.h) with a PostGIS box per element
// under a GiST index.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <nlohmann/json.hpp>

#include "store_impl.h"

namespace mozard::mapdb::internal::pg {
namespace {

using Impl = MapStore::Impl;

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

std::string Num(double v) {
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%.17g", v);
  return buf;
}

/// The table of a layer's elements.
std::string LayerTable(std::int64_t layer_id) { return "elements_" + std::to_string(layer_id); }

/// Maps a failed statement's SQLSTATE to the store's status.
void SetStatus(const Impl* impl, const std::string& state) {
  auto* self = const_cast<Impl*>(impl);
  if (state == "55P03" || state == "40P01") {
    self->status = OpenStatus::kLocked;  // lock_timeout, deadlock
  } else if (state == "42P01") {
    self->status = OpenStatus::kNotAMap;  // a table is missing
  } else if (!state.empty()) {
    self->status = OpenStatus::kFailed;
  }
}

/// Rows queued (Impl::pg_pending) are sent when they hold this many bytes, or before any other
/// statement: one round trip per table and batch instead of one per row.
constexpr std::size_t kBatchBytes = std::size_t(4) << 20;
/// Element ids taken from the sequence at once: the first chunk, and the largest.
constexpr std::size_t kFirstIdChunk = 64, kMaxIdChunk = 16384;

void DropPending(Impl* impl) {
  impl->pg_pending.clear();
  impl->pg_pending_bytes = 0;
  impl->pg_free_ids.clear();
  impl->pg_next_free = 0;
  impl->pg_id_chunk = 0;
}

/// Sends the queued rows, vertices first (elements refer to them).
bool Flush(const Impl* impl, std::string* error) {
  auto* self = const_cast<Impl*>(impl);
  for (auto& [layer, rows] : self->pg_pending) {
    if (rows.rows() == 0) continue;
    std::string state;
    const std::string what =
        layer < 0 ? std::string("adding vertices")
                  : "adding elements of layer '" +
                        (impl->layers_by_id.count(layer) ? impl->layers_by_id.at(layer).name
                                                         : std::to_string(layer)) +
                        "'";
    if (!self->pg->CopyIn(&rows, what, error, &state)) {
      SetStatus(impl, state);
      if (error) *error = impl->display + ": " + *error;
      self->pg_pending.clear();
      self->pg_pending_bytes = 0;
      return false;
    }
  }
  self->pg_pending.clear();
  self->pg_pending_bytes = 0;
  return true;
}

/// Runs a statement on the map's connection; failures name the location.
bool Run(const Impl* impl, const std::string& sql, const PgParams& params, const std::string& what,
         PgResult* result, std::string* error) {
  if (!impl->pg_pending.empty() && !Flush(impl, error)) return false;
  std::string state;
  if (!impl->pg->Query(sql, params, what, result, error, &state)) {
    SetStatus(impl, state);
    if (error) *error = impl->display + ": " + *error;
    return false;
  }
  return true;
}

bool RunPlain(Impl* impl, const std::string& sql, const std::string& what, std::string* error) {
  if (!impl->pg_pending.empty() && !Flush(impl, error)) return false;
  std::string state;
  if (!impl->pg->Exec(sql, what, error, &state)) {
    SetStatus(impl, state);
    if (error) *error = impl->display + ": " + *error;
    return false;
  }
  return true;
}

// Schema version 3, as the SQLite file's (docs/mapdb.md, "Schema"), in PostgreSQL's types.
// Tiles are not rows here: a vertex or an element stores its tile's (ix, iy), so parallel
// writers never wait for each other on a shared tile row.
const char* const kSchema = R"sql(
CREATE TABLE schema_version(version integer NOT NULL);
CREATE TABLE meta(key text PRIMARY KEY, value text NOT NULL);
CREATE TABLE sessions(
  id bigserial PRIMARY KEY,
  name text NOT NULL UNIQUE,
  date text NOT NULL,
  conditions text NOT NULL,
  added text NOT NULL,
  vertex_count bigint NOT NULL DEFAULT 0,
  element_count bigint NOT NULL DEFAULT 0);
CREATE TABLE vertices(
  id bigserial PRIMARY KEY,
  session_id bigint NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
  stamp_ns bigint NOT NULL,
  x double precision NOT NULL, y double precision NOT NULL, z double precision NOT NULL,
  qx double precision NOT NULL, qy double precision NOT NULL, qz double precision NOT NULL,
  qw double precision NOT NULL, yaw double precision NOT NULL,
  tile_ix bigint NOT NULL, tile_iy bigint NOT NULL,
  geom geometry(Point) NOT NULL);
CREATE INDEX vertices_by_session ON vertices(session_id, stamp_ns);
CREATE INDEX vertices_geom ON vertices USING gist(geom);
CREATE TABLE layers(id bigserial PRIMARY KEY, name text NOT NULL UNIQUE, kind integer NOT NULL);
CREATE SEQUENCE element_ids;
)sql";

bool CreateLayerTable(Impl* impl, std::int64_t id, std::string* error) {
  const std::string t = LayerTable(id);
  return RunPlain(impl,
                  "CREATE TABLE " + t +
                      "(id bigint PRIMARY KEY DEFAULT nextval('element_ids'),"
                      " session_id bigint NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,"
                      " vertex_id bigint REFERENCES vertices(id) ON DELETE CASCADE,"
                      " tile_ix bigint NOT NULL, tile_iy bigint NOT NULL,"
                      " observations integer NOT NULL DEFAULT 0, data bytea NOT NULL,"
                      " min_x double precision NOT NULL, min_y double precision NOT NULL,"
                      " min_z double precision NOT NULL, max_x double precision NOT NULL,"
                      " max_y double precision NOT NULL, max_z double precision NOT NULL,"
                      " box geometry NOT NULL);"
                      "CREATE INDEX " + t + "_box ON " + t + " USING gist(box);"
                      "CREATE INDEX " + t + "_session ON " + t + "(session_id);"
                      "CREATE INDEX " + t + "_vertex ON " + t + "(vertex_id);",
                  "creating the table of layer " + std::to_string(id), error);
}

/// Little-endian WKB (what PostGIS's binary input reads) of a point and of the polygon that
/// ST_MakeEnvelope makes of a box: SRID 0, local metres of M.
void WkbUint32(std::string* out, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) out->push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}
void WkbDouble(std::string* out, double v) {
  std::uint64_t bits = 0;
  std::memcpy(&bits, &v, sizeof(bits));
  for (int i = 0; i < 8; ++i) out->push_back(static_cast<char>((bits >> (8 * i)) & 0xff));
}
std::string WkbPoint(double x, double y) {
  std::string out(1, '\x01');
  WkbUint32(&out, 1);
  WkbDouble(&out, x);
  WkbDouble(&out, y);
  return out;
}
std::string WkbEnvelope(double min_x, double min_y, double max_x, double max_y) {
  std::string out(1, '\x01');
  WkbUint32(&out, 3);  // polygon
  WkbUint32(&out, 1);  // one ring
  WkbUint32(&out, 5);
  const double ring[5][2] = {
      {min_x, min_y}, {min_x, max_y}, {max_x, max_y}, {max_x, min_y}, {min_x, min_y}};
  for (const auto& p : ring) WkbDouble(&out, p[0]), WkbDouble(&out, p[1]);
  return out;
}

/// The queue of a table's rows (created on first use).
PgCopyRows* Pending(Impl* impl, std::int64_t layer_id) {
  auto it = impl->pg_pending.find(layer_id);
  if (it == impl->pg_pending.end()) {
    const std::string columns =
        layer_id < 0
            ? std::string("vertices(id, session_id, stamp_ns, x, y, z, qx, qy, qz, qw, yaw,"
                          " tile_ix, tile_iy, geom)")
            : LayerTable(layer_id) +
                  "(id, session_id, vertex_id, tile_ix, tile_iy, observations, data, min_x,"
                  " min_y, min_z, max_x, max_y, max_z, box)";
    it = impl->pg_pending.emplace(layer_id, PgCopyRows(columns)).first;
  }
  return &it->second;
}

/// Sends the queue when it has grown past kBatchBytes (`before`: its size before the last row).
bool Queued(Impl* impl, std::size_t before, const PgCopyRows& rows, std::string* error) {
  impl->pg_pending_bytes += rows.bytes() - before;
  return impl->pg_pending_bytes < kBatchBytes || Flush(impl, error);
}

/// The writers' lock on the state they share: the layer list, landmarks re-observed by several
/// sessions and the geo-reference. A writer takes it at its first such change and holds it to its
/// commit, so those changes are serialized (no update lost) while writers that only add their own
/// rows run in parallel. One lock for all three: writers cannot deadlock over them.
bool LockShared(Impl* impl, std::string* error) {
  if (impl->pg_shared_lock) return true;
  if (!Run(impl, "SELECT pg_advisory_xact_lock(hashtext('mozard-map shared state'))", {},
           "waiting for the writers' shared-state lock", nullptr, error)) {
    return false;
  }
  impl->pg_shared_lock = true;
  return true;
}

std::string ConnectFailure(const std::string& why) {
  if (why.find("password") != std::string::npos ||
      why.find("authentication") != std::string::npos) {
    return "authentication failed (check the user and password): " + why;
  }
  if (why.find("does not exist") != std::string::npos) return "no such database: " + why;
  return "cannot reach the server: " + why;
}

bool Connect(Impl* impl, const ConnectionOptions& c, std::string* error) {
  impl->pg = std::make_unique<PgConnection>();
  std::string why;
  if (!impl->pg->Connect(impl->path, std::max(1, (c.busy_timeout_ms + 999) / 1000), &why)) {
    impl->pg.reset();
    impl->status = OpenStatus::kMissingFile;
    return SetError(error, impl->display + ": " + ConnectFailure(why));
  }
  // The busy timeout is the lock timeout; durable commits unless asked otherwise.
  const std::string setup = "SET lock_timeout = " + std::to_string(c.busy_timeout_ms) +
                            "; SET synchronous_commit = " +
                            (c.synchronous_full ? "on" : "off") +
                            "; SET client_min_messages = warning";
  if (!RunPlain(impl, setup, "configuring the connection", error)) {
    impl->status = OpenStatus::kFailed;
    return false;
  }
  return true;
}

/// The schema version, or 0 when the database has no schema_version table.
bool SchemaVersion(Impl* impl, int* version, std::string* error) {
  PgResult r;
  if (!Run(impl, "SELECT to_regclass('schema_version') IS NOT NULL", {}, "reading the schema",
           &r, error)) {
    return false;
  }
  *version = 0;
  if (r.rows() != 1 || r.Text(0, 0) != "t") return true;
  if (!Run(impl, "SELECT version FROM schema_version", {}, "reading the schema version", &r,
           error)) {
    return false;
  }
  *version = r.rows() == 1 ? static_cast<int>(r.Int(0, 0)) : -1;
  return true;
}

MapVertex ReadVertex(const PgResult& r, int row) {
  MapVertex v;
  v.id = VertexId(r.Int(row, 0));
  v.session = SessionId(r.Int(row, 1));
  v.stamp = Stamp(r.Int(row, 2));
  const Eigen::Vector3d t(r.Double(row, 3), r.Double(row, 4), r.Double(row, 5));
  const Eigen::Quaterniond q(r.Double(row, 9), r.Double(row, 6), r.Double(row, 7),
                             r.Double(row, 8));
  v.T_MB = Pose(q, t);
  return v;
}

constexpr const char* kVertexColumns = "id, session_id, stamp_ns, x, y, z, qx, qy, qz, qw";

bool Decode(int kind, const std::vector<std::uint8_t>& data, ElementId id, SessionId session,
            VertexId vertex, int observations, const std::string& layer, QueryResult* result) {
  switch (kind) {
    case kSpline: {
      CurbSpline s;
      s.id = id, s.session = session, s.source_vertex = vertex;
      if (!DecodeSpline(data.data(), data.size(), &s)) return false;
      result->curb_splines.push_back(std::move(s));
      return true;
    }
    case kPoints: {
      CurbPoints p;
      p.id = id, p.session = session, p.source_vertex = vertex;
      if (!DecodePoints(data.data(), data.size(), &p)) return false;
      result->curb_points.push_back(std::move(p));
      return true;
    }
    case kLandmark: {
      VisualLandmark l;
      l.id = LandmarkId(id.value), l.session = session, l.source_vertex = vertex;
      l.observation_count = observations;
      if (!DecodeLandmark(data.data(), data.size(), &l)) return false;
      result->landmarks.push_back(std::move(l));
      return true;
    }
    case kGeneric: {
      GenericElement g;
      g.id = id, g.session = session, g.source_vertex = vertex, g.layer = layer;
      if (!DecodeGeneric(data.data(), data.size(), &g)) return false;
      result->generic.push_back(std::move(g));
      return true;
    }
    default:
      return false;
  }
}

/// The exact box of a decoded payload (min xyz, max xyz); false when it does not decode.
bool GeometryBox(int kind, const std::vector<std::uint8_t>& data, double box[6]) {
  switch (kind) {
    case kSpline: {
      CurbSpline s;
      if (!DecodeSpline(data.data(), data.size(), &s)) return false;
      BoundingBox(s, box);
      return true;
    }
    case kPoints: {
      CurbPoints p;
      if (!DecodePoints(data.data(), data.size(), &p)) return false;
      BoundingBox(p, box);
      return true;
    }
    case kLandmark: {
      VisualLandmark l;
      if (!DecodeLandmark(data.data(), data.size(), &l)) return false;
      BoundingBox(l, box);
      return true;
    }
    default: {
      GenericElement g;
      if (!DecodeGeneric(data.data(), data.size(), &g)) return false;
      for (int i = 0; i < 3; ++i) box[i] = g.box_min[i], box[i + 3] = g.box_max[i];
      return true;
    }
  }
}

}  // namespace

bool Create(Impl* impl, const MapCreateOptions& options, const ConnectionOptions& connection,
            std::string* error) {
  if (!Connect(impl, connection, error)) return false;
  int version = 0;
  if (!SchemaVersion(impl, &version, error)) return false;
  if (version != 0) {
    impl->status = OpenStatus::kExists;
    return SetError(error, impl->display +
                               ": the database holds a map already (drop its tables or choose "
                               "another database)");
  }
  std::string why;
  if (!impl->pg->Exec("CREATE EXTENSION IF NOT EXISTS postgis", "", &why)) {
    impl->status = OpenStatus::kFailed;
    return SetError(error, impl->display +
                               ": PostGIS is not available in the database (install "
                               "postgresql-15-postgis-3 and run CREATE EXTENSION postgis as the "
                               "database owner): " + why);
  }
  if (!RunPlain(impl, "BEGIN", "starting the transaction", error)) return false;
  // Two processes creating the same map: the second waits here, then finds the schema.
  if (!RunPlain(impl, "SELECT pg_advisory_xact_lock(hashtext('mozard-map schema'))",
                "locking the schema", error) ||
      !SchemaVersion(impl, &version, error)) {
    Rollback(impl);
    return false;
  }
  if (version != 0) {
    Rollback(impl);
    impl->status = OpenStatus::kExists;
    return SetError(error, impl->display + ": the database holds a map already");
  }
  bool ok = RunPlain(impl, kSchema, "creating the schema", error);
  PgResult r;
  for (const auto& [name, kind] : {std::pair<const char*, int>{layers::kCurbSplines, kSpline},
                                   {layers::kCurbPoints, kPoints},
                                   {layers::kLandmarks, kLandmark}}) {
    if (!ok) break;
    ok = Run(impl, "INSERT INTO layers(name, kind) VALUES ($1, $2) RETURNING id",
             PgParams().Add(std::string(name)).Add(kind), "adding the built-in layers", &r,
             error) &&
         CreateLayerTable(impl, r.Int(0, 0), error);
  }
  std::vector<std::pair<std::string, std::string>> meta = {
      {"format", "mozard-map"}, {"name", options.name}, {"created", NowUtc()},
      {"tile_size_m", Num(options.tile_size_m)}, {"origin_x", Num(options.origin_x)},
      {"origin_y", Num(options.origin_y)}};
  if (options.geo_reference) {
    meta.push_back({"geo_latitude_deg", Num(options.geo_reference->latitude_deg)});
    meta.push_back({"geo_longitude_deg", Num(options.geo_reference->longitude_deg)});
    meta.push_back({"geo_altitude_m", Num(options.geo_reference->altitude_m)});
  }
  for (const auto& kv : meta) {
    if (!ok) break;
    ok = Run(impl, "INSERT INTO meta(key, value) VALUES ($1, $2)",
             PgParams().Add(kv.first).Add(kv.second), "writing meta", nullptr, error);
  }
  ok = ok && Run(impl, "INSERT INTO schema_version(version) VALUES ($1)",
                 PgParams().Add(kSchemaVersion), "writing the schema version", nullptr, error);
  if (!ok || !Commit(impl, error)) {
    Rollback(impl);
    if (impl->status == OpenStatus::kOk) impl->status = OpenStatus::kFailed;
    return false;
  }
  impl->info.schema_version = kSchemaVersion;
  if (!LoadInfo(impl, error) || !LoadLayers(impl, error)) {
    impl->status = OpenStatus::kFailed;
    return false;
  }
  impl->status = OpenStatus::kOk;
  return true;
}

bool Open(Impl* impl, const ConnectionOptions& connection, std::string* error) {
  if (!Connect(impl, connection, error)) return false;
  int version = 0;
  if (!SchemaVersion(impl, &version, error)) return false;
  if (version == 0) {
    impl->status = OpenStatus::kNotAMap;
    return SetError(error, impl->display +
                               ": not a MOZARD map (the database has no schema_version table; "
                               "mozard-map create makes one)");
  }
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
  if (version < kSchemaVersion) {
    // The PostgreSQL backend starts at version 3: an older version is not one it wrote.
    impl->status = OpenStatus::kNotAMap;
    return SetError(error, impl->display + ": schema version " + std::to_string(version) +
                               " was never written by a PostgreSQL map (it starts at 3)");
  }
  if (impl->read_only && !RunPlain(impl, "SET default_transaction_read_only = on",
                                   "making the connection read-only", error)) {
    return false;
  }
  impl->info.schema_version = kSchemaVersion;
  if (!LoadInfo(impl, error) || !LoadLayers(impl, error)) {
    if (impl->status == OpenStatus::kOk) impl->status = OpenStatus::kNotAMap;
    return false;
  }
  impl->status = OpenStatus::kOk;
  return true;
}

bool LoadInfo(Impl* impl, std::string* error) {
  PgResult r;
  if (!Run(impl, "SELECT key, value FROM meta", {}, "reading meta", &r, error)) return false;
  std::map<std::string, std::string> meta;
  for (int i = 0; i < r.rows(); ++i) meta[r.Text(i, 0)] = r.Text(i, 1);
  bool ok = meta["format"] == "mozard-map";
  auto num = [&](const std::string& key) {
    char* end = nullptr;
    const std::string& s = meta[key];
    const double v = std::strtod(s.c_str(), &end);
    if (s.empty() || *end != '\0') ok = false;
    return v;
  };
  impl->info.tile_size_m = num("tile_size_m");
  impl->info.origin_x = num("origin_x");
  impl->info.origin_y = num("origin_y");
  impl->info.name = meta["name"];
  impl->info.created = meta["created"];
  impl->info.geo_reference.reset();
  if (meta.count("geo_latitude_deg")) {
    GeoReference g;
    g.latitude_deg = num("geo_latitude_deg");
    g.longitude_deg = num("geo_longitude_deg");
    g.altitude_m = num("geo_altitude_m");
    impl->info.geo_reference = g;
  }
  if (!ok || !(impl->info.tile_size_m > 0)) {
    impl->status = OpenStatus::kNotAMap;
    return SetError(error, impl->display + ": the meta table is not that of a MOZARD map");
  }
  return true;
}

bool LoadLayers(Impl* impl, std::string* error) {
  const std::int64_t version = DataVersion(impl);
  PgResult r;
  if (!Run(impl, "SELECT id, name, kind FROM layers", {}, "reading layers", &r, error)) {
    return false;
  }
  impl->layers_by_name.clear();
  impl->layers_by_id.clear();
  for (int i = 0; i < r.rows(); ++i) {
    Impl::Layer l{r.Int(i, 0), r.Text(i, 1), static_cast<int>(r.Int(i, 2))};
    impl->layers_by_name[l.name] = l;
    impl->layers_by_id[l.id] = l;
  }
  impl->layers_data_version = version;
  return true;
}

std::int64_t DataVersion(const Impl* impl) {
  // Every write adds or removes a session, and session ids are never reused: the count, the
  // largest and the sum of the ids change with every commit of any connection.
  PgResult r;
  std::string ignored;
  if (!impl->pg->Query("SELECT count(*), coalesce(max(id), 0), coalesce(sum(id), 0) FROM sessions",
                       {}, "", &r, &ignored) ||
      r.rows() != 1) {
    return -1;
  }
  const auto n = static_cast<std::uint64_t>(r.Int(0, 0));
  const auto max = static_cast<std::uint64_t>(r.Int(0, 1));
  const auto sum = static_cast<std::uint64_t>(r.Int(0, 2));
  return static_cast<std::int64_t>((n * 0x9E3779B97F4A7C15ull) ^ (max << 20) ^ (sum * 1000003ull)) &
         0x3fffffffffffffffll;
}

bool LayerId(Impl* impl, const std::string& name, int create_kind, std::int64_t* id,
             std::string* error) {
  auto known = impl->layers_by_name.find(name);
  if (known == impl->layers_by_name.end() && create_kind > 0) {
    // Two writers registering the same layer: the second waits for the first's commit here and
    // then finds its row (READ COMMITTED reads what committed before each statement).
    PgResult r;
    if (!LockShared(impl, error) ||
        !Run(impl, "SELECT id, kind FROM layers WHERE name = $1", PgParams().Add(name),
             "reading layers", &r, error)) {
      return false;
    }
    if (r.rows() == 1) {
      Impl::Layer l{r.Int(0, 0), name, static_cast<int>(r.Int(0, 1))};
      impl->layers_by_name[name] = l;
      impl->layers_by_id[l.id] = l;
      known = impl->layers_by_name.find(name);
    }
  }
  if (known != impl->layers_by_name.end()) {
    if (create_kind > 0 && known->second.kind != create_kind) {
      return SetError(error, "layer '" + name + "' holds elements of another type");
    }
    *id = known->second.id;
    return true;
  }
  if (create_kind <= 0) return SetError(error, "no layer '" + name + "' in the map");
  PgResult r;
  if (!Run(impl, "INSERT INTO layers(name, kind) VALUES ($1, $2) RETURNING id",
           PgParams().Add(name).Add(create_kind), "registering layer '" + name + "'", &r,
           error) ||
      !CreateLayerTable(impl, r.Int(0, 0), error)) {
    return false;
  }
  Impl::Layer l{r.Int(0, 0), name, create_kind};
  impl->layers_by_name[name] = l;
  impl->layers_by_id[l.id] = l;
  *id = l.id;
  return true;
}

bool QueryBox(const Impl* impl, const Box& q, const std::set<std::int64_t>& layer_ids,
              const std::set<std::int64_t>& sessions, const Disc* disc, QueryResult* result,
              BoxedResult* boxed, std::string* error) {
  std::vector<const Impl::Layer*> wanted;
  if (layer_ids.empty()) {
    for (const auto& kv : impl->layers_by_name) wanted.push_back(&kv.second);
  } else {
    for (std::int64_t id : layer_ids) {
      auto it = impl->layers_by_id.find(id);
      if (it != impl->layers_by_id.end()) wanted.push_back(&it->second);
    }
  }
  const bool everywhere = !std::isfinite(q[0]) || !std::isfinite(q[1]) || !std::isfinite(q[2]) ||
                          !std::isfinite(q[3]);
  for (const Impl::Layer* layer : wanted) {
    const std::string columns =
        "SELECT id, session_id, vertex_id, observations, data, min_x, min_y, max_x, max_y FROM " +
        LayerTable(layer->id);
    PgResult r;
    bool ok;
    if (everywhere) {
      // Only SessionElements asks for the whole plane, always for one session.
      std::string list;
      for (std::int64_t s : sessions) list += (list.empty() ? "" : ",") + std::to_string(s);
      ok = Run(impl, columns + " WHERE session_id = ANY($1::bigint[])",
               PgParams().Add("{" + list + "}"), "querying elements", &r, error);
    } else {
      // The GiST index finds the candidates; the same comparisons as the SQLite R*Tree query
      // then make the result identical on both backends.
      ok = Run(impl,
               columns +
                   " WHERE box && ST_MakeEnvelope($1, $2, $3, $4)"
                   " AND max_x >= $1 AND min_x <= $3 AND max_y >= $2 AND min_y <= $4",
               PgParams().Add(q[0]).Add(q[1]).Add(q[2]).Add(q[3]), "querying elements", &r,
               error);
    }
    if (!ok) return false;
    for (int i = 0; i < r.rows(); ++i) {
      const std::int64_t session_id = r.Int(i, 1);
      if (!sessions.empty() && !sessions.count(session_id)) continue;
      const Box box{r.Double(i, 5), r.Double(i, 6), r.Double(i, 7), r.Double(i, 8)};
      if (disc && !BoxMeetsDisc(box[0], box[1], box[2], box[3], *disc)) continue;
      const ElementId id(r.Int(i, 0));
      const VertexId vertex(r.IsNull(i, 2) ? -1 : r.Int(i, 2));
      if (!Decode(layer->kind, r.Bytes(i, 4), id, SessionId(session_id), vertex,
                  static_cast<int>(r.Int(i, 3)), layer->name, result)) {
        return SetError(error, impl->display + ": element " + std::to_string(id.value) +
                                   " of layer '" + layer->name + "': corrupt payload");
      }
      if (boxed) {
        switch (layer->kind) {
          case kSpline:
            boxed->spline_boxes.push_back(box);
            break;
          case kPoints:
            boxed->points_boxes.push_back(box);
            break;
          case kLandmark:
            boxed->landmark_boxes.push_back(box);
            break;
          default:
            boxed->generic_boxes.push_back(box);
            boxed->generic_layer_ids.push_back(layer->id);
        }
      }
    }
  }
  return true;
}

bool VerticesInBox(const Impl* impl, const Box& q, const std::set<std::int64_t>& sessions,
                   std::vector<MapVertex>* vertices, std::string* error) {
  PgResult r;
  if (!Run(impl,
           std::string("SELECT ") + kVertexColumns +
               " FROM vertices WHERE geom && ST_MakeEnvelope($1, $2, $3, $4)"
               " AND x >= $1 AND x <= $3 AND y >= $2 AND y <= $4",
           PgParams().Add(q[0]).Add(q[1]).Add(q[2]).Add(q[3]), "querying vertices", &r, error)) {
    return false;
  }
  for (int i = 0; i < r.rows(); ++i) {
    if (!sessions.empty() && !sessions.count(r.Int(i, 1))) continue;
    vertices->push_back(ReadVertex(r, i));
  }
  return true;
}

bool Sessions(const Impl* impl, std::vector<SessionRecord>* sessions, std::string* error) {
  PgResult r;
  if (!Run(impl,
           "SELECT id, name, date, conditions, added, vertex_count, element_count FROM sessions"
           " ORDER BY id",
           {}, "reading sessions", &r, error)) {
    return false;
  }
  sessions->clear();
  for (int i = 0; i < r.rows(); ++i) {
    SessionRecord s;
    s.id = SessionId(r.Int(i, 0));
    s.name = r.Text(i, 1);
    s.date = r.Text(i, 2);
    const auto j = nlohmann::json::parse(r.Text(i, 3), nullptr, false);
    if (j.is_array()) {
      for (const auto& c : j) {
        if (c.is_string()) s.conditions.push_back(c.get<std::string>());
      }
    }
    s.added = r.Text(i, 4);
    s.vertex_count = r.Int(i, 5);
    s.element_count = r.Int(i, 6);
    sessions->push_back(std::move(s));
  }
  return true;
}

bool SessionVertices(const Impl* impl, SessionId session, std::vector<MapVertex>* vertices,
                     std::string* error) {
  PgResult r;
  if (!Run(impl,
           std::string("SELECT ") + kVertexColumns +
               " FROM vertices WHERE session_id = $1 ORDER BY stamp_ns",
           PgParams().Add(session.value), "reading vertices", &r, error)) {
    return false;
  }
  for (int i = 0; i < r.rows(); ++i) vertices->push_back(ReadVertex(r, i));
  return true;
}

bool Tiles(const Impl* impl, std::vector<TileKey>* tiles, std::string* error) {
  std::string sql = "SELECT tile_ix, tile_iy FROM vertices";
  for (const auto& kv : impl->layers_by_id) {
    sql += " UNION SELECT tile_ix, tile_iy FROM " + LayerTable(kv.first);
  }
  PgResult r;
  if (!Run(impl, "SELECT * FROM (" + sql + ") t ORDER BY 1, 2", {}, "reading tiles", &r, error)) {
    return false;
  }
  for (int i = 0; i < r.rows(); ++i) tiles->push_back({r.Int(i, 0), r.Int(i, 1)});
  return true;
}

bool Stats(const Impl* impl, MapStats* stats, std::string* error) {
  std::vector<SessionRecord> sessions;
  if (!Sessions(impl, &sessions, error)) return false;
  std::map<std::int64_t, SessionStats*> by_id;
  stats->sessions.reserve(sessions.size());
  for (auto& s : sessions) {
    stats->sessions.push_back({});
    stats->sessions.back().session = s;
    by_id[s.id.value] = &stats->sessions.back();
  }
  // Bytes per row outside the payload, measured from each table's relation size (table, TOAST,
  // indexes) minus its payload bytes, split over its rows.
  PgResult r;
  std::map<std::string, LayerStats> totals;
  for (const auto& kv : impl->layers_by_name) totals[kv.first].layer = kv.first;
  for (const auto& kv : impl->layers_by_id) {
    const std::string t = LayerTable(kv.first);
    PgResult size;
    if (!Run(impl,
             "SELECT pg_total_relation_size('" + t + "'), count(*),"
             " coalesce(sum(octet_length(data)), 0) FROM " + t,
             {}, "measuring layer '" + kv.second.name + "'", &size, error) ||
        !Run(impl,
             "SELECT session_id, count(*), sum(octet_length(data)) FROM " + t +
                 " GROUP BY session_id",
             {}, "counting elements", &r, error)) {
      return false;
    }
    const std::int64_t n = size.Int(0, 1);
    const double per_row =
        n ? static_cast<double>(size.Int(0, 0) - size.Int(0, 2)) / static_cast<double>(n) : 0.0;
    for (int i = 0; i < r.rows(); ++i) {
      auto session = by_id.find(r.Int(i, 0));
      if (session == by_id.end()) continue;
      LayerStats ls;
      ls.layer = kv.second.name;
      ls.elements = r.Int(i, 1);
      ls.payload_bytes = r.Int(i, 2);
      ls.bytes = ls.payload_bytes + std::llround(per_row * static_cast<double>(ls.elements));
      session->second->layers.push_back(ls);
      session->second->bytes += ls.bytes;
      totals[ls.layer].elements += ls.elements;
      totals[ls.layer].payload_bytes += ls.payload_bytes;
      totals[ls.layer].bytes += ls.bytes;
    }
  }
  for (auto& kv : totals) stats->layers.push_back(kv.second);
  if (!Run(impl, "SELECT pg_total_relation_size('vertices'), count(*) FROM vertices", {},
           "measuring vertices", &r, error)) {
    return false;
  }
  const double vertex_row_bytes =
      r.Int(0, 1) ? static_cast<double>(r.Int(0, 0)) / static_cast<double>(r.Int(0, 1)) : 0.0;
  if (!Run(impl, "SELECT session_id, x, y FROM vertices ORDER BY session_id, stamp_ns", {},
           "reading vertices", &r, error)) {
    return false;
  }
  std::vector<PathPoint> points(static_cast<std::size_t>(r.rows()));
  for (int i = 0; i < r.rows(); ++i) {
    points[static_cast<std::size_t>(i)] = {r.Int(i, 0), r.Double(i, 1), r.Double(i, 2)};
  }
  AccumulatePaths(points, by_id, stats);
  for (auto& s : stats->sessions) {
    s.bytes += std::llround(vertex_row_bytes * static_cast<double>(s.vertices));
  }
  std::vector<TileKey> tiles;
  if (!Tiles(impl, &tiles, error)) return false;
  stats->tiles = static_cast<std::int64_t>(tiles.size());
  if (!Run(impl, "SELECT pg_database_size(current_database())", {}, "measuring the database", &r,
           error)) {
    return false;
  }
  stats->file_bytes = r.Int(0, 0);
  stats->bytes_measured = true;
  return true;
}

bool Check(const Impl* impl, CheckReport* report, std::string* error) {
  auto problem = [&](const std::string& p) {
    report->ok = false;
    if (report->problems.size() < 50) report->problems.push_back(p);
  };
  auto* self = const_cast<Impl*>(impl);
  // One snapshot for all the checks.
  if (!RunPlain(self, "BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY", "starting the check",
                error)) {
    return false;
  }
  struct End {
    Impl* impl;
    ~End() { Rollback(impl); }
  } end{self};
  report->notes.push_back("foreign keys: enforced by PostgreSQL");
  PgResult r;
  std::int64_t elements = 0, bad = 0, corrupt = 0, box_mismatch = 0;
  for (const auto& kv : impl->layers_by_id) {
    const std::string t = LayerTable(kv.first);
    if (!Run(impl,
             "SELECT id, data, min_x, min_y, min_z, max_x, max_y, max_z,"
             " ST_XMin(box) = min_x AND ST_YMin(box) = min_y AND ST_XMax(box) = max_x"
             " AND ST_YMax(box) = max_y FROM " + t,
             {}, "reading layer '" + kv.second.name + "'", &r, error)) {
      return false;
    }
    elements += r.rows();
    for (int i = 0; i < r.rows(); ++i) {
      double box[6];
      if (!GeometryBox(kv.second.kind, r.Bytes(i, 1), box)) {
        if (corrupt++ < 5) problem("element " + std::to_string(r.Int(i, 0)) + ": corrupt payload");
        continue;
      }
      bool contains = true;
      for (int k = 0; k < 3; ++k) {
        contains = contains && r.Double(i, 2 + k) <= box[k] && r.Double(i, 5 + k) >= box[k + 3];
      }
      if (!contains && bad++ < 5) {
        problem("element " + std::to_string(r.Int(i, 0)) + ": its box does not contain it");
      }
      if (r.Text(i, 8) != "t" && box_mismatch++ < 5) {
        problem("element " + std::to_string(r.Int(i, 0)) +
                ": its PostGIS box differs from its box columns");
      }
    }
  }
  if (corrupt > 5) problem(std::to_string(corrupt) + " corrupt elements in all");
  if (bad > 5) problem(std::to_string(bad) + " bad boxes in all");
  if (!Run(impl,
           "SELECT id FROM vertices WHERE ST_X(geom) <> x OR ST_Y(geom) <> y LIMIT 5", {},
           "checking vertices", &r, error)) {
    return false;
  }
  for (int i = 0; i < r.rows(); ++i) {
    problem("vertex " + std::to_string(r.Int(i, 0)) + ": its PostGIS point differs from x, y");
  }
  PgResult vc;
  if (!Run(impl, "SELECT count(*) FROM vertices", {}, "counting vertices", &vc, error)) {
    return false;
  }
  report->notes.push_back("GiST: " + std::to_string(elements) + " elements, " +
                          std::to_string(vc.Int(0, 0)) + " vertices checked");
  // Sessions are complete; elements refer to vertices of their own session.
  std::string counts = "SELECT s.id, s.name, s.vertex_count, s.element_count,"
                       " (SELECT count(*) FROM vertices v WHERE v.session_id = s.id), 0";
  std::string cross = "SELECT 0";
  for (const auto& kv : impl->layers_by_id) {
    const std::string t = LayerTable(kv.first);
    counts += " + (SELECT count(*) FROM " + t + " e WHERE e.session_id = s.id)";
    cross += " + (SELECT count(*) FROM " + t +
             " e JOIN vertices v ON v.id = e.vertex_id WHERE v.session_id <> e.session_id)";
  }
  if (!Run(impl, counts + " FROM sessions s", {}, "checking sessions", &r, error)) return false;
  for (int i = 0; i < r.rows(); ++i) {
    if (r.Int(i, 2) != r.Int(i, 4) || r.Int(i, 3) != r.Int(i, 5)) {
      problem("session '" + r.Text(i, 1) + "': " + std::to_string(r.Int(i, 4)) + " of " +
              std::to_string(r.Int(i, 2)) + " vertices, " + std::to_string(r.Int(i, 5)) + " of " +
              std::to_string(r.Int(i, 3)) + " elements (incomplete)");
    }
  }
  report->notes.push_back("sessions: " + std::to_string(r.rows()) + " checked for completeness");
  if (!Run(impl, cross, {}, "checking source vertices", &r, error)) return false;
  if (r.Int(0, 0)) {
    problem(std::to_string(r.Int(0, 0)) + " elements tied to a vertex of another session");
  }
  int version = 0;
  if (!SchemaVersion(self, &version, error)) return false;
  if (version != kSchemaVersion) {
    problem("schema version " + std::to_string(version) + ", expected " +
            std::to_string(kSchemaVersion));
  }
  report->notes.push_back("schema version " + std::to_string(version));
  return true;
}

bool RemoveSession(Impl* impl, SessionId session, std::string* error) {
  if (!Begin(impl, error)) return false;
  PgResult r;
  // The cascades remove its vertices and the elements of every layer.
  if (!Run(impl, "DELETE FROM sessions WHERE id = $1 RETURNING id", PgParams().Add(session.value),
           "removing the session", &r, error)) {
    Rollback(impl);
    return false;
  }
  if (r.rows() != 1) {
    Rollback(impl);
    return SetError(error, "no session with id " + std::to_string(session.value));
  }
  if (!Commit(impl, error)) {
    Rollback(impl);
    return false;
  }
  return true;
}

bool Vacuum(Impl* impl, std::string* error) {
  return RunPlain(impl, "VACUUM ANALYZE", "vacuum", error);
}

bool Begin(Impl* impl, std::string* error) {
  impl->pg_shared_lock = false;
  DropPending(impl);
  return RunPlain(impl, "BEGIN", "starting the transaction", error);
}

bool Commit(Impl* impl, std::string* error) {
  impl->pg_shared_lock = false;
  const bool ok = RunPlain(impl, "COMMIT", "committing", error);  // sends the queued rows first
  DropPending(impl);
  return ok;
}

void Rollback(Impl* impl) {
  impl->pg_shared_lock = false;
  DropPending(impl);
  if (impl->pg && PQtransactionStatus(impl->pg->get()) != PQTRANS_IDLE) {
    std::string ignored;
    impl->pg->Exec("ROLLBACK", "", &ignored);
  }
}

bool InsertSession(Impl* impl, const SessionRecord& record, std::int64_t vertex_count,
                   std::int64_t* id, bool* exists, std::string* error) {
  *exists = false;
  PgResult r;
  std::string state;
  nlohmann::json conditions = record.conditions;
  // A name taken by a writer that has not committed yet: this insert waits for it (the unique
  // index), then fails when it committed.
  if (!impl->pg->Query(
          "INSERT INTO sessions(name, date, conditions, added, vertex_count)"
          " VALUES ($1, $2, $3, $4, $5) RETURNING id",
          PgParams().Add(record.name).Add(record.date).Add(conditions.dump()).Add(NowUtc()).Add(
              vertex_count),
          "adding the session", &r, error, &state)) {
    if (state == "23505") {
      *exists = true;
    } else {
      SetStatus(impl, state);
    }
    if (error) *error = impl->display + ": " + *error;
    return false;
  }
  *id = r.Int(0, 0);
  return true;
}

bool InsertVertices(Impl* impl, std::int64_t session, const std::vector<MapVertex>& vertices,
                    std::vector<std::int64_t>* ids, std::string* error) {
  ids->clear();
  if (vertices.empty()) return true;
  PgResult r;
  if (!Run(impl,
           "SELECT nextval(pg_get_serial_sequence('vertices', 'id'))"
           " FROM generate_series(1, $1)",
           PgParams().Add(static_cast<std::int64_t>(vertices.size())), "numbering the vertices",
           &r, error)) {
    return false;
  }
  if (r.rows() != static_cast<int>(vertices.size())) {
    return SetError(error, impl->display + ": numbering the vertices: the server gave " +
                               std::to_string(r.rows()) + " ids for " +
                               std::to_string(vertices.size()));
  }
  PgCopyRows* rows = Pending(impl, -1);
  const std::size_t before = rows->bytes();
  for (std::size_t i = 0; i < vertices.size(); ++i) {
    const MapVertex& v = vertices[i];
    const Eigen::Vector3d& t = v.T_MB.translation();
    const Eigen::Quaterniond& q = v.T_MB.rotation();
    const TileKey tile = impl->TileOf(t.x(), t.y());
    const std::int64_t id = r.Int(static_cast<int>(i), 0);
    ids->push_back(id);
    rows->BeginRow(14);
    rows->Int8(id);
    rows->Int8(session);
    rows->Int8(v.stamp.ns);
    for (double c : {t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w(), v.T_MB.yaw()}) {
      rows->Float8(c);
    }
    rows->Int8(tile.ix);
    rows->Int8(tile.iy);
    const std::string geom = WkbPoint(t.x(), t.y());
    rows->Bytes(geom.data(), geom.size());
  }
  return Queued(impl, before, *rows, error);
}

bool InsertElement(Impl* impl, std::int64_t layer_id, std::int64_t session, VertexId vertex,
                   const double box[6], const std::vector<std::uint8_t>& data, int observations,
                   std::int64_t* id, std::string* error) {
  if (impl->pg_next_free == impl->pg_free_ids.size()) {
    // Ids come from the sequence all writers share, a growing chunk per round trip (a chunk's
    // unused ids stay unused, like those of a rolled back transaction).
    impl->pg_id_chunk = std::clamp(impl->pg_id_chunk * 2, kFirstIdChunk, kMaxIdChunk);
    PgResult r;
    if (!Run(impl, "SELECT nextval('element_ids') FROM generate_series(1, $1)",
             PgParams().Add(static_cast<std::int64_t>(impl->pg_id_chunk)),
             "numbering the elements", &r, error)) {
      return false;
    }
    impl->pg_free_ids.clear();
    impl->pg_next_free = 0;
    for (int i = 0; i < r.rows(); ++i) impl->pg_free_ids.push_back(r.Int(i, 0));
    if (impl->pg_free_ids.empty()) {
      return SetError(error, impl->display + ": numbering the elements: no id from the server");
    }
  }
  *id = impl->pg_free_ids[impl->pg_next_free++];
  // The same float-rounded (outward) boxes as the SQLite R*Tree: queries give the same elements.
  double b[6];
  for (int i = 0; i < 3; ++i) {
    b[i] = static_cast<double>(FloatDown(box[i]));
    b[i + 3] = static_cast<double>(FloatUp(box[i + 3]));
  }
  const TileKey tile = impl->TileOf(0.5 * (box[0] + box[3]), 0.5 * (box[1] + box[4]));
  PgCopyRows* rows = Pending(impl, layer_id);
  const std::size_t before = rows->bytes();
  rows->BeginRow(14);
  rows->Int8(*id);
  rows->Int8(session);
  if (vertex.valid()) {
    rows->Int8(vertex.value);
  } else {
    rows->Null();
  }
  rows->Int8(tile.ix);
  rows->Int8(tile.iy);
  rows->Int4(observations);
  rows->Bytes(data.data(), data.size());
  for (double v : b) rows->Float8(v);
  const std::string geom = WkbEnvelope(b[0], b[1], b[3], b[4]);
  rows->Bytes(geom.data(), geom.size());
  return Queued(impl, before, *rows, error);
}

bool LockLandmark(Impl* impl, std::int64_t layer_id, std::int64_t id,
                  std::vector<std::uint8_t>* data, std::int64_t* observations, bool* found,
                  std::string* error) {
  PgResult r;
  if (!LockShared(impl, error)) return false;
  if (!Run(impl,
           "SELECT data, observations FROM " + LayerTable(layer_id) + " WHERE id = $1 FOR UPDATE",
           PgParams().Add(id), "reading landmark " + std::to_string(id), &r, error)) {
    return false;
  }
  *found = r.rows() == 1;
  if (*found) {
    *data = r.Bytes(0, 0);
    *observations = r.Int(0, 1);
  }
  return true;
}

bool UpdateLandmark(Impl* impl, std::int64_t layer_id, std::int64_t id,
                    const std::vector<std::uint8_t>& data, std::int64_t observations,
                    std::string* error) {
  return Run(impl,
             "UPDATE " + LayerTable(layer_id) + " SET data = $1, observations = $2 WHERE id = $3",
             PgParams().Add(data).Add(observations).Add(id),
             "updating landmark " + std::to_string(id), nullptr, error);
}

bool AdoptGeoReference(Impl* impl, std::int64_t session, const GeoReference& geo, bool* adopted,
                       std::string* error) {
  *adopted = false;
  PgResult r;
  // Serialized with other writers adopting one (the first session's wins).
  if (!LockShared(impl, error) ||
      !Run(impl,
           "SELECT (SELECT count(*) FROM meta WHERE key = 'geo_latitude_deg'),"
           " (SELECT count(*) FROM sessions WHERE id <> $1)",
           PgParams().Add(session), "reading the geo-reference", &r, error)) {
    return false;
  }
  if (r.Int(0, 0) > 0 || r.Int(0, 1) > 0) return true;
  for (const auto& [key, value] :
       {std::pair<const char*, double>{"geo_latitude_deg", geo.latitude_deg},
        {"geo_longitude_deg", geo.longitude_deg},
        {"geo_altitude_m", geo.altitude_m}}) {
    if (!Run(impl, "INSERT INTO meta(key, value) VALUES ($1, $2)",
             PgParams().Add(std::string(key)).Add(Num(value)), "writing the geo-reference",
             nullptr, error)) {
      return false;
    }
  }
  *adopted = true;
  return true;
}

bool FinishSession(Impl* impl, std::int64_t session, std::int64_t elements, std::string* error) {
  return Run(impl, "UPDATE sessions SET element_count = $1 WHERE id = $2",
             PgParams().Add(elements).Add(session), "finishing the session", nullptr, error);
}

}  // namespace mozard::mapdb::internal::pg
