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

bool Fail(std::string* error, const std::string& text) {
  if (error) *error = text;
  return false;
}

struct Cell {
  std::uint32_t heights = 0;  // bit b: a point at [b, b+1) * kBinM above ground
  std::int32_t component = -1;
  bool slab = false;          // a point in the slab
};

// A candidate's sums over its column's slab points.
struct Column {
  int min_ix = 0, max_ix = 0, min_iy = 0, max_iy = 0;
  std::uint32_t heights = 0;
  double ground_z = 0;
  double sum_x = 0, sum_y = 0;
  double n = 0;
  double perp_min = std::numeric_limits<double>::max(), perp_max = -std::numeric_limits<double>::max();
  double dir_x = 1, dir_y = 0;  // unit bearing from the sensor to the component's centre
  double height = 0, coverage = 0, clearness = 0;
  bool accepted = false;
};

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
  s << "), " << components << " components, " << candidates << " small, " << poles << " poles (dropped: "
    << not_isolated << " not isolated, " << too_short << " too short or gappy, " << low_confidence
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
  std::vector<std::int32_t> touched;
  // Points in range (B frame) and their ground cell.
  std::vector<float> x, y, z;
  std::vector<std::int32_t> ground_index;
  std::vector<std::int32_t> stack;
  std::vector<Column> columns;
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
                                                  PoleExtractionSummary* summary) {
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

  // 3. Occupancy and height bins per cell.
  const float inv_cell = static_cast<float>(1.0 / o.cell_m);
  const int ch = g.n / 2;
  const float slab_lo = static_cast<float>(o.slab_min_m), slab_hi = static_cast<float>(o.slab_max_m);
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
    if (c.heights == 0 && !c.slab) g.touched.push_back(ci);
    c.heights |= 1u << static_cast<int>(h * inv_bin);
    if (h >= slab_lo && h <= slab_hi) c.slab = true;
  }

  // 4. Components of slab cells; small ones are candidates.
  const int max_cells = static_cast<int>(std::ceil(o.max_diameter_m / o.cell_m));
  const int iso = static_cast<int>(std::ceil(o.isolation_m / o.cell_m));
  g.columns.clear();
  for (std::int32_t seed : g.touched) {
    if (!g.cells[seed].slab || g.cells[seed].component != -1) continue;
    ++s.components;
    const auto id = static_cast<std::int32_t>(g.columns.size());
    Column col;
    col.min_ix = col.max_ix = seed % g.n;
    col.min_iy = col.max_iy = seed / g.n;
    g.stack.assign(1, seed);
    g.cells[seed].component = id;
    while (!g.stack.empty()) {
      const std::int32_t c = g.stack.back();
      g.stack.pop_back();
      const int cx = c % g.n, cy = c / g.n;
      col.min_ix = std::min(col.min_ix, cx), col.max_ix = std::max(col.max_ix, cx);
      col.min_iy = std::min(col.min_iy, cy), col.max_iy = std::max(col.max_iy, cy);
      col.heights |= g.cells[c].heights;
      for (int ny = std::max(0, cy - 1); ny <= std::min(g.n - 1, cy + 1); ++ny) {
        for (int nx = std::max(0, cx - 1); nx <= std::min(g.n - 1, cx + 1); ++nx) {
          Cell& nc = g.cells[ny * g.n + nx];
          if (nc.slab && nc.component == -1) {
            nc.component = id;
            g.stack.push_back(ny * g.n + nx);
          }
        }
      }
    }
    g.columns.push_back(col);
  }
  const int base_bins = static_cast<int>(std::floor(o.max_base_m / kBinM));
  const int gap_bins = static_cast<int>(std::floor(o.max_gap_m / kBinM));
  for (std::size_t id = 0; id < g.columns.size(); ++id) {
    Column& col = g.columns[id];
    if (col.max_ix - col.min_ix + 1 > max_cells || col.max_iy - col.min_iy + 1 > max_cells) {
      ++s.too_wide;
      continue;
    }
    ++s.candidates;
    {  // A component at the range limit may be the visible end of something cut by the limit.
      const double cx = (0.5 * (col.min_ix + col.max_ix) - ch + 0.5) * o.cell_m;
      const double cy = (0.5 * (col.min_iy + col.max_iy) - ch + 0.5) * o.cell_m;
      if (std::hypot(cx, cy) > o.max_range_m - o.max_diameter_m - o.isolation_m) {
        ++s.not_isolated;
        continue;
      }
    }
    // Isolation: no other slab cell within `iso` cells of the box; clearness from the next ring.
    int inner_cells = 0, inner_occupied = 0, ring_cells = 0, ring_occupied = 0;
    for (int cy = col.min_iy - 2 * iso; cy <= col.max_iy + 2 * iso; ++cy) {
      for (int cx = col.min_ix - 2 * iso; cx <= col.max_ix + 2 * iso; ++cx) {
        if (cx < 0 || cy < 0 || cx >= g.n || cy >= g.n) continue;
        const Cell& c = g.cells[cy * g.n + cx];
        const bool inner = cx >= col.min_ix - iso && cx <= col.max_ix + iso && cy >= col.min_iy - iso &&
                           cy <= col.max_iy + iso;
        const bool other = c.slab && c.component != static_cast<std::int32_t>(id);
        if (inner) {
          if (cx >= col.min_ix && cx <= col.max_ix && cy >= col.min_iy && cy <= col.max_iy) continue;
          ++inner_cells;
          if (other) ++inner_occupied;
        } else {
          ++ring_cells;
          if (other) ++ring_occupied;
        }
      }
    }
    if (inner_occupied > o.max_neighbour_share * inner_cells) {
      ++s.not_isolated;
      continue;
    }
    col.clearness = ring_cells > 0 ? 1.0 - static_cast<double>(ring_occupied) / ring_cells : 1.0;
    // The column: the lowest bin at most max_base up, then upwards while gaps are short.
    int lowest = -1;
    for (int b = 0; b <= base_bins && b < kBins; ++b)
      if (col.heights & (1u << b)) {
        lowest = b;
        break;
      }
    if (lowest < 0) {
      ++s.too_short;
      continue;
    }
    int top = lowest, covered = 1;
    for (int b = lowest + 1; b < kBins; ++b) {
      if (!(col.heights & (1u << b))) continue;
      if (b - top - 1 > gap_bins) break;
      top = b;
      ++covered;
    }
    col.height = (top + 0.5) * kBinM;  // the top bin's centre
    col.coverage = static_cast<double>(covered) / (top - lowest + 1);
    if (col.height < o.min_height_m) {
      ++s.too_short;
      continue;
    }
    if (col.coverage * col.clearness < o.min_confidence) {
      ++s.low_confidence;
      continue;
    }
    col.accepted = true;
    const double cx = (0.5 * (col.min_ix + col.max_ix) - ch + 0.5) * o.cell_m;
    const double cy = (0.5 * (col.min_iy + col.max_iy) - ch + 0.5) * o.cell_m;
    const double r = std::hypot(cx, cy);
    col.dir_x = r > 0 ? cx / r : 1.0;
    col.dir_y = r > 0 ? cy / r : 0.0;
  }

  // 5. Position and radius from the slab points of the accepted columns.
  for (std::size_t i = 0; i < g.x.size(); ++i) {
    const int ci = cell_of(g.x[i], g.y[i]);
    if (ci < 0 || g.cells[ci].component < 0) continue;
    Column& col = g.columns[g.cells[ci].component];
    if (!col.accepted) continue;
    const float ground = g.ground[g.ground_index[i]];
    const float h = g.z[i] - ground;
    if (h < slab_lo || h > slab_hi) continue;
    const double dx = g.x[i] - sx, dy = g.y[i] - sy;
    const double perp = -col.dir_y * dx + col.dir_x * dy;
    col.sum_x += dx, col.sum_y += dy, col.n += 1;
    col.perp_min = std::min(col.perp_min, perp), col.perp_max = std::max(col.perp_max, perp);
    col.ground_z = ground;
  }
  std::vector<PoleDetection> out;
  for (Column& col : g.columns) {
    if (!col.accepted || col.n <= 0) continue;
    const double mx = col.sum_x / col.n, my = col.sum_y / col.n;
    const double radius = std::max(0.5 * (col.perp_max - col.perp_min), 0.02);
    const double r = std::hypot(mx, my);
    const double shift = 2.0 * radius / M_PI;
    PoleDetection d;
    d.position_B = Eigen::Vector3d(sx + mx + (r > 0 ? shift * mx / r : 0.0), sy + my + (r > 0 ? shift * my / r : 0.0),
                                   col.ground_z);
    d.radius_m = radius;
    d.height_m = col.height;
    d.range_m = r + shift;
    d.confidence = col.coverage * col.clearness;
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
