// The schema and its migrations (docs/mapdb.md, "Schema"). Migration i takes version i-1 to i.
#include <algorithm>
#include <string>
#include <vector>

#include "store_impl.h"

namespace mozard::mapdb::internal {
namespace {

// Version 1: metadata, sessions, tiles, vertices, layers, elements and the element R*Tree.
const char* const kVersion1 = R"sql(
CREATE TABLE schema_version(version INTEGER NOT NULL);
INSERT INTO schema_version(version) VALUES (0);
CREATE TABLE meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE sessions(
  id INTEGER PRIMARY KEY,
  name TEXT NOT NULL UNIQUE,
  date TEXT NOT NULL,
  conditions TEXT NOT NULL,            -- JSON array of strings
  added TEXT NOT NULL,
  vertex_count INTEGER NOT NULL DEFAULT 0,
  element_count INTEGER NOT NULL DEFAULT 0);
CREATE TABLE tiles(
  id INTEGER PRIMARY KEY,
  ix INTEGER NOT NULL,
  iy INTEGER NOT NULL,
  UNIQUE(ix, iy));
CREATE TABLE vertices(
  id INTEGER PRIMARY KEY,
  session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
  stamp_ns INTEGER NOT NULL,
  x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL,
  qx REAL NOT NULL, qy REAL NOT NULL, qz REAL NOT NULL, qw REAL NOT NULL,
  tile_id INTEGER NOT NULL REFERENCES tiles(id));
CREATE INDEX vertices_by_session ON vertices(session_id, stamp_ns);
CREATE INDEX vertices_by_tile ON vertices(tile_id);
CREATE TABLE layers(
  id INTEGER PRIMARY KEY,
  name TEXT NOT NULL UNIQUE,
  kind INTEGER NOT NULL);              -- 1 spline, 2 raw points, 3 landmark, 4 generic blob
INSERT INTO layers(name, kind) VALUES ('curb_splines', 1), ('curb_points', 2), ('landmarks', 3);
CREATE TABLE elements(
  id INTEGER PRIMARY KEY,
  layer_id INTEGER NOT NULL REFERENCES layers(id),
  session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
  vertex_id INTEGER REFERENCES vertices(id) ON DELETE CASCADE,
  tile_id INTEGER NOT NULL REFERENCES tiles(id),
  observations INTEGER NOT NULL DEFAULT 0,
  data BLOB NOT NULL);
CREATE INDEX elements_by_session ON elements(session_id, layer_id);
CREATE INDEX elements_by_vertex ON elements(vertex_id);
CREATE INDEX elements_by_tile ON elements(tile_id);
CREATE VIRTUAL TABLE element_box USING rtree(
  id, min_x, max_x, min_y, max_y, min_z, max_z, +layer_id INTEGER, +session_id INTEGER);
)sql";

// Version 2: the reference retrieval index: vertex heading and a 2-D R*Tree of vertices.
const char* const kVersion2 = R"sql(
ALTER TABLE vertices ADD COLUMN yaw REAL NOT NULL DEFAULT 0;
UPDATE vertices SET yaw = atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz));
CREATE VIRTUAL TABLE vertex_box USING rtree(id, min_x, max_x, min_y, max_y, +session_id INTEGER);
INSERT INTO vertex_box(id, min_x, max_x, min_y, max_y, session_id)
  SELECT id, x, x, y, y, session_id FROM vertices;
)sql";

// Version 3: one R*Tree per layer (element_box_<layer id>, without the layer column), filled from
// the shared element_box of versions 1 and 2, which is dropped. Payload formats 2 (quantized curb
// splines and points) are written from version 3 on; format 1 payloads stay and stay readable.
bool MigrateTo3(sqlite3* db, std::string* error) {
  std::vector<std::pair<std::int64_t, int>> layers;  // id, kind
  {
    Statement st(db, "SELECT id, kind FROM layers ORDER BY id", error);
    if (!st.ok()) return false;
    int rc;
    while ((rc = st.Step()) == SQLITE_ROW) {
      layers.emplace_back(st.Int(0), static_cast<int>(st.Int(1)));
    }
    if (rc != SQLITE_DONE) {
      if (error) *error = SqliteError(db, "reading layers");
      return false;
    }
  }
  for (auto [id, kind] : layers) {
    const std::string table = BoxTable(id);
    if (!CreateLayerBoxTable(db, id, error)) return false;
    if (kind != kSpline && kind != kPoints) {
      if (!Exec(db,
                "INSERT INTO " + table +
                    "(id, min_x, max_x, min_y, max_y, min_z, max_z, session_id)"
                    " SELECT id, min_x, max_x, min_y, max_y, min_z, max_z, session_id"
                    " FROM element_box WHERE layer_id = " +
                    std::to_string(id),
                error)) {
        return false;
      }
      continue;
    }
    // Versions 1 and 2 boxed the geometry as given, not as decoded from its f32 offsets, which
    // can lie a float step outside: the new box is the old one widened to hold the decoded one.
    Statement get(db,
                  "SELECT b.id, b.min_x, b.max_x, b.min_y, b.max_y, b.min_z, b.max_z,"
                  " b.session_id, e.data FROM element_box b JOIN elements e ON e.id = b.id"
                  " WHERE b.layer_id = " +
                      std::to_string(id),
                  error);
    Statement put(db,
                  "INSERT INTO " + table +
                      "(id, min_x, max_x, min_y, max_y, min_z, max_z, session_id)"
                      " VALUES (?1,?2,?3,?4,?5,?6,?7,?8)",
                  error);
    if (!get.ok() || !put.ok()) return false;
    int rc;
    while ((rc = get.Step()) == SQLITE_ROW) {
      double box[6];
      std::size_t size = 0;
      const std::uint8_t* data = get.Blob(8, &size);
      bool decoded = false;
      if (kind == kSpline) {
        CurbSpline s;
        decoded = DecodeSpline(data, size, &s) && !s.control_points.empty();
        if (decoded) BoundingBox(s, box);
      } else {
        CurbPoints p;
        decoded = DecodePoints(data, size, &p) && !p.points.empty();
        if (decoded) BoundingBox(p, box);
      }
      put.Bind(1, get.Int(0));
      for (int i = 0; i < 3; ++i) {
        double lo = get.Double(1 + 2 * i), hi = get.Double(2 + 2 * i);
        if (decoded) {  // a corrupt payload keeps its box (check reports it)
          lo = std::min(lo, static_cast<double>(FloatDown(box[i])));
          hi = std::max(hi, static_cast<double>(FloatUp(box[i + 3])));
        }
        put.Bind(2 + 2 * i, lo);
        put.Bind(3 + 2 * i, hi);
      }
      put.Bind(8, get.Int(7));
      if (!put.Run(db, "migrating the boxes of layer " + std::to_string(id), error)) return false;
    }
    if (rc != SQLITE_DONE) {
      if (error) *error = SqliteError(db, "migrating the boxes of layer " + std::to_string(id));
      return false;
    }
  }
  return Exec(db, "DROP TABLE element_box", error);
}

using MigrationStep = bool (*)(sqlite3*, std::string*);
bool MigrateTo1(sqlite3* db, std::string* error) { return Exec(db, kVersion1, error); }
bool MigrateTo2(sqlite3* db, std::string* error) { return Exec(db, kVersion2, error); }

const MigrationStep kMigrations[] = {MigrateTo1, MigrateTo2, MigrateTo3};
static_assert(sizeof(kMigrations) / sizeof(kMigrations[0]) == kSchemaVersion,
              "one migration per schema version");

}  // namespace

std::string BoxTable(std::int64_t layer_id) { return "element_box_" + std::to_string(layer_id); }

bool CreateLayerBoxTable(sqlite3* db, std::int64_t layer_id, std::string* error) {
  return Exec(db,
              "CREATE VIRTUAL TABLE " + BoxTable(layer_id) +
                  " USING rtree(id, min_x, max_x, min_y, max_y, min_z, max_z,"
                  " +session_id INTEGER)",
              error);
}

bool Migrate(sqlite3* db, int from, int to, std::string* error) {
  for (int v = from + 1; v <= to; ++v) {
    if (!kMigrations[v - 1](db, error) ||
        !Exec(db, "UPDATE schema_version SET version = " + std::to_string(v), error)) {
      if (error) *error = "migration to schema version " + std::to_string(v) + ": " + *error;
      return false;
    }
  }
  return true;
}

}  // namespace mozard::mapdb::internal
