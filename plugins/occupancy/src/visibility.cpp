// Visibility over the occupancy layer: tiles fetched and decoded once (LRU within a byte budget),
// a 3D DDA per ray over the grids, answers cached per frame (docs/occupancy.md, "Visibility").
#include "mozard/occupancy/visibility.h"

#include <algorithm>
#include <cmath>
#include <cstring>

namespace mozard::occupancy {
namespace {

std::int64_t Floor(double x) { return static_cast<std::int64_t>(std::floor(x)); }

std::uint64_t PackCell(std::int64_t i, std::int64_t j, std::int64_t k) {
  return (static_cast<std::uint64_t>(i & 0x1FFFFF) << 42) | (static_cast<std::uint64_t>(j & 0x1FFFFF) << 21) |
         static_cast<std::uint64_t>(k & 0x1FFFFF);
}

}  // namespace

bool VisibilityOptions::IsValid(std::string* error) const {
  if (!(clearance_m >= 0 && clearance_m <= 10)) {
    if (error) *error = "clearance_m: must be in [0, 10]";
    return false;
  }
  return true;
}

OccupancyVisibility::OccupancyVisibility(const VisibilityOptions& options) : options_(options) {}

void OccupancyVisibility::Fetch(const plugin::MapAccess& map, const Eigen::Vector3d& sensor_M,
                                const std::vector<Eigen::Vector3d>& points_M) {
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
    if (tile_m_ == 0) return;  // no occupancy around: everything visible
  }
  Eigen::Vector2d lo = sensor_M.head<2>(), hi = lo;
  for (const Eigen::Vector3d& p : points_M) lo = lo.cwiseMin(p.head<2>()), hi = hi.cwiseMax(p.head<2>());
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
      ++stats_.tiles_fetched;
      stats_.cache_bytes += t.grid ? t.grid->bytes() : 0;
      lru_.push_front(key);
      t.lru = lru_.begin();
      tiles_[key] = std::move(t);
    }
  // Evict the least recently used beyond the budget (never the ones just touched: at the front).
  while (stats_.cache_bytes > options_.max_cache_bytes && lru_.size() > 4) {
    const auto victim = tiles_.find(lru_.back());
    if (victim->second.grid) stats_.cache_bytes -= victim->second.grid->bytes();
    tiles_.erase(victim);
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
}

bool OccupancyVisibility::Ray(const Eigen::Vector3d& from, const Eigen::Vector3d& to) {
  // Two levels: a DDA over 8x8x8-cell blocks (2.4 m at 0.3 m) that looks at the blocks' bitmap
  // only, and a DDA over the cells inside the blocks that hold an occupied cell.
  const double r = resolution_m_, B = 8 * r;
  const Eigen::Vector3d d = to - from;
  const double length = d.norm();
  ++stats_.rays;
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
  stats_.cells_visited += visited;
  return !hidden;
}

void OccupancyVisibility::Visible(const plugin::MapAccess& map, const Eigen::Vector3d& sensor_M,
                                  const std::vector<Eigen::Vector3d>& points_M, std::vector<std::uint8_t>* visible) {
  visible->assign(points_M.size(), 1);
  ++stats_.queries;
  Fetch(map, sensor_M, points_M);
  if (tile_m_ == 0) return;
  const double r = resolution_m_;
  const Eigen::Matrix<std::int64_t, 3, 1> cell(Floor(sensor_M.x() / r), Floor(sensor_M.y() / r), Floor(sensor_M.z() / r));
  if (cell != frame_cell_) frame_cell_ = cell, frame_answers_.clear();
  for (std::size_t i = 0; i < points_M.size(); ++i) {
    const Eigen::Vector3d& p = points_M[i];
    if (!p.allFinite()) continue;
    const std::uint64_t key = PackCell(Floor(p.x() / r), Floor(p.y() / r), Floor(p.z() / r));
    const auto it = frame_answers_.find(key);
    if (it != frame_answers_.end()) {
      ++stats_.frame_cache_hits;
      (*visible)[i] = it->second;
    } else {
      (*visible)[i] = Ray(sensor_M, p) ? 1 : 0;
      frame_answers_.emplace(key, (*visible)[i]);
    }
    if (!(*visible)[i]) ++stats_.hidden;
  }
}

void OccupancyVisibility::VisibleUncached(const plugin::MapAccess& map, const Eigen::Vector3d& sensor_M,
                                          const std::vector<Eigen::Vector3d>& points_M,
                                          std::vector<std::uint8_t>* visible) {
  visible->assign(points_M.size(), 1);
  Fetch(map, sensor_M, points_M);
  if (tile_m_ == 0) return;
  for (std::size_t i = 0; i < points_M.size(); ++i)
    if (points_M[i].allFinite()) (*visible)[i] = Ray(sensor_M, points_M[i]) ? 1 : 0;
}

}  // namespace mozard::occupancy
