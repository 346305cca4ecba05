#pragma once
/// \file The occupancy map layer (docs/occupancy.md): what is solid and what is free around the
/// roads, from each session's LiDAR scans, as binary OctoMap trees (`octomap::OcTree`) split per
/// occupancy tile and stored as generic elements of the layer `occupancy` (one blob per session
/// and tile, its box in the layer's R*Tree). OctoMap stays inside the library (this header has no
/// OctoMap type): readers get an `OccupancyGrid`, the tile's cells decoded once and merged over
/// the sessions that observed it.
///
/// Voxel indices are global: voxel (i, j, k) is the cube [i r, (i+1) r) x ... in M (r the
/// resolution). A tile (ix, iy) holds the voxels whose centre lies in
/// [ix t, (ix+1) t) x [iy t, (iy+1) t) (t = `tile_m`, grid anchored at M's origin).

#include <cmath>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/map_elements.h"
#include "mozard/stamp.h"

namespace mozard {
namespace config {
class Section;
}

namespace occupancy {

/// The generic layer's name.
inline constexpr const char* kOccupancyLayer = "occupancy";

struct OccupancyOptions {
  double resolution_m = 0.3;        ///< voxel edge [m]
  double tile_m = 100.0;            ///< occupancy tile edge [m] (the default map tile's)
  double max_range_m = 40.0;        ///< returns farther are cut there: free up to it, no hit [m]
  double min_range_m = 2.5;         ///< closer returns are the vehicle [m]
  /// Cells kept from this far below the sensor ... (-1.4: from ~0.3 m above the road for a roof
  /// LiDAR at 1.7-2 m; the road surface would hide ground-level points at grazing angles) [m]
  double min_height_m = -1.4;
  double max_height_m = 8.0;        ///< ... to this far above it [m]
  double min_scan_spacing_m = 2.0;  ///< a scan is integrated when the sensor moved this far [m]
  double max_time_offset_s = 0.2;   ///< scans farther in time from every vertex are not used [s]
  /// Free space is stored at this grain (resolution x 2^n, at most 16x): an unknown cell within
  /// such a node of free cells counts as free (occupied cells stay at `resolution_m`) [m].
  double free_cell_m = 1.2;
  bool IsValid(std::string* error) const;
};

/// The keys by field name (config/occupancy.yaml, `map:` block).
void ReadOptions(config::Section& section, OccupancyOptions* options);

struct TileKey2 {
  std::int64_t ix = 0, iy = 0;
  bool operator<(const TileKey2& o) const { return ix < o.ix || (ix == o.ix && iy < o.iy); }
  bool operator==(const TileKey2& o) const { return ix == o.ix && iy == o.iy; }
};

/// The tile holding voxel (i, j): the one its centre lies in.
inline TileKey2 TileOfVoxel(std::int64_t i, std::int64_t j, double resolution_m, double tile_m) {
  return TileKey2{static_cast<std::int64_t>(std::floor((static_cast<double>(i) + 0.5) * resolution_m / tile_m)),
                  static_cast<std::int64_t>(std::floor((static_cast<double>(j) + 0.5) * resolution_m / tile_m))};
}

/// What a blob's header says, and what decoding it found.
struct BlobInfo {
  double resolution_m = 0;
  TileKey2 tile;
  double tile_m = 0;
  std::uint32_t tree_bytes = 0;      ///< the OcTree's binary stream, before deflate
  std::size_t occupied_leaves = 0, free_leaves = 0;
};

/// Reads the header, checks the checksum and decodes the tree: false with a message naming the
/// element and what is wrong (never a crash on any byte string).
bool InspectBlob(const GenericElement& element, BlobInfo* info, std::string* error);

/// One tile's cells, merged over the sessions whose blobs were given: a cell is occupied when
/// more of them saw it occupied than free, free when more saw it free, else unknown.
class OccupancyGrid {
 public:
  enum Cell : std::uint8_t { kUnknown = 0, kFree = 1, kOccupied = 2 };

  /// Decodes the blobs of one tile (all with the same tile and resolution). Blobs that do not
  /// decode are skipped, each with a message in `problems`. False when none decodes.
  static std::shared_ptr<const OccupancyGrid> Decode(const std::vector<const GenericElement*>& blobs,
                                                     std::vector<std::string>* problems);

  Cell At(std::int64_t i, std::int64_t j, std::int64_t k) const {
    const std::uint64_t x = static_cast<std::uint64_t>(i - lo_[0]), y = static_cast<std::uint64_t>(j - lo_[1]),
                        z = static_cast<std::uint64_t>(k - lo_[2]);  // negative: huge, outside
    if (x >= static_cast<std::uint64_t>(n_[0]) || y >= static_cast<std::uint64_t>(n_[1]) ||
        z >= static_cast<std::uint64_t>(n_[2]))
      return kUnknown;
    const std::uint64_t b = (z * static_cast<std::uint64_t>(n_[1]) + y) * static_cast<std::uint64_t>(n_[0]) + x;
    return static_cast<Cell>((bits_[b >> 5] >> ((b & 31) * 2)) & 3u);
  }
  /// False when no cell of the 8 x 8 x 8 block (bi, bj, bk) is occupied; blocks are aligned to
  /// M's voxel grid (block = voxel index >> 3). A small bitmap that stays in the CPU cache: a ray
  /// through open space looks at it only.
  bool BlockMayBeOccupied(std::int64_t bi, std::int64_t bj, std::int64_t bk) const {
    const std::uint64_t x = static_cast<std::uint64_t>(bi - blo_[0]), y = static_cast<std::uint64_t>(bj - blo_[1]),
                        z = static_cast<std::uint64_t>(bk - blo_[2]);
    if (x >= nb_[0] || y >= nb_[1] || z >= nb_[2]) return false;
    const std::uint64_t b = (z * nb_[1] + y) * nb_[0] + x;
    return (blocks_[b >> 6] >> (b & 63)) & 1u;
  }
  /// The cells held: indices lo .. lo + n - 1 per axis (everything outside is unknown).
  void Bounds(std::int64_t lo[3], std::int64_t n[3]) const {
    for (int a = 0; a < 3; ++a) lo[a] = lo_[a], n[a] = n_[a];
  }
  double resolution_m() const { return resolution_m_; }
  const TileKey2& tile() const { return tile_; }
  double tile_m() const { return tile_m_; }
  std::size_t occupied_cells() const { return occupied_; }
  std::size_t free_cells() const { return free_; }
  std::size_t bytes() const { return (bits_.size() + blocks_.size()) * sizeof(std::uint64_t); }
  std::size_t sessions() const { return sessions_; }

 private:
  double resolution_m_ = 0, tile_m_ = 0;
  TileKey2 tile_;
  std::int64_t lo_[3] = {0, 0, 0}, n_[3] = {0, 0, 0};
  std::vector<std::uint64_t> bits_;  ///< 2 bits per cell, x fastest
  std::int64_t blo_[3] = {0, 0, 0};   ///< the first block (lo_ >> 3)
  std::uint64_t nb_[3] = {0, 0, 0};   ///< blocks of 8^3 cells per axis
  std::vector<std::uint64_t> blocks_;  ///< 1 bit per block: holds an occupied cell
  std::size_t occupied_ = 0, free_ = 0, sessions_ = 0;
};

struct OccupancyBuildSummary {
  std::size_t scans = 0, scans_used = 0;  ///< of the session; integrated
  std::size_t rays = 0;                   ///< returns integrated
  std::size_t tiles = 0, bytes = 0;       ///< blobs written and their payload
  std::size_t occupied_leaves = 0, free_leaves = 0;
  double seconds = 0;
  std::string BriefReport() const;
};

/// Scans in M: each scan's points in M with its sensor origin (and its stamp, for reports).
struct ScanInMap {
  Eigen::Vector3d origin_M = Eigen::Vector3d::Zero();
  std::vector<Eigen::Vector3f> points_M;
  Stamp stamp;
};

/// Integrates scans in M into one OcTree per tile (OctoMap's ray casting: free cells along each
/// ray, the return occupied) and writes each tile's pruned binary tree as one blob. The map
/// building of a session (plugins/occupancy) feeds it scan by scan.
class OccupancyBlobBuilder {
 public:
  explicit OccupancyBlobBuilder(const OccupancyOptions& options);  ///< options must be valid
  ~OccupancyBlobBuilder();
  OccupancyBlobBuilder(const OccupancyBlobBuilder&) = delete;
  OccupancyBlobBuilder& operator=(const OccupancyBlobBuilder&) = delete;
  void Add(const ScanInMap& scan, OccupancyBuildSummary* summary);
  /// The blobs of every tile touched (of `session`, `vertex` their source vertex).
  bool Finish(SessionId session, VertexId vertex, std::vector<GenericElement>* blobs,
              OccupancyBuildSummary* summary, std::string* error);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// All scans at once (tests, tools).
bool BuildOccupancyBlobs(const std::vector<ScanInMap>& scans, const OccupancyOptions& options,
                         SessionId session, VertexId vertex, std::vector<GenericElement>* blobs,
                         OccupancyBuildSummary* summary, std::string* error);

/// The decoded tiles of a set of occupancy elements (any order, any number of tiles), grouped by
/// tile; elements that do not decode are skipped with a message each.
std::map<TileKey2, std::shared_ptr<const OccupancyGrid>> DecodeTiles(const std::vector<GenericElement>& elements,
                                                                    std::vector<std::string>* problems);

/// Writes the occupied voxels of `elements` (merged per tile over sessions) as an OctoMap `.bt`
/// file (binary OcTree in M) or as a PLY of voxel centres with the resolution in a comment.
struct OccupancyExportSummary {
  std::size_t tiles = 0, occupied_voxels = 0, skipped_blobs = 0;
};
bool ExportOccupancy(const std::vector<GenericElement>& elements, const std::string& path, bool bt,
                     OccupancyExportSummary* summary, std::vector<std::string>* problems, std::string* error);

}  // namespace occupancy
}  // namespace mozard
