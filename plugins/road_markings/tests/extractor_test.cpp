// Marking extraction: synthetic ring scans over a painted road, intensity scale and fall-off,
// bad scans, options; the real KITTI scans when ../shared/data is present.
#include <filesystem>

#include <gtest/gtest.h>

#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "mozard/road_markings/extractor.h"
#include "synthetic_markings.h"

namespace mozard::road_markings {
namespace {

using testing::ScanOptions;
using testing::Strip;

const Pose kT_BL = Pose::FromXYZYaw(1.2, 0, 1.9, 0);

/// Share of `points` (in B, with T_MB) lying within `tolerance` of a strip.
double OnPaint(const std::vector<MarkingPoint>& points, const std::vector<Strip>& strips, const Pose& T_MB,
               double tolerance) {
  int on = 0;
  for (const MarkingPoint& m : points) {
    const Eigen::Vector2d p = (T_MB * m.p_B.cast<double>()).head<2>();
    for (const Strip& s : strips) {
      Strip wide = s;
      wide.width += 2 * tolerance;
      const Eigen::Vector2d u = (s.b - s.a).normalized();
      wide.a -= tolerance * u, wide.b += tolerance * u;
      if (wide.Contains(p)) {
        ++on;
        break;
      }
    }
  }
  return points.empty() ? 0.0 : static_cast<double>(on) / points.size();
}

/// Strips with at least one extracted point on them, among those within 25 m of the sensor.
int StripsFound(const std::vector<MarkingPoint>& points, const std::vector<Strip>& strips, const Pose& T_MB,
                int* visible) {
  int found = 0;
  *visible = 0;
  const Eigen::Vector2d sensor = (T_MB * kT_BL).translation().head<2>();
  for (const Strip& s : strips) {
    const Eigen::Vector2d mid = 0.5 * (s.a + s.b);
    if ((mid - sensor).norm() > 25 || (mid - sensor).norm() < 4) continue;
    ++*visible;
    for (const MarkingPoint& m : points) {
      if (s.Contains((T_MB * m.p_B.cast<double>()).head<2>())) {
        ++found;
        break;
      }
    }
  }
  return found;
}

TEST(Extractor, FindsThePaintAndNotTheBrightWall) {
  const std::vector<Strip> strips = testing::Street(-60, 60, 14.0);
  const Pose T_MB = Pose::FromXYZYaw(0.5, -1.75, 0, 0.02);
  MarkingExtractor extractor;
  MarkingExtraction out;
  extractor.Extract(testing::SyntheticScan(strips, T_MB, kT_BL), kT_BL, &out);
  ASSERT_GT(out.points.size(), 200u) << out.BriefReport();
  EXPECT_GT(OnPaint(out.points, strips, T_MB, 0.05), 0.99) << out.BriefReport();
  int visible = 0;
  const int found = StripsFound(out.points, strips, T_MB, &visible);
  EXPECT_GE(visible, 6);
  EXPECT_EQ(found, visible);
  for (const MarkingPoint& m : out.points) {
    EXPECT_LT(std::abs(m.p_B.z()), 0.1f);  // the wall (intensity 0.9, y = 8 m) is not ground
    EXPECT_GT(m.contrast, 4.0f);
  }
  EXPECT_NEAR(out.median_ground_intensity, 0.25, 0.03);
}

TEST(Extractor, SameMarkingsForAnyIntensityScale) {
  const std::vector<Strip> strips = testing::Street(-60, 60);
  const Pose T_MB = Pose::FromXYZYaw(2, -1.75, 0, 0);
  ScanOptions scaled;
  scaled.intensity_scale = 255;
  MarkingExtractor extractor;
  MarkingExtraction a, b;
  extractor.Extract(testing::SyntheticScan(strips, T_MB, kT_BL), kT_BL, &a);
  extractor.Extract(testing::SyntheticScan(strips, T_MB, kT_BL, scaled), kT_BL, &b);
  ASSERT_GT(a.points.size(), 100u);
  // Histogram bins scale with the brightest return: the same points up to rounding at the edges.
  EXPECT_NEAR(static_cast<double>(b.points.size()), static_cast<double>(a.points.size()), 0.02 * a.points.size());
}

TEST(Extractor, FollowsTheFallOffWithRangeWhereAFixedThresholdFails) {
  // Intensity x exp(-0.05 r): paint at 25 m reads 0.23, darker than the road at 3 m (0.22-0.25).
  const std::vector<Strip> strips = testing::Street(-60, 60);
  const Pose T_MB = Pose::FromXYZYaw(0, -1.75, 0, 0);
  ScanOptions dim;
  dim.falloff_per_m = 0.05;
  const LidarScan scan = testing::SyntheticScan(strips, T_MB, kT_BL, dim);
  MarkingExtractor extractor;
  MarkingExtraction out;
  extractor.Extract(scan, kT_BL, &out);
  EXPECT_GT(OnPaint(out.points, strips, T_MB, 0.05), 0.98) << out.BriefReport();
  int far = 0;
  for (const MarkingPoint& m : out.points) far += (m.p_B.head<2>() - kT_BL.translation().head<2>().cast<float>()).norm() > 18;
  EXPECT_GT(far, 10) << "no marking points beyond 18 m";
  // A fixed threshold between road and paint near the sensor (0.4) finds nothing far away.
  int fixed_far = 0;
  for (const LidarPoint& q : scan.points_L)
    fixed_far += q.intensity > 0.4f && std::hypot(q.x, q.y) > 18 && q.z < -1.7f;
  EXPECT_EQ(fixed_far, 0);
}

TEST(Extractor, RefusesEmptyAndNonFiniteScans) {
  LidarScan scan;
  std::string error;
  EXPECT_FALSE(CheckScan(scan, "scan 7", &error));
  EXPECT_EQ(error, "scan 7: empty scan (no points)");
  scan.points_L = {{1, 2, 3, 0.5f}, {1, std::nanf(""), 3, 0.5f}};
  EXPECT_FALSE(CheckScan(scan, "scan 7", &error));
  EXPECT_NE(error.find("scan 7: point 1 is not finite"), std::string::npos) << error;
  scan.points_L[1] = {1, 2, 3, INFINITY};
  EXPECT_FALSE(CheckScan(scan, "scan 7", &error));
  scan.points_L[1] = {1, 2, 3, 0.1f};
  EXPECT_TRUE(CheckScan(scan, "scan 7", &error));
  // A scan without ground in range gives no points (and no crash).
  MarkingExtractor extractor;
  MarkingExtraction out;
  extractor.Extract(scan, Pose(), &out);
  EXPECT_TRUE(out.points.empty());
}

TEST(Extractor, OptionsAreValidatedWithTheKey) {
  config::Section root;
  std::string error;
  ASSERT_TRUE(config::Section::LoadString("extractor:\n  max_range_m: 2\n  bogus: 1\n", "test.yaml", &root, &error));
  config::Section s = root.Child("extractor");
  MarkingExtractorOptions o;
  ReadOptions(s, &o);
  EXPECT_FALSE(root.Finish(&error));
  EXPECT_NE(error.find("test.yaml:2:16: key 'extractor.max_range_m': must be > min_range_m"), std::string::npos) << error;
  EXPECT_NE(error.find("bogus"), std::string::npos) << error;
}

// ---- real scans (skip without ../shared/data) ---------------------------------------------------

TEST(ExtractorKitti, MarkingPointsOnRealScansLieOnTheGround) {
  const std::string dir = std::string(MOZARD_SHARED_DIR) + "/data/kitti-00-first6/velodyne";
  if (!std::filesystem::exists(dir)) GTEST_SKIP() << dir << " absent";
  const Pose T_BL = Pose::FromXYZYaw(0, 0, 1.73, 0);  // HDL-64E 1.73 m above the road
  MarkingExtractor extractor;
  for (const char* name : {"000000.bin", "000005.bin"}) {
    std::vector<LidarPoint> points;
    std::string error;
    ASSERT_TRUE(session::ReadKittiScan(dir + "/" + name, &points, &error)) << error;
    LidarScan scan;
    scan.points_L = points;
    MarkingExtraction out;
    extractor.Extract(scan, T_BL, &out);
    SCOPED_TRACE(std::string(name) + ": " + out.BriefReport());
    // Lane markings are a small part of the ground, well above its median reflectance.
    EXPECT_GT(out.points.size(), 50u);
    EXPECT_LT(static_cast<double>(out.points.size()), 0.05 * out.ground_points);
    EXPECT_GT(out.ground_points, 20000);
    for (const MarkingPoint& m : out.points) {
      ASSERT_LT(std::abs(m.p_B.z()), 1.0f);  // the road rises and falls by up to 3 % within 30 m
      ASSERT_GE(m.contrast, 4.0f);
    }
  }
}

}  // namespace
}  // namespace mozard::road_markings
