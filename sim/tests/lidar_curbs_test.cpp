// The curb detector (plugins/curbstones, `mozard detect-curbs --session`) on simulated scans:
// a session of scans only gets its curbs/ from lidar/, scored against the world's curbs.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>

#include "mozard/core/session.h"
#include "mozard/curbstones/detector.h"
#include "mozard/sim/simulator.h"

namespace mozard::sim {
namespace {

double SegmentDistance(const Eigen::Vector2d& p, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  const Eigen::Vector2d e = b - a;
  const double t = e.squaredNorm() > 0 ? std::clamp((p - a).dot(e) / e.squaredNorm(), 0.0, 1.0) : 0.0;
  return (a + t * e - p).norm();
}

struct Score {
  long samples = 0, found = 0, detections = 0, correct = 0;
  double Recall() const { return samples ? double(found) / samples : 0; }
  double Precision() const { return detections ? double(correct) / detections : 0; }
};

/// Writes a 0.6 km session of scans only with `preset`, runs the detector on it
/// (DetectSessionCurbs, as `mozard detect-curbs --session`) and scores it against the world.
Score DetectOnScans(const std::string& preset) {
  const std::string dir = (std::filesystem::temp_directory_path() /
                           ("mozard_lidar_curbs_" + preset + "_" + std::to_string(::getpid()))).string();
  std::filesystem::remove_all(dir);
  CityOptions o;
  o.seed = 2;
  o.km = 0.6;
  o.sessions = 1;
  o.curbs = false;  // scans only: the detector fills curbs/
  LidarOptions lidar;
  lidar.scan_rate_hz = 0.5;
  EXPECT_TRUE(LidarPreset(preset, &lidar));
  o.noise.lidar = lidar;
  const City city = GenerateCity(o);
  std::string error;
  Score score;
  EXPECT_TRUE(WriteSession(city, 1, dir, nullptr, &error, 2)) << error;
  EXPECT_FALSE(std::filesystem::exists(dir + "/curbs"));
  curbstones::SessionDetectionSummary detected;
  EXPECT_TRUE(curbstones::DetectSessionCurbs(dir, curbstones::CurbDetectorOptions(), false, &detected, &error))
      << error;
  EXPECT_GT(detected.scans, 30);
  EXPECT_EQ(detected.written, detected.scans);

  // The truth: the curbs of session 1 as 2-D segments, and samples every 0.1 m.
  std::vector<std::pair<Eigen::Vector2d, Eigen::Vector2d>> segments;
  std::vector<Eigen::Vector2d> samples;
  for (const Curb& c : city.world.curbs) {
    if (!c.ExistsIn(1)) continue;
    const std::size_t n = c.points.size();
    for (std::size_t k = 0; k + (c.closed ? 0 : 1) < n; ++k) {
      const Eigen::Vector2d a = c.points[k].head<2>(), b = c.points[(k + 1) % n].head<2>();
      segments.emplace_back(a, b);
      for (double t = 0; t < 1; t += 0.1 / std::max(1e-9, (b - a).norm())) samples.push_back(a + t * (b - a));
    }
  }
  std::map<std::int64_t, Pose> truth;
  for (const auto& p : ExactTrajectory(city, 1)) truth[p.stamp.ns] = p.pose;
  session::SessionReader reader;
  EXPECT_TRUE(reader.Open(dir, &error)) << error;
  EXPECT_EQ(reader.curb_stamps().size(), static_cast<std::size_t>(detected.scans));
  for (const Stamp& stamp : reader.curb_stamps()) {
    CurbObservation obs;
    EXPECT_TRUE(reader.ReadCurbs(stamp, &obs, &error)) << error;
    const Pose& T_MB = truth.at(stamp.ns);
    std::vector<Eigen::Vector2d> found;
    for (const auto& p : obs.points_B) {
      const Eigen::Vector2d q = (T_MB * Eigen::Vector3d(p.cast<double>())).head<2>();
      found.push_back(q);
      double d = 1e9;
      for (const auto& [a, b] : segments)
        if ((a - q).squaredNorm() < 400) d = std::min(d, SegmentDistance(q, a, b));
      ++score.detections;
      score.correct += d <= 0.3;
    }
    // Recall over the curbs 3-20 m from the LiDAR (occluded ones included).
    const Eigen::Vector2d sensor = (T_MB * city.rig.T_BL).translation().head<2>();
    for (const Eigen::Vector2d& s : samples) {
      const double r = (s - sensor).norm();
      if (r < 3 || r > 20) continue;
      ++score.samples;
      for (const Eigen::Vector2d& q : found)
        if ((q - s).squaredNorm() <= 0.04) {
          ++score.found;
          break;
        }
    }
  }
  std::printf("detector on %d simulated %s scans: recall %.3f (%ld of %ld curb samples 3-20 m "
              "away), precision %.3f (%ld of %ld points within 0.3 m of a curb)\n",
              detected.scans, preset.c_str(), score.Recall(), score.found, score.samples, score.Precision(),
              score.correct, score.detections);
  std::filesystem::remove_all(dir);
  return score;
}

TEST(LidarCurbs, DetectorFindsTheWorldsCurbsInSimulatedHdl64Scans) {
  const Score score = DetectOnScans("hdl64");
  // Measured 2026-12-16: recall 0.401, precision 0.837 (the labelled KITTI scans: 0.524 / 0.850,
  // docs/curbstones.md); the floors leave room for changes of the detector, not of the world.
  EXPECT_GE(score.Recall(), 0.33);
  EXPECT_GE(score.Precision(), 0.78);
}

TEST(LidarCurbs, DetectorFindsTheWorldsCurbsInSimulatedVlp32Scans) {
  const Score score = DetectOnScans("vlp32");
  // Measured 2026-12-16: recall 0.216, precision 0.287. A known weakness of the detector (tuned
  // on KITTI's HDL-64E), not of the scans: with 32 beams spread evenly over 40 deg the rings are
  // 1.3 deg apart and its RANSAC lines cut across them (docs/simulation.md). These floors only
  // keep it from getting worse; a better detector should raise them.
  EXPECT_GE(score.Recall(), 0.17);
  EXPECT_GE(score.Precision(), 0.23);
}

}  // namespace
}  // namespace mozard::sim
