#pragma once
/// \file Internal: the implementation of MapStore shared by the store, the session writer, the
/// tile cache and the tests (schema, migrations, element encoding).

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <unordered_map>
#include <vector>

#include "mozard/mapdb/map_store.h"
#include "codec.h"
#include "pg.h"
#include "sqlite.h"

namespace mozard::mapdb {

namespace internal {

/// The current time as ISO 8601 UTC ("2026-12-21T17:50:00Z"), for `created` and `added`.
std::string NowUtc();

/// Element kinds (the `layers.kind` column).
enum ElementKind : int { kSpline = 1, kPoints = 2, kLandmark = 3, kGeneric = 4 };

/// A box as the R*Tree holds it (floats widened back to double): min_x, min_y, max_x, max_y.
using Box = std::array<double, 4>;

/// Per-row overhead added to payload bytes in the statistics (row header, ids, R*Tree entry).
inline constexpr std::int64_t kElementRowOverhead = 64;
inline constexpr std::int64_t kVertexRowOverhead = 100;

/// Applies migrations so that the schema goes from `from` to `to` (0 = empty file), inside the
/// caller's transaction.
bool Migrate(sqlite3* db, int from, int to, std::string* error);

/// The R*Tree of a layer's element boxes (schema 3): "element_box_<layer id>".
std::string BoxTable(std::int64_t layer_id);
/// Creates a layer's R*Tree (in the caller's transaction: a new layer is registered with it).
bool CreateLayerBoxTable(sqlite3* db, std::int64_t layer_id, std::string* error);


/// Decoded elements with the R*Tree box of each (parallel arrays), as the tile cache keeps them.
struct BoxedResult {
  QueryResult result;
  std::vector<Box> spline_boxes, points_boxes, landmark_boxes, generic_boxes;
  std::vector<std::int64_t> generic_layer_ids;
};

/// One vertex of a session's path for the statistics (sorted by session, then stamp).
struct PathPoint {
  std::int64_t session;
  double x, y;
};
/// Vertex counts, km driven and km of road (docs/mapdb.md, "Statistics") from the vertices of
/// all sessions; `by_id` maps session ids to their entries of `stats->sessions`.
void AccumulatePaths(const std::vector<PathPoint>& points,
                     const std::map<std::int64_t, SessionStats*>& by_id, MapStats* stats);

}  // namespace internal

struct MapStore::Impl {
  sqlite3* db = nullptr;
  /// Set when the map is a PostgreSQL/PostGIS database (pg_store.cpp); `db` is null then.
  std::unique_ptr<internal::PgConnection> pg;
  std::string path;
  std::string display;  ///< the location as messages show it (no password)
  /// PostgreSQL: this transaction holds the writers' shared-state lock (pg_store.cpp).
  bool pg_shared_lock = false;
  /// PostgreSQL: a write transaction's rows not sent yet, one binary COPY per table, by layer id
  /// (-1: vertices, sent first); sent before any other statement runs on the connection.
  std::map<std::int64_t, internal::PgCopyRows> pg_pending;
  std::size_t pg_pending_bytes = 0;
  /// PostgreSQL: element ids taken from the sequence for this transaction and not used yet.
  std::vector<std::int64_t> pg_free_ids;
  std::size_t pg_next_free = 0, pg_id_chunk = 0;
  bool read_only = true;
  OpenStatus status = OpenStatus::kOk;
  MapInfo info;
  std::int64_t own_commits = 0;

  struct Layer {
    std::int64_t id;
    std::string name;
    int kind;
  };
  std::map<std::string, Layer> layers_by_name;
  std::unordered_map<std::int64_t, Layer> layers_by_id;

  /// Tile ids known inside the current write transaction (cleared when one starts or ends).
  std::map<TileKey, std::int64_t> tile_ids;

  /// Prepared statements, one per SQL text, kept for the connection's life.
  std::unordered_map<std::string, std::unique_ptr<internal::Statement>> statements;

  ~Impl();
  /// The prepared statement for `sql` (reset, bindings cleared); null with `error` on failure.
  internal::Statement* Prepared(const std::string& sql, std::string* error);
  bool LoadInfo(std::string* error);
  bool LoadLayers(std::string* error);
  /// Reloads the layers when another connection committed since they were read (a plugin may
  /// have registered a layer).
  bool RefreshLayers(std::string* error);
  std::int64_t layers_data_version = -1;
  /// Layer id by name; creates the layer (inside the caller's transaction) when `create_kind` > 0.
  bool LayerId(const std::string& name, int create_kind, std::int64_t* id, std::string* error);
  /// Id of a tile row, created when missing (inside the caller's transaction).
  bool TileId(TileKey key, std::int64_t* id, std::string* error);
  TileKey TileOf(double x, double y) const;

  /// Elements whose R*Tree box meets the box (min_x, min_y, max_x, max_y); when `disc` is given,
  /// only those whose box meets the disc. `layer_ids` empty: all layers. `sessions` empty: all.
  bool QueryBox(const internal::Box& box, const std::set<std::int64_t>& layer_ids,
                const std::set<std::int64_t>& sessions, const Disc* disc, QueryResult* result,
                internal::BoxedResult* boxed, std::string* error) const;
  bool VerticesInBox(const internal::Box& box, const std::set<std::int64_t>& sessions,
                     std::vector<MapVertex>* vertices, std::string* error) const;
  /// Resolves layer names to ids; unknown names give `*unknown` (not an error: no elements).
  void ResolveLayers(const std::vector<std::string>& names, std::set<std::int64_t>* ids,
                     bool* none_known) const;
  void SetStatusFromCode(int code);
};

/// The PostgreSQL/PostGIS backend (pg_store.cpp): the same operations on the same `Impl` state
/// (info, layers, status) as the SQLite code in map_store.cpp and session_writer.cpp, for a map
/// whose location is a postgresql:// URL.
namespace internal::pg {
bool Create(MapStore::Impl* impl, const MapCreateOptions& options,
            const ConnectionOptions& connection, std::string* error);
bool Open(MapStore::Impl* impl, const ConnectionOptions& connection, std::string* error);
bool LoadInfo(MapStore::Impl* impl, std::string* error);
bool LoadLayers(MapStore::Impl* impl, std::string* error);
std::int64_t DataVersion(const MapStore::Impl* impl);
bool LayerId(MapStore::Impl* impl, const std::string& name, int create_kind, std::int64_t* id,
             std::string* error);
bool QueryBox(const MapStore::Impl* impl, const Box& box, const std::set<std::int64_t>& layer_ids,
              const std::set<std::int64_t>& sessions, const Disc* disc, QueryResult* result,
              BoxedResult* boxed, std::string* error);
bool VerticesInBox(const MapStore::Impl* impl, const Box& box,
                   const std::set<std::int64_t>& sessions, std::vector<MapVertex>* vertices,
                   std::string* error);
bool Sessions(const MapStore::Impl* impl, std::vector<SessionRecord>* sessions,
              std::string* error);
bool SessionVertices(const MapStore::Impl* impl, SessionId session,
                     std::vector<MapVertex>* vertices, std::string* error);
bool Tiles(const MapStore::Impl* impl, std::vector<TileKey>* tiles, std::string* error);
bool Stats(const MapStore::Impl* impl, MapStats* stats, std::string* error);
bool Check(const MapStore::Impl* impl, CheckReport* report, std::string* error);
bool RemoveSession(MapStore::Impl* impl, SessionId session, std::string* error);
bool Vacuum(MapStore::Impl* impl, std::string* error);

// The session writer's steps, all inside the transaction that Begin opens.
bool Begin(MapStore::Impl* impl, std::string* error);
bool Commit(MapStore::Impl* impl, std::string* error);
void Rollback(MapStore::Impl* impl);
/// Inserts the session row; false with "exists" in `*exists` when the name is taken.
bool InsertSession(MapStore::Impl* impl, const SessionRecord& record, std::int64_t vertex_count,
                   std::int64_t* id, bool* exists, std::string* error);
/// Queues the session's vertices (ids taken from their sequence in one round trip, in input
/// order in `ids`).
bool InsertVertices(MapStore::Impl* impl, std::int64_t session,
                    const std::vector<MapVertex>& vertices, std::vector<std::int64_t>* ids,
                    std::string* error);
/// Queues an element (its id from the shared sequence, taken in chunks): the rows go to the
/// server in one COPY per table when the queue is large, before any other statement, at commit.
bool InsertElement(MapStore::Impl* impl, std::int64_t layer_id, std::int64_t session,
                   VertexId vertex, const double box[6], const std::vector<std::uint8_t>& data,
                   int observations, std::int64_t* id, std::string* error);
/// Reads a landmark and locks its row until the transaction ends (a second writer re-observing
/// it waits, then reads what the first committed: no update is lost). `*found` false: no row.
bool LockLandmark(MapStore::Impl* impl, std::int64_t layer_id, std::int64_t id,
                  std::vector<std::uint8_t>* data, std::int64_t* observations, bool* found,
                  std::string* error);
bool UpdateLandmark(MapStore::Impl* impl, std::int64_t layer_id, std::int64_t id,
                    const std::vector<std::uint8_t>& data, std::int64_t observations,
                    std::string* error);
/// Writes the geo-reference when the map has none and no other session (`*adopted`).
bool AdoptGeoReference(MapStore::Impl* impl, std::int64_t session, const GeoReference& geo,
                       bool* adopted, std::string* error);
bool FinishSession(MapStore::Impl* impl, std::int64_t session, std::int64_t elements,
                   std::string* error);
}  // namespace internal::pg

}  // namespace mozard::mapdb
