// The road-marking map layer (marking_map.h): payload codec, accumulation of a session's marking
// points in M, clustering, straight strokes by RANSAC, polylines by chaining strokes end to end.
#include "mozard/road_markings/marking_map.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>
#include <set>
#include <numeric>
#include <random>
#include <unordered_map>

#include <fmt/format.h>

#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "mozard/mapdb/codec.h"
#include "mozard/road_markings/geometry.h"
#include "mozard/core/linalg.h"

namespace mozard::road_markings {
namespace {

constexpr std::uint8_t kFormat = 1;
constexpr double kGrid = 0.001;               // coordinates and width on a 1 mm grid
constexpr std::int64_t kMaxGrid = 1'000'000'000'000LL;  // |coordinate| <= 1e9 m

void PutVarint(std::vector<std::uint8_t>* out, std::uint64_t v) {
  while (v >= 0x80) {
    out->push_back(static_cast<std::uint8_t>(v | 0x80));
    v >>= 7;
  }
  out->push_back(static_cast<std::uint8_t>(v));
}

bool GetVarint(const std::vector<std::uint8_t>& data, std::size_t* at, std::uint64_t* v) {
  *v = 0;
  for (int shift = 0; shift < 64; shift += 7) {
    if (*at >= data.size()) return false;
    const std::uint8_t b = data[(*at)++];
    *v |= static_cast<std::uint64_t>(b & 0x7f) << shift;
    if (!(b & 0x80)) return true;
  }
  return false;
}

std::uint64_t ZigZag(std::int64_t v) { return (static_cast<std::uint64_t>(v) << 1) ^ static_cast<std::uint64_t>(v >> 63); }
std::int64_t UnZigZag(std::uint64_t v) { return static_cast<std::int64_t>(v >> 1) ^ -static_cast<std::int64_t>(v & 1); }

bool Fail(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

using CellKey = std::int64_t;
CellKey Key(std::int64_t ix, std::int64_t iy) { return (ix << 32) ^ (iy & 0xffffffffLL); }
CellKey KeyOf(const Eigen::Vector3d& p, double cell) {
  return Key(static_cast<std::int64_t>(std::floor(p.x() / cell)),
             static_cast<std::int64_t>(std::floor(p.y() / cell)));
}

int FindRoot(std::vector<int>* parent, int i) {
  while ((*parent)[i] != i) i = (*parent)[i] = (*parent)[(*parent)[i]];
  return i;
}

/// A straight painted stroke found in the cells: centre segment a -> b, width, z at both ends.
struct Stroke {
  Eigen::Vector2d a, b;
  double za = 0, zb = 0;
  double width = 0;
  int observations = 0;
  double Length() const { return (b - a).norm(); }
  Eigen::Vector2d Direction() const { return (b - a).normalized(); }
};

/// Strokes of one group of cells (one cluster within one block), dominant line first.
void ExtractStrokes(const std::vector<const MarkingCell*>& group, const MarkingMapOptions& o,
                    std::mt19937_64* rng, std::vector<Stroke>* strokes, int* dropped) {
  std::vector<const MarkingCell*> remaining = group;
  const double cell = o.cell_m;
  const std::size_t min_cells = 3;
  while (remaining.size() >= min_cells) {
    // 1. RANSAC: the line through two cells with the most cells within stroke_inlier_m.
    const double band0 = o.stroke_inlier_m;
    Eigen::Vector2d best_p = remaining[0]->mean.head<2>(), best_u(1, 0);
    int best_count = -1;
    std::uniform_int_distribution<std::size_t> pick(0, remaining.size() - 1);
    for (int it = 0; it < o.ransac_iterations; ++it) {
      const Eigen::Vector2d p = remaining[pick(*rng)]->mean.head<2>();
      const Eigen::Vector2d q = remaining[pick(*rng)]->mean.head<2>();
      if ((q - p).norm() < 2 * cell) continue;
      const Eigen::Vector2d u = (q - p).normalized(), n(-u.y(), u.x());
      int count = 0;
      for (const MarkingCell* c : remaining) count += std::abs(n.dot(c->mean.head<2>() - p)) <= band0;
      if (count > best_count) best_count = count, best_p = p, best_u = u;
    }
    if (best_count < 0) {  // all cells within 2 cells of each other: a blob, no stroke
      *dropped += static_cast<int>(remaining.size());
      return;
    }
    // 2. Refine: PCA of the band's cells, then the band narrowed to the stroke's width.
    std::vector<const MarkingCell*> inliers;
    double band = band0, width = cell;
    Eigen::Vector2d centre = best_p, u = best_u;
    for (int round = 0; round < 3; ++round) {
      const Eigen::Vector2d n(-u.y(), u.x());
      inliers.clear();
      for (const MarkingCell* c : remaining)
        if (std::abs(n.dot(c->mean.head<2>() - centre)) <= band) inliers.push_back(c);
      if (inliers.size() < 2) break;
      Eigen::Vector2d mean = Eigen::Vector2d::Zero();
      for (const MarkingCell* c : inliers) mean += c->mean.head<2>();
      mean /= static_cast<double>(inliers.size());
      Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
      for (const MarkingCell* c : inliers) {
        const Eigen::Vector2d d = c->mean.head<2>() - mean;
        cov += d * d.transpose();
      }
      cov /= static_cast<double>(inliers.size());
      auto eig = linalg::EigenSymmetric(Eigen::Matrix2d(cov));
      const Eigen::Vector2d axis = eig.vectors.col(1);
      // A blob shorter than it is wide has no axis: keep the RANSAC direction.
      if (eig.values[1] > 1.5 * eig.values[0]) u = axis.dot(u) >= 0 ? axis : -axis;
      centre = mean;
      const Eigen::Vector2d n2(-u.y(), u.x());
      double var = 0;
      for (const MarkingCell* c : inliers) var += std::pow(n2.dot(c->mean.head<2>() - centre), 2);
      var /= static_cast<double>(inliers.size());
      width = std::clamp(std::sqrt(12 * var + cell * cell), cell, o.max_stroke_width_m);
      band = 0.5 * width + cell;
    }
    if (inliers.size() < 2) {
      *dropped += static_cast<int>(remaining.size());
      return;
    }
    // 3. The longest run along the line without a gap: the stroke.
    std::vector<std::pair<double, const MarkingCell*>> along;
    for (const MarkingCell* c : inliers) along.emplace_back(u.dot(c->mean.head<2>() - centre), c);
    std::sort(along.begin(), along.end(),
              [](const auto& x, const auto& y) { return x.first < y.first; });
    std::size_t run_begin = 0, best_begin = 0, best_end = 1;
    for (std::size_t i = 1; i <= along.size(); ++i) {
      if (i == along.size() || along[i].first - along[i - 1].first > o.stroke_gap_m) {
        if (along[i - 1].first - along[run_begin].first > along[best_end - 1].first - along[best_begin].first)
          best_begin = run_begin, best_end = i;
        run_begin = i;
      }
    }
    const double s0 = along[best_begin].first - 0.5 * cell, s1 = along[best_end - 1].first + 0.5 * cell;
    Stroke s;
    s.a = centre + s0 * u;
    s.b = centre + s1 * u;
    s.width = width;
    double za = 0, zb = 0;
    int na = 0, nb = 0;
    for (std::size_t i = best_begin; i < best_end; ++i) {
      const MarkingCell* c = along[i].second;
      s.observations = std::max(s.observations, c->observations);
      if (along[i].first - s0 <= 0.5 * (s1 - s0)) za += c->mean.z(), ++na;
      else zb += c->mean.z(), ++nb;
    }
    s.za = na ? za / na : zb / std::max(nb, 1);
    s.zb = nb ? zb / nb : s.za;
    const double fill = (best_end - best_begin) * cell * cell / (std::max(s.Length(), cell) * width);
    if (s.Length() >= o.min_stroke_length_m && fill >= o.min_fill) {
      strokes->push_back(s);
    } else {
      *dropped += static_cast<int>(best_end - best_begin);
    }
    // 4. The stroke's cells are explained; look for the next one in the rest.
    std::vector<const MarkingCell*> rest;
    std::vector<const MarkingCell*> taken;
    for (std::size_t i = best_begin; i < best_end; ++i) taken.push_back(along[i].second);
    std::sort(taken.begin(), taken.end());
    for (const MarkingCell* c : remaining)
      if (!std::binary_search(taken.begin(), taken.end(), c)) rest.push_back(c);
    remaining.swap(rest);
  }
  *dropped += static_cast<int>(remaining.size());
}

/// Douglas-Peucker on the xy of a polyline (keeps both ends).
void Simplify(const std::vector<Eigen::Vector3d>& in, double tolerance, std::vector<Eigen::Vector3d>* out) {
  std::vector<bool> keep(in.size(), false);
  keep.front() = keep.back() = true;
  std::vector<std::pair<std::size_t, std::size_t>> stack = {{0, in.size() - 1}};
  while (!stack.empty()) {
    const auto [i, j] = stack.back();
    stack.pop_back();
    double worst = -1;
    std::size_t at = i;
    for (std::size_t k = i + 1; k < j; ++k) {
      const double d = PointSegmentDistance(in[k].head<2>(), in[i].head<2>(), in[j].head<2>());
      if (d > worst) worst = d, at = k;
    }
    if (worst > tolerance) {
      keep[at] = true;
      stack.push_back({i, at});
      stack.push_back({at, j});
    }
  }
  out->clear();
  for (std::size_t k = 0; k < in.size(); ++k)
    if (keep[k]) out->push_back(in[k]);
}

/// Chains of strokes end to end (indices; each stroke in exactly one chain, in order, and whether
/// each stroke runs reversed in it).
std::vector<std::vector<std::pair<int, bool>>> ChainStrokes(const std::vector<Stroke>& strokes,
                                                            const MarkingMapOptions& o) {
  const int n = static_cast<int>(strokes.size());
  // End e = 2 * stroke + (0: a, 1: b). link[e] = the end it joins, or -1.
  std::vector<int> link(2 * n, -1);
  auto end_point = [&](int e) { return e % 2 ? strokes[e / 2].b : strokes[e / 2].a; };
  // Direction leaving the stroke through end e.
  auto outward = [&](int e) {
    const Eigen::Vector2d d = strokes[e / 2].Direction();
    return e % 2 ? d : Eigen::Vector2d(-d);
  };
  std::unordered_map<CellKey, std::vector<int>> grid;
  const double g = std::max(o.chain_distance_m, 0.1);
  auto gkey = [&](const Eigen::Vector2d& p) {
    return Key(static_cast<std::int64_t>(std::floor(p.x() / g)), static_cast<std::int64_t>(std::floor(p.y() / g)));
  };
  for (int e = 0; e < 2 * n; ++e) grid[gkey(end_point(e))].push_back(e);
  struct Candidate {
    double distance;
    int e1, e2;
  };
  std::vector<Candidate> candidates;
  const double cos_max = std::cos(o.chain_angle_deg * M_PI / 180.0);
  for (int e = 0; e < 2 * n; ++e) {
    const Eigen::Vector2d p = end_point(e);
    const std::int64_t ix = static_cast<std::int64_t>(std::floor(p.x() / g));
    const std::int64_t iy = static_cast<std::int64_t>(std::floor(p.y() / g));
    for (std::int64_t dx = -1; dx <= 1; ++dx) {
      for (std::int64_t dy = -1; dy <= 1; ++dy) {
        auto it = grid.find(Key(ix + dx, iy + dy));
        if (it == grid.end()) continue;
        for (int f : it->second) {
          if (f / 2 <= e / 2) continue;  // each pair once, never a stroke with itself
          const double d = (end_point(f) - p).norm();
          // The strokes continue each other: one leaves where the other comes in.
          if (d <= o.chain_distance_m && outward(e).dot(-outward(f)) >= cos_max)
            candidates.push_back({d, e, f});
        }
      }
    }
  }
  std::sort(candidates.begin(), candidates.end(),
            [](const Candidate& x, const Candidate& y) { return x.distance < y.distance; });
  std::vector<int> parent(n);
  std::iota(parent.begin(), parent.end(), 0);
  for (const Candidate& c : candidates) {
    if (link[c.e1] >= 0 || link[c.e2] >= 0) continue;
    const int r1 = FindRoot(&parent, c.e1 / 2), r2 = FindRoot(&parent, c.e2 / 2);
    if (r1 == r2) continue;  // would close a loop: left open
    parent[r1] = r2;
    link[c.e1] = c.e2;
    link[c.e2] = c.e1;
  }
  std::vector<std::vector<std::pair<int, bool>>> chains;
  std::vector<bool> used(n, false);
  for (int s = 0; s < n; ++s) {
    if (used[s]) continue;
    // Walk to the chain's first stroke (a free end), then along it.
    int e = 2 * s;  // leave through a
    int guard = 0;
    while (link[e] >= 0 && guard++ <= n) {
      const int next = link[e] / 2;
      e = link[e] % 2 ? 2 * next : 2 * next + 1;  // came in through its end link[e]: leave through the other
    }
    // e is a free end: the chain starts there, entering through e.
    std::vector<std::pair<int, bool>> chain;
    int in = e;
    while (true) {
      const int stroke = in / 2;
      used[stroke] = true;
      const bool reversed = in % 2 == 1;  // entered through b: runs b -> a
      chain.emplace_back(stroke, reversed);
      const int out = reversed ? 2 * stroke : 2 * stroke + 1;
      if (link[out] < 0) break;
      in = link[out];
    }
    chains.push_back(std::move(chain));
  }
  return chains;
}

}  // namespace

double MarkingElement::Length() const {
  double length = 0;
  for (std::size_t i = 1; i < vertices.size(); ++i) length += (vertices[i] - vertices[i - 1]).head<2>().norm();
  return length;
}

const char* ToString(MarkingElement::Kind kind) {
  return kind == MarkingElement::Kind::kLine ? "line" : "patch";
}

std::vector<std::uint8_t> EncodeMarking(const MarkingElement& e) {
  std::vector<std::uint8_t> out;
  out.reserve(8 + 6 * e.vertices.size());
  out.push_back(kFormat);
  out.push_back(static_cast<std::uint8_t>(e.kind));
  out.push_back(static_cast<std::uint8_t>((e.open_start ? 1 : 0) | (e.open_end ? 2 : 0)));
  PutVarint(&out, static_cast<std::uint64_t>(std::llround(std::max(0.0f, e.width_m) / kGrid)));
  PutVarint(&out, static_cast<std::uint64_t>(std::max(0, e.observations)));
  PutVarint(&out, e.vertices.size());
  std::int64_t previous[3] = {0, 0, 0};
  for (const Eigen::Vector3d& v : e.vertices) {
    for (int k = 0; k < 3; ++k) {
      const std::int64_t q = std::llround(v[k] / kGrid);
      PutVarint(&out, ZigZag(q - previous[k]));
      previous[k] = q;
    }
  }
  return out;
}

bool DecodeMarking(const std::vector<std::uint8_t>& data, MarkingElement* e, std::string* error) {
  auto fail = [&](const std::string& what) {
    return Fail(error, "road marking payload (" + std::to_string(data.size()) + " bytes): " + what);
  };
  if (data.size() < 3) return fail("truncated header");
  if (data[0] != kFormat) return fail(fmt::format("unsupported format {}", data[0]));
  if (data[1] != 1 && data[1] != 2) return fail(fmt::format("unknown kind {}", data[1]));
  if (data[2] > 3) return fail(fmt::format("unknown flags {}", data[2]));
  std::size_t at = 3;
  std::uint64_t width = 0, observations = 0, count = 0;
  if (!GetVarint(data, &at, &width) || !GetVarint(data, &at, &observations) || !GetVarint(data, &at, &count))
    return fail("truncated header");
  if (count < 2) return fail(fmt::format("{} vertices (needs at least 2)", count));
  if (count > data.size()) return fail(fmt::format("{} vertices do not fit", count));
  if (width == 0 || width > 100000) return fail(fmt::format("width {} mm out of range", width));
  MarkingElement out;
  out.kind = static_cast<MarkingElement::Kind>(data[1]);
  out.open_start = data[2] & 1;
  out.open_end = data[2] & 2;
  out.width_m = static_cast<float>(width * kGrid);
  out.observations = static_cast<int>(std::min<std::uint64_t>(observations, 1u << 30));
  std::int64_t q[3] = {0, 0, 0};
  for (std::uint64_t i = 0; i < count; ++i) {
    Eigen::Vector3d v;
    for (int k = 0; k < 3; ++k) {
      std::uint64_t z = 0;
      if (!GetVarint(data, &at, &z)) return fail(fmt::format("vertex {}: truncated", i));
      const std::int64_t d = UnZigZag(z);
      if (std::abs(d) > kMaxGrid || std::abs(q[k] + d) > kMaxGrid) return fail(fmt::format("vertex {}: out of range", i));
      q[k] += d;
      v[k] = static_cast<double>(q[k]) * kGrid;
    }
    out.vertices.push_back(v);
  }
  if (at != data.size()) return fail(fmt::format("{} bytes after the last vertex", data.size() - at));
  *e = std::move(out);
  return true;
}

GenericElement ToGeneric(const MarkingElement& e, SessionId session, VertexId source_vertex) {
  GenericElement g;
  g.session = session;
  g.source_vertex = source_vertex;
  g.layer = kLayer;
  Eigen::Vector3d lo = e.vertices.front(), hi = e.vertices.front();
  for (const Eigen::Vector3d& v : e.vertices) lo = lo.cwiseMin(v), hi = hi.cwiseMax(v);
  // Conservative (the R*Tree stores 32-bit floats): half the width plus 1 cm.
  const double margin = 0.5 * e.width_m + 0.01;
  g.box_min = lo - Eigen::Vector3d::Constant(margin);
  g.box_max = hi + Eigen::Vector3d::Constant(margin);
  g.data = EncodeMarking(e);
  return g;
}

bool MarkingMapOptions::IsValid(std::string* error) const {
  if (!(max_time_offset_s >= 0)) return Fail(error, "max_time_offset_s: must be >= 0");
  if (!(max_interpolation_gap_s >= 0)) return Fail(error, "max_interpolation_gap_s: must be >= 0");
  if (!(cell_m >= 0.02 && cell_m <= 1)) return Fail(error, "cell_m: must be in [0.02, 1]");
  if (min_observations < 1) return Fail(error, "min_observations: must be >= 1");
  if (!(observation_cell_m >= cell_m)) return Fail(error, "observation_cell_m: must be >= cell_m");
  if (!(cluster_gap_m >= cell_m)) return Fail(error, "cluster_gap_m: must be >= cell_m");
  if (!(stroke_inlier_m > 0)) return Fail(error, "stroke_inlier_m: must be > 0");
  if (!(stroke_gap_m >= cell_m)) return Fail(error, "stroke_gap_m: must be >= cell_m");
  if (!(min_stroke_length_m > 0)) return Fail(error, "min_stroke_length_m: must be > 0");
  if (!(max_stroke_width_m >= cell_m)) return Fail(error, "max_stroke_width_m: must be >= cell_m");
  if (!(min_fill >= 0 && min_fill <= 1)) return Fail(error, "min_fill: must be in [0, 1]");
  if (!(line_length_m > 0)) return Fail(error, "line_length_m: must be > 0");
  if (!(chain_distance_m >= 0)) return Fail(error, "chain_distance_m: must be >= 0");
  if (!(chain_angle_deg >= 0 && chain_angle_deg <= 90)) return Fail(error, "chain_angle_deg: must be in [0, 90]");
  if (!(simplify_m >= 0)) return Fail(error, "simplify_m: must be >= 0");
  if (!(max_element_length_m >= line_length_m)) return Fail(error, "max_element_length_m: must be >= line_length_m");
  if (!(block_m >= 2 && block_m <= 200)) return Fail(error, "block_m: must be in [2, 200]");
  if (ransac_iterations < 1) return Fail(error, "ransac_iterations: must be >= 1");
  if (!(merge_distance_m >= 0)) return Fail(error, "merge_distance_m: must be >= 0");
  if (!(recover_min_m > 0)) return Fail(error, "recover_min_m: must be > 0");
  return true;
}

void ReadOptions(config::Section& s, MarkingMapOptions* o) {
  s.Get("max_time_offset_s", &o->max_time_offset_s);
  s.Get("max_interpolation_gap_s", &o->max_interpolation_gap_s);
  s.Get("cell_m", &o->cell_m);
  s.Get("min_observations", &o->min_observations);
  s.Get("observation_cell_m", &o->observation_cell_m);
  s.Get("cluster_gap_m", &o->cluster_gap_m);
  s.Get("stroke_inlier_m", &o->stroke_inlier_m);
  s.Get("stroke_gap_m", &o->stroke_gap_m);
  s.Get("min_stroke_length_m", &o->min_stroke_length_m);
  s.Get("max_stroke_width_m", &o->max_stroke_width_m);
  s.Get("min_fill", &o->min_fill);
  s.Get("line_length_m", &o->line_length_m);
  s.Get("chain_distance_m", &o->chain_distance_m);
  s.Get("chain_angle_deg", &o->chain_angle_deg);
  s.Get("simplify_m", &o->simplify_m);
  s.Get("max_element_length_m", &o->max_element_length_m);
  s.Get("block_m", &o->block_m);
  s.Get("ransac_iterations", &o->ransac_iterations);
  s.Get("merge", &o->merge);
  s.Get("merge_distance_m", &o->merge_distance_m);
  s.Get("recover_min_m", &o->recover_min_m);
  s.Get("seed", &o->seed);
  s.Validate([o](std::string* e) { return o->IsValid(e); });
}

std::string MarkingMapSummary::BriefReport() const {
  const double raw_bytes = 16.0 * static_cast<double>(marking_points);
  return fmt::format(
      "road markings: {} scans ({} used, {} far in time), {} marking points -> {} cells ({} seen in "
      "enough scans, {} already in the map), {} clusters -> {} lines ({:.0f} m) + {} patches "
      "({:.0f} m; merge: {} left out, {} recovered whole); {} B stored ({:.0f}x vs the raw marking points as float xyz+i, {:.1f}x vs the "
      "kept cells as float xyz)",
      scans, scans_used, scans_far_in_time, marking_points, cells, cells_kept, cells_merged, clusters,
      lines, line_length_m, patches, patch_length_m, patches_merged, patches_recovered, stored_bytes,
      stored_bytes > 0 ? raw_bytes / static_cast<double>(stored_bytes) : 0.0,
      stored_bytes > 0 ? 12.0 * static_cast<double>(cells_kept - cells_merged) / static_cast<double>(stored_bytes) : 0.0);
}

std::vector<MarkingElement> ParameterizeMarkings(const std::vector<MarkingCell>& cells,
                                                 const MarkingMapOptions& o,
                                                 MarkingMapSummary* summary) {
  // 1. Clusters: cells within cluster_gap_m of each other (union-find over the grid).
  std::unordered_map<CellKey, int> index;
  index.reserve(cells.size() * 2);
  for (std::size_t i = 0; i < cells.size(); ++i) index[KeyOf(cells[i].mean, o.cell_m)] = static_cast<int>(i);
  std::vector<int> parent(cells.size());
  std::iota(parent.begin(), parent.end(), 0);
  const int reach = static_cast<int>(std::floor(o.cluster_gap_m / o.cell_m + 1e-9));
  for (std::size_t i = 0; i < cells.size(); ++i) {
    const std::int64_t ix = static_cast<std::int64_t>(std::floor(cells[i].mean.x() / o.cell_m));
    const std::int64_t iy = static_cast<std::int64_t>(std::floor(cells[i].mean.y() / o.cell_m));
    for (int dx = -reach; dx <= reach; ++dx) {
      for (int dy = -reach; dy <= reach; ++dy) {
        if ((dx * dx + dy * dy) * o.cell_m * o.cell_m > o.cluster_gap_m * o.cluster_gap_m + 1e-12) continue;
        auto it = index.find(Key(ix + dx, iy + dy));
        if (it == index.end()) continue;
        const int a = FindRoot(&parent, static_cast<int>(i)), b = FindRoot(&parent, it->second);
        if (a != b) parent[a] = b;
      }
    }
  }
  // 2. Groups: each cluster cut into pieces of block_m along its own main axis (a cut across a
  //    stroke would make two half-width strokes of it), processed in a fixed order.
  std::map<int, std::vector<const MarkingCell*>> clusters;
  std::unordered_map<int, int> cluster_ids;
  for (std::size_t i = 0; i < cells.size(); ++i) {
    const int root = FindRoot(&parent, static_cast<int>(i));
    const int id = cluster_ids.emplace(root, static_cast<int>(cluster_ids.size())).first->second;
    clusters[id].push_back(&cells[i]);
  }
  std::map<std::pair<int, int>, std::vector<const MarkingCell*>> groups;
  for (const auto& [id, members] : clusters) {
    Eigen::Vector2d mean = Eigen::Vector2d::Zero();
    for (const MarkingCell* c : members) mean += c->mean.head<2>();
    mean /= static_cast<double>(members.size());
    Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
    for (const MarkingCell* c : members) cov += (c->mean.head<2>() - mean) * (c->mean.head<2>() - mean).transpose();
    const Eigen::Vector2d axis = linalg::EigenSymmetric(Eigen::Matrix2d(cov)).vectors.col(1);
    double lo = 1e300;
    for (const MarkingCell* c : members) lo = std::min(lo, axis.dot(c->mean.head<2>() - mean));
    for (const MarkingCell* c : members)
      groups[{id, static_cast<int>((axis.dot(c->mean.head<2>() - mean) - lo) / o.block_m)}].push_back(c);
  }
  if (summary) summary->clusters = static_cast<int>(cluster_ids.size());
  std::mt19937_64 rng(static_cast<std::uint64_t>(o.seed));
  std::vector<Stroke> strokes;
  int dropped = 0;
  for (auto& [key, group] : groups) {
    std::sort(group.begin(), group.end(), [](const MarkingCell* a, const MarkingCell* b) {
      return a->mean.x() != b->mean.x() ? a->mean.x() < b->mean.x() : a->mean.y() < b->mean.y();
    });
    ExtractStrokes(group, o, &rng, &strokes, &dropped);
  }
  // 3. Chains of strokes end to end: polylines (lines) or single strokes (patches).
  std::vector<MarkingElement> out;
  for (const auto& chain : ChainStrokes(strokes, o)) {
    std::vector<Eigen::Vector3d> polyline;
    double width_sum = 0, length_sum = 0;
    int observations = 0;
    for (std::size_t k = 0; k < chain.size(); ++k) {
      const Stroke& s = strokes[chain[k].first];
      Eigen::Vector3d a(s.a.x(), s.a.y(), s.za), b(s.b.x(), s.b.y(), s.zb);
      if (chain[k].second) std::swap(a, b);
      if (k == 0) polyline.push_back(a);
      else polyline.back() = 0.5 * (polyline.back() + a);  // the joint between two strokes
      polyline.push_back(b);
      width_sum += s.width * s.Length();
      length_sum += s.Length();
      observations = std::max(observations, s.observations);
    }
    std::vector<Eigen::Vector3d> simple;
    Simplify(polyline, o.simplify_m, &simple);
    MarkingElement e;
    e.width_m = static_cast<float>(width_sum / std::max(length_sum, 1e-9));
    e.observations = observations;
    e.vertices = simple;
    const double length = e.Length();
    if (length < o.line_length_m) {
      // A patch: a single straight stroke (a bent short chain becomes its chord).
      e.kind = MarkingElement::Kind::kPatch;
      e.vertices = {simple.front(), simple.back()};
      out.push_back(e);
      if (summary) ++summary->patches, summary->patch_length_m += e.Length();
      continue;
    }
    // A line, cut into elements of at most max_element_length_m (open ends between them).
    e.kind = MarkingElement::Kind::kLine;
    if (summary) ++summary->lines, summary->line_length_m += length;
    const int pieces = static_cast<int>(std::ceil(length / o.max_element_length_m));
    const double piece = length / pieces;
    std::vector<Eigen::Vector3d> current = {simple.front()};
    double done = 0;  // arc length of current.back()
    int made = 0;
    for (std::size_t i = 1; i < simple.size(); ++i) {
      const Eigen::Vector3d from = simple[i - 1], to = simple[i];
      const double seg = (to - from).head<2>().norm();
      double at = 0;  // along this segment
      while (made < pieces - 1 && done + (seg - at) >= piece * (made + 1) - 1e-9) {
        const double cut = piece * (made + 1) - done + at;
        const Eigen::Vector3d p = from + (to - from) * (seg > 0 ? cut / seg : 0.0);
        current.push_back(p);
        MarkingElement part = e;
        part.vertices = current;
        part.open_start = made > 0;
        part.open_end = true;
        out.push_back(part);
        ++made;
        current = {p};
        done += cut - at;
        at = cut;
      }
      done += seg - at;
      current.push_back(to);
    }
    MarkingElement last = e;
    last.vertices = current;
    last.open_start = made > 0;
    last.open_end = false;
    if (last.vertices.size() >= 2) out.push_back(last);
  }
  return out;
}

std::vector<MarkingElement> MergeWithMap(const std::vector<MarkingCell>& cells,
                                         const std::vector<MarkingElement>& existing,
                                         const MarkingMapOptions& o, MarkingMapSummary* summary) {
  MarkingMapSummary local;
  MarkingMapSummary& s = summary ? *summary : local;
  if (existing.empty()) return ParameterizeMarkings(cells, o, &s);
  // The existing elements by the blocks their boxes (grown by the merge distance) touch.
  std::unordered_map<CellKey, std::vector<std::size_t>> by_block;
  for (std::size_t i = 0; i < existing.size(); ++i) {
    const MarkingElement& e = existing[i];
    if (e.vertices.empty()) continue;
    Eigen::Vector3d lo = e.vertices.front(), hi = lo;
    for (const auto& v : e.vertices) lo = lo.cwiseMin(v), hi = hi.cwiseMax(v);
    const double grow = 0.5 * e.width_m + o.merge_distance_m;
    const auto x0 = static_cast<std::int64_t>(std::floor((lo.x() - grow) / o.block_m));
    const auto x1 = static_cast<std::int64_t>(std::floor((hi.x() + grow) / o.block_m));
    const auto y0 = static_cast<std::int64_t>(std::floor((lo.y() - grow) / o.block_m));
    const auto y1 = static_cast<std::int64_t>(std::floor((hi.y() + grow) / o.block_m));
    for (auto y = y0; y <= y1; ++y)
      for (auto x = x0; x <= x1; ++x) by_block[Key(x, y)].push_back(i);
  }
  auto near = [&](const Eigen::Vector3d& p, MarkingElement::Kind kind) {
    const auto it = by_block.find(KeyOf(p, o.block_m));
    if (it == by_block.end()) return false;
    for (std::size_t i : it->second)
      if (existing[i].kind == kind && DistanceToMarking(p.head<2>(), existing[i]) <= o.merge_distance_m) return true;
    return false;
  };
  // A point of a new patch is on an existing patch when it projects inside one of its segments
  // (not beyond its ends: a gap between two pieces is not covered) within the merge distance.
  auto on_patch = [&](const Eigen::Vector3d& p) {
    const auto it = by_block.find(KeyOf(p, o.block_m));
    if (it == by_block.end()) return false;
    for (std::size_t i : it->second) {
      const MarkingElement& e = existing[i];
      if (e.kind != MarkingElement::Kind::kPatch) continue;
      for (std::size_t k = 1; k < e.vertices.size(); ++k) {
        const Eigen::Vector2d a = e.vertices[k - 1].head<2>(), d = e.vertices[k].head<2>() - a;
        const double len = d.norm();
        if (len <= 0) continue;
        const Eigen::Vector2d u = d / len, q = p.head<2>() - a;
        const double t = q.dot(u);
        if (t >= 0 && t <= len && std::abs(u.x() * q.y() - u.y() * q.x()) <= 0.5 * e.width_m + o.merge_distance_m)
          return true;
      }
    }
    return false;
  };
  // Cells on existing lines are mapped already.
  std::vector<MarkingCell> rest;
  rest.reserve(cells.size());
  for (const MarkingCell& c : cells) {
    if (near(c.mean, MarkingElement::Kind::kLine)) ++s.cells_merged;
    else rest.push_back(c);
  }
  // Patches: left out when the map's patches cover them, else stored whole.
  std::vector<MarkingElement> out;
  for (MarkingElement& e : ParameterizeMarkings(rest, o, &s)) {
    if (e.kind != MarkingElement::Kind::kPatch) {
      out.push_back(std::move(e));
      continue;
    }
    constexpr double kStepM = 0.05;
    double length = 0, missed = 0;
    bool any = false;
    for (std::size_t k = 1; k < e.vertices.size(); ++k) {
      const Eigen::Vector3d a = e.vertices[k - 1], b = e.vertices[k];
      const double seg = (b - a).norm();
      const int n = std::max(1, static_cast<int>(std::ceil(seg / kStepM)));
      for (int j = 0; j < n; ++j) {
        const bool covered = on_patch(a + (b - a) * ((j + 0.5) / n));
        any = any || covered;
        if (!covered) missed += seg / n;
      }
      length += seg;
    }
    if (any && missed < o.recover_min_m) {
      ++s.patches_merged;
      --s.patches, s.patch_length_m -= length;
      continue;
    }
    if (any) ++s.patches_recovered;
    out.push_back(std::move(e));
  }
  return out;
}

bool BuildMarkingLayer(const plugin::MapBuildInput& input, const SensorRig& rig,
                       const MarkingExtractorOptions& extractor_options,
                       const MarkingMapOptions& o, plugin::MapLayerSink* sink,
                       MarkingMapSummary* summary, std::string* error) {
  std::string why;
  if (!extractor_options.IsValid(&why)) return Fail(error, "road_markings extractor options: " + why);
  if (!o.IsValid(&why)) return Fail(error, "road_markings map options: " + why);
  if (!input.session) return Fail(error, "road_markings map building: no session given");
  if (!sink) return Fail(error, "road_markings map building: no map layer sink given");
  MarkingMapSummary s;
  s.scans = static_cast<int>(input.session->lidar_stamps().size());
  for (std::size_t i = 1; i < input.vertices.size(); ++i) {
    if (input.vertices[i].stamp < input.vertices[i - 1].stamp)
      return Fail(error, fmt::format("road_markings map building: vertices not sorted by stamp (index {})", i));
  }
  // 1. Marking points of every scan in M, accumulated in cells with the scans that saw each.
  struct Accumulator {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    int points = 0, observations = 0, last_scan = -1;
  };
  std::unordered_map<CellKey, Accumulator> grid, coarse;
  MarkingExtractor extractor(extractor_options);
  int scan_index = 0;
  for (const Stamp stamp : input.session->lidar_stamps()) {
    ++scan_index;
    Pose T_MB;
    if (!InterpolateVertexPose(input.vertices, stamp, o.max_time_offset_s, o.max_interpolation_gap_s, &T_MB)) {
      ++s.scans_far_in_time;
      continue;
    }
    LidarScan scan;
    if (!input.session->ReadLidar(stamp, &scan, &why)) return Fail(error, why);
    scan.stamp = stamp;
    MarkingExtraction extraction;
    extractor.Extract(scan, LidarInBody(rig), &extraction);
    ++s.scans_used;
    s.marking_points += static_cast<std::int64_t>(extraction.points.size());
    for (const MarkingPoint& m : extraction.points) {
      const Eigen::Vector3d p_M = T_MB * m.p_B.cast<double>();
      Accumulator& a = grid[KeyOf(p_M, o.cell_m)];
      a.sum += p_M;
      ++a.points;
      if (a.last_scan != scan_index) ++a.observations, a.last_scan = scan_index;
      Accumulator& c = coarse[KeyOf(p_M, o.observation_cell_m)];
      if (c.last_scan != scan_index) ++c.observations, c.last_scan = scan_index;
    }
  }
  s.cells = static_cast<std::int64_t>(grid.size());
  // 2. Cells seen in enough scans, in a fixed order.
  std::vector<std::pair<CellKey, MarkingCell>> kept;
  for (const auto& [key, a] : grid) {
    const Eigen::Vector3d mean = a.sum / a.points;
    const int seen = coarse[KeyOf(mean, o.observation_cell_m)].observations;
    if (seen < o.min_observations) continue;
    kept.push_back({key, MarkingCell{mean, seen}});
  }
  std::sort(kept.begin(), kept.end(), [](const auto& x, const auto& y) { return x.first < y.first; });
  s.cells_kept = static_cast<std::int64_t>(kept.size());
  // 3. Merge with the markings the map already has (those of the blocks the cells lie in), then
  // 4. strokes and polylines, written to the layer.
  std::vector<MarkingCell> cells;
  cells.reserve(kept.size());
  for (auto& [key, c] : kept) cells.push_back(c);
  std::vector<MarkingElement> existing;
  if (o.merge && input.existing && !cells.empty()) {
    std::map<CellKey, Eigen::Vector2d> blocks;  // block -> its centre
    std::set<std::int64_t> seen;
    for (const MarkingCell& c : cells)
      blocks.emplace(KeyOf(c.mean, o.block_m), Eigen::Vector2d((std::floor(c.mean.x() / o.block_m) + 0.5) * o.block_m,
                                                             (std::floor(c.mean.y() / o.block_m) + 0.5) * o.block_m));
    for (const auto& entry : blocks) {
      const Eigen::Vector2d& centre = entry.second;
      for (const GenericElement& g : input.existing->Generic(kLayer, Disc{centre.x(), centre.y(), 0.75 * o.block_m + 1.0})) {
        if (!seen.insert(g.id.value).second) continue;
        MarkingElement e;
        if (!DecodeMarking(g.data, &e, &why))
          return Fail(error, fmt::format("road_markings map building: existing element {}: {}", g.id.value, why));
        existing.push_back(std::move(e));
      }
    }
  }
  const std::vector<MarkingElement> elements = MergeWithMap(cells, existing, o, &s);
  for (const MarkingElement& e : elements) {
    const GenericElement g = ToGeneric(e, input.session_id, VertexId());
    s.stored_bytes += mapdb::EncodedSize(g);
    sink->AddGeneric(g);
  }
  if (summary) *summary = std::move(s);
  return true;
}

}  // namespace mozard::road_markings
