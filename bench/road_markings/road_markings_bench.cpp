// bench_road_markings: marking extraction per scan and marking tracking per frame, each with a
// baseline in the same run, thread CPU time on one core.
//
//   bench_road_markings [--trials N] [--kitti DIR] [--session DIR [--scans K]]
//
// Extraction: the adaptive extractor against a fixed threshold (ground band |z_B| < 0.2 m and
// intensity > 0.5, the obvious method) on (a) a synthetic 128 000-point HDL-64-like scan of a
// painted street, (b) the same with the intensity falling off with range (x exp(-0.05 r)),
// (c) the real KITTI 00 scans (--kitti, default ../shared/data/kitti-00-first6/velodyne),
// (d) K scans of a simulated session (--session, e.g. `mozard sim --lidar hdl64` output).
// On (a) and (b) precision (points on paint within 5 cm) and recall (painted strips within 4-25 m
// with a point) are printed for both.
// Tracking: MarkingTracker::Track on the synthetic street (edge lines, dashes, a stop line), the
// prior off by up to +-1 m along, +-0.3 m lateral, +-1 deg; baseline: pcl::IterativeClosestPoint
// (point to point) of the same downsampled points to the map's paint sampled every 0.1 m.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <map>
#include <random>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/registration/icp.h>

#include "bench_clock.h"
#include "mozard/core/session.h"
#include "mozard/road_markings/extractor.h"
#include "mozard/road_markings/marking_tracker.h"
#include "synthetic_markings.h"

namespace {

using namespace mozard;
using namespace mozard::road_markings;
namespace fs = std::filesystem;

using mozard::bench::CpuMs;
using mozard::bench::LoadAverage;

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(q * (v.size() - 1) + 0.5))];
}

/// The baseline extractor: a fixed ground band and a fixed intensity threshold.
void FixedThreshold(const LidarScan& scan, const Pose& T_BL, std::vector<MarkingPoint>* out) {
  out->clear();
  const Eigen::Matrix3f R = T_BL.rotationMatrix().cast<float>();
  const Eigen::Vector3f t = T_BL.translation().cast<float>();
  for (const LidarPoint& q : scan.points_L) {
    const Eigen::Vector3f p = R * Eigen::Vector3f(q.x, q.y, q.z) + t;
    const float dx = p.x() - t.x(), dy = p.y() - t.y();
    const float r2 = dx * dx + dy * dy;
    if (r2 < 9.0f || r2 > 900.0f || std::abs(p.z()) > 0.2f || q.intensity <= 0.5f) continue;
    MarkingPoint m;
    m.p_B = p;
    m.intensity = q.intensity;
    out->push_back(m);
  }
}

struct Quality {
  double precision = 0, recall = 0;
};

Quality Score(const std::vector<MarkingPoint>& points, const std::vector<testing::Strip>& strips,
              const Pose& T_MB, const Pose& T_BL) {
  Quality q;
  int on = 0;
  for (const MarkingPoint& m : points) {
    const Eigen::Vector2d p = (T_MB * m.p_B.cast<double>()).head<2>();
    for (const testing::Strip& s : strips) {
      testing::Strip wide = s;
      const Eigen::Vector2d u = (s.b - s.a).normalized();
      wide.width += 0.1, wide.a -= 0.05 * u, wide.b += 0.05 * u;
      if (wide.Contains(p)) {
        ++on;
        break;
      }
    }
  }
  q.precision = points.empty() ? 0.0 : static_cast<double>(on) / points.size();
  const Eigen::Vector2d sensor = (T_MB * T_BL).translation().head<2>();
  int visible = 0, found = 0;
  for (const testing::Strip& s : strips) {
    const double d = (0.5 * (s.a + s.b) - sensor).norm();
    if (d < 4 || d > 25) continue;
    ++visible;
    for (const MarkingPoint& m : points) {
      if (s.Contains((T_MB * m.p_B.cast<double>()).head<2>())) {
        ++found;
        break;
      }
    }
  }
  q.recall = visible ? static_cast<double>(found) / visible : 0.0;
  return q;
}

void ExtractionRow(const char* name, const std::vector<LidarScan>& scans, const Pose& T_BL, int trials,
                   const std::vector<testing::Strip>* strips, const Pose* T_MB) {
  MarkingExtractor extractor;
  MarkingExtraction out;
  std::vector<MarkingPoint> fixed;
  std::vector<double> ours, base;
  double points = 0;
  for (int t = 0; t < trials; ++t) {
    for (const LidarScan& scan : scans) {
      double t0 = CpuMs();
      extractor.Extract(scan, T_BL, &out);
      ours.push_back(CpuMs() - t0);
      t0 = CpuMs();
      FixedThreshold(scan, T_BL, &fixed);
      base.push_back(CpuMs() - t0);
      points += static_cast<double>(scan.points_L.size());
    }
  }
  std::printf("%-34s %8.0f | %7.2f %7.2f %7d | %7.2f %7.2f %7zu", name, points / ours.size(), Quantile(ours, 0.5),
              Quantile(ours, 0.9), static_cast<int>(out.points.size()), Quantile(base, 0.5), Quantile(base, 0.9),
              fixed.size());
  if (strips && T_MB) {
    const Quality a = Score(out.points, *strips, *T_MB, T_BL), b = Score(fixed, *strips, *T_MB, T_BL);
    std::printf(" | %.3f/%.3f  %.3f/%.3f", a.precision, a.recall, b.precision, b.recall);
  }
  std::printf("\n");
}

/// PCL point-to-point ICP of the points (B) to map samples (M), from the prior; planar result.
Pose IcpBaseline(const std::vector<Eigen::Vector3d>& points_B, const pcl::PointCloud<pcl::PointXYZ>::Ptr& target,
                 const Pose& prior) {
  pcl::PointCloud<pcl::PointXYZ>::Ptr source(new pcl::PointCloud<pcl::PointXYZ>);
  for (const Eigen::Vector3d& p : points_B) {
    const Eigen::Vector3d q = prior * p;
    source->push_back(pcl::PointXYZ(static_cast<float>(q.x()), static_cast<float>(q.y()), 0.0f));
  }
  pcl::IterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ> icp;
  icp.setInputSource(source);
  icp.setInputTarget(target);
  icp.setMaxCorrespondenceDistance(1.5);
  icp.setMaximumIterations(30);
  icp.setTransformationEpsilon(1e-8);
  pcl::PointCloud<pcl::PointXYZ> aligned;
  icp.align(aligned);
  const Eigen::Matrix4d T = icp.getFinalTransformation().cast<double>();
  return Pose(Eigen::Isometry3d(T)) * prior;
}

}  // namespace

int main(int argc, char** argv) {
  int trials = 5;
  int session_scans = 20;
  std::string kitti = std::string(MOZARD_SHARED_DIR) + "/data/kitti-00-first6/velodyne", session_dir;
  CLI::App app("bench_road_markings: marking extraction and tracking, each beside a baseline");
  app.add_option("--trials", trials, "repetitions")->check(CLI::PositiveNumber);
  app.add_option("--kitti", kitti, "KITTI 00 velodyne folder");
  app.add_option("--session", session_dir, "a simulated session directory (its lidar/)");
  app.add_option("--scans", session_scans, "scans of the session")->check(CLI::PositiveNumber);
  CLI11_PARSE(app, argc, argv);
  std::printf("bench_road_markings: thread CPU time per call [ms], one core; load average %s\n\n",
              LoadAverage().c_str());

  // ---- extraction ------------------------------------------------------------------------------
  std::printf("%-34s %8s | %-23s | %-23s | %s\n", "extraction (budget 10 ms / 120k pts)", "points",
              "ours p50 p90 marks", "fixed 0.5 p50 p90 marks", "precision/recall ours  fixed");
  const std::vector<testing::Strip> street = testing::Street(-80, 80, 14.0);
  const Pose T_BL_sim = Pose::FromXYZYaw(1.2, 0, 1.9, 0);
  const Pose T_MB = Pose::FromXYZYaw(0.5, -1.75, 0, 0.02);
  testing::ScanOptions hdl;
  hdl.azimuth_resolution_deg = 0.18;  // 64 x 2000 = 128 000 rays
  hdl.max_range_m = 120;
  const std::vector<LidarScan> synthetic = {testing::SyntheticScan(street, T_MB, T_BL_sim, hdl)};
  ExtractionRow("synthetic street (HDL-64-like)", synthetic, T_BL_sim, trials, &street, &T_MB);
  testing::ScanOptions dim = hdl;
  dim.falloff_per_m = 0.05;
  const std::vector<LidarScan> falloff = {testing::SyntheticScan(street, T_MB, T_BL_sim, dim)};
  ExtractionRow("same, intensity x exp(-0.05 r)", falloff, T_BL_sim, trials, &street, &T_MB);
  if (fs::exists(kitti)) {
    std::vector<LidarScan> scans;
    for (int k = 0; k < 6; ++k) {
      char name[32];
      std::snprintf(name, sizeof(name), "/%06d.bin", k);
      LidarScan scan;
      std::string error;
      if (!session::ReadKittiScan(kitti + name, &scan.points_L, &error)) {
        std::fprintf(stderr, "%s\n", error.c_str());
        return 3;
      }
      scans.push_back(std::move(scan));
    }
    ExtractionRow("KITTI 00 scans 0-5 (real)", scans, Pose::FromXYZYaw(0, 0, 1.73, 0), trials, nullptr, nullptr);
  } else {
    std::printf("%-34s skipped (%s absent)\n", "KITTI 00 scans 0-5 (real)", kitti.c_str());
  }
  if (!session_dir.empty()) {
    session::SessionReader reader;
    std::string error;
    if (!reader.Open(session_dir, &error)) {
      std::fprintf(stderr, "%s\n", error.c_str());
      return 3;
    }
    std::vector<LidarScan> scans;
    const auto& stamps = reader.lidar_stamps();
    for (std::size_t i = 0; i < stamps.size() && static_cast<int>(scans.size()) < session_scans;
         i += std::max<std::size_t>(1, stamps.size() / session_scans)) {
      LidarScan scan;
      if (!reader.ReadLidar(stamps[i], &scan, &error)) {
        std::fprintf(stderr, "%s\n", error.c_str());
        return 3;
      }
      scans.push_back(std::move(scan));
    }
    ExtractionRow("simulated session scans", scans, reader.info().rig.T_BL, trials, nullptr, nullptr);
  }

  // ---- tracking --------------------------------------------------------------------------------
  std::printf("\n%-34s %8s | %-31s | %-31s\n", "tracking (budget 1 ms / frame)", "frames",
              "ours p50 p90 ms, |along| |lat| p90", "PCL ICP p50 p90 ms, |along| |lat| p90");
  testing::MemoryMap map(testing::TrueMap(street));
  pcl::PointCloud<pcl::PointXYZ>::Ptr target(new pcl::PointCloud<pcl::PointXYZ>);
  for (const MarkingPoint& m : testing::PaintedPoints(street, Pose(), 1e9, 0.1))
    target->push_back(pcl::PointXYZ(m.p_B.x(), m.p_B.y(), 0.0f));
  MarkingTracker tracker;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<double> ours, base, ours_along, ours_lat, base_along, base_lat;
  int accepted = 0, frames = 0;
  std::map<std::string, double> tracking_stats;  // sums over the frames
  Matrix6d cov = Matrix6d::Identity() * 1e-4;
  cov(0, 0) = 0.5 * 0.5, cov(1, 1) = 0.3 * 0.3, cov(5, 5) = std::pow(1.0 * M_PI / 180, 2);
  for (int t = 0; t < 10 * trials; ++t) {
    const Pose truth = Pose::FromXYZYaw(-20 + 4.0 * (t % 10) + u(rng), -1.75 + 0.2 * u(rng), 0, 0.02 * u(rng));
    const Pose prior = truth * Pose::FromXYZYaw(1.0 * u(rng), 0.3 * u(rng), 0, 1.0 * M_PI / 180 * u(rng));
    std::vector<MarkingPoint> points = testing::PaintedPoints(street, truth, 30.0, 0.05);
    for (MarkingPoint& m : points) m.p_B += Eigen::Vector3f(0.02f * static_cast<float>(u(rng)), 0.02f * static_cast<float>(u(rng)), 0.0f);
    double t0 = CpuMs();
    const plugin::FrameResult r = tracker.Track(points, Stamp(t), prior, &cov, map);
    ours.push_back(CpuMs() - t0);
    ++frames;
    for (const char* k : {"input_points", "input_cells", "iterations", "input_cpu_ms", "map_cpu_ms", "align_cpu_ms"}) {
      auto it = r.stats.find(k);
      if (it != r.stats.end()) tracking_stats[k] += it->second;
    }
    if (r.accepted) {
      ++accepted;
      const Vector6d e = r.constraints.poses[0].T_MB.Boxminus(truth);
      ours_along.push_back(std::abs(e[0]));
      ours_lat.push_back(std::abs(e[1]));
    }
    // The baseline on the same downsampled input (one point per 0.3 m cell).
    std::vector<Eigen::Vector3d> cells;
    {
      std::map<std::pair<int, int>, std::pair<Eigen::Vector3d, int>> grid;
      for (const MarkingPoint& m : points) {
        auto& c = grid.try_emplace({static_cast<int>(std::floor(m.p_B.x() / 0.3)), static_cast<int>(std::floor(m.p_B.y() / 0.3))},
                                   Eigen::Vector3d::Zero(), 0).first->second;
        c.first += m.p_B.cast<double>(), ++c.second;
      }
      for (const auto& [k, c] : grid) cells.push_back(c.first / c.second);
    }
    t0 = CpuMs();
    const Pose icp = IcpBaseline(cells, target, prior);
    base.push_back(CpuMs() - t0);
    const Vector6d e = icp.Boxminus(truth);
    base_along.push_back(std::abs(e[0]));
    base_lat.push_back(std::abs(e[1]));
  }
  std::printf("%-34s %8d | %6.3f %6.3f   %5.3f %5.3f m   | %6.3f %6.3f   %5.3f %5.3f m\n",
              "synthetic street, prior +-1 m", frames, Quantile(ours, 0.5), Quantile(ours, 0.9),
              Quantile(ours_along, 0.9), Quantile(ours_lat, 0.9), Quantile(base, 0.5), Quantile(base, 0.9),
              Quantile(base_along, 0.9), Quantile(base_lat, 0.9));
  std::printf("  ours accepted %d of %d frames; speed ratio (PCL ICP / ours, p50) %.1fx\n", accepted, frames,
              Quantile(base, 0.5) / std::max(1e-9, Quantile(ours, 0.5)));
  std::printf("  ours per frame (mean): %.0f marking points in, %.0f after the %.1f m downsampling, %.1f Newton "
              "iterations over %zu blur levels;\n"
              "  CPU per frame (mean): input %.3f ms, map and mask %.3f ms, alignment %.3f ms\n",
              tracking_stats["input_points"] / frames, tracking_stats["input_cells"] / frames,
              tracker.options().downsample_m, tracking_stats["iterations"] / frames, tracker.options().blur_m.size(),
              tracking_stats["input_cpu_ms"] / frames, tracking_stats["map_cpu_ms"] / frames,
              tracking_stats["align_cpu_ms"] / frames);
  return 0;
}
