#include "mozard/curbstones/session_merge.h"

#include <algorithm>
#include <cmath>
#include <unordered_map>

#include <fmt/format.h>

#include "mozard/core/config.h"
#include "mozard/curbstones/bspline.h"

namespace mozard::curbstones {

bool CurbMergeOptions::IsValid(std::string* error) const {
  auto fail = [&](const char* message) { return (*error = message, false); };
  if (!(distance_m > 0.0 && distance_m <= 2.0)) return fail("distance: must be in (0, 2] m");
  return true;
}

void ReadOptions(config::Section& section, CurbMergeOptions* options) {
  section.Get("enabled", &options->enabled);
  section.Get("distance", &options->distance_m);
  section.Validate([&](std::string* e) { return options->IsValid(e); });
}

std::string CurbMergeSummary::BriefReport() const {
  return fmt::format("merged into existing curbs: {} of {} points along them left out",
                     points_covered, points_checked);
}

namespace {

/// Points hashed into cubic cells of the query distance: a point within the distance of a query
/// lies in one of the 27 cells around the query's.
class PointGrid {
 public:
  explicit PointGrid(double cell) : cell_(cell) {}
  void Add(const Eigen::Vector3f& p) {
    if (p.allFinite()) cells_[Key(Cell(p))].push_back(p);
  }
  bool empty() const { return cells_.empty(); }
  bool AnyWithin(const Eigen::Vector3f& q, double distance) const {
    const Cell3 c = Cell(q);
    const float d2 = static_cast<float>(distance * distance);
    for (int dx = -1; dx <= 1; ++dx) {
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dz = -1; dz <= 1; ++dz) {
          const auto it = cells_.find(Key(c + Cell3(dx, dy, dz)));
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
  // Cell indices as 64-bit integers (a float coordinate of any size over a small cell would
  // overflow an int), keyed by their low 21 bits per axis: a collision only adds candidates.
  using Cell3 = Eigen::Matrix<std::int64_t, 3, 1>;
  Cell3 Cell(const Eigen::Vector3f& p) const {
    auto c = [&](float v) {
      const double q = std::floor(double(v) / cell_);
      return static_cast<std::int64_t>(std::clamp(q, -1e15, 1e15));
    };
    return Cell3(c(p.x()), c(p.y()), c(p.z()));
  }
  static std::uint64_t Key(const Cell3& c) {
    auto part = [](std::int64_t v) { return static_cast<std::uint64_t>(v) & 0x1fffff; };
    return part(c.x()) | (part(c.y()) << 21) | (part(c.z()) << 42);
  }
  double cell_;
  std::unordered_map<std::uint64_t, std::vector<Eigen::Vector3f>> cells_;
};

}  // namespace

std::vector<bool> CoveredByExisting(const std::vector<Eigen::Vector3d>& points_M,
                                    const plugin::MapAccess& existing, double distance_m,
                                    double chunk_m) {
  std::vector<bool> covered(points_M.size(), false);
  // The points by chunk (a square of chunk_m in xy), each chunk checked against the existing
  // curbs in the disc around it.
  std::unordered_map<std::uint64_t, std::vector<std::size_t>> chunks;
  auto index = [&](double v) {
    return static_cast<std::int64_t>(std::clamp(std::floor(v / chunk_m), -1e15, 1e15));
  };
  for (std::size_t i = 0; i < points_M.size(); ++i) {
    if (!points_M[i].allFinite()) continue;
    const std::uint64_t key = (static_cast<std::uint64_t>(index(points_M[i].x())) << 32) ^
                              (static_cast<std::uint64_t>(index(points_M[i].y())) & 0xffffffffu);
    chunks[key].push_back(i);
  }
  SplineSamplerOptions dense;  // the gap between samples adds at most distance/32 to a distance
  dense.spacing_m = distance_m / 4.0;
  const SplineSampler sampler(dense);
  for (const auto& [key, members] : chunks) {
    Eigen::Vector2d lo = points_M[members.front()].head<2>(), hi = lo;
    for (std::size_t i : members) {
      lo = lo.cwiseMin(points_M[i].head<2>());
      hi = hi.cwiseMax(points_M[i].head<2>());
    }
    const Eigen::Vector2d centre = 0.5 * (lo + hi);
    const Disc disc{centre.x(), centre.y(), 0.5 * (hi - lo).norm() + distance_m + 0.01};
    std::vector<Eigen::Vector3f> near;
    sampler.Sample(existing.CurbSplines(disc), disc, &near);
    for (const CurbPoints& set : existing.CurbPointSets(disc)) {
      near.insert(near.end(), set.points.begin(), set.points.end());
    }
    if (near.empty()) continue;
    PointGrid grid(distance_m);
    for (const auto& p : near) grid.Add(p);
    for (std::size_t i : members) covered[i] = grid.AnyWithin(points_M[i].cast<float>(), distance_m);
  }
  return covered;
}

}  // namespace mozard::curbstones
