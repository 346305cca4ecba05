// Pole extraction: ground by cells, an occupancy slab, isolated small components, their columns.
// See pole_extractor.h for the recipe and docs/poles.md for the figures.
#include "mozard/poles/pole_extractor.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <sstream>

#include "mozard/core/config.h"

namespace mozard::poles {
namespace {

constexpr double kBinM = 0.25;  // height bins of a cell's column
constexpr int kBins = 32;       // 0 .. 8 m above ground
// How far in front of a candidate its line of sight must be free at its heights [m].
constexpr double kEdgeOnDepthM = 3.0;

bool Fail(std::string* error, const std::string& text) {
  if (error) *error = text;
  return false;
}

struct Cell {
  std::uint32_t heights = 0;  // bit b: a point at [b, b+1) * kBinM above ground
  std::int32_t label = -1;    // the last layer component that took it (ids grow layer by layer)
  std::int32_t segment = -1;  // the last small isolated layer component over it (for the chains)
  std::int32_t pole = -1;     // the accepted chain it belongs to
};

// A small, isolated component of one layer: a piece of a pole.
struct Segment {
  int layer = 0;
  int min_ix = 0, max_ix = 0, min_iy = 0, max_iy = 0;
  std::uint32_t heights = 0;  // the bins its cells fill within the layer
  std::int32_t chain = -1;
};

// Segments stacked over each other: a pole candidate, with its sums over its points.
struct Chain {
  int first_layer = 0, last_layer = 0;
  int min_ix = 0, max_ix = 0, min_iy = 0, max_iy = 0;
  std::uint32_t isolated = 0;  // the bins of its segments
  double ground_z = 0;
  double sum_x = 0, sum_y = 0;
  double n = 0;
  double perp_min = std::numeric_limits<double>::max(), perp_max = -std::numeric_limits<double>::max();
  double dir_x = 1, dir_y = 0;  // unit bearing from the sensor to the footprint's centre
  double height = 0, coverage = 0, clearness = 0;
  bool accepted = false;
};

// The layers in which isolation is judged: runs of `bins` height bins from slab_min_m up to
// slab_max_m (the last one may be shorter).
struct Layers {
  int first_bin = 0, last_bin = 0, bins = 1, count = 0;
  std::uint32_t Mask(int layer) const {
    const int lo = first_bin + layer * bins, hi = std::min(last_bin, lo + bins - 1);
    return static_cast<std::uint32_t>((2ull << hi) - (1ull << lo));
  }
};

Layers MakeLayers(const PoleExtractorOptions& o) {
  Layers l;
  l.first_bin = static_cast<int>(std::floor(o.slab_min_m / kBinM + 1e-9));
  l.last_bin = std::min(kBins - 1, static_cast<int>(std::ceil(o.slab_max_m / kBinM - 1e-9)) - 1);
  l.bins = std::max(1, static_cast<int>(std::lround(o.layer_m / kBinM)));
  l.count = (l.last_bin - l.first_bin + l.bins) / l.bins;
  return l;
}

int LowestBit(std::uint32_t m) { return m == 0 ? -1 : __builtin_ctz(m); }
int HighestBit(std::uint32_t m) { return m == 0 ? -1 : 31 - __builtin_clz(m); }

}  // namespace

bool PoleExtractorOptions::IsValid(std::string* error) const {
  if (!(max_range_m > 0 && max_range_m <= 200)) return Fail(error, "max_range_m: must be in (0, 200]");
  if (!(min_range_m >= 0 && min_range_m < max_range_m))
    return Fail(error, "min_range_m: must be >= 0 and < max_range_m");
  if (!(ground_cell_m >= 0.5 && ground_cell_m <= 10)) return Fail(error, "ground_cell_m: must be in [0.5, 10]");
  if (!(cell_m >= 0.05 && cell_m <= 1.0)) return Fail(error, "cell_m: must be in [0.05, 1]");
  if (!(max_range_m / cell_m <= 4000)) return Fail(error, "cell_m: max_range_m / cell_m must be <= 4000");
  if (!(slab_min_m >= 0)) return Fail(error, "slab_min_m: must be >= 0");
  if (!(slab_max_m > slab_min_m + cell_m && slab_max_m <= kBins * kBinM))
    return Fail(error, "slab_max_m: must be > slab_min_m + cell_m and <= 8");
  if (!(layer_m >= kBinM && layer_m <= slab_max_m - slab_min_m))
    return Fail(error, "layer_m: must be in [0.25, slab_max_m - slab_min_m]");
  if (!(min_isolated_m >= 0 && min_isolated_m <= slab_max_m - slab_min_m))
    return Fail(error, "min_isolated_m: must be in [0, slab_max_m - slab_min_m]");
  if (!(max_diameter_m >= cell_m && max_diameter_m <= 5)) return Fail(error, "max_diameter_m: must be in [cell_m, 5]");
  if (!(isolation_m >= 0 && isolation_m <= 5)) return Fail(error, "isolation_m: must be in [0, 5]");
  if (!(max_neighbour_share >= 0 && max_neighbour_share < 1))
    return Fail(error, "max_neighbour_share: must be in [0, 1)");
  if (!(min_height_m > 0 && min_height_m <= kBins * kBinM)) return Fail(error, "min_height_m: must be in (0, 8]");
  if (!(max_base_m >= 0 && max_base_m < slab_max_m)) return Fail(error, "max_base_m: must be >= 0 and < slab_max_m");
  if (!(max_gap_m >= 0 && max_gap_m <= 4)) return Fail(error, "max_gap_m: must be in [0, 4]");
  if (!(min_confidence >= 0 && min_confidence <= 1)) return Fail(error, "min_confidence: must be in [0, 1]");
  return true;
}

void ReadOptions(config::Section& section, PoleExtractorOptions* o) {
  section.Get("max_range_m", &o->max_range_m);
  section.Get("min_range_m", &o->min_range_m);
  section.Get("ground_cell_m", &o->ground_cell_m);
  section.Get("cell_m", &o->cell_m);
  section.Get("slab_min_m", &o->slab_min_m);
  section.Get("slab_max_m", &o->slab_max_m);
  section.Get("layer_m", &o->layer_m);
  section.Get("min_isolated_m", &o->min_isolated_m);
  section.Get("max_diameter_m", &o->max_diameter_m);
  section.Get("isolation_m", &o->isolation_m);
  section.Get("max_neighbour_share", &o->max_neighbour_share);
  section.Get("min_height_m", &o->min_height_m);
  section.Get("max_base_m", &o->max_base_m);
  section.Get("max_gap_m", &o->max_gap_m);
  section.Get("min_confidence", &o->min_confidence);
  section.Validate([o](std::string* e) { return o->IsValid(e); });
}

std::string PoleExtractionSummary::BriefReport() const {
  std::ostringstream s;
  s << input_points << " points (" << used_points << " in range";
  if (non_finite_points > 0) s << ", " << non_finite_points << " not finite, skipped";
  s << "), " << components << " layer components, " << candidates << " stacks, " << poles
    << " poles (dropped: " << too_wide << " too wide, " << not_isolated << " not isolated, " << edge_on
    << " edge-on, " << too_short << " too short or gappy, " << low_confidence
    << " low confidence)";
  return s.str();
}

struct PoleExtractor::Grids {
  // Ground: lowest z per ground cell, then the lowest of each cell and its 8 neighbours.
  int ground_n = 0;
  std::vector<float> ground_min, ground;
  // Occupancy: cells within max_range; touched cells are reset after each scan.
  int n = 0;
  std::vector<Cell> cells;
  std::vector<std::int32_t> touched;  // cells with a point 0..8 m above ground
  std::vector<std::int32_t> layered;  // ... of which those with a point in the layers
  // Points in range (B frame) and their ground cell.
  std::vector<float> x, y, z;
  std::vector<std::int32_t> ground_index;
  std::vector<std::int32_t> stack;
  std::vector<Segment> segments;
  std::vector<Chain> chains;
};

PoleExtractor::PoleExtractor(const PoleExtractorOptions& options)
    : options_(options), grids_(std::make_unique<Grids>()) {
  Grids& g = *grids_;
  g.ground_n = 2 * static_cast<int>(std::ceil(options_.max_range_m / options_.ground_cell_m)) + 1;
  g.ground_min.assign(static_cast<std::size_t>(g.ground_n) * g.ground_n, 0.0f);
  g.ground.assign(g.ground_min.size(), 0.0f);
  g.n = 2 * static_cast<int>(std::ceil(options_.max_range_m / options_.cell_m)) + 1;
  g.cells.assign(static_cast<std::size_t>(g.n) * g.n, Cell());
}

PoleExtractor::~PoleExtractor() = default;

std::vector<PoleDetection> PoleExtractor::Extract(const std::vector<LidarPoint>& points_L, const Pose& T_BL,
                                                  PoleExtractionSummary* summary,
                                                  std::vector<RejectedPole>* rejected) {
  if (rejected) rejected->clear();
  const PoleExtractorOptions& o = options_;
  Grids& g = *grids_;
  PoleExtractionSummary s;
  s.input_points = points_L.size();
  const Eigen::Matrix3f R = T_BL.rotationMatrix().cast<float>();
  const Eigen::Vector3f t = T_BL.translation().cast<float>();
  const float sx = t.x(), sy = t.y();  // the sensor in B
  const float max_r2 = static_cast<float>(o.max_range_m * o.max_range_m);
  const float min_r2 = static_cast<float>(o.min_range_m * o.min_range_m);
  const float inv_ground = static_cast<float>(1.0 / o.ground_cell_m);
  const int gh = g.ground_n / 2;

  // 1. Points in range, in B; the lowest z per ground cell.
  std::fill(g.ground_min.begin(), g.ground_min.end(), std::numeric_limits<float>::infinity());
  g.x.clear(), g.y.clear(), g.z.clear(), g.ground_index.clear();
  for (const LidarPoint& p : points_L) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) {
      ++s.non_finite_points;
      continue;
    }
    const Eigen::Vector3f b = R * Eigen::Vector3f(p.x, p.y, p.z) + t;
    const float dx = b.x() - sx, dy = b.y() - sy;
    const float r2 = dx * dx + dy * dy;
    if (r2 > max_r2 || r2 < min_r2) continue;
    const int gx = static_cast<int>(std::floor(dx * inv_ground)) + gh;
    const int gy = static_cast<int>(std::floor(dy * inv_ground)) + gh;
    if (gx < 0 || gy < 0 || gx >= g.ground_n || gy >= g.ground_n) continue;
    const std::int32_t gi = gy * g.ground_n + gx;
    g.ground_min[gi] = std::min(g.ground_min[gi], b.z());
    g.x.push_back(b.x()), g.y.push_back(b.y()), g.z.push_back(b.z()), g.ground_index.push_back(gi);
  }
  s.used_points = g.x.size();
  // 2. The ground of a cell: the lowest point of it and its neighbours.
  for (int cy = 0; cy < g.ground_n; ++cy) {
    for (int cx = 0; cx < g.ground_n; ++cx) {
      float m = std::numeric_limits<float>::infinity();
      for (int ny = std::max(0, cy - 1); ny <= std::min(g.ground_n - 1, cy + 1); ++ny)
        for (int nx = std::max(0, cx - 1); nx <= std::min(g.ground_n - 1, cx + 1); ++nx)
          m = std::min(m, g.ground_min[ny * g.ground_n + nx]);
      g.ground[cy * g.ground_n + cx] = m;
    }
  }

  // 3. Height bins per cell.
  const float inv_cell = static_cast<float>(1.0 / o.cell_m);
  const int ch = g.n / 2;
  const float inv_bin = static_cast<float>(1.0 / kBinM);
  auto cell_of = [&](float x, float y) {
    const int ix = static_cast<int>(std::floor((x - sx) * inv_cell)) + ch;
    const int iy = static_cast<int>(std::floor((y - sy) * inv_cell)) + ch;
    if (ix < 0 || iy < 0 || ix >= g.n || iy >= g.n) return -1;
    return iy * g.n + ix;
  };
  for (std::size_t i = 0; i < g.x.size(); ++i) {
    const float h = g.z[i] - g.ground[g.ground_index[i]];
    if (h < 0 || h >= kBins * kBinM) continue;
    const int ci = cell_of(g.x[i], g.y[i]);
    if (ci < 0) continue;
    Cell& c = g.cells[ci];
    if (c.heights == 0) g.touched.push_back(ci);
    c.heights |= 1u << static_cast<int>(h * inv_bin);
  }

  // 4. Layer by layer: 8-connected components of the cells occupied in the layer; a small one
  // with a free ring around its box is a segment, stacked on a segment of a layer below when
  // their boxes touch (across at most max_gap_m of layers without one).
  const Layers layers = MakeLayers(o);
  std::uint32_t all_layers = 0;
  for (int l = 0; l < layers.count; ++l) all_layers |= layers.Mask(l);
  g.layered.clear();
  for (std::int32_t ci : g.touched)
    if (g.cells[ci].heights & all_layers) g.layered.push_back(ci);
  const int max_cells = static_cast<int>(std::ceil(o.max_diameter_m / o.cell_m - 1e-9));
  const int iso = static_cast<int>(std::ceil(o.isolation_m / o.cell_m - 1e-9));
  const int gap_layers = static_cast<int>(std::floor(o.max_gap_m / (layers.bins * kBinM) + 1e-9));
  const double edge_m = o.max_range_m - o.max_diameter_m - o.isolation_m;
  auto centre_m = [&](int min_i, int max_i) { return (0.5 * (min_i + max_i) - ch + 0.5) * o.cell_m; };
  g.segments.clear();
  g.chains.clear();
  std::int32_t next_label = 0;
  for (int l = 0; l < layers.count; ++l) {
    const std::uint32_t mask = layers.Mask(l);
    const std::int32_t layer_first_label = next_label;
    const std::size_t layer_first_segment = g.segments.size();
    for (std::int32_t seed : g.layered) {
      if (!(g.cells[seed].heights & mask) || g.cells[seed].label >= layer_first_label) continue;
      const std::int32_t id = next_label++;
      ++s.components;
      Segment seg;
      seg.layer = l;
      seg.min_ix = seg.max_ix = seed % g.n;
      seg.min_iy = seg.max_iy = seed / g.n;
      g.stack.assign(1, seed);
      g.cells[seed].label = id;
      while (!g.stack.empty()) {
        const std::int32_t c = g.stack.back();
        g.stack.pop_back();
        const int cx = c % g.n, cy = c / g.n;
        seg.min_ix = std::min(seg.min_ix, cx), seg.max_ix = std::max(seg.max_ix, cx);
        seg.min_iy = std::min(seg.min_iy, cy), seg.max_iy = std::max(seg.max_iy, cy);
        seg.heights |= g.cells[c].heights & mask;
        for (int ny = std::max(0, cy - 1); ny <= std::min(g.n - 1, cy + 1); ++ny) {
          for (int nx = std::max(0, cx - 1); nx <= std::min(g.n - 1, cx + 1); ++nx) {
            Cell& nc = g.cells[ny * g.n + nx];
            if ((nc.heights & mask) && nc.label < layer_first_label) {
              nc.label = id;
              g.stack.push_back(ny * g.n + nx);
            }
          }
        }
      }
      if (seg.max_ix - seg.min_ix + 1 > max_cells || seg.max_iy - seg.min_iy + 1 > max_cells) {
        ++s.too_wide;
        continue;
      }
      // A component at the range limit may be the visible end of something the limit cuts.
      if (std::hypot(centre_m(seg.min_ix, seg.max_ix), centre_m(seg.min_iy, seg.max_iy)) > edge_m) {
        ++s.not_isolated;
        continue;
      }
      // Isolation in this layer: (nearly) nothing else within `iso` cells of the box.
      int ring_cells = 0, ring_occupied = 0;
      for (int cy = seg.min_iy - iso; cy <= seg.max_iy + iso; ++cy)
        for (int cx = seg.min_ix - iso; cx <= seg.max_ix + iso; ++cx) {
          if (cx >= seg.min_ix && cx <= seg.max_ix && cy >= seg.min_iy && cy <= seg.max_iy) continue;
          ++ring_cells;
          if (cx < 0 || cy < 0 || cx >= g.n || cy >= g.n) continue;
          const Cell& c = g.cells[cy * g.n + cx];
          if ((c.heights & mask) && c.label != id) ++ring_occupied;
        }
      if (ring_occupied > o.max_neighbour_share * ring_cells) {
        ++s.not_isolated;
        continue;
      }
      // Stack it on the highest segment below (within the gap) whose box touches its box.
      std::int32_t below = -1;
      for (int cy = std::max(0, seg.min_iy - 1); cy <= std::min(g.n - 1, seg.max_iy + 1); ++cy)
        for (int cx = std::max(0, seg.min_ix - 1); cx <= std::min(g.n - 1, seg.max_ix + 1); ++cx) {
          const std::int32_t other = g.cells[cy * g.n + cx].segment;
          if (other < 0 || l - g.segments[other].layer - 1 > gap_layers) continue;
          if (below < 0 || g.segments[other].layer > g.segments[below].layer) below = other;
        }
      if (below >= 0) {
        seg.chain = g.segments[below].chain;
        Chain& chain = g.chains[seg.chain];
        chain.last_layer = l;
        chain.min_ix = std::min(chain.min_ix, seg.min_ix), chain.max_ix = std::max(chain.max_ix, seg.max_ix);
        chain.min_iy = std::min(chain.min_iy, seg.min_iy), chain.max_iy = std::max(chain.max_iy, seg.max_iy);
        chain.isolated |= seg.heights;
      } else {
        seg.chain = static_cast<std::int32_t>(g.chains.size());
        Chain chain;
        chain.first_layer = chain.last_layer = l;
        chain.min_ix = seg.min_ix, chain.max_ix = seg.max_ix, chain.min_iy = seg.min_iy, chain.max_iy = seg.max_iy;
        chain.isolated = seg.heights;
        g.chains.push_back(chain);
      }
      g.segments.push_back(seg);
    }
    // The layer's segments become the ones the next layers stack on (after the whole layer, so
    // that segments of one layer do not stack on each other).
    for (std::size_t k = layer_first_segment; k < g.segments.size(); ++k) {
      const Segment& seg = g.segments[k];
      for (int cy = seg.min_iy; cy <= seg.max_iy; ++cy)
        for (int cx = seg.min_ix; cx <= seg.max_ix; ++cx) {
          Cell& c = g.cells[cy * g.n + cx];
          if (c.heights == 0 && c.segment < 0) g.touched.push_back(cy * g.n + cx);  // reset after the scan
          c.segment = static_cast<std::int32_t>(k);
        }
    }
  }

  // 5. The chains: a footprint that fits, isolated over min_isolated_m, on a column that rises
  // from the ground without long gaps.
  const int base_bins = static_cast<int>(std::floor(o.max_base_m / kBinM));
  const int gap_bins = static_cast<int>(std::floor(o.max_gap_m / kBinM));
  // Whether something nearer on the line of sight (a parked car, a hedge) hides the candidate's
  // column below `height` above its ground: the shadow of its highest point below the sensor.
  auto base_hidden = [&](const Chain& chain, double height) {
    const double cx = centre_m(chain.min_ix, chain.max_ix), cy = centre_m(chain.min_iy, chain.max_iy);
    const double range = std::hypot(cx, cy);
    const int gx = static_cast<int>(std::floor(cx * inv_ground)) + gh, gy = static_cast<int>(std::floor(cy * inv_ground)) + gh;
    if (range <= 0 || gx < 0 || gy < 0 || gx >= g.ground_n || gy >= g.ground_n) return false;
    const double sensor = t.z() - g.ground[gy * g.ground_n + gx];  // the sensor above that ground
    if (!(sensor > height)) return false;
    const int sensor_bins = std::min(kBins, static_cast<int>(std::floor(sensor / kBinM)));
    const std::uint32_t below = sensor_bins >= 32 ? ~0u : (1u << sensor_bins) - 1u;
    const double first = range - 0.5 * o.max_diameter_m - o.cell_m;
    for (double d = first; d >= o.min_range_m; d -= o.cell_m) {
      const int ci = cell_of(static_cast<float>(sx + cx * d / range), static_cast<float>(sy + cy * d / range));
      if (ci < 0) continue;
      const int top = HighestBit(g.cells[ci].heights & below);
      if (top < 0) continue;
      const double shadow = sensor - (sensor - (top + 1) * kBinM) * range / d;
      if (shadow >= height) return true;
    }
    return false;
  };
  // Whether the line of sight to the candidate is occupied just in front of it at the heights it
  // is isolated at: a surface seen edge-on (a car's side, a wall at a grazing angle) returns a
  // column of points per azimuth step, spaced along the surface, each isolated in its layers;
  // its neighbours lie on the line of sight, nearer and farther, over the same heights. A real
  // pole's line of sight is free where it is seen: a cell in front holding half of its isolated
  // heights or more makes it edge-on.
  auto edge_on = [&](const Chain& chain) {
    const double cx = centre_m(chain.min_ix, chain.max_ix), cy = centre_m(chain.min_iy, chain.max_iy);
    const double range = std::hypot(cx, cy);
    if (range <= 0) return false;
    const double ux = cx / range, uy = cy / range;
    const int isolated_bins = __builtin_popcount(chain.isolated);
    const double half = 0.5 * o.cell_m * std::max(chain.max_ix - chain.min_ix + 1, chain.max_iy - chain.min_iy + 1);
    const double from = range - half - o.cell_m, to = std::max(o.min_range_m, range - half - kEdgeOnDepthM);
    for (double d = from; d >= to; d -= 0.5 * o.cell_m)
      for (double side : {-0.5 * o.cell_m, 0.0, 0.5 * o.cell_m}) {
        const int ci = cell_of(static_cast<float>(sx + ux * d - uy * side), static_cast<float>(sy + uy * d + ux * side));
        if (ci >= 0 && 2 * __builtin_popcount(g.cells[ci].heights & chain.isolated) >= isolated_bins) return true;
      }
    return false;
  };
  // Segments of a stack may be offset by a cell (quantization, a leaning post): its footprint
  // may exceed max_diameter_m by one cell on each side.
  const int max_stack_cells = max_cells + 2;
  for (std::size_t id = 0; id < g.chains.size(); ++id) {
    Chain& chain = g.chains[id];
    ++s.candidates;
    auto reject = [&](std::size_t* counter, const char* reason) {
      ++*counter;
      if (rejected)
        rejected->push_back({Eigen::Vector2d(sx + centre_m(chain.min_ix, chain.max_ix),
                                             sy + centre_m(chain.min_iy, chain.max_iy)),
                             reason});
    };
    if (chain.max_ix - chain.min_ix + 1 > max_stack_cells || chain.max_iy - chain.min_iy + 1 > max_stack_cells) {
      reject(&s.too_wide, "too wide");
      continue;
    }
    if ((HighestBit(chain.isolated) - LowestBit(chain.isolated) + 1) * kBinM < o.min_isolated_m - 1e-9) {
      reject(&s.not_isolated, "isolated too briefly");
      continue;
    }
    if (edge_on(chain)) {
      reject(&s.edge_on, "edge-on surface");
      continue;
    }
    // The column over the footprint (every height, isolated or not) and the ring around it.
    std::uint32_t column = 0;
    std::uint32_t chain_layers = 0;
    for (int l = chain.first_layer; l <= chain.last_layer; ++l) chain_layers |= layers.Mask(l);
    int ring_cells = 0, ring_occupied = 0;
    for (int cy = chain.min_iy - 2 * iso; cy <= chain.max_iy + 2 * iso; ++cy)
      for (int cx = chain.min_ix - 2 * iso; cx <= chain.max_ix + 2 * iso; ++cx) {
        const bool in_box = cx >= chain.min_ix && cx <= chain.max_ix && cy >= chain.min_iy && cy <= chain.max_iy;
        const bool inner = cx >= chain.min_ix - iso && cx <= chain.max_ix + iso && cy >= chain.min_iy - iso &&
                           cy <= chain.max_iy + iso;
        if (!in_box && inner) continue;
        const bool inside = cx >= 0 && cy >= 0 && cx < g.n && cy < g.n;
        const std::uint32_t h = inside ? g.cells[cy * g.n + cx].heights : 0u;
        if (in_box) {
          column |= h;
        } else {
          ++ring_cells;
          if (h & chain_layers) ++ring_occupied;
        }
      }
    chain.clearness = ring_cells > 0 ? 1.0 - static_cast<double>(ring_occupied) / ring_cells : 1.0;
    // From the lowest bin at most max_base up, upwards while the gaps are short.
    const int lowest = LowestBit(column);
    if (lowest > base_bins && !base_hidden(chain, (lowest - 1) * kBinM)) {
      reject(&s.too_short, "no base");
      continue;
    }
    int top = lowest, covered = 1;
    for (int b = lowest + 1; b < kBins; ++b) {
      if (!(column & (1u << b))) continue;
      if (b - top - 1 > gap_bins) break;
      top = b;
      ++covered;
    }
    chain.height = (top + 0.5) * kBinM;  // the top bin's centre
    chain.coverage = static_cast<double>(covered) / (top - lowest + 1);
    if (chain.height < o.min_height_m || top < LowestBit(chain.isolated)) {
      reject(&s.too_short, "too short");
      continue;
    }
    if (chain.coverage * chain.clearness < o.min_confidence) {
      reject(&s.low_confidence, "low confidence");
      continue;
    }
    chain.accepted = true;
    const double cx = centre_m(chain.min_ix, chain.max_ix), cy = centre_m(chain.min_iy, chain.max_iy);
    const double r = std::hypot(cx, cy);
    chain.dir_x = r > 0 ? cx / r : 1.0;
    chain.dir_y = r > 0 ? cy / r : 0.0;
    for (int y = chain.min_iy; y <= chain.max_iy; ++y)
      for (int x = chain.min_ix; x <= chain.max_ix; ++x) {
        Cell& c = g.cells[y * g.n + x];
        if (c.heights == 0 && c.segment < 0 && c.pole < 0) g.touched.push_back(y * g.n + x);  // reset after the scan
        if (c.pole < 0) c.pole = static_cast<std::int32_t>(id);
      }
  }

  // 6. Position and radius from the points of the accepted chains at their isolated heights.
  for (std::size_t i = 0; i < g.x.size(); ++i) {
    const int ci = cell_of(g.x[i], g.y[i]);
    if (ci < 0 || g.cells[ci].pole < 0) continue;
    Chain& chain = g.chains[g.cells[ci].pole];
    const float ground = g.ground[g.ground_index[i]];
    const float h = g.z[i] - ground;
    if (h < 0 || h >= kBins * kBinM || !(chain.isolated & (1u << static_cast<int>(h * inv_bin)))) continue;
    const double dx = g.x[i] - sx, dy = g.y[i] - sy;
    const double perp = -chain.dir_y * dx + chain.dir_x * dy;
    chain.sum_x += dx, chain.sum_y += dy, chain.n += 1;
    chain.perp_min = std::min(chain.perp_min, perp), chain.perp_max = std::max(chain.perp_max, perp);
    chain.ground_z = ground;
  }
  std::vector<PoleDetection> out;
  for (Chain& chain : g.chains) {
    if (!chain.accepted || chain.n <= 0) continue;
    const double mx = chain.sum_x / chain.n, my = chain.sum_y / chain.n;
    const double radius = std::max(0.5 * (chain.perp_max - chain.perp_min), 0.02);
    const double r = std::hypot(mx, my);
    const double shift = 2.0 * radius / M_PI;
    PoleDetection d;
    d.position_B = Eigen::Vector3d(sx + mx + (r > 0 ? shift * mx / r : 0.0), sy + my + (r > 0 ? shift * my / r : 0.0),
                                   chain.ground_z);
    d.radius_m = radius;
    d.height_m = chain.height;
    d.range_m = r + shift;
    d.confidence = chain.coverage * chain.clearness;
    out.push_back(d);
  }
  s.poles = out.size();

  // Reset the touched cells for the next scan.
  for (std::int32_t ci : g.touched) g.cells[ci] = Cell();
  g.touched.clear();
  if (summary) *summary = s;
  return out;
}

}  // namespace mozard::poles
