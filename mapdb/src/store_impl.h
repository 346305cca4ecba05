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
#include "sqlite.h"
#include "store_backend.h"

namespace mozard::mapdb {

namespace internal {

/// The current time as ISO 8601 UTC ("2026-12-21T17:50:00Z"), for `created` and `added`.
std::string NowUtc();

/// Element kinds (the `layers.kind` column).
enum ElementKind : int { kSpline = 1, kPoints = 2, kLandmark = 3, kGeneric = 4 };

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
  /// The backend chosen at open (store_backend.h); null when the map is not open.
  std::unique_ptr<internal::StoreBackend> backend;
  std::string path;
  std::string display;  ///< the location as messages show it (no password)
  bool read_only = true;
  OpenStatus status = OpenStatus::kOk;
  MapInfo info;

  using Layer = internal::LayerRow;
  std::map<std::string, Layer> layers_by_name;
  std::unordered_map<std::int64_t, Layer> layers_by_id;
  std::int64_t layers_data_version = -1;

  /// Reads meta into `info` (the checks of docs/mapdb.md, "Schema").
  bool LoadInfo(std::string* error);
  bool LoadLayers(std::string* error);
  /// Reloads the layers when another connection committed since they were read (a plugin may
  /// have registered a layer).
  bool RefreshLayers(std::string* error);
  /// Layer id by name; registers the layer (inside the caller's transaction) when
  /// `create_kind` > 0.
  bool LayerId(const std::string& name, int create_kind, std::int64_t* id, std::string* error);
  TileKey TileOf(double x, double y) const;

  /// Elements whose stored box meets the box (min_x, min_y, max_x, max_y); when `disc` is given,
  /// only those whose box meets the disc. `layer_ids` empty: all layers. `sessions` empty: all.
  bool QueryBox(const internal::Box& box, const std::set<std::int64_t>& layer_ids,
                const std::set<std::int64_t>& sessions, const Disc* disc, QueryResult* result,
                internal::BoxedResult* boxed, std::string* error) const;
  bool VerticesInBox(const internal::Box& box, const std::set<std::int64_t>& sessions,
                     std::vector<MapVertex>* vertices, std::string* error) const;
  /// Resolves layer names to ids; unknown names give `*unknown` (not an error: no elements).
  void ResolveLayers(const std::vector<std::string>& names, std::set<std::int64_t>* ids,
                     bool* none_known) const;
};

}  // namespace mozard::mapdb
