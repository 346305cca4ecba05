// The curb sanity check does not depend on the sensor's point density (issue 13, part 1): the same
// scenes, observed with 40, 120, 500 and 2000 curb points per frame on the straight street (120 m
// of curb within 30 m: 0.33 to 17 points per metre of curb, a sparse camera-based detector to a
// dense 128-beam LiDAR; the other scenes at the same points per metre), with the same noise and a
// few false detections, get the same verdict from the default options, and comparable errors
// where they are accepted.

#include <gtest/gtest.h>

#include <cstdio>
#include <random>

#include "fake_map.h"
#include "mozard/curbstones/curb_tracker.h"
#include "synthetic_curbs.h"

namespace mozard::curbstones {
namespace {

using synthetic::FakeMap;
using synthetic::Polyline;
using synthetic::Scene;
using synthetic::kDeg;
using synthetic::MapOf;
using synthetic::Report;
const std::vector<std::string> kReportKeys = {"input_points", "input_curb_m", "map_curb_m", "score", "overlap"};

constexpr int kDensities[] = {40, 120, 500, 2000};

/// A frame of curb points (sigma 3 cm) of `seen` (default: the scene's curbs) within 30 m, as
/// dense per metre as `count` points on the straight street's 120 m, plus `false_detections`
/// points scattered over the road area, in the body frame.
CurbObservation Frame(const Scene& s, int count, std::uint32_t seed,
                      const std::vector<Polyline>* seen = nullptr, int false_detections = 4) {
  CurbObservation o;
  o.stamp = Stamp(42);
  const std::vector<Polyline>& lines = seen ? *seen : s.curbs;
  const double metres = synthetic::CurbLength(lines, s.T_MB.translation().head<2>(), 30.0);
  const int points = std::max(1, static_cast<int>(std::lround(count * metres / 120.0)));
  o.points_B = synthetic::Detection(s, s.T_MB, points, 30.0, 0.03, seed, seen);
  std::mt19937 rng(seed + 1000);
  std::uniform_real_distribution<double> x(-25.0, 25.0), y(-8.0, 8.0), z(0.0, 0.3);
  for (int i = 0; i < false_detections; ++i) {
    o.points_B.emplace_back(static_cast<float>(x(rng)), static_cast<float>(y(rng)),
                            static_cast<float>(z(rng)));
  }
  return o;
}

plugin::FrameResult Track(const Scene& s, const FakeMap& map, const CurbObservation& o, double x,
                          double y, double yaw) {
  CurbTracker tracker;
  return tracker.Track(o, synthetic::OffsetPrior(s.T_MB, x, y, yaw), map);
}

TEST(CurbDensity, SceneAlignmentsAreAcceptedAtEveryDensityWithComparableErrors) {
  for (const Scene& s : {synthetic::StraightRoad(), synthetic::Curve(), synthetic::Intersection(),
                         synthetic::Roundabout()}) {
    const FakeMap map = MapOf(s);
    for (int count : kDensities) {
      const CurbObservation o = Frame(s, count, 17);
      const plugin::FrameResult r = Track(s, map, o, 0.0, 0.4, 2 * kDeg);
      ASSERT_TRUE(r.accepted) << s.name << " at " << count << " points: " << Report(r, kReportKeys);
      const Eigen::Vector3d e = synthetic::PlanarError(s.T_MB, r.constraints.poses.at(0).T_MB);
      std::printf("[ density  ] %-12s %4d points (%5.1f m of curb): lateral %6.3f m, yaw %6.3f deg, "
                  "score %.2f\n",
                  s.name.c_str(), static_cast<int>(r.stats.at("input_points")),
                  r.stats.at("input_curb_m"), e.y(), e.z() / kDeg,
                  r.stats.at("score"));
      EXPECT_LT(std::abs(e.y()), 0.05) << s.name << " at " << count << ": " << Report(r, kReportKeys);
      EXPECT_LT(std::abs(e.z()), 0.3 * kDeg) << s.name << " at " << count << ": " << Report(r, kReportKeys);
      if (s.name != "straight") {
        EXPECT_LT(std::abs(e.x()), 0.15) << s.name << " at " << count << ": " << Report(r, kReportKeys);
      }
    }
  }
}

TEST(CurbDensity, FailureScenesAreRejectedAtEveryDensity) {
  const Scene s = synthetic::StraightRoad();
  const FakeMap map = MapOf(s);
  // A 5 m piece of curb between parked cars.
  const std::vector<Polyline> stub = {synthetic::Segment({3, 3.5}, {8, 3.5})};
  // The construction site of curb_tracker_test: the right curb moved 2.5 m out, the left one a
  // jagged temporary kerb 1 m further out.
  std::vector<Polyline> moved = {synthetic::Segment({-40, -6.0}, {40, -6.0})};
  Polyline jagged;
  for (double x = -40; x <= 40; x += 1.0) jagged.emplace_back(x, 4.5 + ((int(x) % 2) ? 0.6 : -0.6));
  moved.push_back(jagged);
  // Both sides lined with parked cars: their lower edges 1.8 m into the road, curb in the gaps.
  std::vector<Polyline> cars;
  for (int side : {-1, 1}) {
    for (double x = -40; x < 40; x += 5.5) {
      cars.push_back(synthetic::Segment({x, side * (3.5 - 1.8)}, {x + 4.5, side * (3.5 - 1.8)}));
      cars.push_back(synthetic::Segment({x + 4.5, side * 3.5}, {x + 5.5, side * 3.5}));
    }
  }
  struct Case {
    const char* name;
    const std::vector<Polyline>* seen;
    const char* reason;
  };
  for (const Case& c : {Case{"5 m of curb", &stub, "too little curb observed"},
                        Case{"construction site", &moved, "below P_min"},
                        Case{"parked cars", &cars, "below P_min"}}) {
    for (int count : kDensities) {
      const plugin::FrameResult r = Track(s, map, Frame(s, count, 23, c.seen), 0.0, 0.3, 1 * kDeg);
      std::printf("[ density  ] %-18s %4d points (%5.1f m): accepted=%d | %s\n", c.name,
                  static_cast<int>(r.stats.at("input_points")),
                  r.stats.count("input_curb_m") ? r.stats.at("input_curb_m") : -1.0,
                  r.accepted ? 1 : 0, r.reason.c_str());
      EXPECT_FALSE(r.accepted) << c.name << " at " << count << ": " << Report(r, kReportKeys);
      EXPECT_NE(r.reason.find(c.reason), std::string::npos)
          << c.name << " at " << count << ": " << Report(r, kReportKeys);
    }
  }
}

TEST(CurbDensity, ObservedLengthMeasuresMetresNotPoints) {
  const Scene s = synthetic::StraightRoad();
  // Two 60 m curbs within 30 m of the vehicle: 120 m of curb, whatever the density.
  for (int count : kDensities) {
    const CurbObservation o = Frame(s, count, 5, nullptr, 0);
    const double m = ObservedCurbLength(o.points_B);
    std::printf("[ length   ] %4d points: %.1f m of curb\n", count, m);
    EXPECT_NEAR(m, 120.0, 15.0) << count;
    // False detections add little: isolated ones nothing, one beside a curb half its distance.
    EXPECT_NEAR(ObservedCurbLength(Frame(s, count, 5, nullptr, 6).points_B), m, 12.0) << count;
  }
  const std::vector<Polyline> stub = {synthetic::Segment({2, 3.5}, {8, 3.5})};
  for (int count : {400, 2000, 8000}) {  // 20, 100 and 400 points on the 6 m
    EXPECT_NEAR(ObservedCurbLength(Frame(s, count, 5, &stub, 0).points_B), 6.0, 1.2) << count;
  }
  // A curb sampled more sparsely than the largest gap is not a line.
  const std::vector<Eigen::Vector3f> far = {{0, 0, 0}, {10, 0, 0}, {20, 0, 0}};
  EXPECT_DOUBLE_EQ(ObservedCurbLength(far), 0.0);
  EXPECT_NEAR(ObservedCurbLength(far, 0.5, 12.0), 20.0, 1e-9);  // from first to last point
  std::vector<Eigen::Vector3f> odd = {{0, 0, 0}, {0.1f, 0.1f, 5}, {NAN, 0, 0}, {INFINITY, 1, 1}};
  EXPECT_DOUBLE_EQ(ObservedCurbLength(odd), 0.0);  // one cell: no stretch of curb
  EXPECT_DOUBLE_EQ(ObservedCurbLength({}), 0.0);
  EXPECT_DOUBLE_EQ(ObservedCurbLength(far, 0.0, 4.0), 0.0);
}

}  // namespace
}  // namespace mozard::curbstones
