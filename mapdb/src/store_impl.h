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

namespace mozard::mapdb {

namespace internal {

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

}  // namespace internal

struct MapStore::Impl {
  sqlite3* db = nullptr;
  std::string path;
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

}  // namespace mozard::mapdb
