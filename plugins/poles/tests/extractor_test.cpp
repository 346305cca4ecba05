// PoleExtractor on ray-cast scenes: poles are found where they are, walls, boxes, short stumps
// and poles against walls are not; the result does not depend on the beam count; bad points.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "mozard/core/config.h"
#include "mozard/poles/pole_extractor.h"
#include "synthetic_scan.h"

namespace mozard::poles {
namespace {

using testing::Box;
using testing::CastScan;
using testing::Cylinder;
using testing::Scene;

const Pose kT_BL = Pose::FromXYZYaw(1.2, 0, 1.9, 0);

// The detection nearest (x, y), or nullptr when none is within `tol`.
const PoleDetection* Near(const std::vector<PoleDetection>& d, double x, double y, double tol) {
  const PoleDetection* best = nullptr;
  double best_d = tol;
  for (const auto& p : d) {
    const double dist = std::hypot(p.position_B.x() - x, p.position_B.y() - y);
    if (dist < best_d) best_d = dist, best = &p;
  }
  return best;
}

Scene Street() {
  Scene s;
  s.poles = {{10, 6, 0.1, 7}, {-15, -6, 0.1, 7}, {25, 6.5, 0.04, 2.8}, {5, -6, 0.25, 5}, {18, -6, 0.08, 0.9}};
  s.boxes.push_back({{-40, 10, 0}, {40, 12, 15}});          // a facade on the left
  s.boxes.push_back({{21, -4.5, 0}, {25.5, -2.7, 1.5}});    // a parked car on the right
  s.boxes.push_back({{-30, 6, 0}, {-29.8, 6.4, 0.2}});      // a stone below the slab
  return s;
}

TEST(PoleExtractor, FindsThePolesOfAStreetAndNothingElse) {
  const Scene scene = Street();
  PoleExtractor extractor;
  PoleExtractionSummary summary;
  const auto poles = extractor.Extract(CastScan(scene, kT_BL), kT_BL, &summary);
  EXPECT_EQ(poles.size(), scene.poles.size()) << summary.BriefReport();
  for (const auto& c : scene.poles) {
    const PoleDetection* d = Near(poles, c.x, c.y, 0.15);
    ASSERT_NE(d, nullptr) << "no pole at " << c.x << ", " << c.y << ": " << summary.BriefReport();
    EXPECT_NEAR(d->radius_m, c.radius, std::max(0.05, 0.4 * c.radius)) << c.x;
    // The highest beam (+2 deg) bounds what the LiDAR sees of a pole.
    const double visible = std::min(c.height, 1.9 + std::hypot(c.x - 1.2, c.y) * std::tan(2.0 * M_PI / 180));
    EXPECT_NEAR(d->height_m, visible, 0.4) << c.x;
    EXPECT_NEAR(d->position_B.z(), 0.0, 0.05);
    EXPECT_GT(d->confidence, 0.5);
  }
  EXPECT_EQ(summary.non_finite_points, 0u);
}

TEST(PoleExtractor, APoleAgainstAWallIsNotIsolated) {
  Scene scene;
  scene.poles = {{12, 9.8, 0.1, 7}};
  scene.boxes.push_back({{-40, 10, 0}, {40, 12, 15}});
  PoleExtractor extractor;
  PoleExtractionSummary summary;
  EXPECT_TRUE(extractor.Extract(CastScan(scene, kT_BL), kT_BL, &summary).empty()) << summary.BriefReport();
}

// Isolation per height layer: a pole in front of a hedge, one inside it and one behind a parked
// car are not isolated low down but are above; the hedge and the car are no poles.
TEST(PoleExtractor, PolesRisingAboveHedgesAndParkedCarsAreFound) {
  Scene scene;
  scene.poles = {{12, 5.3, 0.1, 5}, {15, 6.1, 0.12, 5}, {11.5, -4.3, 0.1, 5}};
  scene.boxes.push_back({{9, 5.6, 0}, {18, 6.6, 1.2}});      // a hedge, 1.2 m high
  scene.boxes.push_back({{9, -3.5, 0}, {13.5, -1.7, 1.5}});  // a parked car hiding the third's base
  PoleExtractor extractor;
  PoleExtractionSummary summary;
  const auto poles = extractor.Extract(CastScan(scene, kT_BL), kT_BL, &summary);
  EXPECT_EQ(poles.size(), scene.poles.size()) << summary.BriefReport();
  for (const auto& c : scene.poles) {
    const PoleDetection* d = Near(poles, c.x, c.y, 0.15);
    ASSERT_NE(d, nullptr) << "no pole at " << c.x << ", " << c.y << ": " << summary.BriefReport();
    EXPECT_NEAR(d->radius_m, c.radius, 0.05) << c.x;
    EXPECT_NEAR(d->position_B.z(), 0.0, 0.05);
  }
  // With isolation judged over the whole 0.3-3.25 m at once (one layer), the hedge's two are not
  // found (the third stands 0.7 m behind the car, outside the isolation ring).
  PoleExtractorOptions one_layer;
  one_layer.layer_m = one_layer.slab_max_m - one_layer.slab_min_m;
  PoleExtractor single(one_layer);
  const auto single_poles = single.Extract(CastScan(scene, kT_BL), kT_BL, &summary);
  EXPECT_EQ(Near(single_poles, 12, 5.3, 0.3), nullptr) << summary.BriefReport();
  EXPECT_EQ(Near(single_poles, 15, 6.1, 0.3), nullptr) << summary.BriefReport();
}

// A long low wall (or a car's side) seen at a grazing angle returns a column of points per
// azimuth step, spaced along it and each isolated in its layers: no poles.
TEST(PoleExtractor, ASurfaceSeenEdgeOnIsNoPole) {
  Scene scene;
  scene.boxes.push_back({{12, -3.2, 0}, {39, -3.0, 1.6}});
  PoleExtractor extractor;
  PoleExtractionSummary summary;
  const auto poles = extractor.Extract(CastScan(scene, kT_BL), kT_BL, &summary);
  EXPECT_TRUE(poles.empty()) << summary.BriefReport();
  for (const auto& d : poles) ADD_FAILURE() << "a pole at " << d.position_B.transpose();
}

TEST(PoleExtractor, SameScenesSameVerdictsFrom32To64Beams) {
  const Scene scene = Street();
  PoleExtractor extractor;
  for (int beams : {32, 64}) {
    const auto poles = extractor.Extract(CastScan(scene, kT_BL, beams, 0.2), kT_BL);
    for (const auto& c : scene.poles) {
      if (c.height < 1) continue;  // a 0.9 m bollard at 18 m falls between 32 rings 0.85 deg apart
      EXPECT_NE(Near(poles, c.x, c.y, 0.2), nullptr) << beams << " beams: pole at " << c.x;
    }
    // At most one false pole: the parked car's far corner seen at a grazing angle (a known
    // weakness, docs/poles.md) passes for a 1.4 m post.
    int false_poles = 0;
    for (const auto& d : poles) {
      bool real = false;
      for (const auto& c : scene.poles) real = real || std::hypot(d.position_B.x() - c.x, d.position_B.y() - c.y) < 0.2;
      false_poles += real ? 0 : 1;
    }
    EXPECT_LE(false_poles, 1) << beams << " beams";
  }
}

TEST(PoleExtractor, ABoxIsNoPoleAndAStumpIsTooShort) {
  Scene scene;
  scene.boxes.push_back({{10, 5, 0}, {10.5, 5.5, 0.5}});   // 0.5 m high stump
  scene.boxes.push_back({{10, -5, 0}, {12, -3, 2.0}});     // a 2 m box
  PoleExtractor extractor;
  PoleExtractionSummary summary;
  EXPECT_TRUE(extractor.Extract(CastScan(scene, kT_BL), kT_BL, &summary).empty()) << summary.BriefReport();
  EXPECT_GE(summary.too_short + summary.too_wide, 2u) << summary.BriefReport();
}

TEST(PoleExtractor, SkipsNonFinitePointsAndCountsThem) {
  Scene scene;
  scene.poles = {{10, 4, 0.1, 6}};
  auto scan = CastScan(scene, kT_BL);
  scan.push_back({std::numeric_limits<float>::quiet_NaN(), 0, 0, 0});
  scan.push_back({0, std::numeric_limits<float>::infinity(), 0, 0});
  PoleExtractor extractor;
  PoleExtractionSummary summary;
  const auto poles = extractor.Extract(scan, kT_BL, &summary);
  EXPECT_EQ(summary.non_finite_points, 2u);
  EXPECT_EQ(poles.size(), 1u);
  EXPECT_TRUE(extractor.Extract({}, kT_BL, &summary).empty());
  EXPECT_EQ(summary.input_points, 0u);
}

TEST(PoleExtractor, RepeatedCallsGiveTheSameResult) {
  const Scene scene = Street();
  const auto scan = CastScan(scene, kT_BL);
  PoleExtractor extractor;
  const auto a = extractor.Extract(scan, kT_BL);
  const auto b = extractor.Extract(scan, kT_BL);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a[i].position_B, b[i].position_B);
}

TEST(PoleExtractorOptions, ValidationNamesTheKeyAndTheFileLine) {
  PoleExtractorOptions o;
  std::string error;
  EXPECT_TRUE(o.IsValid(&error)) << error;
  o.slab_max_m = 0.2;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("slab_max_m"), std::string::npos) << error;

  config::Section root;
  ASSERT_TRUE(config::Section::LoadString("max_range_m: 30\nmin_height_m: -1\n", "poles.yaml", &root, &error));
  PoleExtractorOptions read;
  ReadOptions(root, &read);
  EXPECT_FALSE(root.Finish(&error));
  EXPECT_NE(error.find("poles.yaml:2"), std::string::npos) << error;
  EXPECT_NE(error.find("min_height_m"), std::string::npos) << error;

  config::Section unknown;
  ASSERT_TRUE(config::Section::LoadString("max_rang_m: 30\n", "poles.yaml", &unknown, &error));
  ReadOptions(unknown, &read);
  EXPECT_FALSE(unknown.Finish(&error));
  EXPECT_NE(error.find("max_rang_m"), std::string::npos) << error;
}

}  // namespace
}  // namespace mozard::poles
