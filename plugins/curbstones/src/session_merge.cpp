#include "mozard/curbstones/session_merge.h"

#include <algorithm>
#include <cmath>
#include <unordered_map>

#include <fmt/format.h>

#include "mozard/core/config.h"
#include "mozard/curbstones/bspline.h"
#include "mozard/curbstones/parameterization.h"
#include "mozard/mapdb/codec.h"

namespace mozard::curbstones {

bool CurbMergeOptions::IsValid(std::string* error) const {
  auto fail = [&](const char* message) { return (*error = message, false); };
  if (!(distance_m > 0.0 && distance_m <= 2.0)) return fail("distance: must be in (0, 2] m");
  if (!(min_coverage > 0.0 && min_coverage <= 1.0)) {
    return fail("min_coverage: must be in (0, 1]");
  }
  if (!(sample_spacing_m >= 0.01 && sample_spacing_m <= 5.0)) {
    return fail("sample_spacing: must be in [0.01, 5] m");
  }
  return true;
}

void ReadOptions(config::Section& section, CurbMergeOptions* options) {
  section.Get("enabled", &options->enabled);
  section.Get("distance", &options->distance_m);
  section.Get("min_coverage", &options->min_coverage);
  section.Get("sample_spacing", &options->sample_spacing_m);
  section.Validate([&](std::string* e) { return options->IsValid(e); });
}

std::string CurbMergeSummary::BriefReport() const {
  return fmt::format("merged into existing curbs: {} of {} splines, {} of {} raw point sets ({} B)",
                     splines_merged, splines_checked, point_sets_merged, point_sets_checked,
                     bytes_merged);
}

namespace {

/// Points hashed into cubic cells of the query distance: a point within the distance of a query
/// lies in one of the 27 cells around the query's.
class PointGrid {
 public:
  explicit PointGrid(double cell) : cell_(cell) {}
  void Add(const Eigen::Vector3f& p) { cells_[Key(Cell(p))].push_back(p); }
  bool empty() const { return cells_.empty(); }
  bool AnyWithin(const Eigen::Vector3f& q, double distance) const {
    const Eigen::Vector3i c = Cell(q);
    const float d2 = static_cast<float>(distance * distance);
    for (int dx = -1; dx <= 1; ++dx) {
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dz = -1; dz <= 1; ++dz) {
          const auto it = cells_.find(Key(c + Eigen::Vector3i(dx, dy, dz)));
          if (it == cells_.end()) continue;
          for (const auto& p : it->second) {
            if ((p - q).squaredNorm() <= d2) return true;
          }
        }
      }
    }
    return false;
  }

 private:
  Eigen::Vector3i Cell(const Eigen::Vector3f& p) const {
    return Eigen::Vector3i(static_cast<int>(std::floor(p.x() / cell_)),
                           static_cast<int>(std::floor(p.y() / cell_)),
                           static_cast<int>(std::floor(p.z() / cell_)));
  }
  static std::uint64_t Key(const Eigen::Vector3i& c) {  // 21 bits per axis, as unsigned
    auto part = [](int v) { return static_cast<std::uint64_t>(static_cast<std::uint32_t>(v)) & 0x1fffff; };
    return part(c.x()) | (part(c.y()) << 21) | (part(c.z()) << 42);
  }
  double cell_;
  std::unordered_map<std::uint64_t, std::vector<Eigen::Vector3f>> cells_;
};

}  // namespace

double CoverageByExisting(const std::vector<Eigen::Vector3f>& samples,
                          const plugin::MapAccess& existing, double distance_m) {
  if (samples.empty()) return 0.0;
  Eigen::Vector3f lo = samples.front(), hi = samples.front();
  for (const auto& p : samples) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const Eigen::Vector3f centre = 0.5f * (lo + hi);
  const double radius = 0.5 * double((hi - lo).head<2>().norm()) + distance_m + 0.5;
  const Disc disc{centre.x(), centre.y(), radius};
  // Existing splines sampled densely (a quarter of the distance): the gap between two samples
  // adds at most distance/8 to a sample's distance to the curve.
  SplineSamplerOptions dense;
  dense.spacing_m = distance_m / 4.0;
  const SplineSampler sampler(dense);
  std::vector<Eigen::Vector3f> near;
  sampler.Sample(existing.CurbSplines(disc), disc, &near);
  for (const CurbPoints& set : existing.CurbPointSets(disc)) {
    near.insert(near.end(), set.points.begin(), set.points.end());
  }
  PointGrid grid(distance_m);
  for (const auto& p : near) grid.Add(p);
  if (grid.empty()) return 0.0;
  int covered = 0;
  for (const auto& q : samples) covered += grid.AnyWithin(q, distance_m) ? 1 : 0;
  return double(covered) / double(samples.size());
}

void MergeWithExisting(const plugin::MapAccess& existing, const CurbMergeOptions& options,
                       CurbLayers* layers, CurbMergeSummary* summary) {
  CurbMergeSummary s;
  if (options.enabled && layers) {
    SplineSamplerOptions so;
    so.spacing_m = options.sample_spacing_m;
    const SplineSampler sampler(so);
    std::vector<CurbSpline> kept_splines;
    for (auto& spline : layers->splines) {
      ++s.splines_checked;
      std::vector<Eigen::Vector3f> samples;
      sampler.Sample(spline, &samples);
      if (CoverageByExisting(samples, existing, options.distance_m) >= options.min_coverage) {
        ++s.splines_merged;
        s.bytes_merged += mapdb::EncodedSize(spline);
      } else {
        kept_splines.push_back(std::move(spline));
      }
    }
    layers->splines = std::move(kept_splines);
    std::vector<CurbPoints> kept_sets;
    for (auto& set : layers->point_sets) {
      ++s.point_sets_checked;
      if (CoverageByExisting(set.points, existing, options.distance_m) >= options.min_coverage) {
        ++s.point_sets_merged;
        s.bytes_merged += mapdb::EncodedSize(set);
      } else {
        kept_sets.push_back(std::move(set));
      }
    }
    layers->point_sets = std::move(kept_sets);
  }
  if (summary) *summary = s;
}

}  // namespace mozard::curbstones
