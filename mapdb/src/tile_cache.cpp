// TileCache: decoded tiles in memory, LRU within a byte budget, prefetching on a background thread.
#include "mozard/mapdb/tile_cache.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>

#include "store_impl.h"

namespace mozard::mapdb {

using internal::Box;

/// Element indexes by grid cell of the tile (compressed rows: the items of cell c are
/// items[start[c] .. start[c + 1])). An element is listed in every cell its box meets.
struct CellIndex {
  std::vector<std::uint32_t> start;
  std::vector<std::uint32_t> items;
};

struct TileCache::Tile {
  internal::BoxedResult elements;
  CellIndex splines, points, landmarks, generic;
  double x0 = 0, y0 = 0, cell = 1;  ///< the tile's corner and the cell edge [m]
  int cells = 1;                    ///< cells per axis
  std::vector<MapVertex> vertices;
  std::int64_t bytes = 0;

  /// Cell column/row of a coordinate, clamped to the tile.
  int CellX(double x) const { return Clamp((x - x0) / cell); }
  int CellY(double y) const { return Clamp((y - y0) / cell); }
  int Clamp(double c) const {
    if (!(c >= 0)) return 0;
    return c >= cells ? cells - 1 : static_cast<int>(c);
  }
  void Build(const std::vector<Box>& boxes, CellIndex* index) const {
    const std::size_t n_cells = static_cast<std::size_t>(cells) * static_cast<std::size_t>(cells);
    std::vector<std::uint32_t> count(n_cells + 1, 0);
    auto each_cell = [&](const Box& b, auto&& f) {
      const int cx0 = CellX(b[0]), cx1 = CellX(b[2]), cy0 = CellY(b[1]), cy1 = CellY(b[3]);
      for (int cy = cy0; cy <= cy1; ++cy) {
        for (int cx = cx0; cx <= cx1; ++cx) f(static_cast<std::size_t>(cy * cells + cx));
      }
    };
    for (const Box& b : boxes) each_cell(b, [&](std::size_t c) { ++count[c + 1]; });
    for (std::size_t c = 0; c < n_cells; ++c) count[c + 1] += count[c];
    index->start = count;
    index->items.resize(count[n_cells]);
    for (std::size_t i = 0; i < boxes.size(); ++i) {
      each_cell(boxes[i],
                [&](std::size_t c) { index->items[count[c]++] = static_cast<std::uint32_t>(i); });
    }
  }
};

namespace {

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

bool Wanted(const std::vector<std::string>& layers, const std::string& name) {
  return layers.empty() || std::find(layers.begin(), layers.end(), name) != layers.end();
}

std::int64_t EstimateBytes(const internal::BoxedResult& e, const std::vector<MapVertex>& v) {
  std::int64_t b = 0;
  const auto box = static_cast<std::int64_t>(sizeof(Box));
  for (const auto& s : e.result.curb_splines) {
    b += static_cast<std::int64_t>(sizeof(CurbSpline) + s.knots.capacity() * sizeof(double) +
                                   s.control_points.capacity() * sizeof(Eigen::Vector3d)) +
         box;
  }
  for (const auto& p : e.result.curb_points) {
    b += static_cast<std::int64_t>(sizeof(CurbPoints) +
                                   p.points.capacity() * sizeof(Eigen::Vector3f)) +
         box;
  }
  for (const auto& l : e.result.landmarks) {
    b += static_cast<std::int64_t>(sizeof(VisualLandmark) + l.descriptors.capacity()) + box;
  }
  for (const auto& g : e.result.generic) {
    b +=
        static_cast<std::int64_t>(sizeof(GenericElement) + g.data.capacity() + g.layer.capacity()) +
        box + 8;
  }
  b += static_cast<std::int64_t>(v.capacity() * sizeof(MapVertex));
  return b + 256;
}

std::int64_t IndexBytes(const CellIndex& i) {
  return static_cast<std::int64_t>((i.start.capacity() + i.items.capacity()) *
                                   sizeof(std::uint32_t));
}

}  // namespace

void QueryView::clear() {
  curb_splines.clear();
  curb_points.clear();
  landmarks.clear();
  generic.clear();
  tiles.clear();
}

std::string TileCacheStats::BriefReport() const {
  char buf[256];
  std::snprintf(buf, sizeof(buf),
                "tile cache: %lld hits, %lld misses (%lld waited for the prefetcher), %lld "
                "prefetched, %lld evicted, %lld tiles, %.1f MiB, %lld reloads",
                static_cast<long long>(hits), static_cast<long long>(misses),
                static_cast<long long>(waits),
                static_cast<long long>(prefetched), static_cast<long long>(evicted),
                static_cast<long long>(tiles), static_cast<double>(bytes) / (1 << 20),
                static_cast<long long>(reloads));
  return buf;
}

bool TileCacheOptions::IsValid(std::string* error) const {
  if (byte_budget <= 0) return SetError(error, "byte_budget: must be > 0");
  if (!(prefetch_radius_m >= 0)) return SetError(error, "prefetch_radius_m: must be >= 0");
  if (!(lookahead_s >= 0)) return SetError(error, "lookahead_s: must be >= 0");
  if (!(min_lookahead_m >= 0)) return SetError(error, "min_lookahead_m: must be >= 0");
  if (index_cells < 1 || index_cells > 64) return SetError(error, "index_cells: must be in [1, 64]");
  if (connection.busy_timeout_ms < 0) return SetError(error, "busy_timeout_ms: must be >= 0");
  return true;
}

TileCache::TileCache() = default;
TileCache::~TileCache() { Close(); }

bool TileCache::Open(const std::string& path, const TileCacheOptions& options, std::string* error) {
  Close();
  if (!options.IsValid(error)) return false;
  options_ = options;
  if (!foreground_.Open(path, OpenMode::kReadOnly, error, options.connection)) return false;
  if (!background_.Open(path, OpenMode::kReadOnly, error, options.connection)) {
    foreground_.Close();
    return false;
  }
  data_version_ = foreground_.DataVersion();
  stop_ = false;
  if (options_.background_thread) thread_ = std::thread([this] { PrefetchLoop(); });
  return true;
}

void TileCache::Close() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
    queue_.clear();
  }
  queue_cv_.notify_all();
  loaded_cv_.notify_all();
  if (thread_.joinable()) thread_.join();
  std::lock_guard<std::mutex> lock(mutex_);
  tiles_.clear();
  lru_.clear();
  stats_ = TileCacheStats();
  foreground_.Close();
  background_.Close();
}

const MapInfo& TileCache::info() const { return foreground_.info(); }

bool TileCache::GetGeoReference(GeoReference* origin) const {
  if (!foreground_.info().geo_reference) return false;
  *origin = *foreground_.info().geo_reference;
  return true;
}

TileCacheStats TileCache::stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  TileCacheStats s = stats_;
  s.tiles = static_cast<std::int64_t>(tiles_.size());
  return s;
}

bool TileCache::LoadTile(const MapStore& store, TileKey key, Tile* tile, std::string* error) const {
  Box box;
  store.TileBounds(key, &box[0], &box[1], &box[2], &box[3]);
  if (!store.impl()->RefreshLayers(error)) return false;
  std::set<std::int64_t> layer_ids;
  bool none = false;
  store.impl()->ResolveLayers(options_.layers, &layer_ids, &none);
  if (!none && !store.impl()->QueryBox(box, layer_ids, {}, nullptr, &tile->elements.result,
                                       &tile->elements, error)) {
    return false;
  }
  std::vector<MapVertex> vertices;
  if (!store.impl()->VerticesInBox(box, {}, &vertices, error)) return false;
  for (auto& v : vertices) {
    const Eigen::Vector3d& t = v.T_MB.translation();
    if (store.TileOf(t.x(), t.y()) == key) tile->vertices.push_back(std::move(v));
  }
  tile->x0 = box[0];
  tile->y0 = box[1];
  tile->cells = options_.index_cells;
  tile->cell = (box[2] - box[0]) / options_.index_cells;
  tile->Build(tile->elements.spline_boxes, &tile->splines);
  tile->Build(tile->elements.points_boxes, &tile->points);
  tile->Build(tile->elements.landmark_boxes, &tile->landmarks);
  tile->Build(tile->elements.generic_boxes, &tile->generic);
  tile->bytes = EstimateBytes(tile->elements, tile->vertices) + IndexBytes(tile->splines) +
                IndexBytes(tile->points) + IndexBytes(tile->landmarks) + IndexBytes(tile->generic);
  return true;
}

void TileCache::InsertTile(TileKey key, TilePtr tile, bool prefetch) const {
  std::vector<TilePtr> victims;  // freed after the lock is released (thousands of elements)
  std::lock_guard<std::mutex> lock(mutex_);
  if (tiles_.count(key)) return;
  lru_.push_front(key);
  tiles_[key] = {tile, lru_.begin()};
  stats_.bytes += tile->bytes;
  if (prefetch) stats_.prefetched++;
  while (stats_.bytes > options_.byte_budget && lru_.size() > 1) {
    const TileKey victim = lru_.back();
    lru_.pop_back();
    auto it = tiles_.find(victim);
    stats_.bytes -= it->second.first->bytes;
    victims.push_back(std::move(it->second.first));
    tiles_.erase(it);
    stats_.evicted++;
  }
}

TileCache::TilePtr TileCache::GetTile(TileKey key, bool prefetch, std::string* error) const {
  {
    std::unique_lock<std::mutex> lock(mutex_);
    auto it = tiles_.find(key);
    if (it != tiles_.end()) {
      if (!prefetch) {
        stats_.hits++;
        lru_.splice(lru_.begin(), lru_, it->second.second);
      }
      return it->second.first;
    }
    if (!prefetch) stats_.misses++;
    // The prefetcher is loading it: wait rather than load it twice (and compete for the disk).
    if (loading_.count(key)) {
      stats_.waits++;
      loaded_cv_.wait(lock, [&] { return stop_ || !loading_.count(key); });
      it = tiles_.find(key);
      if (it != tiles_.end()) {
        lru_.splice(lru_.begin(), lru_, it->second.second);
        return it->second.first;
      }
    }
    // Load it here; the prefetcher need not.
    auto queued = std::find(queue_.begin(), queue_.end(), key);
    if (queued != queue_.end()) {
      queue_.erase(queued);
      if (queue_.empty() && !busy_) idle_cv_.notify_all();
    }
  }
  auto tile = std::make_shared<Tile>();
  {
    std::lock_guard<std::mutex> lock(fg_mutex_);
    if (!foreground_.is_open()) {
      SetError(error, "tile cache not open");
      return nullptr;
    }
    if (!LoadTile(foreground_, key, tile.get(), error)) return nullptr;
  }
  InsertTile(key, tile, false);
  return tile;
}

std::vector<TileKey> TileCache::TilesMeeting(const Disc& disc) const {
  std::vector<TileKey> keys;
  if (!foreground_.is_open()) return keys;
  const TileKey lo = foreground_.TileOf(disc.x - disc.radius, disc.y - disc.radius);
  const TileKey hi = foreground_.TileOf(disc.x + disc.radius, disc.y + disc.radius);
  for (std::int64_t ix = lo.ix; ix <= hi.ix; ++ix) {
    for (std::int64_t iy = lo.iy; iy <= hi.iy; ++iy) {
      double x0, y0, x1, y1;
      foreground_.TileBounds({ix, iy}, &x0, &y0, &x1, &y1);
      if (BoxMeetsDisc(x0, y0, x1, y1, disc)) keys.push_back({ix, iy});
    }
  }
  return keys;
}

bool TileCache::AllCached(const ElementQuery& query) const {
  if (options_.layers.empty()) return true;
  if (query.layers.empty()) return false;
  for (const auto& l : query.layers) {
    if (!Wanted(options_.layers, l)) return false;
  }
  return true;
}

bool TileCache::View(const ElementQuery& query, QueryView* view, std::string* error) const {
  view->clear();
  if (!foreground_.is_open()) return SetError(error, "tile cache not open");
  if (!(query.disc.radius >= 0)) return SetError(error, "query radius must be >= 0");
  if (!AllCached(query)) return SetError(error, "the query asks for layers the cache does not hold");
  const Disc& d = query.disc;
  const std::vector<TileKey> keys = TilesMeeting(d);
  if (keys.empty()) return true;
  const TileKey qlo = foreground_.TileOf(d.x - d.radius, d.y - d.radius);
  std::set<std::int64_t> sessions;
  for (SessionId s : query.sessions) sessions.insert(s.value);
  // An element whose box spans tiles is reported by the first of the query's tiles it meets.
  auto first_tile = [&](const Box& b) {
    const TileKey t = foreground_.TileOf(b[0], b[1]);
    return TileKey{std::max(t.ix, qlo.ix), std::max(t.iy, qlo.iy)};
  };
  const bool splines = Wanted(query.layers, layers::kCurbSplines);
  const bool points = Wanted(query.layers, layers::kCurbPoints);
  const bool landmarks = Wanted(query.layers, layers::kLandmarks);
  bool generic = query.layers.empty();
  for (const auto& l : query.layers) {
    generic = generic || (l != layers::kCurbSplines && l != layers::kCurbPoints &&
                          l != layers::kLandmarks);
  }
  for (TileKey key : keys) {
    TilePtr tile = GetTile(key, false, error);
    if (!tile) return false;
    view->tiles.push_back(tile);
    const Tile& t = *tile;
    const internal::BoxedResult& e = t.elements;
    const int qcx0 = t.CellX(d.x - d.radius), qcx1 = t.CellX(d.x + d.radius);
    const int qcy0 = t.CellY(d.y - d.radius), qcy1 = t.CellY(d.y + d.radius);
    // The elements in the cells the disc's square meets, each once (in the first of those cells
    // it is listed in, and in the first of the query's tiles its box meets), whose box meets the
    // disc, of the wanted sessions.
    auto collect = [&](const auto& elements, const std::vector<Box>& boxes,
                       const CellIndex& index, auto&& extra, auto* out) {
      for (int cy = qcy0; cy <= qcy1; ++cy) {
        for (int cx = qcx0; cx <= qcx1; ++cx) {
          const std::size_t c = static_cast<std::size_t>(cy * t.cells + cx);
          for (std::uint32_t k = index.start[c]; k < index.start[c + 1]; ++k) {
            const std::uint32_t i = index.items[k];
            const Box& b = boxes[i];
            if (std::max(t.CellX(b[0]), qcx0) != cx || std::max(t.CellY(b[1]), qcy0) != cy) {
              continue;
            }
            const auto& x = elements[i];
            if ((sessions.empty() || sessions.count(x.session.value)) &&
                BoxMeetsDisc(b[0], b[1], b[2], b[3], d) && first_tile(b) == key && extra(x)) {
              out->push_back(&x);
            }
          }
        }
      }
    };
    auto any = [](const auto&) { return true; };
    if (splines) collect(e.result.curb_splines, e.spline_boxes, t.splines, any, &view->curb_splines);
    if (points) collect(e.result.curb_points, e.points_boxes, t.points, any, &view->curb_points);
    if (landmarks) {
      collect(e.result.landmarks, e.landmark_boxes, t.landmarks, any, &view->landmarks);
    }
    if (generic) {
      collect(
          e.result.generic, e.generic_boxes, t.generic,
          [&](const GenericElement& g) { return Wanted(query.layers, g.layer); }, &view->generic);
    }
  }
  return true;
}

bool TileCache::Query(const ElementQuery& query, QueryResult* result, std::string* error) const {
  result->clear();
  if (!foreground_.is_open()) return SetError(error, "tile cache not open");
  if (!(query.disc.radius >= 0)) return SetError(error, "query radius must be >= 0");
  // Layers the cache does not hold go to the database directly.
  if (!AllCached(query)) {
    std::lock_guard<std::mutex> lock(fg_mutex_);
    return foreground_.Query(query, result, error);
  }
  QueryView view;
  if (!View(query, &view, error)) return false;
  result->curb_splines.reserve(view.curb_splines.size());
  for (const CurbSpline* x : view.curb_splines) result->curb_splines.push_back(*x);
  result->curb_points.reserve(view.curb_points.size());
  for (const CurbPoints* x : view.curb_points) result->curb_points.push_back(*x);
  result->landmarks.reserve(view.landmarks.size());
  for (const VisualLandmark* x : view.landmarks) result->landmarks.push_back(*x);
  result->generic.reserve(view.generic.size());
  for (const GenericElement* x : view.generic) result->generic.push_back(*x);
  return true;
}

QueryResult TileCache::RunQuery(const std::string& layer, const Disc& disc) const {
  ElementQuery q;
  q.disc = disc;
  q.layers = {layer};
  QueryResult r;
  std::string error;
  if (!Query(q, &r, &error)) {
    std::fprintf(stderr, "mapdb: cached query of layer '%s' failed: %s\n", layer.c_str(),
                 error.c_str());
    r.clear();
  }
  return r;
}

std::vector<MapVertex> TileCache::Vertices(const Disc& disc) const {
  std::vector<MapVertex> out;
  std::string error;
  for (TileKey key : TilesMeeting(disc)) {
    TilePtr tile = GetTile(key, false, &error);
    if (!tile) {
      std::fprintf(stderr, "mapdb: cached vertex query failed: %s\n", error.c_str());
      return {};
    }
    for (const auto& v : tile->vertices) {
      const Eigen::Vector3d& t = v.T_MB.translation();
      if (std::hypot(t.x() - disc.x, t.y() - disc.y) <= disc.radius) out.push_back(v);
    }
  }
  return out;
}

std::vector<CurbSpline> TileCache::CurbSplines(const Disc& disc) const {
  return RunQuery(layers::kCurbSplines, disc).curb_splines;
}
std::vector<CurbPoints> TileCache::CurbPointSets(const Disc& disc) const {
  return RunQuery(layers::kCurbPoints, disc).curb_points;
}
std::vector<VisualLandmark> TileCache::Landmarks(const Disc& disc) const {
  return RunQuery(layers::kLandmarks, disc).landmarks;
}
std::vector<GenericElement> TileCache::Generic(const std::string& layer, const Disc& disc) const {
  return RunQuery(layer, disc).generic;
}

bool TileCache::ReloadIfChanged() {
  std::int64_t version;
  {
    std::lock_guard<std::mutex> lock(fg_mutex_);
    if (!foreground_.is_open()) return false;
    version = foreground_.DataVersion();
  }
  decltype(tiles_) dropped;  // freed after the lock is released
  std::lock_guard<std::mutex> lock(mutex_);
  if (version == data_version_) return false;
  data_version_ = version;
  dropped.swap(tiles_);
  lru_.clear();
  stats_.bytes = 0;
  stats_.reloads++;
  return true;
}

void TileCache::UpdateVehicle(double x, double y, double yaw, double speed_mps) {
  if (!foreground_.is_open()) return;
  ReloadIfChanged();
  const double ahead =
      std::max(options_.min_lookahead_m, std::abs(speed_mps) * options_.lookahead_s);
  const double dir = speed_mps < 0 ? yaw + M_PI : yaw;
  // Discs along the way ahead, closest first.
  std::vector<TileKey> wanted;
  std::set<TileKey> seen;
  const double step = std::max(1.0, 0.5 * foreground_.info().tile_size_m);
  const int n = static_cast<int>(std::ceil(ahead / step));
  for (int i = 0; i <= n; ++i) {
    const double s = std::min(ahead, i * step);
    const Disc d{x + s * std::cos(dir), y + s * std::sin(dir), options_.prefetch_radius_m};
    for (TileKey k : TilesMeeting(d)) {
      if (seen.insert(k).second) wanted.push_back(k);
    }
  }
  // The tiles around the vehicle first (a query now needs them), then along the way ahead.
  std::stable_sort(wanted.begin(), wanted.end(), [&](TileKey a, TileKey b) {
    auto dist = [&](TileKey k) {
      double x0, y0, x1, y1;
      foreground_.TileBounds(k, &x0, &y0, &x1, &y1);
      const double dx = std::max({x0 - x, 0.0, x - x1}), dy = std::max({y0 - y, 0.0, y - y1});
      return dx * dx + dy * dy;
    };
    return dist(a) < dist(b);
  });
  std::vector<TileKey> missing;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (TileKey k : wanted) {
      if (!tiles_.count(k) && !loading_.count(k)) missing.push_back(k);
    }
    // What is queued from earlier positions and no longer wanted is dropped: when the prefetcher
    // is behind, it works on what the vehicle needs now.
    if (options_.background_thread) queue_.assign(missing.begin(), missing.end());
  }
  if (options_.background_thread) {
    queue_cv_.notify_one();
  } else {
    Prefetch(missing);
  }
}

void TileCache::Prefetch(const std::vector<TileKey>& keys) {
  for (TileKey key : keys) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (tiles_.count(key)) continue;
    }
    auto tile = std::make_shared<Tile>();
    std::string error;
    std::int64_t version_before;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      version_before = data_version_;
    }
    const MapStore& store = options_.background_thread ? background_ : foreground_;
    bool ok;
    if (options_.background_thread) {
      ok = LoadTile(store, key, tile.get(), &error);
    } else {
      std::lock_guard<std::mutex> lock(fg_mutex_);
      ok = LoadTile(store, key, tile.get(), &error);
    }
    if (!ok) {
      std::fprintf(stderr, "mapdb: prefetching tile (%lld, %lld) failed: %s\n",
                   static_cast<long long>(key.ix), static_cast<long long>(key.iy), error.c_str());
      continue;
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (data_version_ != version_before) continue;  // dropped meanwhile: stale
    }
    InsertTile(key, tile, true);
  }
}

void TileCache::PrefetchLoop() {
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    queue_cv_.wait(lock, [this] { return stop_ || !queue_.empty(); });
    if (stop_) break;
    const TileKey key = queue_.front();
    queue_.pop_front();
    if (tiles_.count(key)) {
      if (queue_.empty()) idle_cv_.notify_all();
      continue;
    }
    busy_ = true;
    loading_.insert(key);
    lock.unlock();
    Prefetch({key});
    lock.lock();
    loading_.erase(key);
    loaded_cv_.notify_all();
    busy_ = false;
    if (queue_.empty()) idle_cv_.notify_all();
  }
  busy_ = false;
  idle_cv_.notify_all();
}

void TileCache::WaitForPrefetch() {
  if (!options_.background_thread) return;
  std::unique_lock<std::mutex> lock(mutex_);
  idle_cv_.wait(lock, [this] { return stop_ || (queue_.empty() && !busy_); });
}

}  // namespace mozard::mapdb
