#pragma once
/// \file Visibility of map points from a sensor position over the occupancy layer
/// (docs/occupancy.md, "Visibility"): a ray from the sensor to each point is traversed cell by
/// cell (3D DDA) over the occupied cells of the tiles around; the first occupied cell hides the
/// point. Tiles are fetched through any `plugin::MapAccess` (the layer `occupancy`: mapdb's tile
/// cache is one), decoded once and kept within a byte budget; their occupied cells are gathered
/// into one block-sparse window (8x8x8-cell blocks, one 512-bit record each) that the rays walk;
/// answers are cached per frame (per sensor cell and target cell).

#include <cstdint>
#include <limits>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/occupancy/occupancy_layer.h"
#include "mozard/plugin.h"

namespace mozard::occupancy {

struct VisibilityOptions {
  /// Occupied cells within this of the point do not hide it: the point lies on that surface (a
  /// landmark on a facade, a curb on the ground) [m].
  double clearance_m = 0.6;
  std::size_t max_cache_bytes = std::size_t{256} << 20;  ///< decoded tiles kept (least recently used out)
  bool IsValid(std::string* error) const;
};

struct VisibilityStats {
  std::size_t tiles_fetched = 0, tiles_cached = 0, cache_bytes = 0, skipped_blobs = 0;
  std::size_t queries = 0, rays = 0, frame_cache_hits = 0, hidden = 0, cells_visited = 0;
  std::size_t windows_built = 0;  ///< block windows gathered (when a query spans other tiles)
};

class OccupancyVisibility {
 public:
  explicit OccupancyVisibility(const VisibilityOptions& options = {});

  /// `visible[i]` = 1 when nothing occupied lies between `sensor_M` and `points_M[i]`. Tiles not
  /// held are fetched from `map`; a map without occupancy makes everything visible.
  void Visible(const plugin::MapAccess& map, const Eigen::Vector3d& sensor_M,
               const std::vector<Eigen::Vector3d>& points_M, std::vector<std::uint8_t>* visible);
  /// The reference (the benchmark's baseline, the tests' cross-check): no window and no per-frame
  /// cache, a two-level DDA over each tile's decoded grid.
  void VisibleUncached(const plugin::MapAccess& map, const Eigen::Vector3d& sensor_M,
                       const std::vector<Eigen::Vector3d>& points_M, std::vector<std::uint8_t>* visible);

  /// Problems met decoding tiles (corrupt blobs are skipped), oldest first, at most 100.
  const std::vector<std::string>& problems() const { return problems_; }
  const VisibilityStats& stats() const { return stats_; }

 private:
  struct Blocks;  // a tile's occupied blocks (visibility.cpp)
  struct Window;  // the occupied blocks of the tiles a query spans, in one dense block index
  struct Tile {
    std::shared_ptr<const OccupancyGrid> grid;  // null: no occupancy there
    std::shared_ptr<const Blocks> blocks;
    std::list<TileKey2>::iterator lru;
  };
  /// Fetches the tiles the query spans; false when the map has no occupancy around.
  bool Fetch(const plugin::MapAccess& map, const Eigen::Vector3d& sensor_M,
             const std::vector<Eigen::Vector3d>& points_M, TileKey2* lo, TileKey2* hi);
  bool RayPerTile(const Eigen::Vector3d& from, const Eigen::Vector3d& to);

  VisibilityOptions options_;
  double resolution_m_ = 0, tile_m_ = 0;  // of the layer (from its first tile)
  std::map<TileKey2, Tile> tiles_;
  std::int64_t z_lo_ = 0, z_hi_ = -1;  // the cells' z range over the tiles held
  std::list<TileKey2> lru_;
  std::vector<std::string> problems_;
  VisibilityStats stats_;
  // Per frame: the sensor's cell and the answers by target cell.
  Eigen::Matrix<std::int64_t, 3, 1> frame_cell_ = Eigen::Matrix<std::int64_t, 3, 1>::Constant(std::numeric_limits<std::int64_t>::min());
  std::vector<std::uint64_t> frame_keys_;  // open addressing: cell key + 1, 0 = empty
  std::vector<std::uint8_t> frame_values_;
  std::size_t frame_entries_ = 0;
  std::shared_ptr<Window> window_;
  std::uint64_t generation_ = 0;  // bumped when a tile is fetched or evicted
};

/// A map access that forwards everything to `inner` and answers `Visible` from the occupancy
/// layer (the host wraps its tile cache in it; thread safe).
class OccupancyMapAccess : public plugin::MapAccess {
 public:
  explicit OccupancyMapAccess(const plugin::MapAccess* inner, const VisibilityOptions& options = {})
      : inner_(inner), visibility_(options) {}
  std::vector<MapVertex> Vertices(const Disc& d) const override { return inner_->Vertices(d); }
  std::vector<CurbSpline> CurbSplines(const Disc& d) const override { return inner_->CurbSplines(d); }
  std::vector<CurbPoints> CurbPointSets(const Disc& d) const override { return inner_->CurbPointSets(d); }
  std::vector<VisualLandmark> Landmarks(const Disc& d) const override { return inner_->Landmarks(d); }
  std::vector<GenericElement> Generic(const std::string& layer, const Disc& d) const override {
    return inner_->Generic(layer, d);
  }
  bool GetGeoReference(GeoReference* origin) const override { return inner_->GetGeoReference(origin); }
  void Visible(const Eigen::Vector3d& sensor_M, const std::vector<Eigen::Vector3d>& points_M,
               std::vector<std::uint8_t>* visible) const override {
    std::lock_guard<std::mutex> lock(mutex_);
    visibility_.Visible(*inner_, sensor_M, points_M, visible);
  }
  VisibilityStats stats() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return visibility_.stats();
  }

 private:
  const plugin::MapAccess* inner_;
  mutable std::mutex mutex_;
  mutable OccupancyVisibility visibility_;
};

}  // namespace mozard::occupancy
