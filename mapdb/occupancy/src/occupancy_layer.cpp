// The occupancy layer: scans -> one octomap::OcTree per tile -> pruned binary blobs, and back to
// a dense merged grid per tile (docs/occupancy.md; the blob layout is in docs/formats.md).
#include "mozard/occupancy/occupancy_layer.h"

#include <zlib.h>

#include <octomap/OcTree.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>

#include "mozard/core/config.h"

namespace mozard::occupancy {
namespace {

// Blob (little endian): "MZOC", u8 version (1), 3 reserved bytes (0), f64 resolution, f64 tile
// edge, i64 tile ix, iy, i64 the tree's centre voxel cx, cy (its key 32768 is that voxel; z's
// centre is voxel 0), u32 tree bytes, u32 CRC-32 of them, then the tree's OctoMap binary stream
// (OcTree::writeBinaryData: 2 bits per child, pruned, max-likelihood) deflated by zlib.
constexpr char kMagic[4] = {'M', 'Z', 'O', 'C'};
constexpr std::uint8_t kVersion = 1;
constexpr std::size_t kHeaderBytes = 72;
constexpr std::int64_t kKeyCentre = 32768;       // octomap's tree_max_val at depth 16
constexpr std::uint32_t kMaxTreeBytes = 64u << 20;  // refuse to inflate more than this
constexpr double kMaxTileHeightM = 200.0;        // a tile's cells span at most this in z

bool Fail(std::string* error, const std::string& text) {
  if (error) *error = text;
  return false;
}

template <typename T>
void Put(std::vector<std::uint8_t>* out, std::size_t at, T v) {
  std::memcpy(out->data() + at, &v, sizeof(T));
}
template <typename T>
T Get(const std::vector<std::uint8_t>& in, std::size_t at) {
  T v;
  std::memcpy(&v, in.data() + at, sizeof(T));
  return v;
}

std::int64_t FloorDiv(double x, double d) { return static_cast<std::int64_t>(std::floor(x / d)); }

struct Header {
  double resolution = 0, tile_m = 0;
  TileKey2 tile;
  std::int64_t cx = 0, cy = 0;
  std::uint32_t tree_bytes = 0, crc = 0;
};

std::int64_t CentreIndex(std::int64_t tile_index, double tile_m, double resolution) {
  return FloorDiv((static_cast<double>(tile_index) + 0.5) * tile_m, resolution);
}

// The voxel index range [lo, hi] whose centres lie in the tile along one axis (one cell of slack).
void TileIndexRange(std::int64_t tile_index, double tile_m, double resolution, std::int64_t* lo, std::int64_t* hi) {
  *lo = FloorDiv(static_cast<double>(tile_index) * tile_m, resolution) - 1;
  *hi = FloorDiv(static_cast<double>(tile_index + 1) * tile_m, resolution) + 1;
}

bool ParseBlob(const GenericElement& e, Header* h, std::string* tree, std::string* error) {
  const std::string where = "occupancy element " + std::to_string(e.id.value) + " (session " +
                            std::to_string(e.session.value) + ")";
  if (e.data.size() < kHeaderBytes)
    return Fail(error, where + ": " + std::to_string(e.data.size()) + " bytes, shorter than the " +
                           std::to_string(kHeaderBytes) + "-byte header");
  if (std::memcmp(e.data.data(), kMagic, 4) != 0) return Fail(error, where + ": not an occupancy blob (no MZOC magic)");
  if (e.data[4] != kVersion)
    return Fail(error, where + ": blob version " + std::to_string(e.data[4]) + ", this build reads " +
                           std::to_string(kVersion));
  h->resolution = Get<double>(e.data, 8);
  h->tile_m = Get<double>(e.data, 16);
  h->tile.ix = Get<std::int64_t>(e.data, 24);
  h->tile.iy = Get<std::int64_t>(e.data, 32);
  h->cx = Get<std::int64_t>(e.data, 40);
  h->cy = Get<std::int64_t>(e.data, 48);
  h->tree_bytes = Get<std::uint32_t>(e.data, 64);
  h->crc = Get<std::uint32_t>(e.data, 68);
  if (!(h->resolution >= 0.01 && h->resolution <= 10) || !(h->tile_m >= 1 && h->tile_m <= 10000) ||
      h->tile_m / h->resolution > 16000)
    return Fail(error, where + ": resolution " + std::to_string(h->resolution) + " m / tile " +
                           std::to_string(h->tile_m) + " m out of range");
  if (std::llabs(h->tile.ix) > (1LL << 40) || std::llabs(h->tile.iy) > (1LL << 40) ||
      h->cx != CentreIndex(h->tile.ix, h->tile_m, h->resolution) ||
      h->cy != CentreIndex(h->tile.iy, h->tile_m, h->resolution))
    return Fail(error, where + ": tile and tree centre disagree");
  if (h->tree_bytes == 0 || h->tree_bytes > kMaxTreeBytes)
    return Fail(error, where + ": tree size " + std::to_string(h->tree_bytes) + " bytes out of range");
  tree->assign(h->tree_bytes, '\0');
  uLongf out_len = h->tree_bytes;
  const int z = uncompress(reinterpret_cast<Bytef*>(tree->data()), &out_len, e.data.data() + kHeaderBytes,
                           static_cast<uLong>(e.data.size() - kHeaderBytes));
  if (z != Z_OK || out_len != h->tree_bytes)
    return Fail(error, where + ": compressed tree is corrupt (zlib: " + std::string(zError(z)) + ")");
  const std::uint32_t crc = static_cast<std::uint32_t>(
      crc32(0L, reinterpret_cast<const Bytef*>(tree->data()), static_cast<uInt>(tree->size())));
  if (crc != h->crc) return Fail(error, where + ": checksum mismatch (the tree is corrupt)");
  return true;
}

// The tree of a parsed blob; false when OctoMap's reader fails or a leaf lies outside the tile.
bool ReadTree(const GenericElement& e, const Header& h, const std::string& bytes, octomap::OcTree* tree,
              std::string* error) {
  const std::string where = "occupancy element " + std::to_string(e.id.value) + " (session " +
                            std::to_string(e.session.value) + ")";
  std::istringstream in(bytes);
  tree->readBinaryData(in);
  if (!in.good() && !in.eof()) return Fail(error, where + ": OctoMap could not read the tree");
  std::int64_t lo[2], hi[2];
  TileIndexRange(h.tile.ix, h.tile_m, h.resolution, &lo[0], &hi[0]);
  TileIndexRange(h.tile.iy, h.tile_m, h.resolution, &lo[1], &hi[1]);
  const std::int64_t zmax = static_cast<std::int64_t>(kMaxTileHeightM / h.resolution);
  const std::int64_t centre[2] = {h.cx, h.cy};
  for (auto it = tree->begin_leafs(), end = tree->end_leafs(); it != end; ++it) {
    const octomap::OcTreeKey k = it.getIndexKey();
    const std::int64_t size = std::int64_t{1} << (16 - it.getDepth());
    for (int a = 0; a < 2; ++a) {
      const std::int64_t g = static_cast<std::int64_t>(k[a]) - kKeyCentre + centre[a];
      if (g < lo[a] || g + size - 1 > hi[a]) return Fail(error, where + ": a cell lies outside its tile");
    }
    const std::int64_t gz = static_cast<std::int64_t>(k[2]) - kKeyCentre;
    if (gz < -zmax || gz + size - 1 > zmax) return Fail(error, where + ": a cell lies outside the height range");
  }
  return true;
}

}  // namespace

bool OccupancyOptions::IsValid(std::string* error) const {
  if (!(resolution_m >= 0.05 && resolution_m <= 5)) return Fail(error, "resolution_m: must be in [0.05, 5]");
  if (!(tile_m >= 10 && tile_m <= 1000)) return Fail(error, "tile_m: must be in [10, 1000]");
  if (!(max_range_m > 0 && max_range_m <= 200)) return Fail(error, "max_range_m: must be in (0, 200]");
  if (!(min_range_m >= 0 && min_range_m < max_range_m)) return Fail(error, "min_range_m: must be in [0, max_range_m)");
  if (!(min_height_m < max_height_m) || !(std::abs(min_height_m) <= 100) || !(std::abs(max_height_m) <= 100))
    return Fail(error, "min_height_m / max_height_m: need -100 <= min < max <= 100");
  if (!(min_scan_spacing_m >= 0 && min_scan_spacing_m <= 100)) return Fail(error, "min_scan_spacing_m: must be in [0, 100]");
  if (!(max_time_offset_s > 0 && max_time_offset_s <= 10)) return Fail(error, "max_time_offset_s: must be in (0, 10]");
  if (!(free_cell_m >= resolution_m && free_cell_m <= 16 * resolution_m))
    return Fail(error, "free_cell_m: must be in [resolution_m, 16 resolution_m]");
  return true;
}

void ReadOptions(config::Section& section, OccupancyOptions* o) {
  section.Get("resolution_m", &o->resolution_m);
  section.Get("tile_m", &o->tile_m);
  section.Get("max_range_m", &o->max_range_m);
  section.Get("min_range_m", &o->min_range_m);
  section.Get("min_height_m", &o->min_height_m);
  section.Get("max_height_m", &o->max_height_m);
  section.Get("min_scan_spacing_m", &o->min_scan_spacing_m);
  section.Get("max_time_offset_s", &o->max_time_offset_s);
  section.Get("free_cell_m", &o->free_cell_m);
  section.Validate([o](std::string* e) { return o->IsValid(e); });
}

std::string OccupancyBuildSummary::BriefReport() const {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(2);
  s << scans_used << " of " << scans << " scans integrated (" << rays << " returns) -> " << tiles << " tiles, "
    << occupied_leaves << " occupied / " << free_leaves << " free leaves, " << bytes << " B stored; " << seconds
    << " s";
  return s.str();
}

bool InspectBlob(const GenericElement& element, BlobInfo* info, std::string* error) {
  Header h;
  std::string bytes;
  if (!ParseBlob(element, &h, &bytes, error)) return false;
  octomap::OcTree tree(h.resolution);
  if (!ReadTree(element, h, bytes, &tree, error)) return false;
  BlobInfo b;
  b.resolution_m = h.resolution;
  b.tile = h.tile;
  b.tile_m = h.tile_m;
  b.tree_bytes = h.tree_bytes;
  for (auto it = tree.begin_leafs(), end = tree.end_leafs(); it != end; ++it)
    (tree.isNodeOccupied(*it) ? b.occupied_leaves : b.free_leaves)++;
  if (info) *info = b;
  return true;
}

std::shared_ptr<const OccupancyGrid> OccupancyGrid::Decode(const std::vector<const GenericElement*>& blobs,
                                                           std::vector<std::string>* problems) {
  struct Parsed {
    Header h;
    std::unique_ptr<octomap::OcTree> tree;
  };
  std::vector<Parsed> parsed;
  for (const GenericElement* e : blobs) {
    Parsed p;
    std::string bytes, why;
    if (!ParseBlob(*e, &p.h, &bytes, &why)) {
      if (problems) problems->push_back(why);
      continue;
    }
    if (!parsed.empty() && (p.h.resolution != parsed[0].h.resolution || !(p.h.tile == parsed[0].h.tile) ||
                            p.h.tile_m != parsed[0].h.tile_m)) {
      if (problems)
        problems->push_back("occupancy element " + std::to_string(e->id.value) +
                            ": another resolution or tile than the tile's first blob: skipped");
      continue;
    }
    p.tree = std::make_unique<octomap::OcTree>(p.h.resolution);
    if (!ReadTree(*e, p.h, bytes, p.tree.get(), &why)) {
      if (problems) problems->push_back(why);
      continue;
    }
    parsed.push_back(std::move(p));
  }
  if (parsed.empty()) return nullptr;
  // The cells' index box over all blobs.
  std::int64_t lo[3], hi[3];
  for (int a = 0; a < 3; ++a) lo[a] = std::numeric_limits<std::int64_t>::max(), hi[a] = std::numeric_limits<std::int64_t>::min();
  for (const Parsed& p : parsed) {
    const std::int64_t centre[3] = {p.h.cx, p.h.cy, 0};
    for (auto it = p.tree->begin_leafs(), end = p.tree->end_leafs(); it != end; ++it) {
      const octomap::OcTreeKey k = it.getIndexKey();
      const std::int64_t size = std::int64_t{1} << (16 - it.getDepth());
      for (int a = 0; a < 3; ++a) {
        const std::int64_t g = static_cast<std::int64_t>(k[a]) - kKeyCentre + centre[a];
        lo[a] = std::min(lo[a], g), hi[a] = std::max(hi[a], g + size - 1);
      }
    }
  }
  auto grid = std::make_shared<OccupancyGrid>();
  grid->resolution_m_ = parsed[0].h.resolution;
  grid->tile_m_ = parsed[0].h.tile_m;
  grid->tile_ = parsed[0].h.tile;
  grid->sessions_ = parsed.size();
  if (lo[0] > hi[0]) return grid;  // trees without leaves: everything unknown
  for (int a = 0; a < 3; ++a) grid->lo_[a] = lo[a], grid->n_[a] = hi[a] - lo[a] + 1;
  const std::size_t cells = static_cast<std::size_t>(grid->n_[0] * grid->n_[1] * grid->n_[2]);
  std::vector<std::int8_t> votes(cells, 0);
  for (const Parsed& p : parsed) {
    const std::int64_t centre[3] = {p.h.cx, p.h.cy, 0};
    for (auto it = p.tree->begin_leafs(), end = p.tree->end_leafs(); it != end; ++it) {
      const octomap::OcTreeKey k = it.getIndexKey();
      const std::int64_t size = std::int64_t{1} << (16 - it.getDepth());
      const std::int8_t vote = p.tree->isNodeOccupied(*it) ? 1 : -1;
      std::int64_t g[3];
      for (int a = 0; a < 3; ++a) g[a] = static_cast<std::int64_t>(k[a]) - kKeyCentre + centre[a] - lo[a];
      for (std::int64_t z = g[2]; z < g[2] + size; ++z)
        for (std::int64_t y = g[1]; y < g[1] + size; ++y) {
          std::int8_t* row = votes.data() + (z * grid->n_[1] + y) * grid->n_[0] + g[0];
          for (std::int64_t x = 0; x < size; ++x)
            row[x] = static_cast<std::int8_t>(std::clamp(row[x] + vote, -100, 100));
        }
    }
  }
  grid->bits_.assign((cells + 31) / 32, 0);
  for (int a = 0; a < 3; ++a) {
    grid->blo_[a] = grid->lo_[a] >> 3;  // arithmetic shift: floor division by 8
    grid->nb_[a] = static_cast<std::uint64_t>(((grid->lo_[a] + grid->n_[a] - 1) >> 3) - grid->blo_[a] + 1);
  }
  grid->blocks_.assign((grid->nb_[0] * grid->nb_[1] * grid->nb_[2] + 63) / 64, 0);
  for (std::size_t b = 0; b < cells; ++b) {
    if (votes[b] == 0) continue;
    const std::uint64_t c = votes[b] > 0 ? kOccupied : kFree;
    (votes[b] > 0 ? grid->occupied_ : grid->free_)++;
    grid->bits_[b >> 5] |= c << ((b & 31) * 2);
    if (votes[b] > 0) {
      const std::int64_t n0 = grid->n_[0], n1 = grid->n_[1], ib = static_cast<std::int64_t>(b);
      const std::uint64_t x = static_cast<std::uint64_t>(((ib % n0 + grid->lo_[0]) >> 3) - grid->blo_[0]);
      const std::uint64_t y = static_cast<std::uint64_t>((((ib / n0) % n1 + grid->lo_[1]) >> 3) - grid->blo_[1]);
      const std::uint64_t z = static_cast<std::uint64_t>(((ib / (n0 * n1) + grid->lo_[2]) >> 3) - grid->blo_[2]);
      const std::uint64_t k = (z * grid->nb_[1] + y) * grid->nb_[0] + x;
      grid->blocks_[k >> 6] |= std::uint64_t{1} << (k & 63);
    }
  }
  return grid;
}

namespace {

// Free space is stored coarser than solid space: an unknown cell next to free ones (within a
// node of `free_cell_m`) becomes free, so free regions prune into large leaves; occupied cells
// are never touched. Visibility needs only what is occupied; the stale-tile check compares free
// at that coarser grain.
// Cells outside the tile's local key range [lo, hi] (x, y) are left unknown.
void CoarsenFreeAt(octomap::OcTree* tree, unsigned depth, const std::int64_t lo[2], const std::int64_t hi[2]) {
  std::vector<octomap::OcTreeKey> parents;
  for (auto it = tree->begin_leafs(depth), end = tree->end_leafs(); it != end; ++it)
    if (it.getDepth() == depth && !tree->isNodeOccupied(*it))
      parents.push_back(octomap::computeIndexKey(tree->getTreeDepth() - depth + 1, it.getKey()));
  std::sort(parents.begin(), parents.end(), [](const octomap::OcTreeKey& a, const octomap::OcTreeKey& b) {
    return a[0] != b[0] ? a[0] < b[0] : a[1] != b[1] ? a[1] < b[1] : a[2] < b[2];
  });
  parents.erase(std::unique(parents.begin(), parents.end()), parents.end());
  const octomap::key_type step = static_cast<octomap::key_type>(1u << (tree->getTreeDepth() - depth));
  const float free_value = tree->getClampingThresMinLog();
  for (const octomap::OcTreeKey& p : parents) {
    for (int c = 0; c < 8; ++c) {
      octomap::OcTreeKey k = p;
      if (c & 1) k[0] = static_cast<octomap::key_type>(k[0] + step);
      if (c & 2) k[1] = static_cast<octomap::key_type>(k[1] + step);
      if (c & 4) k[2] = static_cast<octomap::key_type>(k[2] + step);
      if (tree->search(k, depth) == nullptr) {
        // An unknown child: free at this depth (setNodeValue works on the finest cells, so
        // fill the child's finest cells; at most 8^levels of them).
        const octomap::key_type n = step;
        for (octomap::key_type z = 0; z < n; ++z)
          for (octomap::key_type y = 0; y < n; ++y)
            for (octomap::key_type x = 0; x < n; ++x)
              if (k[0] + x >= lo[0] && k[0] + x <= hi[0] && k[1] + y >= lo[1] && k[1] + y <= hi[1])
                tree->setNodeValue(octomap::OcTreeKey(static_cast<octomap::key_type>(k[0] + x),
                                                    static_cast<octomap::key_type>(k[1] + y),
                                                    static_cast<octomap::key_type>(k[2] + z)),
                                 free_value, true);
      }
    }
  }
  tree->updateInnerOccupancy();
  tree->prune();
}

// Scans -> one OcTree per tile (log-odds, lazily updated), then the tiles' blobs.
class Integrator {
 public:
  explicit Integrator(const OccupancyOptions& options) : options_(options), scratch_(options.resolution_m) {}

  void Add(const ScanInMap& scan, OccupancyBuildSummary* s) {
    const double r = options_.resolution_m;
    // The scan in a frame anchored at the sensor's voxel corner, so its keys map to global voxel
    // indices exactly: g = key - 32768 + s.
    Eigen::Matrix<std::int64_t, 3, 1> s_index;
    for (int a = 0; a < 3; ++a) s_index[a] = FloorDiv(scan.origin_M[a], r);
    const Eigen::Vector3d o = s_index.cast<double>() * r;
    const double min_range2 = options_.min_range_m * options_.min_range_m;
    octomap::Pointcloud cloud;
    cloud.reserve(scan.points_M.size());
    for (const Eigen::Vector3f& p : scan.points_M) {
      if (!p.allFinite()) continue;
      if ((p.cast<double>() - scan.origin_M).squaredNorm() < min_range2) continue;
      const Eigen::Vector3d q = p.cast<double>() - o;
      cloud.push_back(static_cast<float>(q.x()), static_cast<float>(q.y()), static_cast<float>(q.z()));
    }
    s->rays += cloud.size();
    const Eigen::Vector3d so = scan.origin_M - o;
    free_keys_.clear(), occupied_keys_.clear();
    scratch_.computeDiscreteUpdate(
        cloud, octomap::point3d(static_cast<float>(so.x()), static_cast<float>(so.y()), static_cast<float>(so.z())),
        free_keys_, occupied_keys_, options_.max_range_m);
    const double zmin = scan.origin_M.z() + options_.min_height_m, zmax = scan.origin_M.z() + options_.max_height_m;
    auto integrate = [&](const octomap::KeySet& keys, bool occupied) {
      for (const octomap::OcTreeKey& k : keys) {
        std::int64_t g[3];
        for (int a = 0; a < 3; ++a) g[a] = static_cast<std::int64_t>(k[a]) - kKeyCentre + s_index[a];
        const double cz = (static_cast<double>(g[2]) + 0.5) * r;
        if (cz < zmin || cz > zmax) continue;
        const TileKey2 t{FloorDiv((static_cast<double>(g[0]) + 0.5) * r, options_.tile_m),
                         FloorDiv((static_cast<double>(g[1]) + 0.5) * r, options_.tile_m)};
        std::unique_ptr<octomap::OcTree>& tree = trees_[t];
        if (!tree) tree = std::make_unique<octomap::OcTree>(r);
        const std::int64_t cx = CentreIndex(t.ix, options_.tile_m, r), cy = CentreIndex(t.iy, options_.tile_m, r);
        const std::int64_t lk[3] = {g[0] - cx + kKeyCentre, g[1] - cy + kKeyCentre, g[2] + kKeyCentre};
        if (lk[2] < 1 || lk[2] >= 2 * kKeyCentre - 1) continue;
        tree->updateNode(octomap::OcTreeKey(static_cast<octomap::key_type>(lk[0]),
                                            static_cast<octomap::key_type>(lk[1]),
                                            static_cast<octomap::key_type>(lk[2])),
                         occupied, true);
      }
    };
    integrate(free_keys_, false);
    integrate(occupied_keys_, true);
    ++s->scans_used;
    if (s->scans_used % 10 == 0)  // keeps the trees small while building
      for (auto& [key, tree] : trees_) tree->updateInnerOccupancy(), tree->prune();
  }

  void CoarsenFree(const TileKey2& t, octomap::OcTree* tree) const {
    const double r = options_.resolution_m;
    std::int64_t lo[2], hi[2];
    TileIndexRange(t.ix, options_.tile_m, r, &lo[0], &hi[0]);
    TileIndexRange(t.iy, options_.tile_m, r, &lo[1], &hi[1]);
    const std::int64_t centre[2] = {CentreIndex(t.ix, options_.tile_m, r), CentreIndex(t.iy, options_.tile_m, r)};
    for (int a = 0; a < 2; ++a) lo[a] += kKeyCentre - centre[a] + 1, hi[a] += kKeyCentre - centre[a] - 1;
    unsigned levels = 0;
    while (r * (1u << (levels + 1)) <= options_.free_cell_m + 1e-9 && levels < 4) ++levels;
    for (unsigned l = 0; l < levels; ++l) CoarsenFreeAt(tree, tree->getTreeDepth() - l, lo, hi);
  }

  bool Finish(SessionId session, VertexId vertex, std::vector<GenericElement>* blobs, OccupancyBuildSummary* s,
              std::string* error) {
    const double r = options_.resolution_m;
    for (auto& [t, tree] : trees_) {
      tree->updateInnerOccupancy();
      tree->toMaxLikelihood();
      tree->prune();
      CoarsenFree(t, tree.get());
      std::ostringstream out;
      tree->writeBinaryData(out);
      const std::string bytes = out.str();
      if (bytes.size() > kMaxTreeBytes)
        return Fail(error, "occupancy: a tile's tree exceeds 64 MiB (use a coarser resolution)");
      uLongf packed_len = compressBound(static_cast<uLong>(bytes.size()));
      std::vector<std::uint8_t> data(kHeaderBytes + packed_len, 0);
      if (compress2(data.data() + kHeaderBytes, &packed_len, reinterpret_cast<const Bytef*>(bytes.data()),
                    static_cast<uLong>(bytes.size()), Z_BEST_COMPRESSION) != Z_OK)
        return Fail(error, "occupancy: zlib could not compress a tile's tree");
      data.resize(kHeaderBytes + packed_len);
      std::memcpy(data.data(), kMagic, 4);
      data[4] = kVersion;
      Put<double>(&data, 8, r);
      Put<double>(&data, 16, options_.tile_m);
      Put<std::int64_t>(&data, 24, t.ix);
      Put<std::int64_t>(&data, 32, t.iy);
      const std::int64_t cx = CentreIndex(t.ix, options_.tile_m, r), cy = CentreIndex(t.iy, options_.tile_m, r);
      Put<std::int64_t>(&data, 40, cx);
      Put<std::int64_t>(&data, 48, cy);
      Put<std::uint32_t>(&data, 64, static_cast<std::uint32_t>(bytes.size()));
      Put<std::uint32_t>(&data, 68,
                         static_cast<std::uint32_t>(crc32(0L, reinterpret_cast<const Bytef*>(bytes.data()),
                                                          static_cast<uInt>(bytes.size()))));
      // The box: the union of the leaves' cubes (a voxel may reach half a cell beyond the tile).
      Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::max()), hi = -lo;
      for (auto it = tree->begin_leafs(), end = tree->end_leafs(); it != end; ++it) {
        const octomap::OcTreeKey k = it.getIndexKey();
        const double size = r * static_cast<double>(std::int64_t{1} << (16 - it.getDepth()));
        const Eigen::Vector3d corner((static_cast<double>(k[0]) - kKeyCentre + cx) * r,
                                     (static_cast<double>(k[1]) - kKeyCentre + cy) * r,
                                     (static_cast<double>(k[2]) - kKeyCentre) * r);
        lo = lo.cwiseMin(corner), hi = hi.cwiseMax(corner + Eigen::Vector3d::Constant(size));
        (tree->isNodeOccupied(*it) ? s->occupied_leaves : s->free_leaves)++;
      }
      if (lo.x() > hi.x()) continue;  // nothing in the tile after all
      GenericElement e;
      e.session = session;
      e.source_vertex = vertex;
      e.layer = kOccupancyLayer;
      e.box_min = lo - Eigen::Vector3d::Constant(0.01);
      e.box_max = hi + Eigen::Vector3d::Constant(0.01);
      e.data = std::move(data);
      s->bytes += e.data.size();
      ++s->tiles;
      blobs->push_back(std::move(e));
    }
    trees_.clear();
    return true;
  }

 private:
  OccupancyOptions options_;
  octomap::OcTree scratch_;
  octomap::KeySet free_keys_, occupied_keys_;
  std::map<TileKey2, std::unique_ptr<octomap::OcTree>> trees_;
};

}  // namespace

struct OccupancyBlobBuilder::Impl : Integrator {
  using Integrator::Integrator;
};

OccupancyBlobBuilder::OccupancyBlobBuilder(const OccupancyOptions& options) : impl_(std::make_unique<Impl>(options)) {}
OccupancyBlobBuilder::~OccupancyBlobBuilder() = default;
void OccupancyBlobBuilder::Add(const ScanInMap& scan, OccupancyBuildSummary* summary) { impl_->Add(scan, summary); }
bool OccupancyBlobBuilder::Finish(SessionId session, VertexId vertex, std::vector<GenericElement>* blobs,
                                  OccupancyBuildSummary* summary, std::string* error) {
  return impl_->Finish(session, vertex, blobs, summary, error);
}

bool BuildOccupancyBlobs(const std::vector<ScanInMap>& scans, const OccupancyOptions& options, SessionId session,
                         VertexId vertex, std::vector<GenericElement>* blobs, OccupancyBuildSummary* summary,
                         std::string* error) {
  const auto start = std::chrono::steady_clock::now();
  std::string why;
  if (!options.IsValid(&why)) return Fail(error, "occupancy options: " + why);
  OccupancyBuildSummary s;
  s.scans = scans.size();
  Integrator integrator(options);
  for (const ScanInMap& scan : scans) {
    if (!scan.origin_M.allFinite()) return Fail(error, "occupancy: a scan origin is not finite");
    integrator.Add(scan, &s);
  }
  if (!integrator.Finish(session, vertex, blobs, &s, error)) return false;
  s.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (summary) *summary = s;
  return true;
}

std::map<TileKey2, std::shared_ptr<const OccupancyGrid>> DecodeTiles(const std::vector<GenericElement>& elements,
                                                                    std::vector<std::string>* problems) {
  std::map<TileKey2, std::vector<const GenericElement*>> by_tile;
  std::vector<std::int64_t> seen;
  for (const GenericElement& e : elements) {
    if (e.id.valid()) {  // a query over tiles can give an element twice
      if (std::find(seen.begin(), seen.end(), e.id.value) != seen.end()) continue;
      seen.push_back(e.id.value);
    }
    Header h;
    if (e.data.size() < kHeaderBytes || std::memcmp(e.data.data(), kMagic, 4) != 0) {
      if (problems)
        problems->push_back("occupancy element " + std::to_string(e.id.value) + " (session " +
                            std::to_string(e.session.value) + "): not an occupancy blob (no MZOC header)");
      continue;
    }
    by_tile[TileKey2{Get<std::int64_t>(e.data, 24), Get<std::int64_t>(e.data, 32)}].push_back(&e);
  }
  std::map<TileKey2, std::shared_ptr<const OccupancyGrid>> out;
  for (const auto& [key, blobs] : by_tile) {
    std::shared_ptr<const OccupancyGrid> g = OccupancyGrid::Decode(blobs, problems);
    if (g) out[key] = std::move(g);
  }
  return out;
}

bool ExportOccupancy(const std::vector<GenericElement>& elements, const std::string& path, bool bt,
                     OccupancyExportSummary* summary, std::vector<std::string>* problems, std::string* error) {
  std::vector<std::string> own;
  const auto tiles = DecodeTiles(elements, &own);
  OccupancyExportSummary s;
  s.skipped_blobs = own.size();
  if (problems) problems->insert(problems->end(), own.begin(), own.end());
  if (tiles.empty()) return Fail(error, "no occupancy tile decodes (" + std::to_string(own.size()) + " blobs skipped)");
  const double r = tiles.begin()->second->resolution_m();
  std::vector<Eigen::Vector3d> centres;
  for (const auto& [key, grid] : tiles) {
    if (grid->resolution_m() != r) {
      if (problems) problems->push_back("a tile of another resolution: left out of the export");
      continue;
    }
    ++s.tiles;
    // Walk the tile's cells and keep the occupied ones.
    std::int64_t lo[3], n[3];
    grid->Bounds(lo, n);
    for (std::int64_t k = lo[2]; k < lo[2] + n[2]; ++k)
      for (std::int64_t j = lo[1]; j < lo[1] + n[1]; ++j)
        for (std::int64_t i = lo[0]; i < lo[0] + n[0]; ++i)
          if (grid->At(i, j, k) == OccupancyGrid::kOccupied)
            centres.emplace_back((i + 0.5) * r, (j + 0.5) * r, (k + 0.5) * r);
  }
  s.occupied_voxels = centres.size();
  if (bt) {
    octomap::OcTree tree(r);
    for (const Eigen::Vector3d& c : centres) {
      octomap::OcTreeKey key;
      if (!tree.coordToKeyChecked(c.x(), c.y(), c.z(), key))
        return Fail(error, "the map reaches beyond an OcTree's extent at " + std::to_string(r) +
                               " m (+-" + std::to_string(32768 * r) + " m around M's origin)");
      tree.updateNode(key, true, true);
    }
    tree.updateInnerOccupancy();
    tree.toMaxLikelihood();
    tree.prune();
    if (!tree.writeBinary(path)) return Fail(error, path + ": cannot write the .bt file");
  } else {
    std::ofstream out(path, std::ios::binary);
    if (!out) return Fail(error, path + ": cannot open for writing");
    out << "ply\nformat binary_little_endian 1.0\ncomment MOZARD occupancy: occupied voxel centres, edge " << r
        << " m\nelement vertex " << centres.size() << "\nproperty float x\nproperty float y\nproperty float z\n"
        << "end_header\n";
    for (const Eigen::Vector3d& c : centres) {
      const float xyz[3] = {static_cast<float>(c.x()), static_cast<float>(c.y()), static_cast<float>(c.z())};
      out.write(reinterpret_cast<const char*>(xyz), sizeof(xyz));
    }
    if (!out) return Fail(error, path + ": write failed");
  }
  if (summary) *summary = s;
  return true;
}

}  // namespace mozard::occupancy
