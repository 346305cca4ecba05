#pragma once
/// \file Internal: the storage backends of a MapStore, chosen at open by the location: an SQLite
/// file (sqlite_store.cpp) or a PostgreSQL/PostGIS database (pg_store.cpp). A backend runs the
/// statements; MapStore and SessionWriter (map_store.cpp, session_writer.cpp) hold what does not
/// depend on the database: argument checks, meta parsing, layer lookup, decoding, filtering,
/// the writer's rules (docs/mapdb.md).

#include <array>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "mozard/mapdb/map_store.h"

namespace mozard::mapdb::internal {

struct BoxedResult;

/// A box as the index holds it (floats widened back to double): min_x, min_y, max_x, max_y.
using Box = std::array<double, 4>;

/// A layer row: id, name, kind (ElementKind).
struct LayerRow {
  std::int64_t id;
  std::string name;
  int kind;
};

/// One element as a backend reads it; `data` is valid during the visitor's call only.
struct ElementRow {
  std::int64_t id = 0, session = 0, vertex = -1;  ///< vertex -1: none
  int observations = 0;
  const std::uint8_t* data = nullptr;
  std::size_t size = 0;
  Box box{};  ///< the stored (float-rounded) box
};
/// Called per element; returning false stops the read (the visitor has set the error).
using ElementVisitor = std::function<bool(const ElementRow&)>;

class StoreBackend {
 public:
  explicit StoreBackend(MapStore::Impl* impl) : impl_(impl) {}
  virtual ~StoreBackend() = default;
  StoreBackend(const StoreBackend&) = delete;
  StoreBackend& operator=(const StoreBackend&) = delete;

  // ---- opening: status and messages (naming the location) on failure
  /// Makes the schema, the built-in layers and `meta` (CreationMeta) in a new map.
  virtual bool Create(const std::vector<std::pair<std::string, std::string>>& meta,
                      const ConnectionOptions& connection, std::string* error) = 0;
  /// Connects and checks (SQLite: migrates) the schema version (CheckSchemaVersion).
  virtual bool Open(const ConnectionOptions& connection, std::string* error) = 0;

  // ---- reads
  virtual bool ReadMeta(std::map<std::string, std::string>* meta, std::string* error) const = 0;
  virtual bool ReadLayers(std::vector<LayerRow>* layers, std::string* error) const = 0;
  /// Changes whenever any connection committed (the tile cache's and the layer list's test).
  virtual std::int64_t DataVersion() const = 0;
  /// Elements of one layer whose stored box meets `box`, or every element of `session` when the
  /// box is infinite (SessionElements); sessions are filtered by the caller.
  virtual bool ReadLayer(const LayerRow& layer, const Box& box, std::int64_t session,
                         const ElementVisitor& visit, std::string* error) const = 0;
  /// Vertices whose position lies in the box, of `sessions` (empty: all).
  virtual bool VerticesInBox(const Box& box, const std::set<std::int64_t>& sessions,
                             std::vector<MapVertex>* vertices, std::string* error) const = 0;
  virtual bool Sessions(std::vector<SessionRecord>* sessions, std::string* error) const = 0;
  virtual bool SessionVertices(SessionId session, std::vector<MapVertex>* vertices,
                               std::string* error) const = 0;
  virtual bool Tiles(std::vector<TileKey>* tiles, std::string* error) const = 0;
  /// The backend's part of the statistics: per session and layer counts and bytes
  /// (AddLayerStats), the vertices' paths (AccumulatePaths), tiles, file bytes.
  virtual bool Stats(MapStats* stats, const std::map<std::int64_t, SessionStats*>& by_id,
                     std::string* error) const = 0;
  virtual bool Check(CheckReport* report, std::string* error) const = 0;

  // ---- writes
  virtual bool RemoveSession(SessionId session, std::string* error) = 0;
  virtual bool Vacuum(std::string* error) = 0;
  /// Registers a layer of `layer->kind` (with its index) in the current write transaction and
  /// sets `layer->id`; a layer of that name another writer registered meanwhile is found instead
  /// (`*layer` is then its row, maybe of another kind), not added twice.
  virtual bool RegisterLayer(const std::string& name, int kind, LayerRow* layer,
                             std::string* error) = 0;

  // The session writer's steps, all inside the transaction that Begin opens.
  virtual bool Begin(std::string* error) = 0;
  virtual bool Commit(std::string* error) = 0;
  virtual void Rollback() = 0;
  /// Inserts the session row; false with `*exists` when the name is taken.
  virtual bool InsertSession(const SessionRecord& record, std::int64_t vertex_count,
                             std::int64_t* id, bool* exists, std::string* error) = 0;
  /// Inserts the (finite) vertices; ids in input order.
  virtual bool InsertVertices(std::int64_t session, const std::vector<MapVertex>& vertices,
                              std::vector<std::int64_t>* ids, std::string* error) = 0;
  /// Inserts an element with its exact box (min xyz, max xyz), stored rounded outward.
  virtual bool InsertElement(std::int64_t layer_id, std::int64_t session, VertexId vertex,
                             const double box[6], const std::vector<std::uint8_t>& data,
                             int observations, std::int64_t* id, std::string* error) = 0;
  /// Reads a landmark for an update in this transaction (PostgreSQL: locks it, so a second
  /// writer re-observing it waits and then reads what the first committed). `*found` false: no
  /// such row.
  virtual bool ReadLandmarkForUpdate(std::int64_t layer_id, std::int64_t id,
                                     std::vector<std::uint8_t>* data, std::int64_t* observations,
                                     bool* found, std::string* error) = 0;
  virtual bool UpdateLandmark(std::int64_t layer_id, std::int64_t id,
                              const std::vector<std::uint8_t>& data, std::int64_t observations,
                              std::string* error) = 0;
  /// Whether the map has a geo-reference, and sessions besides `session` (PostgreSQL: holds the
  /// writers' shared-state lock from here to the commit).
  virtual bool GeoState(std::int64_t session, bool* has_geo, bool* other_sessions,
                        std::string* error) = 0;
  virtual bool InsertMeta(const std::string& key, const std::string& value,
                          std::string* error) = 0;
  /// Writes the session's element count (the completeness check compares it with the rows).
  virtual bool FinishSession(std::int64_t session, std::int64_t elements, std::string* error) = 0;

 protected:
  MapStore::Impl* impl_;
};

std::unique_ptr<StoreBackend> MakeSqliteBackend(MapStore::Impl* impl);
/// An SQLite backend on an in-memory copy of a map file's bytes (MapStore::OpenImage).
std::unique_ptr<StoreBackend> MakeSqliteImageBackend(MapStore::Impl* impl, std::string bytes);
std::unique_ptr<StoreBackend> MakePgBackend(MapStore::Impl* impl);

// ---- shared by the backends (map_store.cpp)

/// The meta rows of a new map (format, name, created, tile grid, geo-reference).
std::vector<std::pair<std::string, std::string>> CreationMeta(const MapCreateOptions& options);
/// "%.17g": doubles written as text come back exactly.
std::string FormatDouble(double v);
/// The checks of a schema version read at open (none, empty, newer than this build); sets the
/// status and the message naming the location.
bool CheckSchemaVersion(MapStore::Impl* impl, int version, std::string* error);
/// A session's conditions column (JSON array of strings).
std::string ConditionsText(const std::vector<std::string>& conditions);
std::vector<std::string> ParseConditions(const std::string& text);
/// Decodes an element of a layer of `kind` into `result` (and its box into `boxed`); false when
/// the payload is corrupt.
bool DecodeElement(int kind, const std::string& layer_name, std::int64_t layer_id,
                   const ElementRow& row, QueryResult* result, BoxedResult* boxed);
/// The exact box (min xyz, max xyz) of a payload; false when it does not decode.
bool GeometryBox(int kind, const std::uint8_t* data, std::size_t size, double box[6]);
/// Adds one (session, layer) count to the session's and the map's statistics.
void AddLayerStats(const std::string& layer, std::int64_t elements, std::int64_t payload_bytes,
                   double row_bytes, SessionStats* session, std::map<std::string, LayerStats>* totals);
/// Adds a problem to a check report (the first 50 are listed).
void AddProblem(CheckReport* report, const std::string& problem);
/// The last checks of both backends: elements tied to a vertex of another session (their
/// count), the schema version.
void FinishCheck(CheckReport* report, std::int64_t cross_session_elements, std::int64_t version);
/// The completeness problem of a session whose stored counts differ from its rows ("" if none).
std::string IncompleteSession(const std::string& name, std::int64_t stored_vertices,
                              std::int64_t stored_elements, std::int64_t vertices,
                              std::int64_t elements);

}  // namespace mozard::mapdb::internal
