#pragma once
/// \file The MOZARD map store: one SQLite file per map (WAL, foreign keys, R*Tree index), tiled,
/// holding many sessions. Schema and file format: docs/mapdb.md.
///
///   mapdb::MapStore store;
///   std::string error;
///   if (!store.Open("city.mzmap", mapdb::OpenMode::kReadWrite, &error)) ...   // store.status()
///   mapdb::SessionWriter writer(&store);            // one transaction: all or nothing
///   writer.AddSession({"drive-1", "2019-08-21", {"sunny"}}, vertices, &vertex_ids, &error);
///   writer.AddCurbSpline(spline);                   // plugin::MapLayerSink
///   writer.Commit(&error);                          // without Commit the destructor rolls back
///
/// Ids: every element (spline, raw points, landmark, generic blob) has an id from one id space;
/// a VisualLandmark's LandmarkId has the same value as its ElementId.
///
/// Threads: one MapStore (one SQLite connection) is used from one thread at a time. Readers in
/// other processes or threads open their own MapStore; WAL lets them read while one writer writes.

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "mozard/geodesy.h"
#include "mozard/ids.h"
#include "mozard/map_elements.h"
#include "mozard/plugin.h"

namespace mozard::mapdb {

/// The schema version this build writes. Older files are migrated on a read-write open; newer
/// files are refused (OpenStatus::kNewerSchema).
inline constexpr int kSchemaVersion = 3;

enum class OpenMode { kReadOnly, kReadWrite };

/// Why an Open or Create failed (the CLI maps these to exit codes, see docs/mapdb.md).
enum class OpenStatus {
  kOk,
  kMissingFile,  ///< no file at the path (Open), or the directory does not exist (Create)
  kNotAMap,      ///< not an SQLite file, or an SQLite file without the MOZARD map tables
  kNewerSchema,  ///< written by a newer MOZARD (schema version > kSchemaVersion)
  kLocked,       ///< another connection holds a lock longer than the busy timeout
  kExists,       ///< Create: a file is already there
  kFailed,       ///< anything else (I/O error, permissions, ...)
};
const char* ToString(OpenStatus status);

/// True when a map location names a PostgreSQL/PostGIS database (`postgresql://` or
/// `postgres://` URL, docs/mapdb.md); anything else is the path of an SQLite map file.
bool IsDatabaseUrl(const std::string& location);
/// The location as it may be printed or logged: a password in a URL is replaced by `***`.
std::string PrintableLocation(const std::string& location);

/// Options of a new map, fixed at creation.
struct MapCreateOptions {
  double tile_size_m = 100.0;  ///< edge of the square tiles [m], > 0
  double origin_x =
      0.0;  ///< tile grid origin in M [m]: tile (0,0) is [x0, x0+size) x [y0, y0+size)
  double origin_y = 0.0;
  std::optional<GeoReference> geo_reference;  ///< the WGS84 origin of M, when known
  std::string name;                           ///< free text (shown by `mozard-map stats`)

  bool IsValid(std::string* error) const;
};

/// Options of a connection.
struct ConnectionOptions {
  int busy_timeout_ms = 5000;    ///< how long to wait for another writer's lock
  int cache_size_kib = 16384;    ///< SQLite page cache per connection
  bool synchronous_full = true;  ///< PRAGMA synchronous=FULL (durable commits); NORMAL otherwise
};

/// The map's metadata.
struct MapInfo {
  int schema_version = 0;
  double tile_size_m = 0;
  double origin_x = 0, origin_y = 0;
  std::optional<GeoReference> geo_reference;
  std::string name;
  std::string created;  ///< ISO 8601 UTC time of creation
};

/// A square tile of the grid, by integer index.
struct TileKey {
  std::int64_t ix = 0, iy = 0;
  friend bool operator==(TileKey a, TileKey b) { return a.ix == b.ix && a.iy == b.iy; }
  friend bool operator<(TileKey a, TileKey b) { return a.ix != b.ix ? a.ix < b.ix : a.iy < b.iy; }
};

/// What a session is, as stored (the session directory's session.yaml, without the rig).
struct SessionRecord {
  SessionId id;
  std::string name;  ///< unique in the map
  std::string date;  ///< ISO 8601 date
  std::vector<std::string> conditions;
  std::string added;               ///< ISO 8601 UTC time the session was committed
  std::int64_t vertex_count = 0;   ///< as written in the session's transaction
  std::int64_t element_count = 0;  ///< elements written in the session's transaction
};

/// Which elements a radius query returns. Empty lists mean "all".
struct ElementQuery {
  Disc disc;
  std::vector<std::string>
      layers;  ///< layers::kCurbSplines, layers::kCurbPoints, ... or plugin layers
  std::vector<SessionId> sessions;
};

/// The elements a query found, by type. Generic elements carry their layer name.
struct QueryResult {
  std::vector<CurbSpline> curb_splines;
  std::vector<CurbPoints> curb_points;
  std::vector<VisualLandmark> landmarks;
  std::vector<GenericElement> generic;

  std::size_t size() const {
    return curb_splines.size() + curb_points.size() + landmarks.size() + generic.size();
  }
  void clear();
};

/// The paper's reference retrieval: vertices within `radius` of (x, y) whose heading differs from
/// `yaw` by at most `max_yaw_difference` (radians; >= pi means any heading). Sorted by distance.
struct VertexQuery {
  double x = 0, y = 0, radius = 10.0;
  double yaw = 0.0;
  double max_yaw_difference = 3.2;
  std::vector<SessionId> sessions;  ///< empty: all
  std::size_t max_results = 0;      ///< 0: no limit
};

/// Counts and sizes of one layer (of one session, or of the map).
struct LayerStats {
  std::string layer;
  std::int64_t elements = 0;
  std::int64_t bytes = 0;  ///< payload bytes plus the rows' share of the file (docs/mapdb.md)
  std::int64_t payload_bytes = 0;  ///< the encoded elements alone (mapdb::EncodedSize)
};

struct SessionStats {
  SessionRecord session;
  std::int64_t vertices = 0;
  double trajectory_km = 0.0;  ///< length of the vertex path
  double road_km = 0.0;        ///< road it covered: its path with its own revisits counted once
  std::vector<LayerStats> layers;
  std::int64_t bytes = 0;  ///< all layers plus vertices
};

struct MapStats {
  MapInfo info;
  std::vector<SessionStats> sessions;
  std::vector<LayerStats> layers;  ///< totals per layer
  std::int64_t tiles = 0;
  std::int64_t vertices = 0;
  double trajectory_km = 0.0;   ///< summed over sessions
  double road_km = 0.0;         ///< union of the paths (within 5 m = same road), each road once
  std::int64_t file_bytes = 0;  ///< the database file (page_count * page_size)
  /// True when the per-row bytes were measured from the file's pages (SQLite's dbstat); false
  /// when they are fixed estimates (an SQLite without dbstat).
  bool bytes_measured = false;
};

/// One problem `Check` found.
struct CheckReport {
  bool ok = true;
  std::vector<std::string> problems;  ///< empty when ok
  std::vector<std::string> notes;     ///< what was checked, with counts
};

class SessionWriter;

/// A map file. Not copyable; movable.
class MapStore {
 public:
  MapStore();
  ~MapStore();
  MapStore(MapStore&&) noexcept;
  MapStore& operator=(MapStore&&) noexcept;
  MapStore(const MapStore&) = delete;
  MapStore& operator=(const MapStore&) = delete;

  /// Creates a new map file (fails with kExists when the path exists) and leaves it open
  /// read-write.
  bool Create(const std::string& path, const MapCreateOptions& options, std::string* error,
              const ConnectionOptions& connection = {});
  /// Opens an existing map. A read-write open migrates an older schema.
  bool Open(const std::string& path, OpenMode mode, std::string* error,
            const ConnectionOptions& connection = {});
  /// Opens a copy of a map file's bytes as an in-memory database (read-write: an old schema is
  /// migrated in memory; nothing is ever written to a file). `name` stands for the file in
  /// messages. The same checks as Open; used to fuzz the read path without temporary files.
  bool OpenImage(const std::string& bytes, const std::string& name, std::string* error);
  void Close();

  bool is_open() const;
  bool read_only() const;
  /// The reason of the last failed Open/Create/write (kOk after success).
  OpenStatus status() const;
  const std::string& path() const;
  const MapInfo& info() const;

  /// Tile index of a point in M, and the square of a tile.
  TileKey TileOf(double x, double y) const;
  void TileBounds(TileKey tile, double* min_x, double* min_y, double* max_x, double* max_y) const;

  // ---- reads ------------------------------------------------------------------------------------
  bool Sessions(std::vector<SessionRecord>* sessions, std::string* error) const;
  /// Finds a session by name; false (without error) when there is none.
  bool FindSession(const std::string& name, SessionRecord* session, std::string* error) const;
  /// Layers present in the map (built-in and registered plugin layers), sorted by name.
  bool Layers(std::vector<std::string>* layers, std::string* error) const;

  /// Elements whose (conservative) bounding box meets the disc, filtered by layer and session.
  bool Query(const ElementQuery& query, QueryResult* result, std::string* error) const;
  /// Every element whose bounding box meets the tile's square (elements may appear in two tiles).
  bool QueryTile(TileKey tile, const std::vector<std::string>& layers, QueryResult* result,
                 std::string* error) const;
  /// Vertices whose position lies in the disc (all sessions when `sessions` is empty).
  bool VerticesInDisc(const Disc& disc, const std::vector<SessionId>& sessions,
                      std::vector<MapVertex>* vertices, std::string* error) const;
  /// Reference retrieval (see VertexQuery).
  bool NearVertices(const VertexQuery& query, std::vector<MapVertex>* vertices,
                    std::string* error) const;
  /// All vertices of a session, sorted by stamp.
  bool SessionVertices(SessionId session, std::vector<MapVertex>* vertices,
                       std::string* error) const;
  /// All elements of a session (for export), optionally of some layers only.
  bool SessionElements(SessionId session, const std::vector<std::string>& layers,
                       QueryResult* result, std::string* error) const;
  /// Tiles that hold at least one vertex or element.
  bool Tiles(std::vector<TileKey>* tiles, std::string* error) const;

  bool Stats(MapStats* stats, std::string* error) const;

  /// Integrity of everything: SQLite integrity_check, foreign keys, R*Tree against the element and
  /// vertex tables (same ids, boxes containing the exact geometry), every session complete
  /// (stored counts match rows), the schema version.
  bool Check(CheckReport* report, std::string* error) const;

  /// A counter that changes whenever any connection commits to the file (PRAGMA data_version
  /// plus this connection's own commits): caches compare it to know when to reload.
  std::int64_t DataVersion() const;

  // ---- writes (read-write only) -----------------------------------------------------------------
  /// Removes a session and everything tied to it in one transaction. Observations the session
  /// added to other sessions' landmarks (UpdateLandmark) stay.
  bool RemoveSession(SessionId session, std::string* error);
  /// VACUUM and a WAL checkpoint (needs no other connection writing).
  bool Vacuum(std::string* error);

  /// For the internal parts (SessionWriter, TileCache, tests): the implementation.
  struct Impl;
  Impl* impl() const { return impl_.get(); }

 private:
  /// The part of Open after the connection exists: schema version, migration, meta, layers.
  bool FinishOpen(const ConnectionOptions& connection, std::string* error);
  std::unique_ptr<Impl> impl_;
};

/// Adds one session in one transaction (BEGIN IMMEDIATE): everything or nothing. Implements the
/// plugins' `MapLayerSink`; the first failing Add* call is remembered and makes Commit fail.
/// Destroying the writer without a successful Commit rolls everything back.
class SessionWriter : public plugin::MapLayerSink {
 public:
  explicit SessionWriter(MapStore* store);
  ~SessionWriter() override;
  SessionWriter(const SessionWriter&) = delete;
  SessionWriter& operator=(const SessionWriter&) = delete;

  /// Starts the transaction and writes the session and its vertices (sorted by stamp or not; ids
  /// come back in input order). Fails when the name exists. Call once per writer, first.
  /// `record.id` and counts are ignored; vertices' `id` and `session` fields are ignored.
  bool AddSession(const SessionRecord& record, const std::vector<MapVertex>& vertices,
                  SessionId* session, std::vector<VertexId>* vertex_ids, std::string* error);

  SessionId session() const { return session_; }

  /// Gives the map `geo` as its geo-reference, in this transaction, when it has none and no
  /// session besides this writer's: the first session of an empty map brings its frame. Sets
  /// `*adopted` false (and succeeds) when the map has a geo-reference or other sessions.
  bool AdoptGeoReference(const GeoReference& geo, bool* adopted, std::string* error);

  // plugin::MapLayerSink. The element's `session` is replaced by this writer's session; `id` is
  // ignored (the store assigns it; see last_element_id()). A `source_vertex` must be one of this
  // session's vertices, or invalid.
  void AddCurbSpline(const CurbSpline& spline) override;
  void AddCurbPoints(const CurbPoints& points) override;
  void AddLandmark(const VisualLandmark& landmark) override;
  void UpdateLandmark(LandmarkId id, int added_observations,
                      const std::vector<std::uint8_t>& extra_descriptors) override;
  void AddGeneric(const GenericElement& element) override;

  /// The id of the element the last Add* call wrote (invalid after a failure).
  ElementId last_element_id() const { return last_element_; }
  std::int64_t elements_written() const { return elements_; }
  /// False once an Add* call failed; error() says why.
  bool ok() const { return error_.empty(); }
  const std::string& error() const { return error_; }

  /// Commits everything. False (and rolled back) after any failed call or when SQLite fails.
  bool Commit(std::string* error);
  /// Rolls back explicitly (the destructor does the same).
  void Rollback();

 private:
  struct State;
  bool geo_changed_ = false;
  bool AddElement(const std::string& layer, int kind, VertexId vertex, const double box[6],
                  const std::vector<std::uint8_t>& data, int observation_count);
  void Fail(const std::string& message);

  MapStore* store_;
  std::unique_ptr<State> state_;
  SessionId session_;
  ElementId last_element_;
  std::int64_t elements_ = 0;
  std::string error_;
};

/// `plugin::MapAccess` straight on a store (no cache), for map building (`MapBuildInput::existing`)
/// and tools. Read failures are logged to stderr and give empty results (the interface has no
/// error channel). Elements of `exclude` (e.g. the session being written) are left out.
class StoreMapAccess : public plugin::MapAccess {
 public:
  explicit StoreMapAccess(const MapStore* store, SessionId exclude = SessionId());
  std::vector<MapVertex> Vertices(const Disc& disc) const override;
  std::vector<CurbSpline> CurbSplines(const Disc& disc) const override;
  std::vector<CurbPoints> CurbPointSets(const Disc& disc) const override;
  std::vector<VisualLandmark> Landmarks(const Disc& disc) const override;
  std::vector<GenericElement> Generic(const std::string& layer, const Disc& disc) const override;
  bool GetGeoReference(GeoReference* origin) const override;

 private:
  QueryResult Run(const std::string& layer, const Disc& disc) const;
  const MapStore* store_;
  SessionId exclude_;
};

/// Exact bounding boxes of elements (xy z), as the store indexes them (before float rounding).
void BoundingBox(const CurbSpline& spline, double box[6]);
void BoundingBox(const CurbPoints& points, double box[6]);
void BoundingBox(const VisualLandmark& landmark, double box[6]);

/// Whether an axis-aligned box (min_x, min_y, max_x, max_y) meets a disc.
bool BoxMeetsDisc(double min_x, double min_y, double max_x, double max_y, const Disc& disc);

}  // namespace mozard::mapdb
