// The demo's "stretches without facades" (demo::OpenStretches): the reference poses Table I's
// "without facades" columns are evaluated on. A straight trunk with one zone of each kind: a pose
// counts when the nearest trunk point within 20 m lies in a park, field or bare zone, and never
// in a city zone (facades on both sides or on one), nor away from the trunk.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <vector>

#include "demo.h"
#include "mozard/sim/world.h"

namespace mozard::demo {
namespace {

session::StampedPose At(double x, double y, double yaw = 0) {
  session::StampedPose p;
  static std::int64_t ns = 0;
  ns += 100'000'000;
  p.stamp = Stamp(ns);
  p.pose = Pose::FromXYZYaw(x, y, 0, yaw);
  return p;
}

// A trunk along x from 0 to 600 m, a point every 0.5 m; zones of 100 m each.
sim::World StraightTrunk() {
  sim::World w;
  for (int i = 0; i <= 1200; ++i) {
    w.trunk.points.push_back({0.5 * i, 0.0});
    w.trunk.s.push_back(0.5 * i);
  }
  const sim::ZoneType types[] = {sim::ZoneType::kCity, sim::ZoneType::kPark,        sim::ZoneType::kCityOneSide,
                                 sim::ZoneType::kField, sim::ZoneType::kBare, sim::ZoneType::kCity};
  for (int k = 0; k < 6; ++k) {
    sim::Zone z;
    z.s_begin = 100.0 * k;
    z.s_end = 100.0 * (k + 1);
    z.type = types[k];
    w.zones.push_back(z);
  }
  return w;
}

TEST(OpenStretches, ParkFieldAndBareCountCityZonesAndSideStreetsDoNot) {
  const sim::World world = StraightTrunk();
  const std::vector<session::StampedPose> reference = {
      At(50, 0),          // city
      At(150, 0),         // park
      At(250, -3),        // city, buildings on one side
      At(350, 4, M_PI),   // field, driven the other way
      At(450, 0),         // bare
      At(550, 0),         // city again
      At(99.6, 0),        // the last metre of the city zone
      At(100.4, 0),       // the first of the park
      At(150, 15),        // beside the park, within 20 m of the trunk
      At(150, 25),        // a side street 25 m away: not on the trunk
      At(699, 0),         // beyond the trunk's end by more than 20 m
      At(310, 0),         // field
  };
  const std::vector<char> open = OpenStretches(world, reference);
  const std::vector<char> expected = {0, 1, 0, 1, 1, 0, 0, 1, 1, 0, 0, 1};
  ASSERT_EQ(open.size(), reference.size());
  for (std::size_t i = 0; i < reference.size(); ++i)
    EXPECT_EQ(open[i], expected[i]) << "pose " << i << " at " << reference[i].pose.translation().transpose();
}

TEST(OpenStretches, AWindingTrunkIsJudgedByTheNearestPointNotByX) {
  // The trunk goes east 100 m (city) and comes back west 20 m to the north (park): a pose near
  // the return leg is in the park though its x lies in the city leg's range.
  sim::World w;
  double s = 0;
  auto add = [&](double x, double y) {
    if (!w.trunk.points.empty()) s += (Eigen::Vector2d(x, y) - w.trunk.points.back()).norm();
    w.trunk.points.push_back({x, y});
    w.trunk.s.push_back(s);
  };
  for (int i = 0; i <= 100; ++i) add(i, 0);
  for (int i = 1; i <= 40; ++i) add(100, 0.5 * i);
  for (int i = 99; i >= 0; --i) add(i, 20);
  sim::Zone city, park;
  city.s_begin = 0, city.s_end = 110, city.type = sim::ZoneType::kCity;
  park.s_begin = 110, park.s_end = 1000, park.type = sim::ZoneType::kPark;
  w.zones = {city, park};
  const auto open = OpenStretches(w, {At(50, 2), At(50, 18), At(50, 9), At(50, 11)});
  EXPECT_EQ(open, (std::vector<char>{0, 1, 0, 1}));
}

TEST(OpenStretches, NoTrunkOrNoPosesSelectNothing) {
  EXPECT_TRUE(OpenStretches(StraightTrunk(), {}).empty());
  const auto open = OpenStretches(sim::World(), {At(0, 0), At(10, 0)});
  EXPECT_EQ(open, (std::vector<char>{0, 0}));
}

}  // namespace
}  // namespace mozard::demo
