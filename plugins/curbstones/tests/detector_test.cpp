#include "mozard/curbstones/detector.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <functional>
#include <limits>
#include <random>

#include "mozard/core/config.h"
#include "mozard/core/session.h"

namespace mozard::curbstones {
namespace {

const std::string kKitti = std::string(MOZARD_SHARED_DIR) + "/data/kitti-00-first6/velodyne";

// Options of `method`; step with the previous detector's own thresholds (method lines uses
// lower ones: config/curbstones.yaml).
CurbDetectorOptions MethodOptions(const std::string& method) {
  CurbDetectorOptions o;
  o.method = method;
  if (method == "step") {
    o.min_step_m = 0.06;
    o.max_side_slope = 0.08;
  }
  return o;
}

// A synthetic scan from a LiDAR 1.7 m above a flat road with curbs (12 cm) at y = +4 m and
// y = -5 m, pavement beyond, in KITTI point order (ring after ring, azimuth sweeping): `rings`
// beams spread evenly over -24 .. -2.3 degrees (32 beams: 0.7 degrees apart).
std::vector<LidarPoint> SyntheticStreet(std::mt19937* rng, int rings = 32) {
  std::normal_distribution<double> noise(0.0, 0.005);
  std::vector<LidarPoint> scan;
  const double H = 1.7, curb = 0.12;
  for (int r = 0; r < rings; ++r) {
    const double el = (-24.0 + 21.7 * r / (rings - 1)) * M_PI / 180.0;
    if (el > -2.0 * M_PI / 180.0) break;
    for (int k = 0; k < 2000; ++k) {
      const double az = M_PI - 2 * M_PI * k / 2000.0;
      const Eigen::Vector3d dir(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az),
                                std::sin(el));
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

// Both methods; the lines method also at 16, 64 and 128 beams (rings from the point order).
class SyntheticStreetTest : public ::testing::TestWithParam<std::pair<std::string, int>> {};

TEST_P(SyntheticStreetTest, FindsBothCurbs) {
  const auto [method, beams] = GetParam();
  std::mt19937 rng(2);
  const auto scan = SyntheticStreet(&rng, beams);
  std::vector<Eigen::Vector3f> curbs;
  CurbDetectionSummary summary;
  std::string error;
  const CurbDetectorOptions options = MethodOptions(method);
  const Pose T_BL = Pose::FromXYZYaw(0.5, 0.0, 1.7, 0.0);
  ASSERT_TRUE(CurbDetector(options).Detect(scan, T_BL, &curbs, &summary, &error)) << error;
  EXPECT_EQ(summary.ring_mode, "order");
  EXPECT_EQ(summary.rings, beams);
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
  if (method == "lines") {
    // One straight line per curb, on it (not a scatter) and several metres long.
    EXPECT_EQ(summary.lines, 2) << summary.BriefReport();
    EXPECT_EQ(wrong, 0);
    float x_min_left = 1e9f, x_max_left = -1e9f;
    for (const auto& c : curbs) {
      if (c.y() > 0) {
        EXPECT_NEAR(c.y(), 4.0f, 0.08f);
        x_min_left = std::min(x_min_left, c.x()), x_max_left = std::max(x_max_left, c.x());
      } else {
        EXPECT_NEAR(c.y(), -5.0f, 0.08f);
      }
    }
    EXPECT_GT(x_max_left - x_min_left, 10.0f) << summary.BriefReport();
  }
}

INSTANTIATE_TEST_SUITE_P(Methods, SyntheticStreetTest,
                         ::testing::Values(std::make_pair(std::string("step"), 32),
                                           std::make_pair(std::string("lines"), 16),
                                           std::make_pair(std::string("lines"), 32),
                                           std::make_pair(std::string("lines"), 64),
                                           std::make_pair(std::string("lines"), 128)),
                         [](const auto& info) {
                           return info.param.first + std::to_string(info.param.second);
                         });

// A street whose left curb (8 cm) bends away: y = 4 + x^2 / (2 R) for x > 0 (R = 40 m: 7.1 m at
// x = 16 m, 13 degrees off the x axis there), straight behind the sensor; a straight right curb
// at y = -4.5. 64 beams over -24 .. -2.3 degrees, KITTI point order. Rays are cast against road,
// pavement and curb face (the face by bisection along the ray).
double CurvedCurbY(double x) { return x > 0 ? 4.0 + x * x / 80.0 : 4.0; }

std::vector<LidarPoint> SyntheticCurvedStreet(std::mt19937* rng) {
  std::normal_distribution<double> noise(0.0, 0.005);
  std::vector<LidarPoint> scan;
  const double H = 1.7, curb = 0.08;
  auto pavement = [&](const Eigen::Vector3d& q) {
    return q.y() >= CurvedCurbY(q.x()) || q.y() <= -4.5;
  };
  for (int r = 0; r < 64; ++r) {
    const double el = (-24.0 + 21.7 * r / 63) * M_PI / 180.0;
    for (int k = 0; k < 2000; ++k) {
      const double az = M_PI - 2 * M_PI * k / 2000.0;
      const Eigen::Vector3d dir(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az),
                                std::sin(el));
      const double t_pave = (-H + curb) / dir.z(), t_road = -H / dir.z();
      if (t_road > 60) continue;
      Eigen::Vector3d p;
      if (pavement(t_pave * dir)) {
        p = t_pave * dir;  // the ray reaches the pavement before it could reach the road
      } else if (!pavement(t_road * dir)) {
        p = t_road * dir;
      } else {  // it hits the face between the two
        double a = t_pave, b = t_road;
        for (int it = 0; it < 30; ++it) {
          const double m = 0.5 * (a + b);
          (pavement(m * dir) ? b : a) = m;
        }
        p = b * dir;
      }
      scan.push_back({float(p.x() + noise(*rng)), float(p.y() + noise(*rng)),
                      float(p.z() + noise(*rng)), 0.3f});
    }
  }
  return scan;
}

// Tracking along the road follows a bending curb that a straight line leaves after a few metres.
TEST(CurbDetector, TrackingFollowsABendingCurb) {
  std::mt19937 rng(5);
  const auto scan = SyntheticCurvedStreet(&rng);
  struct Result {
    int on = 0, near = 0, off = 0;  // left points within 0.10 m, 0.10-0.30 m, farther
    double x_max = -1e9;
  };
  auto run = [&](bool track) {
    CurbDetectorOptions o;
    o.track_along_road = track;
    std::vector<Eigen::Vector3f> curbs;
    CurbDetectionSummary summary;
    std::string error;
    EXPECT_TRUE(CurbDetector(o).Detect(scan, Pose(), &curbs, &summary, &error)) << error;
    Result r;
    for (const auto& c : curbs) {
      if (c.y() < 0) continue;
      const double e = std::abs(c.y() - CurvedCurbY(c.x()));
      if (e <= 0.10) {
        ++r.on;
        r.x_max = std::max(r.x_max, double(c.x()));
      } else if (e <= 0.30) {
        ++r.near;
      } else {
        ++r.off;
      }
    }
    std::cout << (track ? "tracked" : "straight") << ": " << summary.BriefReport() << "; left "
              << r.on << " on the curb, " << r.near << " near, " << r.off
              << " off, on it up to x = " << r.x_max << "\n";
    return r;
  };
  const Result tracked = run(true), straight = run(false);
  // The bend followed to where the curb is 6.5 m to the side, on it (a few points 0.1-0.3 m out
  // where the rings are 1 m apart), never beside it; the straight line leaves it.
  EXPECT_GT(tracked.x_max, 14.0);
  EXPECT_GE(tracked.on, 9 * (tracked.on + tracked.near + tracked.off) / 10);
  EXPECT_EQ(tracked.off, 0);
  EXPECT_GT(tracked.x_max, straight.x_max + 4.0);
  EXPECT_GT(straight.off, 50);
}

TEST(CurbDetector, BadScansAreAClearError) {
  const CurbDetector detector;
  std::vector<Eigen::Vector3f> curbs;
  std::string error;
  EXPECT_FALSE(detector.Detect({}, Pose(), &curbs, nullptr, &error));
  EXPECT_NE(error.find("empty scan"), std::string::npos) << error;
  std::mt19937 rng(3);
  auto scan = SyntheticStreet(&rng);
  for (const float bad :
       {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity()}) {
    auto broken = scan;
    broken[1234].z = bad;
    error.clear();
    EXPECT_FALSE(detector.Detect(broken, Pose(), &curbs, nullptr, &error));
    EXPECT_NE(error.find("scan point 1234 of"), std::string::npos) << error;
    EXPECT_NE(error.find("not finite"), std::string::npos) << error;
  }
  EXPECT_TRUE(curbs.empty());
  EXPECT_FALSE(detector.Detect(scan, Pose(), nullptr, nullptr, &error));
  // A scan without any road surface (one point) gives no curbs, no error.
  CurbDetectionSummary summary;
  ASSERT_TRUE(detector.Detect({{10.f, 0.f, -1.7f, 0.f}}, Pose(), &curbs, &summary, &error))
      << error;
  EXPECT_FALSE(summary.ground_found);
  EXPECT_TRUE(curbs.empty());
}

TEST(CurbDetector, FlatRoadHasNoCurbs) {
  std::vector<LidarPoint> scan;
  std::mt19937 rng(4);
  std::normal_distribution<double> noise(0.0, 0.005);
  for (int r = 0; r < 20; ++r) {
    const double el = (-24.0 + r) * M_PI / 180.0;
    for (int k = 0; k < 1500; ++k) {
      const double az = M_PI - 2 * M_PI * k / 1500.0, t = -1.7 / std::sin(el);
      scan.push_back({float(t * std::cos(el) * std::cos(az)),
                      float(t * std::cos(el) * std::sin(az)), float(-1.7 + noise(rng)), 0.f});
    }
  }
  for (const std::string method : {"lines", "step"}) {
    const CurbDetectorOptions options = MethodOptions(method);
    std::vector<Eigen::Vector3f> curbs;
    CurbDetectionSummary summary;
    ASSERT_TRUE(CurbDetector(options).Detect(scan, Pose(), &curbs, &summary, nullptr));
    EXPECT_TRUE(summary.ground_found) << method;
    EXPECT_EQ(summary.curb_points, 0) << method;
  }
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
  options = CurbDetectorOptions();
  options.method = "cnn";
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_EQ(error.rfind("method:", 0), 0u);
  options = CurbDetectorOptions();
  options.line_min_lateral_m = 20.0;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_EQ(error.rfind("line_max_lateral_m:", 0), 0u);
  // The tracking keys: each bad value named.
  const std::pair<std::function<void(CurbDetectorOptions&)>, std::string> bad[] = {
      {[](CurbDetectorOptions& o) { o.track_max_gap_m = 0.0; }, "track_max_gap_m:"},
      {[](CurbDetectorOptions& o) { o.track_slab_m = 0.0; }, "track_slab_m:"},
      {[](CurbDetectorOptions& o) { o.track_window_m = 0.1; }, "track_window_m:"},
      {[](CurbDetectorOptions& o) { o.track_bin_m = 1.0; }, "track_bin_m:"},
      {[](CurbDetectorOptions& o) { o.track_corridor_m = 0.1; }, "track_corridor_m:"},
      {[](CurbDetectorOptions& o) { o.track_max_face_m = 2.0; }, "track_max_face_m:"},
      {[](CurbDetectorOptions& o) { o.track_tolerance_m = -1.0; }, "track_tolerance_m:"},
  };
  for (const auto& [spoil, key] : bad) {
    options = CurbDetectorOptions();
    spoil(options);
    EXPECT_FALSE(options.IsValid(&error)) << key;
    EXPECT_EQ(error.rfind(key, 0), 0u) << error;
  }
}

// config/curbstones.yaml's detector block holds every key with the defaults of the header;
// an unknown key stays an error that names it.
TEST(CurbDetectorOptions, TheConfigBlockIsTheDefaultsAndUnknownKeysAreErrors) {
  config::Section root;
  std::string error;
  ASSERT_TRUE(config::Section::LoadFile(std::string(MOZARD_SOURCE_DIR) + "/config/curbstones.yaml",
                                        &root, &error))
      << error;
  for (const auto& key : root.Keys()) {
    if (key != "detector") root.Skip(key);
  }
  config::Section d = root.Child("detector");
  CurbDetectorOptions o;
  o.method = "step";
  o.line_inlier_m = 9.0;
  o.ring_spacing_m = 9.0;
  o.line_extend_min_step_m = 0.0;
  ReadOptions(d, &o);
  ASSERT_TRUE(root.Finish(&error)) << error;
  const CurbDetectorOptions defaults;
  EXPECT_EQ(o.method, defaults.method);
  EXPECT_DOUBLE_EQ(o.min_step_m, defaults.min_step_m);
  EXPECT_DOUBLE_EQ(o.max_side_slope, defaults.max_side_slope);
  EXPECT_DOUBLE_EQ(o.ring_spacing_m, defaults.ring_spacing_m);
  EXPECT_DOUBLE_EQ(o.ground_grid_cell_m, defaults.ground_grid_cell_m);
  EXPECT_DOUBLE_EQ(o.line_inlier_m, defaults.line_inlier_m);
  EXPECT_DOUBLE_EQ(o.line_min_support_m, defaults.line_min_support_m);
  EXPECT_DOUBLE_EQ(o.line_max_gap_m, defaults.line_max_gap_m);
  EXPECT_DOUBLE_EQ(o.line_max_angle_deg, defaults.line_max_angle_deg);
  EXPECT_DOUBLE_EQ(o.line_max_lateral_m, defaults.line_max_lateral_m);
  EXPECT_EQ(o.line_max_per_side, defaults.line_max_per_side);
  EXPECT_EQ(o.line_iterations, defaults.line_iterations);
  EXPECT_DOUBLE_EQ(o.line_extend_min_step_m, defaults.line_extend_min_step_m);
  EXPECT_EQ(o.min_rings, defaults.min_rings);
  EXPECT_EQ(o.max_rings, defaults.max_rings);
  EXPECT_EQ(o.track_along_road, defaults.track_along_road);
  EXPECT_DOUBLE_EQ(o.track_max_gap_m, defaults.track_max_gap_m);
  EXPECT_DOUBLE_EQ(o.track_slab_m, defaults.track_slab_m);
  EXPECT_DOUBLE_EQ(o.track_window_m, defaults.track_window_m);
  EXPECT_DOUBLE_EQ(o.track_bin_m, defaults.track_bin_m);
  EXPECT_DOUBLE_EQ(o.track_corridor_m, defaults.track_corridor_m);
  EXPECT_DOUBLE_EQ(o.track_max_face_m, defaults.track_max_face_m);
  EXPECT_DOUBLE_EQ(o.track_tolerance_m, defaults.track_tolerance_m);

  config::Section bad;
  ASSERT_TRUE(config::Section::LoadString("detector:\n  method: lines\n  line_inliers_m: 0.2\n",
                                          "test.yaml", &bad, &error));
  config::Section bd = bad.Child("detector");
  CurbDetectorOptions ignored;
  ReadOptions(bd, &ignored);
  EXPECT_FALSE(bad.Finish(&error));
  EXPECT_NE(error.find("line_inliers_m"), std::string::npos) << error;
  ASSERT_TRUE(
      config::Section::LoadString("detector:\n  method: guess\n", "test.yaml", &bad, &error));
  bd = bad.Child("detector");
  ReadOptions(bd, &ignored);
  EXPECT_FALSE(bad.Finish(&error));
  EXPECT_NE(error.find("detector.method': must be lines or step"), std::string::npos) << error;
  // A tracking key's bad value and a bad boolean: the file, line and key named.
  ASSERT_TRUE(
      config::Section::LoadString("detector:\n  track_window_m: 0.1\n", "test.yaml", &bad, &error));
  bd = bad.Child("detector");
  ignored = CurbDetectorOptions();
  ReadOptions(bd, &ignored);
  EXPECT_FALSE(bad.Finish(&error));
  EXPECT_NE(error.find("test.yaml:2:"), std::string::npos) << error;
  EXPECT_NE(error.find("detector.track_window_m': must be in [track_slab_m, 10]"),
            std::string::npos)
      << error;
  ASSERT_TRUE(config::Section::LoadString("detector:\n  track_along_road: maybe\n", "test.yaml",
                                          &bad, &error));
  bd = bad.Child("detector");
  ignored = CurbDetectorOptions();
  ReadOptions(bd, &ignored);
  EXPECT_FALSE(bad.Finish(&error));
  EXPECT_NE(error.find("detector.track_along_road' must be true or false"), std::string::npos)
      << error;
}

// Real data: KITTI 00, scans 0-5 (the car drives straight on a street with curbs on both sides).
// The previous detector (method step with its own thresholds); the lines method is scored
// against labelled curbs in detector_kitti_test.cpp.
TEST(CurbDetectorKitti, StepFindsCurbsLeftAndRightOfTheCar) {
  if (!std::filesystem::exists(kKitti + "/000000.bin")) GTEST_SKIP() << "no " << kKitti;
  const CurbDetector detector(MethodOptions("step"));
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
