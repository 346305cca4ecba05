// The SQLite backend of MapStore (docs/mapdb.md, "Schema"): one file, WAL, an R*Tree per layer,
// migrations (schema.cpp).
#include <sqlite3.h>

#include <cmath>
#include <cstring>
#include <filesystem>

#include "store_impl.h"

namespace mozard::mapdb::internal {
namespace {

using Impl = MapStore::Impl;

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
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

bool ConfigureConnection(sqlite3* db, const ConnectionOptions& c, bool read_only,
                         std::string* error) {
  sqlite3_busy_timeout(db, c.busy_timeout_ms);
  sqlite3_extended_result_codes(db, 1);
  std::string sql =
      "PRAGMA foreign_keys = ON; PRAGMA cache_size = -" + std::to_string(c.cache_size_kib) + ";";
  if (!read_only)
    sql += c.synchronous_full ? "PRAGMA synchronous = FULL;" : "PRAGMA synchronous = NORMAL;";
  return Exec(db, sql, error);
}

class SqliteBackend final : public StoreBackend {
 public:
  SqliteBackend(Impl* impl, std::string image, bool from_image)
      : StoreBackend(impl), image_(std::move(image)), from_image_(from_image) {}
  ~SqliteBackend() override {
    tx_.reset();
    statements_.clear();
    if (db_) sqlite3_close_v2(db_);
  }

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
  /// The prepared statement for `sql` (reset, bindings cleared); null with `error` on failure.
  Statement* Prepared(const std::string& sql, std::string* error) const;
  void SetStatusFromCode(int code) const;
  /// Id of a tile row, created when missing (inside the caller's transaction).
  bool TileId(TileKey key, std::int64_t* id, std::string* error);
  bool OpenFile(std::string* error);
  bool OpenImage(std::string* error);

  sqlite3* db_ = nullptr;
  std::string image_;
  bool from_image_ = false;
  /// Prepared statements, one per SQL text, kept for the connection's life.
  mutable std::unordered_map<std::string, std::unique_ptr<Statement>> statements_;
  /// Tile ids known inside the current write transaction (cleared when one starts or ends).
  std::map<TileKey, std::int64_t> tile_ids_;
  /// Commits of this connection (PRAGMA data_version counts only other connections').
  std::int64_t own_commits_ = 0;
  std::unique_ptr<Transaction> tx_;  ///< the session writer's
};

Statement* SqliteBackend::Prepared(const std::string& sql, std::string* error) const {
  auto it = statements_.find(sql);
  if (it == statements_.end()) {
    auto st = std::make_unique<Statement>();
    if (!st->Prepare(db_, sql, error)) return nullptr;
    it = statements_.emplace(sql, std::move(st)).first;
  }
  it->second->Reset();
  return it->second.get();
}

void SqliteBackend::SetStatusFromCode(int code) const {
  const int primary = code & 0xff;
  if (primary == SQLITE_BUSY || primary == SQLITE_LOCKED) {
    impl_->status = OpenStatus::kLocked;
  } else if (primary == SQLITE_NOTADB || primary == SQLITE_CORRUPT) {
    impl_->status = OpenStatus::kNotAMap;
  } else if (primary != SQLITE_OK && primary != SQLITE_ROW && primary != SQLITE_DONE) {
    impl_->status = OpenStatus::kFailed;
  }
}

// ---- opening

bool SqliteBackend::Create(const std::vector<std::pair<std::string, std::string>>& meta,
                           const ConnectionOptions& connection, std::string* error) {
  const std::string& path = impl_->path;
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
  if (sqlite3_open_v2(path.c_str(), &db_,
                      SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_EXRESCODE,
                      nullptr) != SQLITE_OK) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, SqliteError(db_, path + ": creating"));
  }
  std::string why;
  if (!ConfigureConnection(db_, connection, false, &why) ||
      !Exec(db_, "PRAGMA journal_mode = WAL", &why)) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, path + ": " + why);
  }
  Transaction tx(db_);
  if (!tx.Begin(true, &why) || !Migrate(db_, 0, kSchemaVersion, &why)) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, path + ": " + why);
  }
  Statement st(db_, "INSERT INTO meta(key, value) VALUES (?1, ?2)", &why);
  for (const auto& kv : meta) {
    st.Bind(1, kv.first);
    st.Bind(2, kv.second);
    if (!st.Run(db_, "writing meta", &why)) break;
  }
  if (!why.empty() || !tx.Commit(&why)) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, path + ": " + why);
  }
  own_commits_++;
  return true;
}

bool SqliteBackend::OpenFile(std::string* error) {
  const std::string& path = impl_->path;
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
  if (sqlite3_open_v2(path.c_str(), &db_, flags, nullptr) != SQLITE_OK) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, SqliteError(db_, path + ": opening"));
  }
  return true;
}

bool SqliteBackend::OpenImage(std::string* error) {
  const std::string& name = impl_->path;
  if (sqlite3_open_v2(":memory:", &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_EXRESCODE,
                      nullptr) != SQLITE_OK) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, SqliteError(db_, name + ": opening in memory"));
  }
  // SQLite owns the copy (freed on close) and may grow it (a migration writes).
  const auto size = static_cast<sqlite3_int64>(image_.size());
  auto* copy = static_cast<unsigned char*>(sqlite3_malloc64(image_.empty() ? 1 : image_.size()));
  if (!copy) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, name + ": out of memory");
  }
  if (!image_.empty()) std::memcpy(copy, image_.data(), image_.size());
  std::string().swap(image_);
  // A map file is in WAL mode (header bytes 18 and 19 are 2); an in-memory database has no WAL,
  // so the image is read as a rollback-journal file.
  if (size >= 20 && copy[18] == 2 && copy[19] == 2) copy[18] = copy[19] = 1;
  if (sqlite3_deserialize(db_, "main", copy, size, size,
                          SQLITE_DESERIALIZE_FREEONCLOSE | SQLITE_DESERIALIZE_RESIZEABLE) !=
      SQLITE_OK) {
    impl_->status = OpenStatus::kFailed;
    return SetError(error, SqliteError(db_, name + ": loading the image"));
  }
  return true;
}

bool SqliteBackend::Open(const ConnectionOptions& options, std::string* error) {
  const ConnectionOptions connection = from_image_ ? ConnectionOptions() : options;
  if (!(from_image_ ? OpenImage(error) : OpenFile(error))) return false;
  const std::string& path = impl_->path;
  std::string why;
  if (!ConfigureConnection(db_, connection, impl_->read_only, &why)) {
    if (sqlite3_extended_errcode(db_) == SQLITE_READONLY_ROLLBACK) {
      // A writer was killed inside a rollback-journal transaction (a migration): only a
      // read-write open can roll it back (found by the migration kill test).
      impl_->status = OpenStatus::kFailed;
      return SetError(error, path + ": a writer stopped inside a transaction (a hot journal); "
                                    "open the map read-write once to roll it back (e.g. "
                                    "mozard-map vacuum)");
    }
    SetStatusFromCode(sqlite3_extended_errcode(db_));
    if (impl_->status == OpenStatus::kNotAMap) {
      return SetError(error, path + ": not a MOZARD map (not an SQLite database)");
    }
    return SetError(error, path + ": " + why);
  }
  // Is it a MOZARD map, and of which version?
  int version = -1;
  {
    Statement st;
    if (!st.Prepare(db_, "SELECT version FROM schema_version", &why)) {
      const int code = sqlite3_extended_errcode(db_) & 0xff;
      SetStatusFromCode(code);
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
      SetStatusFromCode(rc);
      return SetError(error, SqliteError(db_, path + ": reading the schema version"));
    }
  }
  if (!CheckSchemaVersion(impl_, version, error)) return false;
  if (version < kSchemaVersion) {
    if (impl_->read_only) {
      impl_->status = OpenStatus::kFailed;
      return SetError(error, path + ": schema version " + std::to_string(version) +
                                 " needs a migration to " + std::to_string(kSchemaVersion) +
                                 ": open it read-write once (e.g. mozard-map vacuum)");
    }
    Transaction tx(db_);
    int code = 0;
    if (!tx.Begin(true, &why, &code) || !Migrate(db_, version, kSchemaVersion, &why) ||
        !tx.Commit(&why, &code)) {
      SetStatusFromCode(code ? code : sqlite3_extended_errcode(db_));
      if (impl_->status == OpenStatus::kOk) impl_->status = OpenStatus::kFailed;
      return SetError(error, path + ": " + why);
    }
    own_commits_++;
  }
  if (!impl_->read_only && !Exec(db_, "PRAGMA journal_mode = WAL", &why)) {
    SetStatusFromCode(sqlite3_extended_errcode(db_));
    return SetError(error, path + ": " + why);
  }
  return true;
}

// ---- reads

bool SqliteBackend::ReadMeta(std::map<std::string, std::string>* meta, std::string* error) const {
  Statement st(db_, "SELECT key, value FROM meta", error);
  if (!st.ok()) return false;
  int rc;
  while ((rc = st.Step()) == SQLITE_ROW) (*meta)[st.Text(0)] = st.Text(1);
  if (rc != SQLITE_DONE) return SetError(error, SqliteError(db_, impl_->path + ": reading meta"));
  return true;
}

bool SqliteBackend::ReadLayers(std::vector<LayerRow>* layers, std::string* error) const {
  Statement st(db_, "SELECT id, name, kind FROM layers", error);
  if (!st.ok()) return false;
  int rc;
  while ((rc = st.Step()) == SQLITE_ROW) {
    layers->push_back({st.Int(0), st.Text(1), static_cast<int>(st.Int(2))});
  }
  if (rc != SQLITE_DONE) return SetError(error, SqliteError(db_, "reading layers"));
  return true;
}

std::int64_t SqliteBackend::DataVersion() const {
  Statement* st = Prepared("PRAGMA data_version", nullptr);
  std::int64_t v = -1;
  if (st && st->Step() == SQLITE_ROW) v = st->Int(0);
  if (st) st->Reset();
  return v + own_commits_ * (std::int64_t(1) << 32);
}

bool SqliteBackend::ReadLayer(const LayerRow& layer, const Box& q, std::int64_t session,
                              const ElementVisitor& visit, std::string* error) const {
  // One R*Tree per layer (schema 3): a query of one layer visits that layer's boxes only.
  const bool everywhere = !std::isfinite(q[0]) || !std::isfinite(q[1]) || !std::isfinite(q[2]) ||
                          !std::isfinite(q[3]);
  const std::string columns =
      "SELECT e.id, b.session_id, e.vertex_id, e.observations, e.data,"
      " b.min_x, b.min_y, b.max_x, b.max_y FROM " +
      BoxTable(layer.id) + " b JOIN elements e ON e.id = b.id";
  Statement* st = Prepared(
      everywhere ? columns + " WHERE e.session_id = ?1 AND e.layer_id = ?2 ORDER BY e.id"
                 : columns +
                       " WHERE b.max_x >= ?1 AND b.min_x <= ?3 AND b.max_y >= ?2 AND b.min_y <= ?4",
      error);
  if (!st) return false;
  if (everywhere) {
    st->Bind(1, session);
    st->Bind(2, layer.id);
  } else {
    for (int i = 0; i < 4; ++i) st->Bind(i + 1, q[static_cast<std::size_t>(i)]);
  }
  int rc;
  ElementRow row;
  while ((rc = st->Step()) == SQLITE_ROW) {
    row.id = st->Int(0);
    row.session = st->Int(1);
    row.vertex = st->IsNull(2) ? -1 : st->Int(2);
    row.observations = static_cast<int>(st->Int(3));
    row.data = st->Blob(4, &row.size);
    row.box = {st->Double(5), st->Double(6), st->Double(7), st->Double(8)};
    if (!visit(row)) {
      st->Reset();
      return false;
    }
  }
  st->Reset();
  if (rc != SQLITE_DONE) {
    SetStatusFromCode(rc);
    return SetError(error, SqliteError(db_, "querying elements"));
  }
  return true;
}

bool SqliteBackend::VerticesInBox(const Box& q, const std::set<std::int64_t>& sessions,
                                  std::vector<MapVertex>* vertices, std::string* error) const {
  static const std::string kSql = std::string("SELECT ") + kVertexColumns +
                                  " FROM vertex_box b JOIN vertices v ON v.id = b.id"
                                  " WHERE b.max_x >= ?1 AND b.min_x <= ?3 AND b.max_y >= ?2"
                                  " AND b.min_y <= ?4";
  Statement* st = Prepared(kSql, error);
  if (!st) return false;
  for (int i = 0; i < 4; ++i) st->Bind(i + 1, q[static_cast<std::size_t>(i)]);
  int rc;
  while ((rc = st->Step()) == SQLITE_ROW) {
    if (!sessions.empty() && !sessions.count(st->Int(1))) continue;
    vertices->push_back(ReadVertex(*st, 0));
  }
  st->Reset();
  if (rc != SQLITE_DONE) return SetError(error, SqliteError(db_, "querying vertices"));
  return true;
}

bool SqliteBackend::Sessions(std::vector<SessionRecord>* sessions, std::string* error) const {
  Statement* st = Prepared(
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
    SetStatusFromCode(rc);
    return SetError(error, SqliteError(db_, "reading sessions"));
  }
  return true;
}

bool SqliteBackend::SessionVertices(SessionId session, std::vector<MapVertex>* vertices,
                                    std::string* error) const {
  Statement* st = Prepared(std::string("SELECT ") + kVertexColumns +
                               " FROM vertices v WHERE v.session_id = ?1 ORDER BY v.stamp_ns",
                           error);
  if (!st) return false;
  st->Bind(1, session.value);
  int rc;
  while ((rc = st->Step()) == SQLITE_ROW) vertices->push_back(ReadVertex(*st, 0));
  st->Reset();
  if (rc != SQLITE_DONE) return SetError(error, SqliteError(db_, "reading vertices"));
  return true;
}

bool SqliteBackend::Tiles(std::vector<TileKey>* tiles, std::string* error) const {
  Statement* st = Prepared(
      "SELECT ix, iy FROM tiles t WHERE EXISTS (SELECT 1 FROM vertices WHERE tile_id = t.id)"
      " OR EXISTS (SELECT 1 FROM elements WHERE tile_id = t.id) ORDER BY ix, iy",
      error);
  if (!st) return false;
  int rc;
  while ((rc = st->Step()) == SQLITE_ROW) tiles->push_back({st->Int(0), st->Int(1)});
  st->Reset();
  if (rc != SQLITE_DONE) return SetError(error, SqliteError(db_, "reading tiles"));
  return true;
}

bool SqliteBackend::Stats(MapStats* stats, const std::map<std::int64_t, SessionStats*>& by_id,
                          std::string* error) const {
  sqlite3* db = db_;
  // Bytes per row outside the payload, measured from the pages of each b-tree (dbstat): a
  // layer's own R*Tree pages split over its rows, plus per element row a share of the elements
  // table's pages that are not payload and of its indexes; per vertex the vertex table, its
  // indexes and the vertex R*Tree. Without dbstat: fixed estimates.
  std::map<std::int64_t, double> layer_row_bytes;  // R*Tree bytes per row, by layer id
  double element_row_bytes = kElementRowOverhead, vertex_row_bytes = 0;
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
        const std::string table = BoxTable(per_layer.Int(0)) + "_";
        layer_row_bytes[per_layer.Int(0)] =
            static_cast<double>(sum_prefix(table)) / static_cast<double>(per_layer.Int(1));
      }
      stats->bytes_measured = true;
    } else {
      vertex_row_bytes = kVertexRowOverhead;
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
    AddLayerStats(layer->second.name, st.Int(2), st.Int(3),
                  element_row_bytes + layer_row_bytes[st.Int(1)], session->second, &totals);
  }
  if (rc != SQLITE_DONE) return SetError(error, SqliteError(db, "counting elements"));
  for (auto& kv : totals) stats->layers.push_back(kv.second);
  // Vertices: counts, path length, and the km of road (AccumulatePaths).
  Statement vs(db, "SELECT session_id, x, y FROM vertices ORDER BY session_id, stamp_ns", error);
  if (!vs.ok()) return false;
  std::vector<PathPoint> points;
  while ((rc = vs.Step()) == SQLITE_ROW) points.push_back({vs.Int(0), vs.Double(1), vs.Double(2)});
  if (rc != SQLITE_DONE) return SetError(error, SqliteError(db, "reading vertices"));
  AccumulatePaths(points, by_id, stats);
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

bool SqliteBackend::Check(CheckReport* report, std::string* error) const {
  sqlite3* db = db_;
  auto problem = [&](const std::string& p) { AddProblem(report, p); };
  // A consistent snapshot for all the checks.
  Transaction tx(db);
  if (!tx.Begin(false, error)) return false;
  {
    Statement st(db, "PRAGMA integrity_check", error);
    if (!st.ok()) return false;
    int rc;
    while ((rc = st.Step()) == SQLITE_ROW) {
      const std::string line = st.Text(0);
      if (line != "ok") problem("integrity_check: " + line);
    }
    if (rc != SQLITE_DONE) {
      SetStatusFromCode(rc);
      return SetError(error, SqliteError(db, "integrity_check"));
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
  for (const auto& kv : impl_->layers_by_id) box_tables.push_back(BoxTable(kv.first));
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
    const std::string table = BoxTable(kv.first);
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
      Statement st(db,
                   "SELECT e.id, e.session_id, e.data, b.min_x, b.max_x, b.min_y, b.max_y,"
                   " b.min_z, b.max_z, b.session_id FROM elements e JOIN " +
                       BoxTable(kv.first) + " b ON b.id = e.id",
                   error);
      if (!st.ok()) return false;
      while (st.Step() == SQLITE_ROW) {
        std::size_t size = 0;
        const std::uint8_t* data = st.Blob(2, &size);
        double box[6];
        if (!GeometryBox(kv.second.kind, data, size, box)) {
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
      const std::string p = IncompleteSession(st.Text(1), st.Int(2), st.Int(3), st.Int(4), st.Int(5));
      if (!p.empty()) problem(p);
    }
    report->notes.push_back("sessions: " + std::to_string(n) + " checked for completeness");
    std::int64_t cross = 0, version = 0;
    if (!count("SELECT count(*) FROM elements e JOIN vertices v ON v.id = e.vertex_id"
               " WHERE v.session_id != e.session_id",
               &cross) ||
        !count("SELECT version FROM schema_version", &version)) {
      return false;
    }
    FinishCheck(report, cross, version);
  }
  return true;
}

// ---- writes

bool SqliteBackend::RemoveSession(SessionId session, std::string* error) {
  Transaction tx(db_);
  int code = 0;
  if (!tx.Begin(true, error, &code)) {
    SetStatusFromCode(code);
    return false;
  }
  if (!impl_->LoadLayers(error)) return false;  // every layer's R*Tree, as of this transaction
  std::string why;
  Statement exists(db_, "SELECT 1 FROM sessions WHERE id = ?1", &why);
  if (!exists.ok()) return SetError(error, why);
  exists.Bind(1, session.value);
  if (exists.Step() != SQLITE_ROW) {
    return SetError(error, "no session with id " + std::to_string(session.value));
  }
  // The R*Trees have no foreign keys: remove their rows first, then let the cascade do the rest.
  std::vector<std::string> steps;
  for (const auto& kv : impl_->layers_by_id) {
    steps.push_back("DELETE FROM " + BoxTable(kv.first) +
                    " WHERE id IN (SELECT id FROM elements WHERE session_id = ?1 AND layer_id = " +
                    std::to_string(kv.first) + ")");
  }
  for (const char* sql : {
           "DELETE FROM vertex_box WHERE id IN (SELECT id FROM vertices WHERE session_id = ?1)",
           "DELETE FROM elements WHERE session_id = ?1",
           "DELETE FROM vertices WHERE session_id = ?1", "DELETE FROM sessions WHERE id = ?1",
           "DELETE FROM tiles WHERE NOT EXISTS (SELECT 1 FROM vertices v WHERE v.tile_id = "
           "tiles.id) AND NOT EXISTS (SELECT 1 FROM elements e WHERE e.tile_id = tiles.id)"
           " AND ?1 = ?1"}) {
    steps.push_back(sql);
  }
  for (const std::string& sql : steps) {
    Statement st(db_, sql, &why);
    if (!st.ok()) return SetError(error, why);
    st.Bind(1, session.value);
    if (!st.Run(db_, "removing the session", &why)) {
      SetStatusFromCode(sqlite3_extended_errcode(db_));
      return SetError(error, why);
    }
  }
  tile_ids_.clear();  // orphan tiles were deleted
  if (!tx.Commit(&why, &code)) {
    SetStatusFromCode(code);
    return SetError(error, why);
  }
  own_commits_++;
  return true;
}

bool SqliteBackend::Vacuum(std::string* error) {
  statements_.clear();  // VACUUM needs no pending statements
  std::string why;
  if (!Exec(db_, "VACUUM; PRAGMA wal_checkpoint(TRUNCATE);", &why)) {
    SetStatusFromCode(sqlite3_extended_errcode(db_));
    return SetError(error, impl_->path + ": " + why);
  }
  own_commits_++;
  return true;
}

bool SqliteBackend::RegisterLayer(const std::string& name, int kind, LayerRow* layer,
                                  std::string* error) {
  // The writer holds the file's write lock: no other writer can have registered it meanwhile.
  Statement* st = Prepared("INSERT INTO layers(name, kind) VALUES (?1, ?2)", error);
  if (!st) return false;
  st->Bind(1, name);
  st->Bind(2, kind);
  if (!st->Run(db_, "registering layer '" + name + "'", error)) return false;
  *layer = {sqlite3_last_insert_rowid(db_), name, kind};
  // Its own R*Tree, in the same transaction (a rolled back session takes the layer with it).
  return CreateLayerBoxTable(db_, layer->id, error);
}

bool SqliteBackend::TileId(TileKey key, std::int64_t* id, std::string* error) {
  auto known = tile_ids_.find(key);
  if (known != tile_ids_.end()) {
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
    tile_ids_[key] = *id;
    return true;
  }
  st->Reset();
  if (rc != SQLITE_DONE) return SetError(error, SqliteError(db_, "reading tiles"));
  Statement* ins = Prepared("INSERT INTO tiles(ix, iy) VALUES (?1, ?2)", error);
  if (!ins) return false;
  ins->Bind(1, key.ix);
  ins->Bind(2, key.iy);
  if (!ins->Run(db_, "adding a tile", error)) return false;
  *id = sqlite3_last_insert_rowid(db_);
  tile_ids_[key] = *id;
  return true;
}

bool SqliteBackend::Begin(std::string* error) {
  tile_ids_.clear();  // another connection may have changed the tiles since
  tx_ = std::make_unique<Transaction>(db_);
  int code = 0;
  std::string why;
  if (!tx_->Begin(true, &why, &code)) {
    SetStatusFromCode(code);
    tx_.reset();
    return SetError(error, impl_->path + ": " + why);
  }
  return true;
}

bool SqliteBackend::Commit(std::string* error) {
  int code = 0;
  if (!tx_ || !tx_->Commit(error, &code)) {
    SetStatusFromCode(code ? code : sqlite3_extended_errcode(db_));
    return false;
  }
  tx_.reset();
  own_commits_++;
  return true;
}

void SqliteBackend::Rollback() {
  tx_.reset();        // rolls back (a no-op when a failed COMMIT rolled back already)
  tile_ids_.clear();  // tiles of the rolled back transaction are gone
}

bool SqliteBackend::InsertSession(const SessionRecord& record, std::int64_t vertex_count,
                                  std::int64_t* id, bool* exists, std::string* error) {
  Statement* find = Prepared("SELECT id FROM sessions WHERE name = ?1", error);
  if (!find) return false;
  find->Bind(1, record.name);
  *exists = find->Step() == SQLITE_ROW;
  find->Reset();
  if (*exists) return false;
  Statement* ins = Prepared(
      "INSERT INTO sessions(name, date, conditions, added, vertex_count) VALUES (?1,?2,?3,?4,?5)",
      error);
  if (!ins) return false;
  ins->Bind(1, record.name);
  ins->Bind(2, record.date);
  ins->Bind(3, ConditionsText(record.conditions));
  ins->Bind(4, NowUtc());
  ins->Bind(5, vertex_count);
  if (!ins->Run(db_, "adding the session", error)) return false;
  *id = sqlite3_last_insert_rowid(db_);
  return true;
}

bool SqliteBackend::InsertVertices(std::int64_t session, const std::vector<MapVertex>& vertices,
                                   std::vector<std::int64_t>* ids, std::string* error) {
  Statement* vins = Prepared(
      "INSERT INTO vertices(session_id, stamp_ns, x, y, z, qx, qy, qz, qw, tile_id, yaw)"
      " VALUES (?1,?2,?3,?4,?5,?6,?7,?8,?9,?10,?11)",
      error);
  Statement* bins = Prepared(
      "INSERT INTO vertex_box(id, min_x, max_x, min_y, max_y, session_id) VALUES "
      "(?1,?2,?3,?4,?5,?6)",
      error);
  if (!vins || !bins) return false;
  ids->clear();
  for (std::size_t i = 0; i < vertices.size(); ++i) {
    const MapVertex& v = vertices[i];
    const Eigen::Vector3d& t = v.T_MB.translation();
    const Eigen::Quaterniond& q = v.T_MB.rotation();
    std::int64_t tile = 0;
    if (!TileId(impl_->TileOf(t.x(), t.y()), &tile, error)) return false;
    vins->Bind(1, session);
    vins->Bind(2, v.stamp.ns);
    vins->Bind(3, t.x());
    vins->Bind(4, t.y());
    vins->Bind(5, t.z());
    vins->Bind(6, q.x());
    vins->Bind(7, q.y());
    vins->Bind(8, q.z());
    vins->Bind(9, q.w());
    vins->Bind(10, tile);
    vins->Bind(11, v.T_MB.yaw());
    if (!vins->Run(db_, "adding vertex " + std::to_string(i), error)) return false;
    const std::int64_t id = sqlite3_last_insert_rowid(db_);
    bins->Bind(1, id);
    bins->Bind(2, static_cast<double>(FloatDown(t.x())));
    bins->Bind(3, static_cast<double>(FloatUp(t.x())));
    bins->Bind(4, static_cast<double>(FloatDown(t.y())));
    bins->Bind(5, static_cast<double>(FloatUp(t.y())));
    bins->Bind(6, session);
    if (!bins->Run(db_, "indexing vertex " + std::to_string(i), error)) return false;
    ids->push_back(id);
  }
  return true;
}

bool SqliteBackend::InsertElement(std::int64_t layer_id, std::int64_t session, VertexId vertex,
                                  const double box[6], const std::vector<std::uint8_t>& data,
                                  int observations, std::int64_t* id, std::string* error) {
  const std::string& layer = impl_->layers_by_id.at(layer_id).name;
  std::int64_t tile = 0;
  if (!TileId(impl_->TileOf(0.5 * (box[0] + box[3]), 0.5 * (box[1] + box[4])), &tile, error)) {
    return false;
  }
  Statement* ins = Prepared(
      "INSERT INTO elements(layer_id, session_id, vertex_id, tile_id, observations, data)"
      " VALUES (?1,?2,?3,?4,?5,?6)",
      error);
  Statement* bins = Prepared("INSERT INTO " + BoxTable(layer_id) +
                                 "(id, min_x, max_x, min_y, max_y, min_z, max_z, session_id)"
                                 " VALUES (?1,?2,?3,?4,?5,?6,?7,?8)",
                             error);
  if (!ins || !bins) return false;
  ins->Bind(1, layer_id);
  ins->Bind(2, session);
  if (vertex.valid()) {
    ins->Bind(3, vertex.value);
  } else {
    ins->BindNull(3);
  }
  ins->Bind(4, tile);
  ins->Bind(5, observations);
  ins->Bind(6, data);
  if (!ins->Run(db_, "adding an element of layer '" + layer + "'", error)) {
    SetStatusFromCode(sqlite3_extended_errcode(db_));
    return false;
  }
  *id = sqlite3_last_insert_rowid(db_);
  bins->Bind(1, *id);
  for (int i = 0; i < 3; ++i) {
    bins->Bind(2 + 2 * i, static_cast<double>(FloatDown(box[i])));
    bins->Bind(3 + 2 * i, static_cast<double>(FloatUp(box[i + 3])));
  }
  bins->Bind(8, session);
  if (!bins->Run(db_, "indexing an element of layer '" + layer + "'", error)) {
    SetStatusFromCode(sqlite3_extended_errcode(db_));
    return false;
  }
  return true;
}

bool SqliteBackend::ReadLandmarkForUpdate(std::int64_t layer_id, std::int64_t id,
                                          std::vector<std::uint8_t>* data,
                                          std::int64_t* observations, bool* found,
                                          std::string* error) {
  // The writer holds the file's write lock (BEGIN IMMEDIATE): nobody else changes the row.
  Statement* get =
      Prepared("SELECT data, observations FROM elements WHERE id = ?1 AND layer_id = ?2", error);
  if (!get) return false;
  get->Bind(1, id);
  get->Bind(2, layer_id);
  *found = get->Step() == SQLITE_ROW;
  if (*found) {
    std::size_t size = 0;
    const std::uint8_t* p = get->Blob(0, &size);
    data->assign(p, p + size);
    *observations = get->Int(1);
  }
  get->Reset();
  return true;
}

bool SqliteBackend::UpdateLandmark(std::int64_t, std::int64_t id,
                                   const std::vector<std::uint8_t>& data,
                                   std::int64_t observations, std::string* error) {
  Statement* put =
      Prepared("UPDATE elements SET data = ?1, observations = ?2 WHERE id = ?3", error);
  if (!put) return false;
  put->Bind(1, data);
  put->Bind(2, observations);
  put->Bind(3, id);
  return put->Run(db_, "updating landmark " + std::to_string(id), error);
}

bool SqliteBackend::GeoState(std::int64_t session, bool* has_geo, bool* other_sessions,
                             std::string* error) {
  Statement* geo = Prepared("SELECT COUNT(*) FROM meta WHERE key = 'geo_latitude_deg'", error);
  Statement* others = Prepared("SELECT COUNT(*) FROM sessions WHERE id != ?1", error);
  if (!geo || !others) return false;
  *has_geo = geo->Step() == SQLITE_ROW && geo->Int(0) > 0;
  geo->Reset();
  others->Bind(1, session);
  *other_sessions = others->Step() == SQLITE_ROW && others->Int(0) > 0;
  others->Reset();
  return true;
}

bool SqliteBackend::InsertMeta(const std::string& key, const std::string& value,
                               std::string* error) {
  Statement* ins = Prepared("INSERT INTO meta(key, value) VALUES (?1, ?2)", error);
  if (!ins) return false;
  ins->Bind(1, key);
  ins->Bind(2, value);
  return ins->Run(db_, "writing meta '" + key + "'", error);
}

bool SqliteBackend::FinishSession(std::int64_t session, std::int64_t elements,
                                  std::string* error) {
  Statement* count = Prepared("UPDATE sessions SET element_count = ?1 WHERE id = ?2", error);
  if (!count) return false;
  count->Bind(1, elements);
  count->Bind(2, session);
  if (!count->Run(db_, "finishing the session", error)) {
    SetStatusFromCode(sqlite3_extended_errcode(db_));
    return false;
  }
  return true;
}

}  // namespace

std::unique_ptr<StoreBackend> MakeSqliteBackend(MapStore::Impl* impl) {
  return std::make_unique<SqliteBackend>(impl, std::string(), false);
}

std::unique_ptr<StoreBackend> MakeSqliteImageBackend(MapStore::Impl* impl, std::string bytes) {
  return std::make_unique<SqliteBackend>(impl, std::move(bytes), true);
}

}  // namespace mozard::mapdb::internal
