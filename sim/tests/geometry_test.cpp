// The exact 2D visibility geometry of the simulator.
#include <gtest/gtest.h>

#include "../src/geometry.h"

namespace mozard::sim::internal {
namespace {

TEST(ClipSegment, EntersAndLeavesABox) {
  const auto box = BoxCorners({5, 0}, 0.0, 2.0, 2.0);  // x in [4, 6], y in [-1, 1]
  double t0 = 0, t1 = 0;
  ASSERT_TRUE(ClipSegment({0, 0}, {10, 0}, box, &t0, &t1));
  EXPECT_NEAR(t0, 0.4, 1e-12);
  EXPECT_NEAR(t1, 0.6, 1e-12);
  EXPECT_FALSE(ClipSegment({0, 2}, {10, 2}, box, &t0, &t1));  // passes beside
  EXPECT_FALSE(ClipSegment({0, 0}, {3.9, 0}, box, &t0, &t1));  // stops before
}

TEST(ClipSegment, RotatedBox) {
  const auto box = BoxCorners({0, 0}, M_PI / 4, 2.0 * std::sqrt(2.0), 2.0 * std::sqrt(2.0));
  double t0 = 0, t1 = 0;
  ASSERT_TRUE(ClipSegment({-5, 0}, {5, 0}, box, &t0, &t1));  // a diamond with corners at +-2
  EXPECT_NEAR(t0, 0.3, 1e-9);
  EXPECT_NEAR(t1, 0.7, 1e-9);
}

TEST(ClipSegmentCircle, ChordOfADisc) {
  double t0 = 0, t1 = 0;
  ASSERT_TRUE(ClipSegmentCircle({-2, 0}, {2, 0}, {0, 0}, 1.0, &t0, &t1));
  EXPECT_NEAR(t0, 0.25, 1e-12);
  EXPECT_NEAR(t1, 0.75, 1e-12);
  EXPECT_FALSE(ClipSegmentCircle({-2, 1.5}, {2, 1.5}, {0, 0}, 1.0, &t0, &t1));
}

TEST(HeightOverlap, ARayCanPassOverAnObstacle) {
  // From 1.9 m down to 0.1 m; inside the obstacle between t = 0.4 and 0.6: heights 1.18 .. 0.82.
  EXPECT_TRUE(HeightOverlap(1.9, 0.1, 0.4, 0.6, 0.0, 1.5));   // a 1.5 m car blocks
  EXPECT_FALSE(HeightOverlap(1.9, 0.1, 0.4, 0.6, 0.0, 0.5));  // a 0.5 m wall does not
  EXPECT_FALSE(HeightOverlap(1.9, 0.1, 0.4, 0.6, 2.5, 8.0));  // passes under a canopy
}

TEST(QuadsOverlap, SeparatingAxis) {
  const auto a = BoxCorners({0, 0}, 0.0, 2, 2);
  EXPECT_TRUE(QuadsOverlap(a, BoxCorners({1.5, 0}, 0.3, 2, 2)));
  EXPECT_FALSE(QuadsOverlap(a, BoxCorners({3, 0}, 0.0, 2, 2)));
  EXPECT_TRUE(QuadsOverlap(a, BoxCorners({2.2, 0}, 0.0, 2, 2), 0.5));  // within the margin
}

TEST(Grid, FindsItemsInTheQueryBox) {
  Grid g(10);
  g.Insert(1, {5, 5});
  g.Insert(2, {-25, 3}, {-5, 4});
  g.Insert(3, {100, 100});
  std::vector<int> out;
  g.QueryUnique({-8, 0}, {8, 8}, &out);
  EXPECT_EQ(out, (std::vector<int>{1, 2}));
}

}  // namespace
}  // namespace mozard::sim::internal
