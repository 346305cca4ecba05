// Visibility over the occupancy layer: tiles fetched and decoded once (LRU within a byte budget),
// their occupied cells gathered into a block-sparse window, a two-level 3D DDA per ray over it,
// answers cached per frame (docs/occupancy.md, "Visibility").
#include "mozard/occupancy/visibility.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>

namespace mozard::occupancy {
namespace {

// floor() without the libm call (x86-64's baseline has no SSE4.1 round): truncate, then step
// down for negative non-integers. |x| stays far below 2^63 here (cell indices of a map).
inline std::int64_t Floor(double x) {
  const std::int64_t t = static_cast<std::int64_t>(x);
  return t - (static_cast<double>(t) > x ? 1 : 0);
}

std::uint64_t PackCell(std::int64_t i, std::int64_t j, std::int64_t k) {
  return (static_cast<std::uint64_t>(i & 0x1FFFFF) << 42) | (static_cast<std::uint64_t>(j & 0x1FFFFF) << 21) |
         static_cast<std::uint64_t>(k & 0x1FFFFF);
}

using Record = std::array<std::uint64_t, 8>;  // 8x8x8 cells: word z, bit 8 y + x (one cache line)
using CellBox = std::array<std::uint8_t, 6>;  // the occupied cells' bounds in a block: lo xyz, hi xyz

CellBox BoxOf(const Record& r) {
  CellBox b{7, 7, 7, 0, 0, 0};
  for (int z = 0; z < 8; ++z) {
    const std::uint64_t w = r[static_cast<std::size_t>(z)];
    if (!w) continue;
    b[2] = std::min<std::uint8_t>(b[2], static_cast<std::uint8_t>(z)), b[5] = std::max<std::uint8_t>(b[5], static_cast<std::uint8_t>(z));
    for (int y = 0; y < 8; ++y) {
      const std::uint64_t row = (w >> (8 * y)) & 0xFFu;
      if (!row) continue;
      b[1] = std::min<std::uint8_t>(b[1], static_cast<std::uint8_t>(y)), b[4] = std::max<std::uint8_t>(b[4], static_cast<std::uint8_t>(y));
      b[0] = std::min<std::uint8_t>(b[0], static_cast<std::uint8_t>(__builtin_ctzll(row)));
      b[3] = std::max<std::uint8_t>(b[3], static_cast<std::uint8_t>(63 - __builtin_clzll(row)));
    }
  }
  return b;
}

// The voxel index range [lo, hi] a tile owns along one axis (the voxels whose centre lies in it).
void OwnedRange(std::int64_t tile_index, double tile_m, double r, std::int64_t* lo, std::int64_t* hi) {
  *lo = static_cast<std::int64_t>(std::ceil(static_cast<double>(tile_index) * tile_m / r - 0.5));
  *hi = static_cast<std::int64_t>(std::ceil(static_cast<double>(tile_index + 1) * tile_m / r - 0.5)) - 1;
}

}  // namespace

// A tile's occupied cells by block (block = voxel index >> 3, aligned to M's grid), only the
// cells the tile owns (a block on a tile border is split between the tiles' records).
struct OccupancyVisibility::Blocks {
  std::vector<std::array<std::int64_t, 3>> keys;
  std::vector<Record> records;
  std::int64_t z_lo = 0, z_hi = -1;  // block z range
  std::size_t bytes() const { return keys.size() * (sizeof(Record) + 3 * sizeof(std::int64_t)); }

  static std::shared_ptr<const Blocks> Of(const OccupancyGrid& g) {
    auto b = std::make_shared<Blocks>();
    std::int64_t lo[3], n[3], own_lo[2], own_hi[2];
    g.Bounds(lo, n);
    if (n[0] <= 0) return b;
    OwnedRange(g.tile().ix, g.tile_m(), g.resolution_m(), &own_lo[0], &own_hi[0]);
    OwnedRange(g.tile().iy, g.tile_m(), g.resolution_m(), &own_lo[1], &own_hi[1]);
    for (std::int64_t bk = lo[2] >> 3; bk <= (lo[2] + n[2] - 1) >> 3; ++bk)
      for (std::int64_t bj = lo[1] >> 3; bj <= (lo[1] + n[1] - 1) >> 3; ++bj)
        for (std::int64_t bi = lo[0] >> 3; bi <= (lo[0] + n[0] - 1) >> 3; ++bi) {
          if (!g.BlockMayBeOccupied(bi, bj, bk)) continue;
          Record rec{};
          bool any = false;
          for (int z = 0; z < 8; ++z)
            for (int y = 0; y < 8; ++y)
              for (int x = 0; x < 8; ++x) {
                const std::int64_t i = bi * 8 + x, j = bj * 8 + y;
                if (i < own_lo[0] || i > own_hi[0] || j < own_lo[1] || j > own_hi[1]) continue;
                if (g.At(i, j, bk * 8 + z) != OccupancyGrid::kOccupied) continue;
                rec[static_cast<std::size_t>(z)] |= std::uint64_t{1} << (y * 8 + x);
                any = true;
              }
          if (!any) continue;
          b->keys.push_back({bi, bj, bk});
          b->records.push_back(rec);
          if (b->z_lo > b->z_hi) b->z_lo = b->z_hi = bk;
          b->z_lo = std::min(b->z_lo, bk), b->z_hi = std::max(b->z_hi, bk);
        }
    return b;
  }
};

// The occupied blocks of a range of tiles in one dense index (record number per block, -1 none),
// so that a ray looks up each block it crosses with one array access, whatever tile owns it.
struct OccupancyVisibility::Window {
  TileKey2 lo, hi;              // the tiles gathered
  std::uint64_t generation = 0;  // of the tile cache when gathered
  std::int64_t b0[3] = {0, 0, 0};  // the first block
  std::int64_t nb[3] = {0, 0, 0};  // blocks per axis
  std::vector<std::int32_t> index;
  std::vector<Record> records;
  std::vector<CellBox> boxes;  // per record
  /// Per block: 0 when it holds an occupied cell, else the Chebyshev distance (in blocks, at most
  /// kMaxSkip) to the nearest block that does: a ray in a block at distance k may jump to where it
  /// leaves the cube of k - 1 blocks around it (empty-space skipping).
  std::vector<std::uint8_t> distance;
  static constexpr std::uint8_t kMaxSkip = 8;

  /// The chamfer distance transform of the occupied blocks (two passes over the 26-neighbourhood).
  void ComputeDistance() {
    const std::int64_t nx = nb[0], ny = nb[1], nz = nb[2];
    distance.assign(index.size(), kMaxSkip);
    for (std::size_t b = 0; b < index.size(); ++b)
      if (index[b] >= 0) distance[b] = 0;
    auto pass = [&](int dir) {
      const std::int64_t z0 = dir > 0 ? 0 : nz - 1, y0 = dir > 0 ? 0 : ny - 1, x0 = dir > 0 ? 0 : nx - 1;
      for (std::int64_t z = z0; z >= 0 && z < nz; z += dir)
        for (std::int64_t y = y0; y >= 0 && y < ny; y += dir)
          for (std::int64_t x = x0; x >= 0 && x < nx; x += dir) {
            std::uint8_t& v = distance[static_cast<std::size_t>((z * ny + y) * nx + x)];
            if (v == 0) continue;
            // The neighbours already visited in this pass: those before (x, y, z) in scan order.
            for (std::int64_t dz = -1; dz <= 0; ++dz)
              for (std::int64_t dy = -1; dy <= 1; ++dy)
                for (std::int64_t dx = -1; dx <= 1; ++dx) {
                  if (dz == 0 && (dy > 0 || (dy == 0 && dx >= 0))) continue;
                  const std::int64_t qx = x + dir * dx, qy = y + dir * dy, qz = z + dir * dz;
                  if (qx < 0 || qy < 0 || qz < 0 || qx >= nx || qy >= ny || qz >= nz) continue;
                  const std::uint8_t q = distance[static_cast<std::size_t>((qz * ny + qy) * nx + qx)];
                  if (q + 1 < v) v = static_cast<std::uint8_t>(q + 1);
                }
          }
    };
    pass(1);
    pass(-1);
  }
  std::uint8_t Distance(std::int64_t x, std::int64_t y, std::int64_t z) const {  // outside: far
    if (static_cast<std::uint64_t>(x) >= static_cast<std::uint64_t>(nb[0]) ||
        static_cast<std::uint64_t>(y) >= static_cast<std::uint64_t>(nb[1]) ||
        static_cast<std::uint64_t>(z) >= static_cast<std::uint64_t>(nb[2]))
      return 1;
    return distance[static_cast<std::size_t>((z * nb[1] + y) * nb[0] + x)];
  }

  std::int32_t At(std::int64_t x, std::int64_t y, std::int64_t z) const {  // window-local block
    if (static_cast<std::uint64_t>(x) >= static_cast<std::uint64_t>(nb[0]) ||
        static_cast<std::uint64_t>(y) >= static_cast<std::uint64_t>(nb[1]) ||
        static_cast<std::uint64_t>(z) >= static_cast<std::uint64_t>(nb[2]))
      return -1;
    return index[static_cast<std::size_t>((z * nb[1] + y) * nb[0] + x)];
  }
};

bool VisibilityOptions::IsValid(std::string* error) const {
  if (!(clearance_m >= 0 && clearance_m <= 10)) {
    if (error) *error = "clearance_m: must be in [0, 10]";
    return false;
  }
  return true;
}

OccupancyVisibility::OccupancyVisibility(const VisibilityOptions& options) : options_(options) {}

bool OccupancyVisibility::Fetch(const plugin::MapAccess& map, const Eigen::Vector3d& sensor_M,
                                const std::vector<Eigen::Vector3d>& points_M, TileKey2* lo_tile, TileKey2* hi_tile) {
  if (tile_m_ == 0) {
    // The layer's grid: from any blob near the sensor.
    const std::vector<GenericElement> near = map.Generic(kOccupancyLayer, Disc{sensor_M.x(), sensor_M.y(), 150.0});
    for (const GenericElement& e : near) {
      BlobInfo info;
      std::string why;
      if (InspectBlob(e, &info, &why)) {
        resolution_m_ = info.resolution_m, tile_m_ = info.tile_m;
        break;
      }
      ++stats_.skipped_blobs;
      if (problems_.size() < 100) problems_.push_back(why);
    }
    if (tile_m_ == 0) return false;  // no occupancy around: everything visible
  }
  Eigen::Vector2d lo = sensor_M.head<2>(), hi = lo;
  for (const Eigen::Vector3d& p : points_M)
    if (p.allFinite()) lo = lo.cwiseMin(p.head<2>()), hi = hi.cwiseMax(p.head<2>());
  *lo_tile = TileKey2{Floor(lo.x() / tile_m_), Floor(lo.y() / tile_m_)};
  *hi_tile = TileKey2{Floor(hi.x() / tile_m_), Floor(hi.y() / tile_m_)};
  for (std::int64_t ix = Floor(lo.x() / tile_m_); ix <= Floor(hi.x() / tile_m_); ++ix)
    for (std::int64_t iy = Floor(lo.y() / tile_m_); iy <= Floor(hi.y() / tile_m_); ++iy) {
      const TileKey2 key{ix, iy};
      auto it = tiles_.find(key);
      if (it != tiles_.end()) {
        lru_.splice(lru_.begin(), lru_, it->second.lru);
        continue;
      }
      // Every blob of the tile lies in its square (plus half a cell): the circumscribed disc meets it.
      const double cx = (static_cast<double>(ix) + 0.5) * tile_m_, cy = (static_cast<double>(iy) + 0.5) * tile_m_;
      std::vector<GenericElement> blobs = map.Generic(kOccupancyLayer, Disc{cx, cy, tile_m_ * 0.7072 + resolution_m_});
      std::vector<GenericElement> mine;
      for (GenericElement& e : blobs) {
        if (e.data.size() >= 40 && std::equal(e.data.begin(), e.data.begin() + 4, "MZOC")) {
          std::int64_t tx, ty;
          std::memcpy(&tx, e.data.data() + 24, 8);
          std::memcpy(&ty, e.data.data() + 32, 8);
          if (tx != ix || ty != iy) continue;
        }
        mine.push_back(std::move(e));
      }
      std::vector<std::string> problems;
      const auto decoded = DecodeTiles(mine, &problems);
      stats_.skipped_blobs += problems.size();
      for (auto& p : problems)
        if (problems_.size() < 100) problems_.push_back(std::move(p));
      Tile t;
      const auto d = decoded.find(key);
      if (d != decoded.end() && d->second->resolution_m() == resolution_m_) t.grid = d->second;
      if (t.grid) t.blocks = Blocks::Of(*t.grid);
      ++stats_.tiles_fetched;
      ++generation_;
      stats_.cache_bytes += t.grid ? t.grid->bytes() + t.blocks->bytes() : 0;
      lru_.push_front(key);
      t.lru = lru_.begin();
      tiles_[key] = std::move(t);
    }
  // Evict the least recently used beyond the budget (never the ones just touched: at the front).
  while (stats_.cache_bytes > options_.max_cache_bytes && lru_.size() > 4) {
    const auto victim = tiles_.find(lru_.back());
    if (victim->second.grid) stats_.cache_bytes -= victim->second.grid->bytes() + victim->second.blocks->bytes();
    tiles_.erase(victim);
    ++generation_;
    lru_.pop_back();
  }
  stats_.tiles_cached = tiles_.size();
  z_lo_ = std::numeric_limits<std::int64_t>::max(), z_hi_ = std::numeric_limits<std::int64_t>::min();
  for (const auto& [key, t] : tiles_) {
    if (!t.grid) continue;
    std::int64_t lo[3], n[3];
    t.grid->Bounds(lo, n);
    if (n[2] > 0) z_lo_ = std::min(z_lo_, lo[2]), z_hi_ = std::max(z_hi_, lo[2] + n[2] - 1);
  }
  return true;
}

bool OccupancyVisibility::RayPerTile(const Eigen::Vector3d& from, const Eigen::Vector3d& to) {
  // Two levels: a DDA over 8x8x8-cell blocks (2.4 m at 0.3 m) that looks at the blocks' bitmap
  // only, and a DDA over the cells inside the blocks that hold an occupied cell.
  const double r = resolution_m_, B = 8 * r;
  const Eigen::Vector3d d = to - from;
  const double length = d.norm();
  if (length <= options_.clearance_m) return true;
  const double stop = 1.0 - options_.clearance_m / length;  // the ray's parameter where it stops
  std::int64_t step[3];
  for (int a = 0; a < 3; ++a) step[a] = d[a] > 0 ? 1 : d[a] < 0 ? -1 : 0;
  // The parameter where the ray leaves cell c (edge e) along axis a.
  auto exit_t = [&](int a, std::int64_t c, double e) {
    if (step[a] == 0) return std::numeric_limits<double>::infinity();
    return ((static_cast<double>(c) + (step[a] > 0 ? 1.0 : 0.0)) * e - from[a]) / d[a];
  };
  const std::int64_t sensor_cell[3] = {Floor(from[0] / r), Floor(from[1] / r), Floor(from[2] / r)};
  const std::int64_t z_lo = z_lo_, z_hi = z_hi_;
  // Tile of a cell, cached with the range of cells the tile owns.
  const OccupancyGrid* grid = nullptr;
  std::int64_t own_lo[2] = {1, 1}, own_hi[2] = {0, 0};
  auto grid_of = [&](std::int64_t i, std::int64_t j) {
    if (i < own_lo[0] || i > own_hi[0] || j < own_lo[1] || j > own_hi[1]) {
      const TileKey2 t = TileOfVoxel(i, j, r, tile_m_);
      const auto it = tiles_.find(t);
      grid = it == tiles_.end() ? nullptr : it->second.grid.get();
      for (int k = 0; k < 2; ++k) {
        const std::int64_t ti = k == 0 ? t.ix : t.iy, c = k == 0 ? i : j;
        own_lo[k] = static_cast<std::int64_t>(std::ceil(static_cast<double>(ti) * tile_m_ / r - 0.5));
        own_hi[k] = static_cast<std::int64_t>(std::ceil(static_cast<double>(ti + 1) * tile_m_ / r - 0.5)) - 1;
        if (c < own_lo[k] || c > own_hi[k]) own_lo[k] = own_hi[k] = c;  // rounding at the edge
      }
    }
    return grid;
  };
  std::size_t visited = 0;
  std::int64_t block[3];
  double bt_max[3], bt_delta[3];
  for (int a = 0; a < 3; ++a) {
    block[a] = Floor(from[a] / B);
    bt_max[a] = exit_t(a, block[a], B);
    bt_delta[a] = step[a] == 0 ? std::numeric_limits<double>::infinity() : B / std::abs(d[a]);
  }
  double t_enter = 0;
  bool hidden = false;
  for (;;) {
    const int a = bt_max[0] < bt_max[1] ? (bt_max[0] < bt_max[2] ? 0 : 2) : (bt_max[1] < bt_max[2] ? 1 : 2);
    const double t_exit = std::min(bt_max[a], stop);
    // Does any tile owning cells of this block have an occupied cell in it?
    bool may = false;
    if (block[2] * 8 + 7 >= z_lo && block[2] * 8 <= z_hi) {
      const std::int64_t i0 = block[0] * 8, j0 = block[1] * 8;
      for (int c = 0; c < 4 && !may; ++c) {
        const OccupancyGrid* g = grid_of(i0 + ((c & 1) ? 7 : 0), j0 + ((c & 2) ? 7 : 0));
        may = g && g->BlockMayBeOccupied(block[0], block[1], block[2]);
      }
    }
    if (may) {
      // The cells of the block along the ray, from where it enters to where it leaves.
      const Eigen::Vector3d p = from + d * (t_enter + 1e-9);
      std::int64_t cell[3];
      double t_max[3];
      for (int k = 0; k < 3; ++k) {
        cell[k] = std::clamp(Floor(p[k] / r), block[k] * 8, block[k] * 8 + 7);
        t_max[k] = exit_t(k, cell[k], r);
      }
      for (;;) {
        ++visited;
        if (cell[0] != sensor_cell[0] || cell[1] != sensor_cell[1] || cell[2] != sensor_cell[2]) {
          const OccupancyGrid* g = grid_of(cell[0], cell[1]);
          if (g && g->At(cell[0], cell[1], cell[2]) == OccupancyGrid::kOccupied) {
            hidden = true;
            break;
          }
        }
        const int k = t_max[0] < t_max[1] ? (t_max[0] < t_max[2] ? 0 : 2) : (t_max[1] < t_max[2] ? 1 : 2);
        if (t_max[k] >= t_exit) break;
        cell[k] += step[k];
        t_max[k] += r / std::abs(d[k]);
      }
      if (hidden) break;
    }
    if (bt_max[a] >= stop) break;
    // Above (below) every cell held and still rising (falling): nothing can hide the point.
    if ((step[2] > 0 && block[2] * 8 > z_hi) || (step[2] < 0 && block[2] * 8 + 7 < z_lo)) break;
    t_enter = bt_max[a];
    block[a] += step[a];
    bt_max[a] += bt_delta[a];
    ++visited;
  }
  (void)visited;  // the window path's stats only
  return !hidden;
}

namespace {

// The window's blocks for a ray: a DDA over 8x8x8-cell blocks in window-local cell units (the
// window's first block's corner is 0), and inside the blocks that hold an occupied cell a DDA
// over its cells against the block's 512-bit record. `stop` is the ray parameter where the
// clearance before the point begins; the sensor's own cell never hides.
template <typename Window>
bool WindowRay(const Window& w, const double o[3], const double d[3], double stop, const std::int64_t sensor_cell[3],
               std::size_t* visited) {
  const std::vector<Record>& records = w.records;
  const std::int64_t z_blocks = w.nb[2];
  std::int64_t step[3], block[3];
  double inv[3], bt_max[3], bt_delta[3];
  for (int a = 0; a < 3; ++a) {
    step[a] = d[a] > 0 ? 1 : d[a] < 0 ? -1 : 0;
    inv[a] = step[a] == 0 ? 0.0 : 1.0 / d[a];
    block[a] = Floor(o[a] * 0.125);
    bt_max[a] = step[a] == 0 ? std::numeric_limits<double>::infinity()
                             : (static_cast<double>((block[a] + (step[a] > 0)) * 8) - o[a]) * inv[a];
    bt_delta[a] = step[a] == 0 ? std::numeric_limits<double>::infinity() : 8.0 * std::abs(inv[a]);
  }
  double t_enter = 0;
  std::size_t n = 0;
  for (;;) {
    ++n;
    const std::uint8_t far = w.Distance(block[0], block[1], block[2]);
    if (far >= 2) {
      // Every block within far - 1 of this one is empty: jump to where the ray leaves that cube.
      const std::int64_t k = far - 1;
      double t_jump = std::numeric_limits<double>::infinity();
      for (int c = 0; c < 3; ++c)
        if (step[c] != 0)
          t_jump = std::min(t_jump, (static_cast<double>((step[c] > 0 ? block[c] + k + 1 : block[c] - k) * 8) - o[c]) * inv[c]);
      if (t_jump >= stop) break;
      t_enter = t_jump;
      const double te = t_jump + 1e-9;
      for (int c = 0; c < 3; ++c) {
        block[c] = Floor((o[c] + d[c] * te) * 0.125);
        bt_max[c] = step[c] == 0 ? std::numeric_limits<double>::infinity()
                                 : (static_cast<double>((block[c] + (step[c] > 0)) * 8) - o[c]) * inv[c];
      }
      if ((step[2] > 0 && block[2] >= z_blocks) || (step[2] < 0 && block[2] < 0)) break;
      continue;
    }
    const int a = bt_max[0] < bt_max[1] ? (bt_max[0] < bt_max[2] ? 0 : 2) : (bt_max[1] < bt_max[2] ? 1 : 2);
    const double t_exit = std::min(bt_max[a], stop);
    const std::int32_t rec = far == 0 ? w.At(block[0], block[1], block[2]) : -1;
    // The part of the ray inside the box of the block's occupied cells, if any.
    double t_in = t_enter, t_out = t_exit;
    if (rec >= 0) {
      const CellBox& box = w.boxes[static_cast<std::size_t>(rec)];
      for (int c = 0; c < 3 && t_in <= t_out; ++c) {
        const double lo = static_cast<double>(block[c] * 8 + box[static_cast<std::size_t>(c)]);
        const double hi = static_cast<double>(block[c] * 8 + box[static_cast<std::size_t>(c) + 3] + 1);
        if (step[c] == 0) {
          if (o[c] < lo || o[c] >= hi) t_in = t_out + 1;
          continue;
        }
        double ta = (lo - o[c]) * inv[c], tb = (hi - o[c]) * inv[c];
        if (ta > tb) std::swap(ta, tb);
        t_in = std::max(t_in, ta), t_out = std::min(t_out, tb);
      }
    }
    if (rec >= 0 && t_in <= t_out + 1e-9) {
      const Record& bits = records[static_cast<std::size_t>(rec)];
      // The cells of the block along the ray, from where it enters the box to where it leaves
      // (inside the window every coordinate is >= 0: truncation is the floor).
      std::int64_t cell[3];
      double t_max[3], t_delta[3];
      const double te = t_in + 1e-9;
      for (int k = 0; k < 3; ++k) {
        const std::int64_t lo = block[k] * 8;
        cell[k] = std::clamp(static_cast<std::int64_t>(o[k] + d[k] * te), lo, lo + 7);
        t_max[k] = step[k] == 0 ? std::numeric_limits<double>::infinity()
                                : (static_cast<double>(cell[k] + (step[k] > 0)) - o[k]) * inv[k];
        t_delta[k] = std::abs(inv[k]);
      }
      for (;;) {
        ++n;
        const int x = static_cast<int>(cell[0] & 7), y = static_cast<int>(cell[1] & 7), z = static_cast<int>(cell[2] & 7);
        if (((bits[static_cast<std::size_t>(z)] >> (y * 8 + x)) & 1u) &&
            (cell[0] != sensor_cell[0] || cell[1] != sensor_cell[1] || cell[2] != sensor_cell[2])) {
          *visited += n;
          return false;
        }
        const int k = t_max[0] < t_max[1] ? (t_max[0] < t_max[2] ? 0 : 2) : (t_max[1] < t_max[2] ? 1 : 2);
        if (t_max[k] >= t_out + 1e-9) break;
        cell[k] += step[k];
        // Left the block (the accumulated block and cell parameters differ by rounding): the
        // block DDA goes on from here.
        if ((cell[k] >> 3) != block[k]) break;
        t_max[k] += t_delta[k];
      }
    }
    if (bt_max[a] >= stop) break;
    // Above (below) every block held and still rising (falling): nothing can hide the point.
    if ((step[2] > 0 && block[2] >= z_blocks) || (step[2] < 0 && block[2] < 0)) break;
    t_enter = bt_max[a];
    block[a] += step[a];
    bt_max[a] += bt_delta[a];
  }
  *visited += n;
  return true;
}

}  // namespace

void OccupancyVisibility::Visible(const plugin::MapAccess& map, const Eigen::Vector3d& sensor_M,
                                  const std::vector<Eigen::Vector3d>& points_M, std::vector<std::uint8_t>* visible) {
  visible->assign(points_M.size(), 1);
  ++stats_.queries;
  TileKey2 lo, hi;
  if (!Fetch(map, sensor_M, points_M, &lo, &hi)) return;
  const double r = resolution_m_;
  // The window over the query's tiles, gathered again when it spans other tiles or the cache changed.
  if (!window_ || window_->generation != generation_ || lo.ix < window_->lo.ix || lo.iy < window_->lo.iy ||
      hi.ix > window_->hi.ix || hi.iy > window_->hi.iy) {
    auto w = std::make_shared<Window>();
    w->lo = lo, w->hi = hi, w->generation = generation_;
    std::int64_t zb_lo = std::numeric_limits<std::int64_t>::max(), zb_hi = std::numeric_limits<std::int64_t>::min();
    std::vector<const Blocks*> parts;
    for (std::int64_t ix = lo.ix; ix <= hi.ix; ++ix)
      for (std::int64_t iy = lo.iy; iy <= hi.iy; ++iy) {
        const auto it = tiles_.find(TileKey2{ix, iy});
        if (it == tiles_.end() || !it->second.blocks || it->second.blocks->keys.empty()) continue;
        parts.push_back(it->second.blocks.get());
        zb_lo = std::min(zb_lo, it->second.blocks->z_lo), zb_hi = std::max(zb_hi, it->second.blocks->z_hi);
      }
    std::int64_t own_lo[2], own_hi[2], unused;
    OwnedRange(lo.ix, tile_m_, r, &own_lo[0], &unused);
    OwnedRange(lo.iy, tile_m_, r, &own_lo[1], &unused);
    OwnedRange(hi.ix, tile_m_, r, &unused, &own_hi[0]);
    OwnedRange(hi.iy, tile_m_, r, &unused, &own_hi[1]);
    for (int a = 0; a < 2; ++a) w->b0[a] = own_lo[a] >> 3, w->nb[a] = (own_hi[a] >> 3) - w->b0[a] + 1;
    if (!parts.empty()) w->b0[2] = zb_lo, w->nb[2] = zb_hi - zb_lo + 1;
    w->index.assign(static_cast<std::size_t>(w->nb[0] * w->nb[1] * w->nb[2]), -1);
    for (const Blocks* b : parts)
      for (std::size_t k = 0; k < b->keys.size(); ++k) {
        const auto& key = b->keys[k];
        const std::int32_t at = w->At(key[0] - w->b0[0], key[1] - w->b0[1], key[2] - w->b0[2]);
        if (at >= 0) {  // a block on a tile border: the other tile's cells join its record
          for (int z = 0; z < 8; ++z) w->records[static_cast<std::size_t>(at)][static_cast<std::size_t>(z)] |= b->records[k][static_cast<std::size_t>(z)];
          continue;
        }
        const std::int64_t x = key[0] - w->b0[0], y = key[1] - w->b0[1], z = key[2] - w->b0[2];
        if (x < 0 || y < 0 || x >= w->nb[0] || y >= w->nb[1]) continue;  // outside the query's tiles
        w->index[static_cast<std::size_t>((z * w->nb[1] + y) * w->nb[0] + x)] = static_cast<std::int32_t>(w->records.size());
        w->records.push_back(b->records[k]);
      }
    w->boxes.reserve(w->records.size());
    for (const Record& rec : w->records) w->boxes.push_back(BoxOf(rec));
    w->ComputeDistance();
    window_ = std::move(w);
    ++stats_.windows_built;
  }
  const Window& w = *window_;
  // The per-frame cache: cleared when the sensor moved to another cell.
  const Eigen::Matrix<std::int64_t, 3, 1> cell(Floor(sensor_M.x() / r), Floor(sensor_M.y() / r), Floor(sensor_M.z() / r));
  const std::size_t want = std::max<std::size_t>(1024, 4 * (frame_entries_ + points_M.size()));
  if (cell != frame_cell_ || frame_keys_.size() < want) {
    if (cell == frame_cell_ && !frame_keys_.empty()) {  // grow, keeping the answers
      std::vector<std::uint64_t> keys;
      std::vector<std::uint8_t> values;
      keys.swap(frame_keys_), values.swap(frame_values_);
      std::size_t cap = 1024;
      while (cap < want) cap *= 2;
      frame_keys_.assign(cap, 0), frame_values_.assign(cap, 0);
      for (std::size_t k = 0; k < keys.size(); ++k) {
        if (!keys[k]) continue;
        std::size_t h = (keys[k] * 0x9E3779B97F4A7C15ull) >> 20 & (cap - 1);
        while (frame_keys_[h]) h = (h + 1) & (cap - 1);
        frame_keys_[h] = keys[k], frame_values_[h] = values[k];
      }
    } else {
      std::size_t cap = std::max<std::size_t>(frame_keys_.size(), 1024);
      while (cap < want) cap *= 2;
      frame_keys_.assign(cap, 0), frame_values_.assign(cap, 0), frame_entries_ = 0;
    }
    frame_cell_ = cell;
  }
  const std::size_t mask = frame_keys_.size() - 1;
  // Window-local cell coordinates of the sensor.
  const double inv_r = 1.0 / r;
  const double o[3] = {sensor_M.x() * inv_r - static_cast<double>(w.b0[0] * 8),
                       sensor_M.y() * inv_r - static_cast<double>(w.b0[1] * 8),
                       sensor_M.z() * inv_r - static_cast<double>(w.b0[2] * 8)};
  const std::int64_t sensor_cell[3] = {cell.x() - w.b0[0] * 8, cell.y() - w.b0[1] * 8, cell.z() - w.b0[2] * 8};
  const double clearance2 = options_.clearance_m * options_.clearance_m;
  for (std::size_t i = 0; i < points_M.size(); ++i) {
    const Eigen::Vector3d& p = points_M[i];
    if (!p.allFinite()) continue;
    const Eigen::Vector3d dm = p - sensor_M;
    const double length2 = dm.squaredNorm();
    if (length2 <= clearance2) continue;  // nearer than the clearance: nothing can lie between
    const std::uint64_t key = PackCell(Floor(p.x() * inv_r), Floor(p.y() * inv_r), Floor(p.z() * inv_r)) + 1;
    std::size_t h = (key * 0x9E3779B97F4A7C15ull) >> 20 & mask;
    while (frame_keys_[h] && frame_keys_[h] != key) h = (h + 1) & mask;
    std::uint8_t answer;
    if (frame_keys_[h] == key) {
      ++stats_.frame_cache_hits;
      answer = frame_values_[h];
    } else {
      ++stats_.rays;
      const double d[3] = {dm.x() * inv_r, dm.y() * inv_r, dm.z() * inv_r};
      const double stop = 1.0 - options_.clearance_m / std::sqrt(length2);
      answer = w.records.empty() ||
                       WindowRay(w, o, d, stop, sensor_cell, &stats_.cells_visited)
                   ? 1
                   : 0;
      frame_keys_[h] = key, frame_values_[h] = answer, ++frame_entries_;
    }
    (*visible)[i] = answer;
    if (!answer) ++stats_.hidden;
  }
}

void OccupancyVisibility::VisibleUncached(const plugin::MapAccess& map, const Eigen::Vector3d& sensor_M,
                                          const std::vector<Eigen::Vector3d>& points_M,
                                          std::vector<std::uint8_t>* visible) {
  visible->assign(points_M.size(), 1);
  TileKey2 lo, hi;
  if (!Fetch(map, sensor_M, points_M, &lo, &hi)) return;
  for (std::size_t i = 0; i < points_M.size(); ++i)
    if (points_M[i].allFinite()) (*visible)[i] = RayPerTile(sensor_M, points_M[i]) ? 1 : 0;
}

}  // namespace mozard::occupancy
