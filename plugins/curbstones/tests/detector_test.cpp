#include "mozard/curbstones/detector.h"

#include <cmath>
#include <filesystem>
#include <random>

#include <gtest/gtest.h>

#include "mozard/core/session.h"

namespace mozard::curbstones {
namespace {

const std::string kKitti = std::string(MOZARD_SHARED_DIR) + "/data/kitti-00-first6/velodyne";

// A synthetic 32-ring scan from a LiDAR 1.7 m above a flat road with curbs (12 cm) at y = +4 m
// and y = -5 m, pavement beyond, in KITTI point order (ring after ring, azimuth sweeping).
std::vector<LidarPoint> SyntheticStreet(std::mt19937* rng) {
  std::normal_distribution<double> noise(0.0, 0.005);
  std::vector<LidarPoint> scan;
  const double H = 1.7, curb = 0.12;
  for (int r = 0; r < 32; ++r) {
    const double el = (-24.0 + 0.7 * r) * M_PI / 180.0;
    if (el > -2.0 * M_PI / 180.0) break;
    for (int k = 0; k < 2000; ++k) {
      const double az = M_PI - 2 * M_PI * k / 2000.0;
      const Eigen::Vector3d dir(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      // Ray against the road (z = -H) and the pavements (z = -H + curb beyond the curbs) and
      // the curb faces (y = 4, y = -5).
      double best = 1e9;
      auto hit_plane_z = [&](double z, double ylo, double yhi) {
        const double t = z / dir.z();
        const double y = t * dir.y();
        if (t > 0 && y >= ylo && y <= yhi) best = std::min(best, t);
      };
      hit_plane_z(-H, -5.0, 4.0);
      hit_plane_z(-H + curb, 4.0, 1e9);
      hit_plane_z(-H + curb, -1e9, -5.0);
      for (double yc : {4.0, -5.0}) {
        if (std::abs(dir.y()) < 1e-9) continue;
        const double t = yc / dir.y();
        const double z = t * dir.z();
        if (t > 0 && z >= -H && z <= -H + curb) best = std::min(best, t);
      }
      if (best > 80) continue;
      const Eigen::Vector3d p = best * dir;
      scan.push_back({float(p.x() + noise(*rng)), float(p.y() + noise(*rng)),
                      float(p.z() + noise(*rng)), 0.3f});
    }
  }
  return scan;
}

TEST(CurbDetector, FindsBothCurbsOfASyntheticStreet) {
  std::mt19937 rng(2);
  const auto scan = SyntheticStreet(&rng);
  std::vector<Eigen::Vector3f> curbs;
  CurbDetectionSummary summary;
  std::string error;
  CurbDetectorOptions options;
  options.expected_rings = 32;
  const Pose T_BL = Pose::FromXYZYaw(0.5, 0.0, 1.7, 0.0);
  ASSERT_TRUE(CurbDetector(options).Detect(scan, T_BL, &curbs, &summary, &error)) << error;
  EXPECT_EQ(summary.ring_mode, "order");
  EXPECT_TRUE(summary.ground_found);
  ASSERT_GT(summary.curb_points, 20) << summary.BriefReport();
  int left = 0, right = 0, wrong = 0;
  for (const auto& c : curbs) {
    if (std::abs(c.y() - 4.0f) < 0.3f) {
      ++left;
    } else if (std::abs(c.y() + 5.0f) < 0.3f) {
      ++right;
    } else {
      ++wrong;
    }
    EXPECT_NEAR(c.z(), 0.06, 0.12);  // body frame: road at z = 0
  }
  EXPECT_GT(left, 10);
  EXPECT_GT(right, 10);
  EXPECT_LE(wrong, summary.curb_points / 20) << summary.BriefReport();
}

TEST(CurbDetector, FlatRoadHasNoCurbs) {
  std::vector<LidarPoint> scan;
  std::mt19937 rng(4);
  std::normal_distribution<double> noise(0.0, 0.005);
  for (int r = 0; r < 20; ++r) {
    const double el = (-24.0 + r) * M_PI / 180.0;
    for (int k = 0; k < 1500; ++k) {
      const double az = M_PI - 2 * M_PI * k / 1500.0, t = -1.7 / std::sin(el);
      scan.push_back({float(t * std::cos(el) * std::cos(az)), float(t * std::cos(el) * std::sin(az)),
                      float(-1.7 + noise(rng)), 0.f});
    }
  }
  CurbDetectorOptions options;
  options.expected_rings = 20;
  std::vector<Eigen::Vector3f> curbs;
  CurbDetectionSummary summary;
  ASSERT_TRUE(CurbDetector(options).Detect(scan, Pose(), &curbs, &summary, nullptr));
  EXPECT_TRUE(summary.ground_found);
  EXPECT_EQ(summary.curb_points, 0);
}

TEST(CurbDetector, RingsFromElevationWhenTheOrderIsLost) {
  std::mt19937 rng(2);
  auto scan = SyntheticStreet(&rng);
  std::shuffle(scan.begin(), scan.end(), rng);
  CurbDetectorOptions options;
  options.expected_rings = 32;
  options.min_elevation_deg = -24.0;
  options.max_elevation_deg = -24.0 + 0.7 * 31;
  std::vector<int> ring;
  std::string mode;
  EXPECT_EQ(ReconstructRings(scan, options, &ring, &mode), 32);
  EXPECT_EQ(mode, "elevation");
  std::vector<Eigen::Vector3f> curbs;
  CurbDetectionSummary summary;
  ASSERT_TRUE(CurbDetector(options).Detect(scan, Pose(), &curbs, &summary, nullptr));
  EXPECT_GT(summary.curb_points, 20) << summary.BriefReport();
}

TEST(CurbDetector, InvalidOptionsAreNamed) {
  CurbDetectorOptions options;
  options.max_step_m = 0.01;
  std::string error;
  std::vector<Eigen::Vector3f> curbs;
  EXPECT_FALSE(CurbDetector(options).Detect({}, Pose(), &curbs, nullptr, &error));
  EXPECT_EQ(error.rfind("max_step_m:", 0), 0u) << error;
  options = CurbDetectorOptions();
  options.ring_mode = "guess";
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_EQ(error.rfind("ring_mode:", 0), 0u);
}

// Real data: KITTI 00, scans 0-5 (the car drives straight on a street with curbs on both sides).
TEST(CurbDetectorKitti, FindsCurbsLeftAndRightOfTheCar) {
  if (!std::filesystem::exists(kKitti + "/000000.bin")) GTEST_SKIP() << "no " << kKitti;
  const CurbDetector detector;
  for (int i = 0; i < 6; ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "/%06d.bin", i);
    std::vector<LidarPoint> scan;
    std::string error;
    ASSERT_TRUE(session::ReadKittiBin(kKitti + name, &scan, &error)) << error;
    std::vector<Eigen::Vector3f> curbs;
    CurbDetectionSummary summary;
    ASSERT_TRUE(detector.Detect(scan, Pose(), &curbs, &summary, &error)) << error;
    SCOPED_TRACE(std::string(name) + ": " + summary.BriefReport());
    EXPECT_EQ(summary.ring_mode, "order");
    EXPECT_GE(summary.rings, 60);
    EXPECT_LE(summary.rings, 68);
    // Near the car (|x| < 15 m): curb points on both sides at street-like lateral distances, and
    // few in the middle of the road.
    int left = 0, right = 0, middle = 0, near = 0;
    for (const auto& c : curbs) {
      if (std::abs(c.x()) > 15.0f) continue;
      ++near;
      if (c.y() > 2.0f && c.y() < 12.0f) ++left;
      if (c.y() < -2.0f && c.y() > -12.0f) ++right;
      if (std::abs(c.y()) < 1.5f) ++middle;
    }
    std::cout << name << ": " << summary.BriefReport() << "; near " << near << " left " << left
              << " right " << right << " middle " << middle << "\n";
    EXPECT_GT(left, 10);
    EXPECT_GT(right, 10);
    EXPECT_LT(middle, std::max(3, near / 20));
  }
}

}  // namespace
}  // namespace mozard::curbstones
