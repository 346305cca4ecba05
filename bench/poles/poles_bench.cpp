// bench_poles: the pole modality's costs on one core (thread CPU time, median of repetitions),
// each beside a baseline in the same run (docs/poles.md, "Speed"):
//   extraction  on the 6 real KITTI 00 HDL-64E scans (~121 000 points each): ours (ground cells,
//               isolation per height layer, stacks) against PCL's EuclideanClusterExtraction
//               (kd-tree, 0.3 m tolerance) on the same slab points above the same ground, its
//               clusters filtered by the same footprint;
//   tracking    one frame of 12 detections against 60 map poles (a street of lamps, posts and
//               trunks) from a prior 0.8 m off: ours (gated pairs) against the same RANSAC on
//               every detection x map pole pair (no gate), and the map merge of 120 elements.
//
//   bench_poles [--data DIR] [--repeat N]
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/extract_clusters.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "mozard/core/session.h"
#include "mozard/poles/pole_extractor.h"
#include "mozard/poles/pole_map.h"
#include "mozard/poles/pole_tracker.h"
#include "bench_clock.h"

namespace {

using namespace mozard;
using namespace mozard::poles;

using bench::LoadAverage;
const auto ThreadCpuMs = bench::CpuMs;

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

// The baseline: the same ground (lowest point per 2 m cell and neighbours) and slab, then PCL's
// Euclidean clustering; a cluster whose xy box fits max_diameter_m is a pole.
std::size_t PclPoles(const std::vector<LidarPoint>& scan, const Pose& T_BL, const PoleExtractorOptions& o) {
  const double cell = o.ground_cell_m;
  const int n = 2 * static_cast<int>(std::ceil(o.max_range_m / cell)) + 1, h = n / 2;
  std::vector<float> low(static_cast<size_t>(n) * n, std::numeric_limits<float>::infinity());
  std::vector<Eigen::Vector3f> pts;
  std::vector<int> cells;
  const Eigen::Vector3f s = T_BL.translation().cast<float>();
  for (const auto& p : scan) {
    const Eigen::Vector3f b = T_BL.rotationMatrix().cast<float>() * Eigen::Vector3f(p.x, p.y, p.z) + s;
    const float dx = b.x() - s.x(), dy = b.y() - s.y(), r = std::hypot(dx, dy);
    if (r > o.max_range_m || r < o.min_range_m) continue;
    const int ix = static_cast<int>(std::floor(dx / cell)) + h, iy = static_cast<int>(std::floor(dy / cell)) + h;
    if (ix < 0 || iy < 0 || ix >= n || iy >= n) continue;
    low[iy * n + ix] = std::min(low[iy * n + ix], b.z());
    pts.push_back(b);
    cells.push_back(iy * n + ix);
  }
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  for (size_t i = 0; i < pts.size(); ++i) {
    const int c = cells[i], cx = c % n, cy = c / n;
    float g = std::numeric_limits<float>::infinity();
    for (int y = std::max(0, cy - 1); y <= std::min(n - 1, cy + 1); ++y)
      for (int x = std::max(0, cx - 1); x <= std::min(n - 1, cx + 1); ++x) g = std::min(g, low[y * n + x]);
    const float height = pts[i].z() - g;
    if (height >= o.slab_min_m && height <= o.slab_max_m) cloud->push_back({pts[i].x(), pts[i].y(), pts[i].z()});
  }
  pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
  tree->setInputCloud(cloud);
  std::vector<pcl::PointIndices> clusters;
  pcl::EuclideanClusterExtraction<pcl::PointXYZ> ec;
  ec.setClusterTolerance(0.3);
  ec.setMinClusterSize(1);
  ec.setMaxClusterSize(100000000);
  ec.setSearchMethod(tree);
  ec.setInputCloud(cloud);
  ec.extract(clusters);
  std::size_t poles = 0;
  for (const auto& c : clusters) {
    float x0 = 1e9f, x1 = -1e9f, y0 = 1e9f, y1 = -1e9f;
    for (int i : c.indices) {
      x0 = std::min(x0, (*cloud)[i].x), x1 = std::max(x1, (*cloud)[i].x);
      y0 = std::min(y0, (*cloud)[i].y), y1 = std::max(y1, (*cloud)[i].y);
    }
    if (x1 - x0 <= o.max_diameter_m && y1 - y0 <= o.max_diameter_m) ++poles;
  }
  return poles;
}

}  // namespace

int main(int argc, char** argv) {
  std::string data = std::string(MOZARD_SHARED_DIR) + "/data/kitti-00-first6/velodyne";
  int repeat = 5;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--data" && i + 1 < argc) {
      data = argv[++i];
    } else if (a == "--repeat" && i + 1 < argc) {
      repeat = std::max(1, std::atoi(argv[++i]));
    } else {
      std::fprintf(stderr, "usage: %s [--data DIR] [--repeat N]\n", argv[0]);
      return 2;
    }
  }
  std::printf("bench_poles: %d repetitions, thread CPU time, load average %s\n", repeat, LoadAverage().c_str());

  // ---- extraction on real scans ----
  const Pose T_BL = Pose::FromXYZYaw(0, 0, 1.73, 0);
  PoleExtractor extractor;
  std::vector<double> ours_ms, pcl_ms;
  std::size_t points = 0, ours_poles = 0, pcl_poles = 0, scans = 0;
  for (int k = 0; k < 6; ++k) {
    char name[32];
    std::snprintf(name, sizeof(name), "/%06d.bin", k);
    std::vector<LidarPoint> scan;
    std::string error;
    if (!session::ReadKittiBin(data + name, &scan, &error)) {
      std::fprintf(stderr, "%s (pass --data DIR)\n", error.c_str());
      return 1;
    }
    ++scans;
    points += scan.size();
    std::vector<double> a, b;
    for (int r = 0; r < repeat; ++r) {
      double t0 = ThreadCpuMs();
      ours_poles += r == 0 ? extractor.Extract(scan, T_BL).size() : (extractor.Extract(scan, T_BL), 0);
      a.push_back(ThreadCpuMs() - t0);
      t0 = ThreadCpuMs();
      const std::size_t p = PclPoles(scan, T_BL, extractor.options());
      b.push_back(ThreadCpuMs() - t0);
      if (r == 0) pcl_poles += p;
    }
    ours_ms.push_back(Median(a));
    pcl_ms.push_back(Median(b));
  }
  std::printf("extraction, %zu KITTI 00 scans, %.0f points per scan:\n", scans, double(points) / scans);
  std::printf("  %-42s median %7.2f ms  max %7.2f ms per scan, %zu poles\n", "ours (height layers, stacks)",
              Median(ours_ms), *std::max_element(ours_ms.begin(), ours_ms.end()), ours_poles);
  std::printf("  %-42s median %7.2f ms  max %7.2f ms per scan, %zu small clusters\n",
              "baseline: PCL Euclidean clustering (0.3 m)", Median(pcl_ms),
              *std::max_element(pcl_ms.begin(), pcl_ms.end()), pcl_poles);

  // ---- tracking ----
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  std::vector<PoleLandmark> map;
  std::vector<GenericElement> elements;
  for (int i = 0; i < 60; ++i) {
    PoleLandmark p;
    p.id = ElementId(i + 1);
    p.position_M = Eigen::Vector3d(-60 + 2.0 * i + u(rng) * 2, (i % 2 ? 6.0 : -6.0) + u(rng), 0);
    p.radius_m = 0.1, p.height_m = 5, p.observations = 10;
    map.push_back(p);
    elements.push_back(ToElement(p));
    PoleLandmark again = p;
    again.id = ElementId(1000 + i);
    again.root = p.id;
    elements.push_back(ToElement(again));
  }
  const Pose truth = Pose::FromXYZYaw(0, 0, 0, 0.02);
  std::vector<PoleDetection> detections;
  std::normal_distribution<double> noise(0, 0.05);
  for (const auto& p : map) {
    Eigen::Vector3d b = truth.inverse() * p.position_M;
    if (b.head<2>().norm() > 40 || detections.size() >= 12 || (rng() % 3) != 0) continue;
    b.x() += noise(rng), b.y() += noise(rng);
    PoleDetection d;
    d.position_B = b, d.confidence = 0.9, d.radius_m = 0.1;
    detections.push_back(d);
  }
  PoseWithCovariance prior;
  prior.pose = truth * Pose::FromXYZYaw(0.8, -0.2, 0, 0.01);
  prior.covariance = Covariance6d::Identity() * 1e-4;
  prior.covariance(0, 0) = 1.0, prior.covariance(1, 1) = 0.25, prior.covariance(5, 5) = 0.001;
  PoleTracker gated;
  PoleTrackerOptions open_options;
  open_options.gate_chi2 = 1e12;
  open_options.max_pairs = 1000;
  open_options.innovation_chi2 = 1e12;
  PoleTracker ungated(open_options);
  const int frames = 200 * repeat;
  auto time_track = [&](const PoleTracker& t, bool* accepted, double* inliers) {
    std::vector<double> ms;
    for (int f = 0; f < frames; ++f) {
      const double t0 = ThreadCpuMs();
      const auto r = t.Track(Stamp(f), detections, prior, map);
      ms.push_back(ThreadCpuMs() - t0);
      *accepted = r.accepted;
      *inliers = r.stats.count("inliers") ? r.stats.at("inliers") : 0;
    }
    return ms;
  };
  bool acc_a = false, acc_b = false;
  double in_a = 0, in_b = 0;
  const auto ta = time_track(gated, &acc_a, &in_a);
  const auto tb = time_track(ungated, &acc_b, &in_b);
  std::vector<double> merge_ms;
  for (int f = 0; f < frames; ++f) {
    const double t0 = ThreadCpuMs();
    const auto merged = MergeLandmarks(elements);
    merge_ms.push_back(ThreadCpuMs() - t0);
    if (merged.size() != map.size()) return 1;
  }
  auto p99 = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[static_cast<size_t>(0.99 * (v.size() - 1))];
  };
  std::printf("tracking, %zu detections against %zu map poles, %d frames:\n", detections.size(), map.size(), frames);
  std::printf("  %-42s median %7.3f ms  p99 %7.3f ms per frame (%s, %.0f inliers)\n", "ours (gated pairs)",
              Median(ta), p99(ta), acc_a ? "accepted" : "rejected", in_a);
  std::printf("  %-42s median %7.3f ms  p99 %7.3f ms per frame (%s, %.0f inliers)\n",
              "baseline: every pair, no gate", Median(tb), p99(tb), acc_b ? "accepted" : "rejected", in_b);
  std::printf("  %-42s median %7.3f ms  p99 %7.3f ms per frame\n", "map merge of 120 elements", Median(merge_ms),
              p99(merge_ms));
  return 0;
}
