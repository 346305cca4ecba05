// bench_curb_tracking: the same input and map curb clouds through our planar NDT and through
// pcl::NormalDistributionsTransform, in one run. Prints, per input size, the time per alignment
// (median, p90), the iterations, the final error against the known offset and the speed ratio.
// Ours runs as in the tracker: a coarse pass (0.20 m cell sigma floor, step tolerance
// coarse_epsilon 0.01; its correction only),
// then a fine one (0.10 m) with the evaluation at its end (score, information).
//
//   bench_curb_tracking [--trials N] [--no-pcl]   (N alignments per scene and size; default 10)
//
// Scenes: straight road, bend, intersection, roundabout (synthetic curbs, plugins/curbstones/
// tests/synthetic_curbs.h); map cloud = curbs sampled every 0.30 m within 50 m (as the spline
// sampler does); input = noisy detections (sigma 3 cm) within 30 m; prior offsets uniform in
// along +-0.5 m, lateral +-0.5 m, yaw +-3 deg. Errors: lateral |y| and |yaw| over all scenes, and
// along-road |x| over the scenes that observe it (not the straight road). Single thread.

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <random>
#include <string>
#include <vector>

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/registration/ndt.h>

#include "bench_clock.h"
#include "mozard/curbstones/curb_tracker.h"
#include "mozard/curbstones/ndt.h"
#include "synthetic_curbs.h"

namespace {

using mozard::Pose;
using namespace mozard::curbstones;
using Clock = std::chrono::steady_clock;

using mozard::bench::CpuMs;
using mozard::bench::LoadAverage;

struct Stats {
  std::vector<double> ms, wall_ms, iterations, along, lateral, yaw_deg;
};

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const std::size_t i = std::min(v.size() - 1, static_cast<std::size_t>(q * (v.size() - 1) + 0.5));
  return v[i];
}

pcl::PointCloud<pcl::PointXYZ>::Ptr ToPcl(const std::vector<Eigen::Vector3f>& points) {
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  cloud->reserve(points.size());
  for (const Eigen::Vector3f& p : points) cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  return cloud;
}

void Record(Stats* s, double ms, double wall_ms, int iterations, const Eigen::Vector3d& e,
            bool along_observable) {
  s->ms.push_back(ms);
  s->wall_ms.push_back(wall_ms);
  s->iterations.push_back(iterations);
  if (along_observable) s->along.push_back(std::abs(e.x()));
  s->lateral.push_back(std::abs(e.y()));
  s->yaw_deg.push_back(std::abs(e.z()) * 180.0 / M_PI);
}

void PrintRow(const char* name, int n, const Stats& s) {
  std::printf("%-5s %6d %9.3f %9.3f %9.3f %6.1f %10.4f %10.4f %10.4f %10.4f %9.3f\n", name, n,
              Quantile(s.ms, 0.5), Quantile(s.ms, 0.9), Quantile(s.wall_ms, 0.5),
              Quantile(s.iterations, 0.5),
              Quantile(s.lateral, 0.5), Quantile(s.lateral, 0.9), Quantile(s.along, 0.5),
              Quantile(s.along, 0.9), Quantile(s.yaw_deg, 0.9));
}

}  // namespace

int main(int argc, char** argv) {
  int trials = 10;
  bool with_pcl = true;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--trials") == 0 && i + 1 < argc) {
      trials = std::atoi(argv[++i]);
    } else if (std::strcmp(argv[i], "--no-pcl") == 0) {
      with_pcl = false;  // profiling our NDT alone
    } else {
      std::fprintf(stderr, "usage: bench_curb_tracking [--trials N] [--no-pcl]\n");
      return 2;
    }
  }
  if (trials < 1) {
    std::fprintf(stderr, "bench_curb_tracking: --trials must be >= 1\n");
    return 2;
  }
  const std::vector<synthetic::Scene> scenes = {synthetic::StraightRoad(), synthetic::Curve(),
                                                synthetic::Intersection(), synthetic::Roundabout()};
  NdtOptions options;  // resolution 1 m, outlier ratio 0.55, epsilon 1e-3, 35 iterations
  const Ndt ndt(options);
  NdtOptions coarse_options = options;
  coarse_options.transformation_epsilon = CurbTrackerOptions().coarse_epsilon;
  const Ndt coarse_ndt(coarse_options);  // the tracker's coarse pass

  std::printf("curb tracking: our planar NDT vs pcl::NormalDistributionsTransform (same clouds)\n");
  std::printf("%d scenes x %d trials per size; resolution %.2f m; thread CPU ms per alignment "
              "(wall_med: wall clock)\n",
              static_cast<int>(scenes.size()), trials, options.resolution_m);
  std::printf("load average at start: %s (2 cores)\n", LoadAverage().c_str());
  std::printf("%-5s %6s %9s %9s %9s %6s %10s %10s %10s %10s %9s\n", "impl", "points", "med_ms",
              "p90_ms", "wall_med", "iters", "lat_med_m", "lat_p90_m", "alg_med_m", "alg_p90_m", "yaw_p90");

  double map_ours_ms = 0.0, map_pcl_ms = 0.0;
  for (int n : {500, 2000, 5000}) {
    Stats ours, theirs;
    for (std::size_t si = 0; si < scenes.size(); ++si) {
      const synthetic::Scene& scene = scenes[si];
      const bool along_observable = scene.name != "straight";
      const auto map_points = synthetic::MapCloud(scene, 50.0);

      // Map side, built once per region by both implementations.
      auto t0 = Clock::now();
      NdtMap map, coarse_map;
      NdtOptions coarse = options;
      coarse.min_sigma_m = 0.20;  // the tracker's coarse_min_sigma
      std::string error;
      if (!map.Build(map_points, options, &error) ||
          !coarse_map.Build(map_points, coarse, &error)) {
        std::fprintf(stderr, "bench_curb_tracking: %s\n", error.c_str());
        return 1;
      }
      map_ours_ms += std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
      pcl::NormalDistributionsTransform<pcl::PointXYZ, pcl::PointXYZ> pcl_ndt;
      // PCL default 6 would drop 1 m cells of 0.30 m spline samples; must precede the target.
      pcl_ndt.setMinPointPerVoxel(static_cast<unsigned>(options.min_points_per_cell));
      pcl_ndt.setResolution(static_cast<float>(options.resolution_m));
      pcl_ndt.setOulierRatio(options.outlier_ratio);
      pcl_ndt.setTransformationEpsilon(options.transformation_epsilon);
      pcl_ndt.setStepSize(0.1);
      pcl_ndt.setMaximumIterations(options.max_iterations);
      t0 = Clock::now();
      pcl_ndt.setInputTarget(ToPcl(map_points));
      map_pcl_ms += std::chrono::duration<double, std::milli>(Clock::now() - t0).count();

      std::mt19937 rng(static_cast<std::uint32_t>(1000 * n + si));
      std::uniform_real_distribution<double> u(-1.0, 1.0);
      for (int t = 0; t < trials; ++t) {
        const auto input =
            synthetic::Detection(scene, scene.T_MB, n, 30.0, 0.03, static_cast<std::uint32_t>(t));
        const Pose prior = synthetic::OffsetPrior(scene.T_MB, 0.5 * u(rng), 0.5 * u(rng),
                                                  3.0 * M_PI / 180.0 * u(rng));
        // Ours.
        double c0 = CpuMs();
        auto w0 = Clock::now();
        // As the tracker does: a coarse pass (wide cells) and a fine pass from its result.
        const NdtSummary c = coarse_ndt.Align(coarse_map, input, prior, {}, /*evaluate_at_end=*/false);
        const NdtSummary s = ndt.Align(map, input, prior, c.correction);
        const double ms_ours = CpuMs() - c0;
        const double wall_ours = std::chrono::duration<double, std::milli>(Clock::now() - w0).count();
        Record(&ours, ms_ours, wall_ours, c.iterations + s.iterations,
               synthetic::PlanarError(scene.T_MB, prior * s.correction.ToPose()), along_observable);
        if (!with_pcl) continue;
        // PCL: the same input cloud in the body frame, the prior as the initial guess.
        const auto source = ToPcl(input);
        pcl::PointCloud<pcl::PointXYZ> aligned;
        c0 = CpuMs();
        w0 = Clock::now();
        pcl_ndt.setInputSource(source);
        pcl_ndt.align(aligned, prior.matrix().cast<float>());
        const double ms_pcl = CpuMs() - c0;
        const double wall_pcl = std::chrono::duration<double, std::milli>(Clock::now() - w0).count();
        const Pose estimate(Eigen::Isometry3d(pcl_ndt.getFinalTransformation().cast<double>()));
        Record(&theirs, ms_pcl, wall_pcl, pcl_ndt.getFinalNumIteration(),
               synthetic::PlanarError(scene.T_MB, estimate), along_observable);
      }
    }
    PrintRow("ours", n, ours);
    if (!with_pcl) continue;
    PrintRow("pcl", n, theirs);
    std::printf("speed ratio at %d points: %.1fx (median), %.1fx (p90)\n", n,
                Quantile(theirs.ms, 0.5) / Quantile(ours.ms, 0.5),
                Quantile(theirs.ms, 0.9) / Quantile(ours.ms, 0.9));
  }
  std::printf("load average at end: %s\n", LoadAverage().c_str());
  std::printf("map build (once per region, mean over scenes and sizes): ours %.3f ms, pcl %.3f ms\n",
              map_ours_ms / 12.0, map_pcl_ms / 12.0);
  return 0;
}
