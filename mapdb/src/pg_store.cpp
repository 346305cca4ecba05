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

#include "pg.h"
#include "store_impl.h"

namespace mozard::mapdb::internal {
namespace {

using Impl = MapStore::Impl;

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

/// The table of a layer's elements.
std::string LayerTable(std::int64_t layer_id) { return "elements_" + std::to_string(layer_id); }

class PgBackend final : public StoreBackend {
 public:
  explicit PgBackend(Impl* impl) : StoreBackend(impl) {}

  bool Create(const std::vector<std::pair<std::string, std::string>>& meta,
              const ConnectionOptions& connection, std::string* error) override;
  bool Open(const ConnectionOptions& connection, std::string* error) override;
  bool ReadMeta(std::map<std::string, std::string>* meta, std::string* error) const override;
  bool ReadLayers(std::vector<LayerRow>* layers, std::string* error) const override;
  std::int64_t DataVersion() const override;
  bool ReadLayer(const LayerRow& layer, const Box& box, std::int64_t session,
                 const ElementVisitor& visit, std::string* error) const override;
  bool VerticesInBox(const Box& box, const std::set<std::int64_t>& sessions,
                     std::vector<MapVertex>* vertices, std::string* error) const override;
  bool Sessions(std::vector<SessionRecord>* sessions, std::string* error) const override;
  bool SessionVertices(SessionId session, std::vector<MapVertex>* vertices,
                       std::string* error) const override;
  bool Tiles(std::vector<TileKey>* tiles, std::string* error) const override;
  bool Stats(MapStats* stats, const std::map<std::int64_t, SessionStats*>& by_id,
             std::string* error) const override;
  bool Check(CheckReport* report, std::string* error) const override;
  bool RemoveSession(SessionId session, std::string* error) override;
  bool Vacuum(std::string* error) override;
  bool RegisterLayer(const std::string& name, int kind, LayerRow* layer,
                     std::string* error) override;
  bool Begin(std::string* error) override;
  bool Commit(std::string* error) override;
  void Rollback() override;
  bool InsertSession(const SessionRecord& record, std::int64_t vertex_count, std::int64_t* id,
                     bool* exists, std::string* error) override;
  bool InsertVertices(std::int64_t session, const std::vector<MapVertex>& vertices,
                      std::vector<std::int64_t>* ids, std::string* error) override;
  bool InsertElement(std::int64_t layer_id, std::int64_t session, VertexId vertex,
                     const double box[6], const std::vector<std::uint8_t>& data, int observations,
                     std::int64_t* id, std::string* error) override;
  bool ReadLandmarkForUpdate(std::int64_t layer_id, std::int64_t id,
                             std::vector<std::uint8_t>* data, std::int64_t* observations,
                             bool* found, std::string* error) override;
  bool UpdateLandmark(std::int64_t layer_id, std::int64_t id,
                      const std::vector<std::uint8_t>& data, std::int64_t observations,
                      std::string* error) override;
  bool GeoState(std::int64_t session, bool* has_geo, bool* other_sessions,
                std::string* error) override;
  bool InsertMeta(const std::string& key, const std::string& value, std::string* error) override;
  bool FinishSession(std::int64_t session, std::int64_t elements, std::string* error) override;

 private:
  /// Maps a failed statement's SQLSTATE to the store's status.
  void SetStatus(const std::string& state) const;
  /// Runs a statement (after the queued rows); failures name the location.
  bool Run(const std::string& sql, const PgParams& params, const std::string& what,
           PgResult* result, std::string* error) const;
  bool RunPlain(const std::string& sql, const std::string& what, std::string* error) const;
  bool Connect(const ConnectionOptions& c, std::string* error);
  /// The schema version, or 0 when the database has no schema_version table.
  bool SchemaVersion(int* version, std::string* error) const;
  bool CreateLayerTable(std::int64_t id, std::string* error);
  bool LockShared(std::string* error);
  /// The queue of a table's rows (created on first use).
  PgCopyRows* Pending(std::int64_t layer_id);
  /// Sends the queues when they have grown past kBatchBytes (`before`: the size of `rows`
  /// before the last rows were added).
  bool Queued(std::size_t before, const PgCopyRows& rows, std::string* error);
  /// Sends the queued rows, vertices first (elements refer to them).
  bool Flush(std::string* error) const;
  void DropPending() const;

  std::unique_ptr<PgConnection> pg_;
  /// This transaction holds the writers' shared-state lock (LockShared).
  bool shared_lock_ = false;
  /// A write transaction's rows not sent yet, one binary COPY per table, by layer id (-1:
  /// vertices, sent first); sent before any other statement runs on the connection.
  mutable std::map<std::int64_t, PgCopyRows> pending_;
  mutable std::size_t pending_bytes_ = 0;
  /// Element ids taken from the sequence for this transaction and not used yet.
  mutable std::vector<std::int64_t> free_ids_;
  mutable std::size_t next_free_ = 0, id_chunk_ = 0;
};

/// Maps a failed statement's SQLSTATE to the store's status.
void PgBackend::SetStatus(const std::string& state) const {
  Impl* self = impl_;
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

void PgBackend::DropPending() const {
  pending_.clear();
  pending_bytes_ = 0;
  free_ids_.clear();
  next_free_ = 0;
  id_chunk_ = 0;
}

/// Sends the queued rows, vertices first (elements refer to them).
bool PgBackend::Flush(std::string* error) const {
  for (auto& [layer, rows] : pending_) {
    if (rows.rows() == 0) continue;
    std::string state;
    const std::string what =
        layer < 0 ? std::string("adding vertices")
                  : "adding elements of layer '" +
                        (impl_->layers_by_id.count(layer) ? impl_->layers_by_id.at(layer).name
                                                         : std::to_string(layer)) +
                        "'";
    if (!pg_->CopyIn(&rows, what, error, &state)) {
      SetStatus(state);
      if (error) *error = impl_->display + ": " + *error;
      pending_.clear();
      pending_bytes_ = 0;
      return false;
    }
  }
  pending_.clear();
  pending_bytes_ = 0;
  return true;
}

/// Runs a statement on the map's connection; failures name the location.
bool PgBackend::Run(const std::string& sql, const PgParams& params, const std::string& what,
                    PgResult* result, std::string* error) const {
  if (!pending_.empty() && !Flush(error)) return false;
  std::string state;
  if (!pg_->Query(sql, params, what, result, error, &state)) {
    SetStatus(state);
    if (error) *error = impl_->display + ": " + *error;
    return false;
  }
  return true;
}

bool PgBackend::RunPlain(const std::string& sql, const std::string& what,
                         std::string* error) const {
  if (!pending_.empty() && !Flush(error)) return false;
  std::string state;
  if (!pg_->Exec(sql, what, error, &state)) {
    SetStatus(state);
    if (error) *error = impl_->display + ": " + *error;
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

bool PgBackend::CreateLayerTable(std::int64_t id, std::string* error) {
  const std::string t = LayerTable(id);
  return RunPlain("CREATE TABLE " + t +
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
PgCopyRows* PgBackend::Pending(std::int64_t layer_id) {
  auto it = pending_.find(layer_id);
  if (it == pending_.end()) {
    const std::string columns =
        layer_id < 0
            ? std::string("vertices(id, session_id, stamp_ns, x, y, z, qx, qy, qz, qw, yaw,"
                          " tile_ix, tile_iy, geom)")
            : LayerTable(layer_id) +
                  "(id, session_id, vertex_id, tile_ix, tile_iy, observations, data, min_x,"
                  " min_y, min_z, max_x, max_y, max_z, box)";
    it = pending_.emplace(layer_id, PgCopyRows(columns)).first;
  }
  return &it->second;
}

/// Sends the queue when it has grown past kBatchBytes (`before`: its size before the last row).
bool PgBackend::Queued(std::size_t before, const PgCopyRows& rows, std::string* error) {
  pending_bytes_ += rows.bytes() - before;
  return pending_bytes_ < kBatchBytes || Flush(error);
}

/// The writers' lock on the state they share: the layer list, landmarks re-observed by several
/// sessions and the geo-reference. A writer takes it at its first such change and holds it to its
/// commit, so those changes are serialized (no update lost) while writers that only add their own
/// rows run in parallel. One lock for all three: writers cannot deadlock over them.
bool PgBackend::LockShared(std::string* error) {
  if (shared_lock_) return true;
  if (!Run("SELECT pg_advisory_xact_lock(hashtext('mozard-map shared state'))", {},
           "waiting for the writers' shared-state lock", nullptr, error)) {
    return false;
  }
  shared_lock_ = true;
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

bool PgBackend::Connect(const ConnectionOptions& c, std::string* error) {
  pg_ = std::make_unique<PgConnection>();
  std::string why;
  if (!pg_->Connect(impl_->path, std::max(1, (c.busy_timeout_ms + 999) / 1000), &why)) {
    pg_.reset();
    impl_->status = OpenStatus::kMissingFile;
    return SetError(error, impl_->display + ": " + ConnectFailure(why));
  }
  // The busy timeout is the lock timeout; durable commits unless asked otherwise.
  const std::string setup = "SET lock_timeout = " + std::to_string(c.busy_timeout_ms) +
                            "; SET synchronous_commit = " +
                            (c.synchronous_full ? "on" : "off") +
                            "; SET client_min_messages = warning";
  if (!RunPlain(setup, "configuring the connection", error)) {
    impl_->status = OpenStatus::kFailed;
    return false;
  }
  return true;
}

/// The schema version, or 0 when the database has no schema_version table.
bool PgBackend::SchemaVersion(int* version, std::string* error) const {
  PgResult r;
  if (!Run("SELECT to_regclass('schema_version') IS NOT NULL", {}, "reading the schema",
           &r, error)) {
    return false;
  }
  *version = 0;
  if (r.rows() != 1 || r.Text(0, 0) != "t") return true;
  if (!Run("SELECT version FROM schema_version", {}, "reading the schema version", &r,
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

bool PgBackend::Create(const std::vector<std::pair<std::string, std::string>>& meta,
                       const ConnectionOptions& connection, std::string* error) {
  if (!Connect(connection, error)) return false;
  int version = 0;
  if (!SchemaVersion(&version, error)) return false;
  if (version != 0) {
    impl_->status = OpenStatus::kExists;
    return SetError(error, impl_->display +
                               ": the database holds a map already (drop its tables or choose "
                               "another database)");
  }
  std::string why;
  if (!pg_->Exec("CREATE EXTENSION IF NOT EXISTS postgis", "", &why)) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, impl_->display +
                               ": PostGIS is not available in the database (install "
                               "postgresql-15-postgis-3 and run CREATE EXTENSION postgis as the "
                               "database owner): " + why);
  }
  if (!RunPlain("BEGIN", "starting the transaction", error)) return false;
  // Two processes creating the same map: the second waits here, then finds the schema.
  if (!RunPlain("SELECT pg_advisory_xact_lock(hashtext('mozard-map schema'))",
                "locking the schema", error) ||
      !SchemaVersion(&version, error)) {
    Rollback();
    return false;
  }
  if (version != 0) {
    Rollback();
    impl_->status = OpenStatus::kExists;
    return SetError(error, impl_->display + ": the database holds a map already");
  }
  bool ok = RunPlain(kSchema, "creating the schema", error);
  PgResult r;
  for (const auto& [name, kind] : {std::pair<const char*, int>{layers::kCurbSplines, kSpline},
                                   {layers::kCurbPoints, kPoints},
                                   {layers::kLandmarks, kLandmark}}) {
    if (!ok) break;
    ok = Run("INSERT INTO layers(name, kind) VALUES ($1, $2) RETURNING id",
             PgParams().Add(std::string(name)).Add(kind), "adding the built-in layers", &r,
             error) &&
         CreateLayerTable(r.Int(0, 0), error);
  }
  for (const auto& kv : meta) {
    if (!ok) break;
    ok = Run("INSERT INTO meta(key, value) VALUES ($1, $2)",
             PgParams().Add(kv.first).Add(kv.second), "writing meta", nullptr, error);
  }
  ok = ok && Run("INSERT INTO schema_version(version) VALUES ($1)",
                 PgParams().Add(kSchemaVersion), "writing the schema version", nullptr, error);
  if (!ok || !Commit(error)) {
    Rollback();
    if (impl_->status == OpenStatus::kOk) impl_->status = OpenStatus::kFailed;
    return false;
  }
  return true;
}

bool PgBackend::Open(const ConnectionOptions& connection, std::string* error) {
  if (!Connect(connection, error)) return false;
  int version = 0;
  if (!SchemaVersion(&version, error)) return false;
  if (version == 0) {
    impl_->status = OpenStatus::kNotAMap;
    return SetError(error, impl_->display +
                               ": not a MOZARD map (the database has no schema_version table; "
                               "mozard-map create makes one)");
  }
  if (!CheckSchemaVersion(impl_, version, error)) return false;
  if (version < kSchemaVersion) {
    // The PostgreSQL backend starts at version 3: an older version is not one it wrote.
    impl_->status = OpenStatus::kNotAMap;
    return SetError(error, impl_->display + ": schema version " + std::to_string(version) +
                               " was never written by a PostgreSQL map (it starts at 3)");
  }
  if (impl_->read_only && !RunPlain("SET default_transaction_read_only = on",
                                   "making the connection read-only", error)) {
    return false;
  }
  return true;
}

bool PgBackend::ReadMeta(std::map<std::string, std::string>* meta, std::string* error) const {
  PgResult r;
  if (!Run("SELECT key, value FROM meta", {}, "reading meta", &r, error)) return false;
  for (int i = 0; i < r.rows(); ++i) (*meta)[r.Text(i, 0)] = r.Text(i, 1);
  return true;
}

bool PgBackend::ReadLayers(std::vector<LayerRow>* layers, std::string* error) const {
  PgResult r;
  if (!Run("SELECT id, name, kind FROM layers", {}, "reading layers", &r, error)) return false;
  for (int i = 0; i < r.rows(); ++i) {
    layers->push_back({r.Int(i, 0), r.Text(i, 1), static_cast<int>(r.Int(i, 2))});
  }
  return true;
}

std::int64_t PgBackend::DataVersion() const {
  // Every write adds or removes a session, and session ids are never reused: the count, the
  // largest and the sum of the ids change with every commit of any connection.
  PgResult r;
  std::string ignored;
  if (!pg_->Query("SELECT count(*), coalesce(max(id), 0), coalesce(sum(id), 0) FROM sessions",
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

bool PgBackend::RegisterLayer(const std::string& name, int kind, LayerRow* layer,
                              std::string* error) {
  // Two writers registering the same layer: the second waits for the first's commit at the lock
  // and then finds its row (READ COMMITTED reads what committed before each statement).
  PgResult r;
  if (!LockShared(error) || !Run("SELECT id, kind FROM layers WHERE name = $1",
                                 PgParams().Add(name), "reading layers", &r, error)) {
    return false;
  }
  if (r.rows() == 1) {
    *layer = {r.Int(0, 0), name, static_cast<int>(r.Int(0, 1))};
    return true;
  }
  if (!Run("INSERT INTO layers(name, kind) VALUES ($1, $2) RETURNING id",
           PgParams().Add(name).Add(kind), "registering layer '" + name + "'", &r, error) ||
      !CreateLayerTable(r.Int(0, 0), error)) {
    return false;
  }
  *layer = {r.Int(0, 0), name, kind};
  return true;
}

bool PgBackend::ReadLayer(const LayerRow& layer, const Box& q, std::int64_t session,
                          const ElementVisitor& visit, std::string* error) const {
  const bool everywhere = !std::isfinite(q[0]) || !std::isfinite(q[1]) || !std::isfinite(q[2]) ||
                          !std::isfinite(q[3]);
  const std::string columns =
      "SELECT id, session_id, vertex_id, observations, data, min_x, min_y, max_x, max_y FROM " +
      LayerTable(layer.id);
  PgResult r;
  bool ok;
  if (everywhere) {
    ok = Run(columns + " WHERE session_id = $1 ORDER BY id", PgParams().Add(session),
             "querying elements", &r, error);
  } else {
    // The GiST index finds the candidates; the same comparisons as the SQLite R*Tree query
    // then make the result identical on both backends.
    ok = Run(columns +
                 " WHERE box && ST_MakeEnvelope($1, $2, $3, $4)"
                 " AND max_x >= $1 AND min_x <= $3 AND max_y >= $2 AND min_y <= $4",
             PgParams().Add(q[0]).Add(q[1]).Add(q[2]).Add(q[3]), "querying elements", &r, error);
  }
  if (!ok) return false;
  ElementRow row;
  for (int i = 0; i < r.rows(); ++i) {
    row.id = r.Int(i, 0);
    row.session = r.Int(i, 1);
    row.vertex = r.IsNull(i, 2) ? -1 : r.Int(i, 2);
    row.observations = static_cast<int>(r.Int(i, 3));
    const std::vector<std::uint8_t> data = r.Bytes(i, 4);
    row.data = data.data();
    row.size = data.size();
    row.box = {r.Double(i, 5), r.Double(i, 6), r.Double(i, 7), r.Double(i, 8)};
    if (!visit(row)) return false;
  }
  return true;
}

bool PgBackend::VerticesInBox(const Box& q, const std::set<std::int64_t>& sessions,
                              std::vector<MapVertex>* vertices, std::string* error) const {
  PgResult r;
  if (!Run(std::string("SELECT ") + kVertexColumns +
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

bool PgBackend::Sessions(std::vector<SessionRecord>* sessions, std::string* error) const {
  PgResult r;
  if (!Run("SELECT id, name, date, conditions, added, vertex_count, element_count FROM sessions"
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
    s.conditions = ParseConditions(r.Text(i, 3));
    s.added = r.Text(i, 4);
    s.vertex_count = r.Int(i, 5);
    s.element_count = r.Int(i, 6);
    sessions->push_back(std::move(s));
  }
  return true;
}

bool PgBackend::SessionVertices(SessionId session, std::vector<MapVertex>* vertices,
                                std::string* error) const {
  PgResult r;
  if (!Run(std::string("SELECT ") + kVertexColumns +
               " FROM vertices WHERE session_id = $1 ORDER BY stamp_ns",
           PgParams().Add(session.value), "reading vertices", &r, error)) {
    return false;
  }
  for (int i = 0; i < r.rows(); ++i) vertices->push_back(ReadVertex(r, i));
  return true;
}

bool PgBackend::Tiles(std::vector<TileKey>* tiles, std::string* error) const {
  std::string sql = "SELECT tile_ix, tile_iy FROM vertices";
  for (const auto& kv : impl_->layers_by_id) {
    sql += " UNION SELECT tile_ix, tile_iy FROM " + LayerTable(kv.first);
  }
  PgResult r;
  if (!Run("SELECT * FROM (" + sql + ") t ORDER BY 1, 2", {}, "reading tiles", &r, error)) {
    return false;
  }
  for (int i = 0; i < r.rows(); ++i) tiles->push_back({r.Int(i, 0), r.Int(i, 1)});
  return true;
}

bool PgBackend::Stats(MapStats* stats, const std::map<std::int64_t, SessionStats*>& by_id,
                      std::string* error) const {
  // Bytes per row outside the payload, measured from each table's relation size (table, TOAST,
  // indexes) minus its payload bytes, split over its rows.
  PgResult r;
  std::map<std::string, LayerStats> totals;
  for (const auto& kv : impl_->layers_by_name) totals[kv.first].layer = kv.first;
  for (const auto& kv : impl_->layers_by_id) {
    const std::string t = LayerTable(kv.first);
    PgResult size;
    if (!Run("SELECT pg_total_relation_size('" + t + "'), count(*),"
             " coalesce(sum(octet_length(data)), 0) FROM " + t,
             {}, "measuring layer '" + kv.second.name + "'", &size, error) ||
        !Run("SELECT session_id, count(*), sum(octet_length(data)) FROM " + t +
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
      AddLayerStats(kv.second.name, r.Int(i, 1), r.Int(i, 2), per_row, session->second, &totals);
    }
  }
  for (auto& kv : totals) stats->layers.push_back(kv.second);
  if (!Run("SELECT pg_total_relation_size('vertices'), count(*) FROM vertices", {},
           "measuring vertices", &r, error)) {
    return false;
  }
  const double vertex_row_bytes =
      r.Int(0, 1) ? static_cast<double>(r.Int(0, 0)) / static_cast<double>(r.Int(0, 1)) : 0.0;
  if (!Run("SELECT session_id, x, y FROM vertices ORDER BY session_id, stamp_ns", {},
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
  if (!Tiles(&tiles, error)) return false;
  stats->tiles = static_cast<std::int64_t>(tiles.size());
  if (!Run("SELECT pg_database_size(current_database())", {}, "measuring the database", &r,
           error)) {
    return false;
  }
  stats->file_bytes = r.Int(0, 0);
  stats->bytes_measured = true;
  return true;
}

bool PgBackend::Check(CheckReport* report, std::string* error) const {
  auto problem = [&](const std::string& p) { AddProblem(report, p); };
  // One snapshot for all the checks.
  if (!RunPlain("BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY", "starting the check",
                error)) {
    return false;
  }
  struct End {
    PgBackend* backend;
    ~End() { backend->Rollback(); }
  } end{const_cast<PgBackend*>(this)};
  report->notes.push_back("foreign keys: enforced by PostgreSQL");
  PgResult r;
  std::int64_t elements = 0, bad = 0, corrupt = 0, box_mismatch = 0;
  for (const auto& kv : impl_->layers_by_id) {
    const std::string t = LayerTable(kv.first);
    if (!Run("SELECT id, data, min_x, min_y, min_z, max_x, max_y, max_z,"
             " ST_XMin(box) = min_x AND ST_YMin(box) = min_y AND ST_XMax(box) = max_x"
             " AND ST_YMax(box) = max_y FROM " + t,
             {}, "reading layer '" + kv.second.name + "'", &r, error)) {
      return false;
    }
    elements += r.rows();
    for (int i = 0; i < r.rows(); ++i) {
      double box[6];
      const std::vector<std::uint8_t> data = r.Bytes(i, 1);
      if (!GeometryBox(kv.second.kind, data.data(), data.size(), box)) {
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
  if (!Run("SELECT id FROM vertices WHERE ST_X(geom) <> x OR ST_Y(geom) <> y LIMIT 5", {},
           "checking vertices", &r, error)) {
    return false;
  }
  for (int i = 0; i < r.rows(); ++i) {
    problem("vertex " + std::to_string(r.Int(i, 0)) + ": its PostGIS point differs from x, y");
  }
  PgResult vc;
  if (!Run("SELECT count(*) FROM vertices", {}, "counting vertices", &vc, error)) {
    return false;
  }
  report->notes.push_back("GiST: " + std::to_string(elements) + " elements, " +
                          std::to_string(vc.Int(0, 0)) + " vertices checked");
  // Sessions are complete; elements refer to vertices of their own session.
  std::string counts = "SELECT s.id, s.name, s.vertex_count, s.element_count,"
                       " (SELECT count(*) FROM vertices v WHERE v.session_id = s.id), 0";
  std::string cross = "SELECT 0";
  for (const auto& kv : impl_->layers_by_id) {
    const std::string t = LayerTable(kv.first);
    counts += " + (SELECT count(*) FROM " + t + " e WHERE e.session_id = s.id)";
    cross += " + (SELECT count(*) FROM " + t +
             " e JOIN vertices v ON v.id = e.vertex_id WHERE v.session_id <> e.session_id)";
  }
  if (!Run(counts + " FROM sessions s", {}, "checking sessions", &r, error)) return false;
  for (int i = 0; i < r.rows(); ++i) {
    const std::string p =
        IncompleteSession(r.Text(i, 1), r.Int(i, 2), r.Int(i, 3), r.Int(i, 4), r.Int(i, 5));
    if (!p.empty()) problem(p);
  }
  report->notes.push_back("sessions: " + std::to_string(r.rows()) + " checked for completeness");
  PgResult cross_count;
  int version = 0;
  if (!Run(cross, {}, "checking source vertices", &cross_count, error) ||
      !SchemaVersion(&version, error)) {
    return false;
  }
  FinishCheck(report, cross_count.Int(0, 0), version);
  return true;
}

bool PgBackend::RemoveSession(SessionId session, std::string* error) {
  if (!Begin(error)) return false;
  PgResult r;
  // The cascades remove its vertices and the elements of every layer.
  if (!Run("DELETE FROM sessions WHERE id = $1 RETURNING id", PgParams().Add(session.value),
           "removing the session", &r, error)) {
    Rollback();
    return false;
  }
  if (r.rows() != 1) {
    Rollback();
    return SetError(error, "no session with id " + std::to_string(session.value));
  }
  if (!Commit(error)) {
    Rollback();
    return false;
  }
  return true;
}

bool PgBackend::Vacuum(std::string* error) {
  return RunPlain("VACUUM ANALYZE", "vacuum", error);
}

bool PgBackend::Begin(std::string* error) {
  shared_lock_ = false;
  DropPending();
  return RunPlain("BEGIN", "starting the transaction", error);
}

bool PgBackend::Commit(std::string* error) {
  shared_lock_ = false;
  const bool ok = RunPlain("COMMIT", "committing", error);  // sends the queued rows first
  DropPending();
  return ok;
}

void PgBackend::Rollback() {
  shared_lock_ = false;
  DropPending();
  if (pg_ && PQtransactionStatus(pg_->get()) != PQTRANS_IDLE) {
    std::string ignored;
    pg_->Exec("ROLLBACK", "", &ignored);
  }
}

bool PgBackend::InsertSession(const SessionRecord& record, std::int64_t vertex_count,
                              std::int64_t* id, bool* exists, std::string* error) {
  *exists = false;
  PgResult r;
  std::string state;
  // A name taken by a writer that has not committed yet: this insert waits for it (the unique
  // index), then fails when it committed.
  if (!pg_->Query(
          "INSERT INTO sessions(name, date, conditions, added, vertex_count)"
          " VALUES ($1, $2, $3, $4, $5) RETURNING id",
          PgParams().Add(record.name).Add(record.date).Add(ConditionsText(record.conditions)).Add(NowUtc()).Add(
              vertex_count),
          "adding the session", &r, error, &state)) {
    if (state == "23505") {
      *exists = true;
    } else {
      SetStatus(state);
    }
    if (error) *error = impl_->display + ": " + *error;
    return false;
  }
  *id = r.Int(0, 0);
  return true;
}

bool PgBackend::InsertVertices(std::int64_t session, const std::vector<MapVertex>& vertices,
                               std::vector<std::int64_t>* ids, std::string* error) {
  ids->clear();
  if (vertices.empty()) return true;
  PgResult r;
  if (!Run("SELECT nextval(pg_get_serial_sequence('vertices', 'id'))"
           " FROM generate_series(1, $1)",
           PgParams().Add(static_cast<std::int64_t>(vertices.size())), "numbering the vertices",
           &r, error)) {
    return false;
  }
  if (r.rows() != static_cast<int>(vertices.size())) {
    return SetError(error, impl_->display + ": numbering the vertices: the server gave " +
                               std::to_string(r.rows()) + " ids for " +
                               std::to_string(vertices.size()));
  }
  PgCopyRows* rows = Pending(-1);
  const std::size_t before = rows->bytes();
  for (std::size_t i = 0; i < vertices.size(); ++i) {
    const MapVertex& v = vertices[i];
    const Eigen::Vector3d& t = v.T_MB.translation();
    const Eigen::Quaterniond& q = v.T_MB.rotation();
    const TileKey tile = impl_->TileOf(t.x(), t.y());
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
  return Queued(before, *rows, error);
}

bool PgBackend::InsertElement(std::int64_t layer_id, std::int64_t session, VertexId vertex,
                              const double box[6], const std::vector<std::uint8_t>& data,
                              int observations, std::int64_t* id, std::string* error) {
  if (next_free_ == free_ids_.size()) {
    // Ids come from the sequence all writers share, a growing chunk per round trip (a chunk's
    // unused ids stay unused, like those of a rolled back transaction).
    id_chunk_ = std::clamp(id_chunk_ * 2, kFirstIdChunk, kMaxIdChunk);
    PgResult r;
    if (!Run("SELECT nextval('element_ids') FROM generate_series(1, $1)",
             PgParams().Add(static_cast<std::int64_t>(id_chunk_)),
             "numbering the elements", &r, error)) {
      return false;
    }
    free_ids_.clear();
    next_free_ = 0;
    for (int i = 0; i < r.rows(); ++i) free_ids_.push_back(r.Int(i, 0));
    if (free_ids_.empty()) {
      return SetError(error, impl_->display + ": numbering the elements: no id from the server");
    }
  }
  *id = free_ids_[next_free_++];
  // The same float-rounded (outward) boxes as the SQLite R*Tree: queries give the same elements.
  double b[6];
  for (int i = 0; i < 3; ++i) {
    b[i] = static_cast<double>(FloatDown(box[i]));
    b[i + 3] = static_cast<double>(FloatUp(box[i + 3]));
  }
  const TileKey tile = impl_->TileOf(0.5 * (box[0] + box[3]), 0.5 * (box[1] + box[4]));
  PgCopyRows* rows = Pending(layer_id);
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
  return Queued(before, *rows, error);
}

bool PgBackend::ReadLandmarkForUpdate(std::int64_t layer_id, std::int64_t id,
                                      std::vector<std::uint8_t>* data, std::int64_t* observations,
                                      bool* found, std::string* error) {
  PgResult r;
  if (!LockShared(error)) return false;
  if (!Run("SELECT data, observations FROM " + LayerTable(layer_id) + " WHERE id = $1 FOR UPDATE",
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

bool PgBackend::UpdateLandmark(std::int64_t layer_id, std::int64_t id,
                               const std::vector<std::uint8_t>& data, std::int64_t observations,
                               std::string* error) {
  return Run("UPDATE " + LayerTable(layer_id) + " SET data = $1, observations = $2 WHERE id = $3",
             PgParams().Add(data).Add(observations).Add(id),
             "updating landmark " + std::to_string(id), nullptr, error);
}

bool PgBackend::GeoState(std::int64_t session, bool* has_geo, bool* other_sessions,
                         std::string* error) {
  PgResult r;
  // Serialized with other writers adopting one (the first session's wins).
  if (!LockShared(error) ||
      !Run("SELECT (SELECT count(*) FROM meta WHERE key = 'geo_latitude_deg'),"
           " (SELECT count(*) FROM sessions WHERE id <> $1)",
           PgParams().Add(session), "reading the geo-reference", &r, error)) {
    return false;
  }
  *has_geo = r.Int(0, 0) > 0;
  *other_sessions = r.Int(0, 1) > 0;
  return true;
}

bool PgBackend::InsertMeta(const std::string& key, const std::string& value,
                           std::string* error) {
  return Run("INSERT INTO meta(key, value) VALUES ($1, $2)", PgParams().Add(key).Add(value),
             "writing meta '" + key + "'", nullptr, error);
}

bool PgBackend::FinishSession(std::int64_t session, std::int64_t elements,
                              std::string* error) {
  return Run("UPDATE sessions SET element_count = $1 WHERE id = $2",
             PgParams().Add(elements).Add(session), "finishing the session", nullptr, error);
}

}  // namespace

std::unique_ptr<StoreBackend> MakePgBackend(MapStore::Impl* impl) {
  return std::make_unique<PgBackend>(impl);
}

}  // namespace mozard::mapdb::internal
