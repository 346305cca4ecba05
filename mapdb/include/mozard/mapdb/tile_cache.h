#pragma once
/// \file The daemon's read-side tile cache: keeps the tiles around the vehicle in memory within a
/// byte budget (least recently used tiles are dropped first), loads tiles ahead along the direction
/// of travel on a background thread, and serves `plugin::MapAccess` from memory.
///
///   mapdb::TileCache cache;
///   if (!cache.Open("city.mzmap", {}, &error)) ...
///   cache.UpdateVehicle(x, y, yaw, speed);   // each frame: schedules prefetching
///   auto splines = cache.CurbSplines({x, y, 50.0});
///   mapdb::QueryView view;                   // the same without copies: pointers into tiles
///   cache.View({{x, y, 30.0}, {layers::kLandmarks}, {}}, &view, &error);
///
/// Each tile is decoded once, when it is loaded, and indexed by a grid of cells inside it, so a
/// query visits only the elements of the cells its disc meets. Loading happens without the cache
/// lock held; a query that needs a tile the prefetcher is loading waits for it instead of loading
/// it a second time.
///
/// Thread safety: all public methods may be called from any thread.

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "mozard/mapdb/map_store.h"
#include "mozard/plugin.h"

namespace mozard::mapdb {

struct TileCacheOptions {
  std::int64_t byte_budget = 256ll << 20;  ///< memory for decoded tiles [bytes], > 0
  double prefetch_radius_m = 150.0;        ///< tiles meeting this disc around the vehicle, >= 0
  double lookahead_s = 5.0;                ///< also around the position this far ahead, >= 0
  double min_lookahead_m = 100.0;          ///< lookahead distance at low speed [m], >= 0
  int index_cells = 8;  ///< per tile, a grid of index_cells^2 cells indexes the elements, 1..64
  bool background_thread = true;           ///< false: prefetching happens inside UpdateVehicle
  std::vector<std::string> layers;         ///< layers to cache; empty: all
  ConnectionOptions connection;

  bool IsValid(std::string* error) const;
};

struct TileCacheStats {
  std::int64_t hits = 0;        ///< tile lookups served from memory
  std::int64_t misses = 0;      ///< tile lookups that had to load (in the caller's thread)
  std::int64_t waits = 0;       ///< of the misses: waited for the prefetcher's load of the tile
  std::int64_t prefetched = 0;  ///< tiles loaded by the prefetcher
  std::int64_t evicted = 0;
  std::int64_t tiles = 0;    ///< tiles held now
  std::int64_t bytes = 0;    ///< bytes held now (estimate of the decoded elements)
  std::int64_t reloads = 0;  ///< times the cache was dropped because the file changed
  std::string BriefReport() const;
};

/// What a query through the cache found, without copies: pointers into the cached tiles, which
/// the view holds, so they stay valid while the view lives (also when the cache drops the tiles).
struct QueryView {
  std::vector<const CurbSpline*> curb_splines;
  std::vector<const CurbPoints*> curb_points;
  std::vector<const VisualLandmark*> landmarks;
  std::vector<const GenericElement*> generic;
  std::vector<std::shared_ptr<const void>> tiles;  ///< keeps the tiles alive

  std::size_t size() const {
    return curb_splines.size() + curb_points.size() + landmarks.size() + generic.size();
  }
  void clear();
};

class TileCache : public plugin::MapAccess {
 public:
  TileCache();
  ~TileCache() override;
  TileCache(const TileCache&) = delete;
  TileCache& operator=(const TileCache&) = delete;

  /// Opens the map read-only (two connections: one for callers, one for the prefetcher).
  bool Open(const std::string& path, const TileCacheOptions& options, std::string* error);
  void Close();
  const MapInfo& info() const;

  /// Where the vehicle is and where it goes (yaw in radians, speed in m/s): the prefetcher loads
  /// the tiles around the position and around the point `lookahead` ahead.
  void UpdateVehicle(double x, double y, double yaw, double speed_mps);
  /// Blocks until the prefetch queue is empty (tests, benchmarks).
  void WaitForPrefetch();
  /// Drops everything when the file changed since the tiles were loaded (another process
  /// committed). Returns true when it dropped. Called by UpdateVehicle too.
  bool ReloadIfChanged();

  /// A radius query through the cache (same results as MapStore::Query).
  bool Query(const ElementQuery& query, QueryResult* result, std::string* error) const;
  /// The same query without copying the elements. Layers the cache does not hold (see
  /// TileCacheOptions::layers) are not in a view: false with an error.
  bool View(const ElementQuery& query, QueryView* view, std::string* error) const;

  TileCacheStats stats() const;

  // plugin::MapAccess (errors are logged to stderr and give empty results)
  std::vector<MapVertex> Vertices(const Disc& disc) const override;
  std::vector<CurbSpline> CurbSplines(const Disc& disc) const override;
  std::vector<CurbPoints> CurbPointSets(const Disc& disc) const override;
  std::vector<VisualLandmark> Landmarks(const Disc& disc) const override;
  std::vector<GenericElement> Generic(const std::string& layer, const Disc& disc) const override;
  bool GetGeoReference(GeoReference* origin) const override;

 private:
  struct Tile;
  using TilePtr = std::shared_ptr<const Tile>;
  TilePtr GetTile(TileKey key, bool prefetch, std::string* error) const;
  bool LoadTile(const MapStore& store, TileKey key, Tile* tile, std::string* error) const;
  void InsertTile(TileKey key, TilePtr tile, bool prefetch) const;
  bool AllCached(const ElementQuery& query) const;
  std::vector<TileKey> TilesMeeting(const Disc& disc) const;
  void PrefetchLoop();
  void Prefetch(const std::vector<TileKey>& keys);
  QueryResult RunQuery(const std::string& layer, const Disc& disc) const;

  TileCacheOptions options_;
  MapStore foreground_;  ///< used under fg_mutex_
  MapStore background_;  ///< used by the prefetch thread only
  mutable std::mutex fg_mutex_;

  mutable std::mutex mutex_;  ///< guards everything below
  mutable std::map<TileKey, std::pair<TilePtr, std::list<TileKey>::iterator>> tiles_;
  mutable std::list<TileKey> lru_;  ///< front: most recently used
  mutable TileCacheStats stats_;
  mutable std::int64_t data_version_ = 0;
  mutable std::deque<TileKey> queue_;  ///< to prefetch, most urgent first
  mutable std::set<TileKey> loading_;  ///< being loaded by the prefetcher now
  mutable std::condition_variable loaded_cv_, idle_cv_;
  std::condition_variable queue_cv_;
  bool busy_ = false;
  bool stop_ = false;
  std::thread thread_;
};

}  // namespace mozard::mapdb
