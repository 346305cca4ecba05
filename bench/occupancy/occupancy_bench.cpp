// bench_occupancy --map MAP.mzmap [--points 5000] [--frames 200]
// Per frame (a vertex of the map's first session as the sensor, 2 m above it): the visibility of
// N points spread over the 50 m around it (0.3-8 m above the sensor's ground), three ways:
//   ours       OccupancyVisibility: tiles fetched and decoded once, their occupied blocks in one
//              window (empty-space skipping, occupied-cell boxes), DDA per ray, per-frame cache
//   previous   the same cached tiles, a two-level DDA over each tile's grid (no window, no cache)
//   no cache   tiles fetched and decoded again every frame, then the same DDA
//   octomap    OctoMap's castRay per point on the whole layer as one OcTree (ignoreUnknown)
// Thread CPU time per frame (median, p95) and the load average; the answers must agree.
#include <octomap/OcTree.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "bench_clock.h"
#include "mozard/mapdb/map_store.h"
#include "mozard/occupancy/occupancy_layer.h"
#include "mozard/occupancy/visibility.h"

using namespace mozard;

namespace {

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1))];
}

}  // namespace

int main(int argc, char** argv) {
  std::string map_path;
  int points = 5000, frames = 200;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--map" && i + 1 < argc) map_path = argv[++i];
    else if (a == "--points" && i + 1 < argc) points = std::atoi(argv[++i]);
    else if (a == "--frames" && i + 1 < argc) frames = std::atoi(argv[++i]);
    else {
      std::fprintf(stderr, "usage: bench_occupancy --map MAP.mzmap [--points N] [--frames N]\n");
      return 2;
    }
  }
  if (map_path.empty() || points <= 0 || frames <= 0) {
    std::fprintf(stderr, "bench_occupancy: --map MAP.mzmap (with an occupancy layer) is required\n");
    return 2;
  }
  mapdb::MapStore store;
  std::string error;
  if (!store.Open(map_path, mapdb::OpenMode::kReadOnly, &error)) {
    std::fprintf(stderr, "bench_occupancy: %s\n", error.c_str());
    return 3;
  }
  std::vector<mapdb::SessionRecord> sessions;
  std::vector<MapVertex> vertices;
  if (!store.Sessions(&sessions, &error) || sessions.empty() ||
      !store.SessionVertices(sessions[0].id, &vertices, &error) || vertices.empty()) {
    std::fprintf(stderr, "bench_occupancy: %s: no session with vertices %s\n", map_path.c_str(), error.c_str());
    return 3;
  }
  const mapdb::StoreMapAccess map(&store);
  // The whole layer as one OcTree in M (the export's tree), for OctoMap's castRay.
  std::vector<GenericElement> blobs;
  for (const auto& s : sessions) {
    mapdb::QueryResult r;
    if (!store.SessionElements(s.id, {occupancy::kOccupancyLayer}, &r, &error)) return 3;
    blobs.insert(blobs.end(), r.generic.begin(), r.generic.end());
  }
  const std::string bt = (std::filesystem::temp_directory_path() / "bench_occupancy.bt").string();
  occupancy::OccupancyExportSummary es;
  if (!occupancy::ExportOccupancy(blobs, bt, true, &es, nullptr, &error)) {
    std::fprintf(stderr, "bench_occupancy: %s\n", error.c_str());
    return 3;
  }
  octomap::OcTree tree(bt);
  std::filesystem::remove(bt);
  const double clearance = occupancy::VisibilityOptions().clearance_m;

  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1, 1), h(0.3, 8.0);
  occupancy::OccupancyVisibility ours;
  std::vector<double> t_ours, t_first, t_nocache, t_octomap, t_previous;
  std::size_t hidden = 0, disagree_nocache = 0, disagree_octomap = 0, disagree_previous = 0, total = 0;
  const std::size_t stride = std::max<std::size_t>(1, vertices.size() / static_cast<std::size_t>(frames));
  for (std::size_t f = 0; f < vertices.size() && t_ours.size() + t_first.size() < static_cast<std::size_t>(frames);
       f += stride) {
    const Eigen::Vector3d ground = vertices[f].T_MB.translation();
    const Eigen::Vector3d sensor = ground + Eigen::Vector3d(0, 0, 2.0);
    std::vector<Eigen::Vector3d> p;
    while (p.size() < static_cast<std::size_t>(points)) {
      const Eigen::Vector2d d(u(rng), u(rng));
      if (d.norm() > 1) continue;
      p.emplace_back(ground.x() + 50 * d.x(), ground.y() + 50 * d.y(), ground.z() + h(rng));
    }
    std::vector<std::uint8_t> a, b;
    double t0 = bench::CpuMs();
    const std::size_t fetched = ours.stats().tiles_fetched;
    ours.Visible(map, sensor, p, &a);
    double t1 = bench::CpuMs();
    (ours.stats().tiles_fetched > fetched ? t_first : t_ours).push_back(t1 - t0);
    // The previous way on the same cached tiles: a two-level DDA over each tile's grid, no window,
    // no per-frame cache.
    std::vector<std::uint8_t> prev;
    t0 = bench::CpuMs();
    ours.VisibleUncached(map, sensor, p, &prev);
    t1 = bench::CpuMs();
    t_previous.push_back(t1 - t0);
    for (std::size_t i = 0; i < p.size(); ++i) {
      disagree_previous += a[i] != prev[i];
    }
    occupancy::OccupancyVisibility fresh;  // no tile cache: fetched and decoded this frame
    t0 = bench::CpuMs();
    fresh.VisibleUncached(map, sensor, p, &b);
    t1 = bench::CpuMs();
    t_nocache.push_back(t1 - t0);
    for (std::size_t i = 0; i < p.size(); ++i) disagree_nocache += a[i] != b[i];
    t0 = bench::CpuMs();
    std::vector<std::uint8_t> c(p.size(), 1);
    const octomap::point3d origin(static_cast<float>(sensor.x()), static_cast<float>(sensor.y()),
                                  static_cast<float>(sensor.z()));
    for (std::size_t i = 0; i < p.size(); ++i) {
      const Eigen::Vector3d d = p[i] - sensor;
      const double range = d.norm() - clearance;
      if (range <= 0) continue;
      octomap::point3d end;
      const octomap::point3d dir(static_cast<float>(d.x()), static_cast<float>(d.y()), static_cast<float>(d.z()));
      if (tree.castRay(origin, dir, end, true, range)) c[i] = (end - origin).norm() > range ? 1 : 0;
    }
    t1 = bench::CpuMs();
    t_octomap.push_back(t1 - t0);
    for (std::size_t i = 0; i < p.size(); ++i) {
      disagree_octomap += a[i] != c[i];
      hidden += a[i] == 0;
    }
    total += p.size();
  }
  std::printf("bench_occupancy: %s, %zu occupied voxels at %.2f m, %d points per frame within 50 m, %zu frames; "
              "load average %s\n",
              map_path.c_str(), es.occupied_voxels, tree.getResolution(), points, t_nocache.size(),
              bench::LoadAverage().c_str());
  std::printf("  %.1f %% of the points hidden; answers differing from ours: previous %zu, no-cache %zu, octomap %zu of %zu\n",
              100.0 * static_cast<double>(hidden) / static_cast<double>(std::max<std::size_t>(1, total)),
              disagree_previous, disagree_nocache, disagree_octomap, total);
  std::printf("  ours: %zu rays, %.0f cells visited per ray, %zu per-frame cache hits\n", ours.stats().rays,
              static_cast<double>(ours.stats().cells_visited) / static_cast<double>(std::max<std::size_t>(1, ours.stats().rays)),
              ours.stats().frame_cache_hits);
  std::printf("  %-44s %10s %10s %8s\n", "thread CPU per frame [ms]", "median", "p95", "frames");
  std::printf("  %-44s %10.3f %10.3f %8zu\n", "ours (block window, skipping, cell boxes)", Quantile(t_ours, 0.5),
              Quantile(t_ours, 0.95), t_ours.size());
  std::printf("  %-44s %10.3f %10.3f %8zu\n", "ours, frames that fetched a new tile", Quantile(t_first, 0.5),
              Quantile(t_first, 0.95), t_first.size());
  std::printf("  %-44s %10.3f %10.3f %8zu\n", "previous: DDA per tile grid, no frame cache", Quantile(t_previous, 0.5),
              Quantile(t_previous, 0.95), t_previous.size());
  std::printf("  %-44s %10.3f %10.3f %8zu\n", "no tile cache (fetch + decode every frame)", Quantile(t_nocache, 0.5),
              Quantile(t_nocache, 0.95), t_nocache.size());
  std::printf("  %-44s %10.3f %10.3f %8zu\n", "OctoMap castRay per point (whole OcTree)", Quantile(t_octomap, 0.5),
              Quantile(t_octomap, 0.95), t_octomap.size());
  return 0;
}
