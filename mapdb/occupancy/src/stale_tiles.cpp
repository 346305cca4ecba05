// Stale tiles: scans compared with the map's occupancy cell by cell, counted per tile.
#include "mozard/occupancy/stale_tiles.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <list>
#include <sstream>
#include <unordered_map>
#include <unordered_set>
#include <utility>
#include <vector>

namespace mozard::occupancy {
bool StaleTileOptions::IsValid(std::string* error) const {
  auto fail = [error](const char* m) {
    if (error) *error = m;
    return false;
  };
  if (!(max_seen_through_share > 0 && max_seen_through_share <= 1)) return fail("max_seen_through_share: must be in (0, 1]");
  if (!(min_observed_m3 >= 0)) return fail("min_observed_m3: must be >= 0");
  if (!(min_piece_extent_m > 0)) return fail("min_piece_extent_m: must be > 0");
  if (!(piece_gap_m >= 0 && piece_gap_m <= 5)) return fail("piece_gap_m: must be in [0, 5] m");
  if (!(min_piece_height_m >= 0)) return fail("min_piece_height_m: must be >= 0");
  if (!(clearance_m >= 0 && clearance_m <= 10)) return fail("clearance_m: must be in [0, 10]");
  return true;
}

struct StaleTileDetector::Impl {
  Impl(const OccupancyOptions& b, const StaleTileOptions& o) : build(b), options(o) {}
  struct Counts {
    std::size_t confirmed_free = 0;  // per scan (each cell once per scan)
    Stamp first{std::numeric_limits<std::int64_t>::max()}, last{std::numeric_limits<std::int64_t>::min()};
  };
  // The drive's evidence on one map-occupied cell: scans that passed through it, and whether a
  // return ended in it or next to it (then the surface is still there, perhaps a pose error or a
  // cell border away).
  struct Evidence {
    std::uint32_t passes = 0;
    bool hit = false;
  };
  OccupancyOptions build;
  StaleTileOptions options;
  std::map<TileKey2, Counts> counts;
  std::unordered_map<std::uint64_t, Evidence> occupied;  // by packed cell
  std::unordered_set<std::uint64_t> new_cells;          // map-free cells hit away from any occupied one
  std::size_t scans = 0;
  // Tiles fetched through a map access (AddScan(scan, map)): decoded once, most recent first.
  std::map<TileKey2, std::shared_ptr<const OccupancyGrid>> held;
  std::list<TileKey2> recent;
  std::vector<std::string> problems;
  double layer_resolution = 0, layer_tile = 0;  // from the layer's first blob
};

namespace {
std::uint64_t PackCell(const std::int64_t c[3]) {
  return (static_cast<std::uint64_t>(c[0] & 0x1FFFFF) << 42) | (static_cast<std::uint64_t>(c[1] & 0x1FFFFF) << 21) |
         static_cast<std::uint64_t>(c[2] & 0x1FFFFF);
}
std::int64_t Unpack21(std::uint64_t v) {  // sign-extends 21 bits
  const std::int64_t x = static_cast<std::int64_t>(v & 0x1FFFFF);
  return x >= (1 << 20) ? x - (1 << 21) : x;
}
void UnpackCell(std::uint64_t key, std::int64_t c[3]) {
  c[0] = Unpack21(key >> 42), c[1] = Unpack21(key >> 21), c[2] = Unpack21(key);
}
}  // namespace

StaleTileDetector::StaleTileDetector(const OccupancyOptions& build, const StaleTileOptions& options)
    : impl_(std::make_unique<Impl>(build, options)) {}
StaleTileDetector::~StaleTileDetector() = default;

void StaleTileDetector::AddScan(const ScanInMap& scan,
                                const std::map<TileKey2, std::shared_ptr<const OccupancyGrid>>& map_tiles) {
  Impl& m = *impl_;
  if (!scan.origin_M.allFinite() || map_tiles.empty()) return;
  ++m.scans;
  const double r = m.build.resolution_m;
  const double min_range2 = m.build.min_range_m * m.build.min_range_m;
  // The returns, one per cell (the cell's centre), those beyond the range cut there.
  std::unordered_set<std::uint64_t> ends;
  std::vector<std::pair<Eigen::Vector3d, bool>> rays;  // end, whether it is a hit
  rays.reserve(scan.points_M.size() / 2);
  for (const Eigen::Vector3f& p : scan.points_M) {
    if (!p.allFinite()) continue;
    Eigen::Vector3d q = p.cast<double>();
    const double range2 = (q - scan.origin_M).squaredNorm();
    if (range2 < min_range2) continue;
    const bool hit = range2 <= m.build.max_range_m * m.build.max_range_m;
    if (!hit) q = scan.origin_M + (q - scan.origin_M) * (m.build.max_range_m / std::sqrt(range2));
    const std::int64_t c[3] = {static_cast<std::int64_t>(std::floor(q.x() / r)),
                               static_cast<std::int64_t>(std::floor(q.y() / r)),
                               static_cast<std::int64_t>(std::floor(q.z() / r))};
    if (!ends.insert(PackCell(c) ^ (hit ? 0 : (std::uint64_t{1} << 63))).second) continue;
    rays.emplace_back(hit ? Eigen::Vector3d((c[0] + 0.5) * r, (c[1] + 0.5) * r, (c[2] + 0.5) * r) : q, hit);
  }
  const double zmin = scan.origin_M.z() + m.build.min_height_m, zmax = scan.origin_M.z() + m.build.max_height_m;
  const OccupancyGrid* grid = nullptr;
  TileKey2 current{std::numeric_limits<std::int64_t>::min(), 0};
  // The map's cell (unknown outside the height band and the map's tiles).
  auto map_cell = [&](const std::int64_t g[3], TileKey2* tile) {
    const double cz = (static_cast<double>(g[2]) + 0.5) * r;
    if (cz < zmin || cz > zmax) return OccupancyGrid::kUnknown;
    const TileKey2 t = TileOfVoxel(g[0], g[1], r, m.build.tile_m);
    if (!(t == current)) {
      current = t;
      const auto it = map_tiles.find(t);
      grid = it == map_tiles.end() ? nullptr : it->second.get();
    }
    if (!grid) return OccupancyGrid::kUnknown;
    *tile = t;
    return grid->At(g[0], g[1], g[2]);
  };
  auto observed = [&](const TileKey2& t) -> Impl::Counts& {
    Impl::Counts& n = m.counts[t];
    n.first = std::min(n.first, scan.stamp), n.last = std::max(n.last, scan.stamp);
    return n;
  };
  // What the scan hit: a map-occupied cell, or one next to it, confirms that cell; solid in the
  // map's free space away from any occupied cell is new.
  for (const auto& [end, hit] : rays) {
    if (!hit) continue;
    const std::int64_t g[3] = {static_cast<std::int64_t>(std::floor(end.x() / r)),
                               static_cast<std::int64_t>(std::floor(end.y() / r)),
                               static_cast<std::int64_t>(std::floor(end.z() / r))};
    TileKey2 t;
    const OccupancyGrid::Cell c = map_cell(g, &t);
    if (c == OccupancyGrid::kUnknown) continue;
    observed(t);
    if (c == OccupancyGrid::kOccupied) {
      m.occupied[PackCell(g)].hit = true;
      continue;
    }
    bool near = false;
    for (std::int64_t dz = -1; dz <= 1; ++dz)
      for (std::int64_t dy = -1; dy <= 1; ++dy)
        for (std::int64_t dx = -1; dx <= 1; ++dx) {
          const std::int64_t q[3] = {g[0] + dx, g[1] + dy, g[2] + dz};
          TileKey2 tq;
          if ((dx || dy || dz) && map_cell(q, &tq) == OccupancyGrid::kOccupied) {
            m.occupied[PackCell(q)].hit = true;
            near = true;
          }
        }
    if (!near) m.new_cells.insert(PackCell(g));
  }
  // What the scan saw through: the cells each ray crossed, up to `clearance_m` before its end (a
  // ray grazing a surface crosses that surface's cells just before it ends there), each cell once.
  std::unordered_set<std::uint64_t> crossed;
  for (const auto& [end, hit] : rays) {
    const Eigen::Vector3d d = end - scan.origin_M;
    const double length = d.norm();
    const double clearance = hit ? m.options.clearance_m : 0.0;  // a cut ray goes on beyond
    if (length <= clearance) continue;
    const double stop = 1.0 - clearance / length;
    std::int64_t cell[3], step[3];
    double t_max[3], t_delta[3];
    for (int a = 0; a < 3; ++a) {
      cell[a] = static_cast<std::int64_t>(std::floor(scan.origin_M[a] / r));
      if (d[a] > 0) {
        step[a] = 1, t_max[a] = ((static_cast<double>(cell[a]) + 1) * r - scan.origin_M[a]) / d[a], t_delta[a] = r / d[a];
      } else if (d[a] < 0) {
        step[a] = -1, t_max[a] = (static_cast<double>(cell[a]) * r - scan.origin_M[a]) / d[a], t_delta[a] = -r / d[a];
      } else {
        step[a] = 0, t_max[a] = std::numeric_limits<double>::infinity(), t_delta[a] = t_max[a];
      }
    }
    for (;;) {
      const int a = t_max[0] < t_max[1] ? (t_max[0] < t_max[2] ? 0 : 2) : (t_max[1] < t_max[2] ? 1 : 2);
      if (t_max[a] >= stop) break;
      cell[a] += step[a];
      t_max[a] += t_delta[a];
      TileKey2 t;
      const OccupancyGrid::Cell c = map_cell(cell, &t);
      if (c == OccupancyGrid::kUnknown) continue;
      const std::uint64_t key = PackCell(cell);
      if (!crossed.insert(key).second) continue;
      if (c == OccupancyGrid::kOccupied) {
        ++m.occupied[key].passes;
        observed(t);
      } else {
        ++observed(t).confirmed_free;
      }
    }
  }
}

namespace {
// Cells in connected pieces: two cells are neighbours when they are at most `gap_cells` apart
// horizontally and one cell vertically (a fence goes on past a pole in its line). Per tile: the
// longest piece reaching into it that stands at least `min_height_cells` tall (not a patch of
// ground the height band clips), as the diagonal of its horizontal box in cells.
std::map<TileKey2, double> LongestStandingPieces(const std::unordered_set<std::uint64_t>& cells, std::int64_t gap_cells,
                                                 std::int64_t min_height_cells, double r, double tile_m) {
  std::map<TileKey2, double> out;
  std::unordered_set<std::uint64_t> seen;
  std::vector<std::uint64_t> piece, stack;
  for (std::uint64_t start : cells) {
    if (!seen.insert(start).second) continue;
    piece.clear(), stack.assign(1, start);
    std::int64_t lo[3], hi[3];
    UnpackCell(start, lo);
    UnpackCell(start, hi);
    while (!stack.empty()) {
      const std::uint64_t key = stack.back();
      stack.pop_back();
      piece.push_back(key);
      std::int64_t g[3];
      UnpackCell(key, g);
      for (int k = 0; k < 3; ++k) lo[k] = std::min(lo[k], g[k]), hi[k] = std::max(hi[k], g[k]);
      for (std::int64_t dz = -1; dz <= 1; ++dz)
        for (std::int64_t dy = -gap_cells; dy <= gap_cells; ++dy)
          for (std::int64_t dx = -gap_cells; dx <= gap_cells; ++dx) {
            const std::int64_t q[3] = {g[0] + dx, g[1] + dy, g[2] + dz};
            const std::uint64_t k = PackCell(q);
            if (cells.count(k) && seen.insert(k).second) stack.push_back(k);
          }
    }
    if (hi[2] - lo[2] + 1 < min_height_cells) continue;
    const double extent = std::hypot(static_cast<double>(hi[0] - lo[0] + 1), static_cast<double>(hi[1] - lo[1] + 1)) * r;
    for (std::uint64_t key : piece) {
      std::int64_t g[3];
      UnpackCell(key, g);
      double& longest = out[TileOfVoxel(g[0], g[1], r, tile_m)];
      longest = std::max(longest, extent);
    }
  }
  return out;
}
}  // namespace

std::vector<TileChange> StaleTileDetector::Tiles() const {
  const Impl& m = *impl_;
  const double r = m.build.resolution_m, cell = std::pow(r, 3);
  // Per map-occupied cell over the whole drive: confirmed when a return ended in it or next to
  // it, seen through when rays crossed it and none ended there.
  std::map<TileKey2, std::pair<std::size_t, std::size_t>> occupied;  // confirmed, seen through
  std::unordered_set<std::uint64_t> through;
  for (const auto& [key, e] : m.occupied) {
    std::int64_t g[3];
    UnpackCell(key, g);
    auto& n = occupied[TileOfVoxel(g[0], g[1], r, m.build.tile_m)];
    if (e.hit) {
      ++n.first;
    } else if (e.passes > 0) {
      ++n.second;
      through.insert(key);
    }
  }
  std::map<TileKey2, std::size_t> fresh;
  for (std::uint64_t key : m.new_cells) {
    std::int64_t g[3];
    UnpackCell(key, g);
    ++fresh[TileOfVoxel(g[0], g[1], r, m.build.tile_m)];
  }
  // Structures that appeared or went: pieces longer than any vehicle.
  const auto gap = static_cast<std::int64_t>(std::ceil(m.options.piece_gap_m / r - 1e-9));
  const auto tall = static_cast<std::int64_t>(std::ceil(m.options.min_piece_height_m / r - 1e-9));
  const std::map<TileKey2, double> new_pieces = LongestStandingPieces(m.new_cells, gap, tall, r, m.build.tile_m);
  const std::map<TileKey2, double> gone_pieces = LongestStandingPieces(through, gap, tall, r, m.build.tile_m);
  std::vector<TileChange> out;
  for (const auto& [key, n] : m.counts) {
    TileChange c;
    c.tile = key;
    const auto o = occupied.find(key);
    const auto f = fresh.find(key);
    const auto np = new_pieces.find(key), gp = gone_pieces.find(key);
    c.confirmed_occupied_m3 = o == occupied.end() ? 0.0 : static_cast<double>(o->second.first) * cell;
    c.seen_through_m3 = o == occupied.end() ? 0.0 : static_cast<double>(o->second.second) * cell;
    c.confirmed_free_m3 = static_cast<double>(n.confirmed_free) * cell;
    c.new_occupied_m3 = f == fresh.end() ? 0.0 : static_cast<double>(f->second) * cell;
    c.new_extent_m = np == new_pieces.end() ? 0.0 : np->second;
    c.seen_through_extent_m = gp == gone_pieces.end() ? 0.0 : gp->second;
    c.first_stamp = n.first, c.last_stamp = n.last;
    const double observed = c.confirmed_occupied_m3 + c.seen_through_m3;
    c.seen_through_share = observed > 0 ? c.seen_through_m3 / observed : 0.0;
    std::ostringstream why;
    why.precision(3);
    if (observed >= m.options.min_observed_m3 && c.seen_through_m3 > m.options.max_seen_through_share * observed)
      why << "seen through " << c.seen_through_m3 << " of " << observed << " m^3 the map has occupied";
    if (c.seen_through_extent_m >= m.options.min_piece_extent_m) {
      if (why.tellp() > 0) why << "; ";
      why << "a solid " << c.seen_through_extent_m << " m long is gone";
    }
    if (c.new_extent_m >= m.options.min_piece_extent_m) {
      if (why.tellp() > 0) why << "; ";
      why << c.new_occupied_m3 << " m^3 solid where the map is free, in a piece " << c.new_extent_m << " m long";
    }
    c.reason = why.str();
    c.stale = !c.reason.empty();
    out.push_back(c);
  }
  return out;
}

std::vector<TileChange> StaleTileDetector::Stale() const {
  std::vector<TileChange> out;
  for (const TileChange& c : Tiles())
    if (c.stale) out.push_back(c);
  return out;
}

std::size_t StaleTileDetector::scans() const { return impl_->scans; }
const std::vector<std::string>& StaleTileDetector::problems() const { return impl_->problems; }

void StaleTileDetector::AddScan(const ScanInMap& scan, const plugin::MapAccess& map, std::size_t max_tiles) {
  Impl& m = *impl_;
  if (!scan.origin_M.allFinite()) return;
  const double t = m.build.tile_m, reach = m.build.max_range_m;
  if (m.layer_tile == 0) {
    // The layer's grid from a blob near the scan; the detector's must agree with it.
    for (const GenericElement& e : map.Generic(kOccupancyLayer, Disc{scan.origin_M.x(), scan.origin_M.y(), reach})) {
      BlobInfo info;
      std::string why;
      if (InspectBlob(e, &info, &why)) {
        m.layer_resolution = info.resolution_m, m.layer_tile = info.tile_m;
        break;
      }
      if (m.problems.size() < 100) m.problems.push_back(why);
    }
    if (m.layer_tile == 0) return;  // no occupancy here (yet)
    if (m.layer_tile != t || m.layer_resolution != m.build.resolution_m) {
      m.problems.push_back("the map's occupancy layer has " + std::to_string(m.layer_resolution) + " m cells in " +
                           std::to_string(m.layer_tile) + " m tiles, the detector was set up for " +
                           std::to_string(m.build.resolution_m) + " m / " + std::to_string(t) +
                           " m: taking the map's");
      m.build.resolution_m = m.layer_resolution, m.build.tile_m = m.layer_tile;
    }
  }
  const double tile = m.build.tile_m;
  std::map<TileKey2, std::shared_ptr<const OccupancyGrid>> around;
  for (std::int64_t ix = static_cast<std::int64_t>(std::floor((scan.origin_M.x() - reach) / tile));
       ix <= static_cast<std::int64_t>(std::floor((scan.origin_M.x() + reach) / tile)); ++ix)
    for (std::int64_t iy = static_cast<std::int64_t>(std::floor((scan.origin_M.y() - reach) / tile));
         iy <= static_cast<std::int64_t>(std::floor((scan.origin_M.y() + reach) / tile)); ++iy) {
      const TileKey2 key{ix, iy};
      auto it = m.held.find(key);
      if (it == m.held.end()) {
        const double cx = (static_cast<double>(ix) + 0.5) * tile, cy = (static_cast<double>(iy) + 0.5) * tile;
        std::vector<GenericElement> mine;
        for (GenericElement& e : map.Generic(kOccupancyLayer, Disc{cx, cy, tile * 0.7072 + m.build.resolution_m})) {
          if (e.data.size() >= 40 && std::memcmp(e.data.data(), "MZOC", 4) == 0) {
            std::int64_t tx, ty;
            std::memcpy(&tx, e.data.data() + 24, 8);
            std::memcpy(&ty, e.data.data() + 32, 8);
            if (tx != ix || ty != iy) continue;
          }
          mine.push_back(std::move(e));
        }
        std::vector<std::string> problems;
        auto decoded = DecodeTiles(mine, &problems);
        for (auto& p : problems)
          if (m.problems.size() < 100) m.problems.push_back(std::move(p));
        const auto d = decoded.find(key);
        it = m.held.emplace(key, d == decoded.end() ? nullptr : d->second).first;
        m.recent.push_front(key);
      } else {
        m.recent.remove(key);
        m.recent.push_front(key);
      }
      if (it->second) around.emplace(key, it->second);
    }
  while (m.recent.size() > std::max<std::size_t>(max_tiles, around.size())) {
    m.held.erase(m.recent.back());
    m.recent.pop_back();
  }
  AddScan(scan, around);
}

std::string StaleTileDetector::ListJson() const {
  const double t = impl_->build.tile_m;
  auto num = [](double v) {
    char b[40];
    std::snprintf(b, sizeof(b), "%.6g", v);
    return std::string(b);
  };
  auto quoted = [](const std::string& text) {
    std::string q = "\"";
    for (char c : text) {
      if (c == '"' || c == '\\') q += '\\';
      if (static_cast<unsigned char>(c) < 0x20) continue;
      q += c;
    }
    return q + "\"";
  };
  const std::vector<TileChange> tiles = Tiles();
  std::string out = "{\"tile_m\":" + num(t) + ",\"scans\":" + std::to_string(impl_->scans) +
                    ",\"observed_tiles\":" + std::to_string(tiles.size()) + ",\"stale\":[";
  bool first = true;
  for (const TileChange& c : tiles) {
    if (!c.stale) continue;
    if (!first) out += ",";
    first = false;
    out += "{\"tile\":[" + std::to_string(c.tile.ix) + "," + std::to_string(c.tile.iy) + "],\"box\":[" +
           num(static_cast<double>(c.tile.ix) * t) + "," + num(static_cast<double>(c.tile.iy) * t) + "," +
           num(static_cast<double>(c.tile.ix + 1) * t) + "," + num(static_cast<double>(c.tile.iy + 1) * t) +
           "],\"seen_through_m3\":" + num(c.seen_through_m3) + ",\"seen_through_share\":" + num(c.seen_through_share) +
           ",\"confirmed_occupied_m3\":" + num(c.confirmed_occupied_m3) + ",\"new_occupied_m3\":" +
           num(c.new_occupied_m3) + ",\"new_extent_m\":" + num(c.new_extent_m) + ",\"seen_through_extent_m\":" + num(c.seen_through_extent_m) + ",\"confirmed_free_m3\":" + num(c.confirmed_free_m3) + ",\"first_stamp_ns\":" +
           std::to_string(c.first_stamp.ns) + ",\"last_stamp_ns\":" + std::to_string(c.last_stamp.ns) +
           ",\"reason\":" + quoted(c.reason) + "}";
  }
  return out + "]}";
}

bool StaleTileDetector::WriteList(const std::string& path, std::string* error) const {
  std::ofstream out(path);
  if (!out) {
    if (error) *error = path + ": cannot open for writing";
    return false;
  }
  const double t = impl_->build.tile_m;
  if (path.size() >= 5 && path.compare(path.size() - 5, 5, ".json") == 0) {
    out << ListJson() << "\n";
    if (!out) {
      if (error) *error = path + ": write failed";
      return false;
    }
    return true;
  }
  out << "tile_ix,tile_iy,x_min,y_min,x_max,y_max,seen_through_m3,seen_through_share,confirmed_occupied_m3,"
         "new_occupied_m3,new_extent_m,seen_through_extent_m,confirmed_free_m3,first_stamp_ns,last_stamp_ns,reason\n";
  for (const TileChange& c : Stale()) {
    out << c.tile.ix << ',' << c.tile.iy << ',' << static_cast<double>(c.tile.ix) * t << ','
        << static_cast<double>(c.tile.iy) * t << ',' << static_cast<double>(c.tile.ix + 1) * t << ','
        << static_cast<double>(c.tile.iy + 1) * t << ',' << c.seen_through_m3 << ',' << c.seen_through_share << ','
        << c.confirmed_occupied_m3 << ',' << c.new_occupied_m3 << ',' << c.new_extent_m << ',' << c.seen_through_extent_m << ',' << c.confirmed_free_m3 << ','
        << c.first_stamp.ns << ',' << c.last_stamp.ns << ",\"" << c.reason << "\"\n";
  }
  if (!out) {
    if (error) *error = path + ": write failed";
    return false;
  }
  return true;
}

}  // namespace mozard::occupancy
