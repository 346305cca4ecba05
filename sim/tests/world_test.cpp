// The city generator: determinism and the cases the issue asks for.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <set>

#include "../src/geometry.h"
#include "mozard/sim/simulator.h"

namespace mozard::sim {
namespace {

CityOptions Small(double km = 3.0, int sessions = 5) {
  CityOptions o;
  o.seed = 7;
  o.km = km;
  o.sessions = sessions;
  return o;
}

TEST(World, IsDeterministicForASeed) {
  const City a = GenerateCity(Small(1.5, 2));
  const City b = GenerateCity(Small(1.5, 2));
  ASSERT_EQ(a.world.curbs.size(), b.world.curbs.size());
  ASSERT_EQ(a.world.landmarks.size(), b.world.landmarks.size());
  for (std::size_t i = 0; i < a.world.landmarks.size(); ++i) {
    EXPECT_EQ(a.world.landmarks[i].position, b.world.landmarks[i].position);
    EXPECT_EQ(a.world.landmarks[i].descriptor, b.world.landmarks[i].descriptor);
  }
  CityOptions other = Small(1.5, 2);
  other.seed = 8;
  const City c = GenerateCity(other);
  EXPECT_NE(a.world.landmarks.front().position, c.world.landmarks.front().position);
}

TEST(World, HasTheRequestedLengthAndEveryCase) {
  const City city = GenerateCity(Small(3.0, 5));
  const World& w = city.world;
  EXPECT_NEAR(w.trunk.length(), 3000.0, 60.0);
  std::set<ZoneType> types;
  for (const Zone& z : w.zones) types.insert(z.type);
  EXPECT_TRUE(types.count(ZoneType::kCity));
  EXPECT_TRUE(types.count(ZoneType::kPark));
  EXPECT_TRUE(types.count(ZoneType::kField));
  EXPECT_TRUE(types.count(ZoneType::kBare));
  double without_buildings = 0;
  for (const Zone& z : w.zones)
    if (z.type == ZoneType::kPark || z.type == ZoneType::kField || z.type == ZoneType::kBare)
      without_buildings += z.s_end - z.s_begin;
  EXPECT_GT(without_buildings / w.trunk.length(), 0.08);
  EXPECT_LT(without_buildings / w.trunk.length(), 0.5);
  EXPECT_FALSE(w.intersections.empty());
  EXPECT_FALSE(w.changes.empty());
  EXPECT_FALSE(w.poles.empty());
  EXPECT_FALSE(w.markings.empty());
  EXPECT_FALSE(w.trees.empty());
  EXPECT_GT(w.landmarks.size(), 1000u);
  int islands = 0;
  for (const Curb& c : w.curbs) {
    EXPECT_GE(c.height, 0.10);
    EXPECT_LE(c.height, 0.15);
    EXPECT_GE(c.points.size(), 2u);
    islands += c.closed;
  }
  EXPECT_EQ(islands, 1);
}

TEST(World, WorksUpToTenKilometres) {
  const City city = GenerateCity(Small(10.0, 2));
  EXPECT_NEAR(city.world.trunk.length(), 10000.0, 200.0);
}

TEST(World, BuildingsKeepClearOfTheRoads) {
  const City city = GenerateCity(Small(2.0, 1));
  for (const Building& b : city.world.buildings)
    for (const Eigen::Vector2d& corner : b.footprint)
      for (const Road& r : city.world.roads)
        for (const Eigen::Vector2d& p : r.centerline)
          ASSERT_GT((corner - p).norm(), r.half_width + 2.0) << "building " << b.id << " road " << r.id;
}

TEST(World, ConstructionChangesEndACurbAndMayStartAnother) {
  const City city = GenerateCity(Small(3.0, 5));
  for (const ConstructionChange& c : city.world.changes) {
    ASSERT_GE(c.removed_curb, 0);
    const Curb& old = city.world.curbs[c.removed_curb];
    EXPECT_TRUE(old.ExistsIn(c.session - 1));
    EXPECT_FALSE(old.ExistsIn(c.session));
    if (c.kind == "moved") {
      ASSERT_GE(c.added_curb, 0);
      EXPECT_FALSE(city.world.curbs[c.added_curb].ExistsIn(c.session - 1));
      EXPECT_TRUE(city.world.curbs[c.added_curb].ExistsIn(c.session));
    }
  }
}

/// Distance from q to the trunk's centre line (its 0.5 m samples).
double DistanceToTrunk(const World& w, const Eigen::Vector2d& q) {
  double best = 1e300;
  for (const Eigen::Vector2d& p : w.trunk.points) best = std::min(best, (p - q).norm());
  return best;
}

TEST(World, ConstructionSitesAreFencedAndBuildingsDemolishedBetweenSessions) {
  const City city = GenerateCity(Small(3.0, 5));
  const World& w = city.world;
  ASSERT_FALSE(w.changes.empty());
  // Every curb change is a site fenced with a hoarding from the change's session on, 2-2.5 m
  // high, along the whole stretch, between the road and the facades, clear of the buildings.
  for (int ci = 0; ci < static_cast<int>(w.changes.size()); ++ci) {
    const ConstructionChange& change = w.changes[ci];
    const Curb& old = w.curbs[change.removed_curb];
    double fenced = 0;
    for (const SiteStructure& st : w.structures) {
      if (st.change != ci) continue;
      EXPECT_EQ(st.first_session, change.session);
      EXPECT_FALSE(st.ExistsIn(change.session - 1));
      EXPECT_TRUE(st.ExistsIn(change.session));
      for (const Building& b : w.buildings)
        EXPECT_FALSE(internal::QuadsOverlap(st.footprint, b.footprint)) << st.kind << " " << st.id;
      if (st.kind != "hoarding") {
        EXPECT_EQ(st.kind, "site_cabin");
        EXPECT_NEAR(st.height, 2.59, 1e-9);
        continue;
      }
      EXPECT_GE(st.height, 2.0);
      EXPECT_LE(st.height, 2.5);
      const Eigen::Vector2d mid = (st.footprint[0] + st.footprint[2]) / 2;
      EXPECT_GT(DistanceToTrunk(w, mid), 5.5 + 0.4) << "behind the curb";
      EXPECT_LT(DistanceToTrunk(w, mid), 8.5) << "before the facades";
      fenced += (st.footprint[1] - st.footprint[0]).norm();
    }
    EXPECT_NEAR(fenced, old.s_end - old.s_begin, 0.1 * (old.s_end - old.s_begin)) << "change " << ci;
  }
  // Demolitions: as many as curb changes here (round(3 / 1.5) = 2), each building standing up to
  // a session and gone after it, its former street front fenced from then on.
  int demolished = 0;
  for (const Building& b : w.buildings) {
    if (b.last_session < 0) continue;
    ++demolished;
    EXPECT_GE(b.last_session, 1);
    EXPECT_LE(b.last_session, 4);
    EXPECT_TRUE(b.ExistsIn(b.last_session));
    EXPECT_FALSE(b.ExistsIn(b.last_session + 1));
    int panels = 0;
    for (const SiteStructure& st : w.structures)
      if (st.building == b.id) {
        ++panels;
        EXPECT_EQ(st.first_session, b.last_session + 1);
        EXPECT_EQ(st.kind, "hoarding");
      }
    EXPECT_GE(panels, 3) << "a 10-30 m front in panels of at most 3.5 m";
  }
  EXPECT_EQ(demolished, 2);
  // Session 1 is the world as first mapped: nothing is put up or pulled down before session 2.
  for (const SiteStructure& st : w.structures) EXPECT_GE(st.first_session, 2);
  // One session: no change, no site, no demolition.
  const City one = GenerateCity(Small(3.0, 1));
  EXPECT_TRUE(one.world.changes.empty());
  EXPECT_TRUE(one.world.structures.empty());
  for (const Building& b : one.world.buildings) EXPECT_EQ(b.last_session, -1);
}

TEST(Sessions, TwoOpposedOverlappingRoutesMonthsApart) {
  const City city = GenerateCity(Small(3.0, 5));
  ASSERT_EQ(city.sessions.size(), 5u);
  std::set<std::string> conditions;
  for (const SessionPlan& s : city.sessions) {
    ASSERT_EQ(s.segments.size(), 2u);
    EXPECT_GT(s.segments[0].s_to, s.segments[0].s_from);
    EXPECT_LT(s.segments[1].s_to, s.segments[1].s_from);
    EXPECT_LT(s.segments[1].s_to, s.segments[0].s_to);  // overlap
    EXPECT_GT(s.segments[1].start, s.segments[0].start);
    conditions.insert(std::string(kWeathers[s.weather]) + kSeasons[s.season]);
  }
  EXPECT_GE(conditions.size(), 4u);
  EXPECT_NE(city.sessions[0].date.substr(5, 2), city.sessions[1].date.substr(5, 2));
}

TEST(Sessions, ExactTrajectoryFollowsTheRightLane) {
  const City city = GenerateCity(Small(1.5, 1));
  const auto truth = ExactTrajectory(city, 1);
  ASSERT_GT(truth.size(), 1000u);
  for (std::size_t i = 1; i < truth.size(); ++i) {
    const double dt = (truth[i].stamp - truth[i - 1].stamp).ToSeconds();
    if (dt > 1.0) continue;  // the gap between the two routes
    EXPECT_NEAR(dt, 0.01, 1e-9);
    EXPECT_LT((truth[i].pose.translation() - truth[i - 1].pose.translation()).norm(), 0.2);
  }
  // Away from the roundabout the vehicle is 1.75 m (+- wander) right of the trunk centreline.
  const World& w = city.world;
  int checked = 0;
  for (std::size_t i = 0; i < truth.size(); i += 500) {
    const Eigen::Vector2d p = truth[i].pose.translation().head<2>();
    if ((p - w.roundabout.center).norm() < 60) continue;
    double best = 1e9;
    for (const Eigen::Vector2d& q : w.trunk.points) best = std::min(best, (p - q).norm());
    EXPECT_NEAR(best, 1.75, 0.5);
    ++checked;
  }
  EXPECT_GT(checked, 5);
  EXPECT_TRUE(ExactTrajectory(city, 2).empty());
}

TEST(Options, RejectOutOfRangeValuesNamingTheKey) {
  CityOptions o;
  std::string error;
  EXPECT_TRUE(o.IsValid(&error));
  o.km = 0.1;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_EQ(error.rfind("km:", 0), 0u);
  o = CityOptions();
  o.noise.curb_detection_probability = 0;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_EQ(error.rfind("curb_detection_probability:", 0), 0u);
}

}  // namespace
}  // namespace mozard::sim
