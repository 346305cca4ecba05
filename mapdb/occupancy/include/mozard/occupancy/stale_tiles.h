#pragma once
/// \file Stale tiles (docs/occupancy.md, "Stale tiles"): while driving on a map, the cells each
/// scan sees through (free) where the map has them occupied, and the cells it hits (occupied)
/// where the map has them free, are counted per occupancy tile. A tile whose map-occupied cells
/// the drive saw through make more than `max_seen_through_share` of those it observed, or where
/// the drive found a connected piece of new solid, or of solid gone, longer than
/// `min_piece_extent_m` (longer than any road vehicle: parked cars and trucks come and go), is
/// stale: it goes to the re-mapping list. Each cell is judged once over the whole drive.

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "mozard/occupancy/occupancy_layer.h"
#include "mozard/plugin.h"

namespace mozard::occupancy {

struct StaleTileOptions {
  double max_seen_through_share = 0.2;  ///< of the map-occupied cells observed (0..1)
  /// That share is judged once this much of the map's solid was observed [m^3]: about one
  /// parked car's surface cells (~8 m^3 at 0.3 m); a tile seen only at its edge is not judged.
  double min_observed_m3 = 10.0;
  /// A structure that appeared (new solid: returns in the map's free space, not next to a
  /// map-occupied cell) or went (map-occupied cells the drive saw through and never hit) makes
  /// its tiles stale when one connected piece of it is at least this long (the diagonal of its
  /// horizontal box) [m]: longer than any road vehicle (EU: 18.75 m), so parked cars, vans and
  /// trucks that differ between drives do not; a hoarding along a site, a building put up or
  /// pulled down does.
  double min_piece_extent_m = 20.0;
  /// Cells at most this far apart horizontally (and one cell vertically) belong to one piece
  /// (a hoarding goes on past a street light in its line) [m].
  double piece_gap_m = 1.0;
  /// A piece counts only when it stands at least this tall (not a patch of rising ground that
  /// the height band clips) [m].
  double min_piece_height_m = 1.0;
  /// A ray's last metres are not "seen through": grazing a surface, it crosses the surface's
  /// cells just before it ends on it [m].
  double clearance_m = 2.0;
  bool IsValid(std::string* error) const;
};

struct TileChange {
  TileKey2 tile;
  double confirmed_occupied_m3 = 0;  ///< map occupied, the scans hit it
  double seen_through_m3 = 0;        ///< map occupied, the scans passed through it
  double confirmed_free_m3 = 0;      ///< map free, the scans passed through it
  double new_occupied_m3 = 0;        ///< map free, the scans hit something there (not next to map-occupied cells)
  double new_extent_m = 0;           ///< the longest standing piece of that new solid reaching into the tile [m]
  double seen_through_extent_m = 0;  ///< the same of the solid seen through (gone) [m]
  /// seen_through / (seen_through + confirmed_occupied): the share of the map's solid the drive
  /// saw through (0 when nothing occupied was observed).
  double seen_through_share = 0;
  Stamp first_stamp, last_stamp;     ///< of the scans that observed the tile
  bool stale = false;
  std::string reason;  ///< why stale (empty otherwise)
};

class StaleTileDetector {
 public:
  /// `build` is the layer's resolution, ranges and height band (as the map was built).
  StaleTileDetector(const OccupancyOptions& build, const StaleTileOptions& options);
  ~StaleTileDetector();
  StaleTileDetector(const StaleTileDetector&) = delete;
  StaleTileDetector& operator=(const StaleTileDetector&) = delete;

  /// Compares one scan (points in M, its origin, its stamp) with the map's decoded tiles.
  void AddScan(const ScanInMap& scan, const std::map<TileKey2, std::shared_ptr<const OccupancyGrid>>& map_tiles);
  /// The same with the tiles the scan reaches fetched from `map` (the layer `occupancy`), decoded
  /// once and kept (the `max_tiles` most recently used). Blobs that do not decode are skipped,
  /// each with a message in problems().
  void AddScan(const ScanInMap& scan, const plugin::MapAccess& map, std::size_t max_tiles = 32);
  /// Scans compared so far.
  std::size_t scans() const;
  const std::vector<std::string>& problems() const;
  /// Every tile the scans observed, judged (sorted by tile).
  std::vector<TileChange> Tiles() const;
  /// The stale ones only.
  std::vector<TileChange> Stale() const;
  /// The re-mapping list: CSV ("tile_ix,tile_iy,x_min,y_min,x_max,y_max,seen_through_m3,
  /// seen_through_share,confirmed_occupied_m3,new_occupied_m3,new_extent_m,seen_through_extent_m,confirmed_free_m3,first_stamp_ns,
  /// last_stamp_ns,reason", one line per stale tile), or JSON when `path` ends in ".json"
  /// (ListJson()).
  bool WriteList(const std::string& path, std::string* error) const;
  /// {"tile_m":..,"scans":..,"observed_tiles":..,"stale":[{"tile":[ix,iy],"box":[x0,y0,x1,y1],
  /// "seen_through_m3":..,"seen_through_share":..,"confirmed_occupied_m3":..,"new_occupied_m3":..,"new_extent_m":..,"seen_through_extent_m":..,
  /// "confirmed_free_m3":..,"first_stamp_ns":..,"last_stamp_ns":..,"reason":".."}, ...]}
  std::string ListJson() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mozard::occupancy
