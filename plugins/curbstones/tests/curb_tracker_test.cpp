// Curb map-tracking on synthetic scenes: known offsets are recovered (straight road, bend,
// intersection, roundabout), along-road on a straight road is reported degenerate and gets no
// information, and the failure suite is rejected by the sanity check with a clear reason.

#include "mozard/curbstones/curb_tracker.h"

#include <gtest/gtest.h>

#include <cstdio>

#include "fake_map.h"
#include "mozard/core/config.h"
#include "mozard/testing/wall.h"
#include "synthetic_curbs.h"

namespace mozard::curbstones {
namespace {

using synthetic::FakeMap;
using synthetic::Scene;
using synthetic::kDeg;
using synthetic::MapOf;
using synthetic::Report;


CurbObservation Observe(const Scene& s, int count = 2000, std::uint32_t seed = 11,
                        const std::vector<synthetic::Polyline>* curbs = nullptr) {
  CurbObservation o;
  o.stamp = Stamp(42);
  o.points_B = synthetic::Detection(s, s.T_MB, count, 30.0, 0.03, seed, curbs);
  return o;
}

struct Offset {
  double x, y, yaw;
};

plugin::FrameResult TrackWithOffset(const Scene& s, const FakeMap& map, Offset off,
                                    CurbTrackerOptions options = {},
                                    const CurbObservation* obs = nullptr) {
  CurbTracker tracker(options);
  const CurbObservation o = obs ? *obs : Observe(s);
  return tracker.Track(o, synthetic::OffsetPrior(s.T_MB, off.x, off.y, off.yaw), map);
}

/// One line of alignment error for the table in docs/evaluation.md.
void PrintAlignment(const std::string& scene, Offset off, const Eigen::Vector3d& e,
                    const plugin::FrameResult& r) {
  std::printf("[ align    ] %-12s offset x %5.2f y %5.2f yaw %5.2f deg -> error x %7.4f y %7.4f "
              "yaw %7.4f deg, score %.2f, %s\n",
              scene.c_str(), off.x, off.y, off.yaw / kDeg, e.x(), e.y(), e.z() / kDeg,
              r.stats.at("score"), r.reason.c_str());
}

/// One line for the evaluation table in docs/evaluation.md.
void PrintVerdict(const char* name, const plugin::FrameResult& r) {
  const auto get = [&](const char* k) { return r.stats.count(k) ? r.stats.at(k) : -1.0; };
  std::printf("[ verdict  ] %-28s accepted=%d score=%.3f input=%.0f map=%.0f inliers=%.2f | %s\n",
              name, r.accepted ? 1 : 0, get("score"), get("input_points"), get("map_points"),
              get("inlier_ratio"), r.reason.c_str());
}

Eigen::Vector3d ErrorOf(const Scene& s, const plugin::FrameResult& r) {
  return synthetic::PlanarError(s.T_MB, r.constraints.poses.at(0).T_MB);
}

TEST(CurbTracker, StraightRoadRecoversLateralAndYawAndReportsAlongRoadDegenerate) {
  const Scene s = synthetic::StraightRoad();
  const FakeMap map = MapOf(s);
  const plugin::FrameResult r = TrackWithOffset(s, map, {0.0, 0.5, 3 * kDeg});
  ASSERT_TRUE(r.accepted) << Report(r);
  const Eigen::Vector3d e = ErrorOf(s, r);
  PrintAlignment(s.name, {0.0, 0.5, 3 * kDeg}, e, r);
  EXPECT_LT(std::abs(e.y()), 0.03) << Report(r);
  EXPECT_LT(std::abs(e.z()), 0.2 * kDeg) << Report(r);
  EXPECT_NE(r.reason.find("degenerate along body x"), std::string::npos) << Report(r);
  EXPECT_EQ(r.stats.at("degenerate_directions"), 1.0);
  EXPECT_LT(r.stats.at("weakest_eigen"), 1e-3);
  EXPECT_EQ(r.stats.at("sigma_x_m"), -1.0) << "no information claimed along the road";
  const Matrix6d& I = r.constraints.poses[0].information;
  EXPECT_LT(I(0, 0), 1e-6 * I(1, 1)) << I;
  EXPECT_GT(I(1, 1), 0.0);
  EXPECT_GT(I(5, 5), 0.0);
  // z, roll, pitch: from the height alignment, block-diagonal to the planar part.
  for (int i : {2, 3, 4}) EXPECT_GT(I(i, i), 0.0) << I;
  for (int i : {2, 3, 4}) {
    for (int k : {0, 1, 5}) EXPECT_EQ(I(i, k), 0.0) << I;
  }
  EXPECT_GT(r.stats.at("height_pairs"), 100.0);
  EXPECT_LT(std::abs(r.stats.at("height_dz_m")), 0.05) << "the prior's height was right";
  for (const char* key : {"input_points", "map_points", "score", "iterations", "inlier_ratio",
                          "weakest_eigen", "kept_points", "reference_vertex"}) {
    EXPECT_TRUE(r.stats.count(key)) << key;
  }
  EXPECT_GT(r.stats.at("inlier_ratio"), 0.8);
}

TEST(CurbTracker, AlongRoadOffsetOnAStraightRoadIsNotClaimed) {
  // A 1 m along-road error on a straight road cannot be seen: the constraint may keep it, but
  // must not claim information along x.
  const Scene s = synthetic::StraightRoad();
  const FakeMap map = MapOf(s);
  const plugin::FrameResult r = TrackWithOffset(s, map, {1.0, 0.3, 0.0});
  ASSERT_TRUE(r.accepted) << Report(r);
  PrintAlignment(s.name, {1.0, 0.3, 0.0}, ErrorOf(s, r), r);
  EXPECT_LT(std::abs(ErrorOf(s, r).y()), 0.03);
  const Matrix6d& I = r.constraints.poses[0].information;
  EXPECT_LT(I(0, 0), 1e-6 * I(1, 1));
}

TEST(CurbTracker, RecoversAllOffsetsOnBendIntersectionAndRoundabout) {
  for (const Scene& s : {synthetic::Curve(), synthetic::Intersection(), synthetic::Roundabout()}) {
    const FakeMap map = MapOf(s);
    for (Offset off : {Offset{0.0, 0.5, 0.0}, Offset{0.0, 0.0, 3 * kDeg}, Offset{0.8, 0.0, 0.0},
                       Offset{-0.6, 0.4, -2 * kDeg}}) {
      const plugin::FrameResult r = TrackWithOffset(s, map, off);
      ASSERT_TRUE(r.accepted) << s.name << ": " << Report(r);
      const Eigen::Vector3d e = ErrorOf(s, r);
      PrintAlignment(s.name, off, e, r);
      EXPECT_LT(std::abs(e.x()), 0.05) << s.name << ": " << Report(r);
      EXPECT_LT(std::abs(e.y()), 0.03) << s.name << ": " << Report(r);
      EXPECT_LT(std::abs(e.z()), 0.2 * kDeg) << s.name << ": " << Report(r);
      EXPECT_EQ(r.stats.at("degenerate_directions"), 0.0) << s.name << ": " << Report(r);
      EXPECT_GT(r.constraints.poses[0].information(0, 0), 0.0);
    }
  }
}

TEST(CurbTracker, RawFallbackPointsAloneAreAMapCloud) {
  const Scene s = synthetic::Intersection();
  const FakeMap map = MapOf(s, /*raw=*/true);
  const plugin::FrameResult r = TrackWithOffset(s, map, {0.5, -0.4, 2 * kDeg});
  ASSERT_TRUE(r.accepted) << Report(r);
  EXPECT_LT(ErrorOf(s, r).head<2>().norm(), 0.05) << Report(r);
}

TEST(CurbTracker, PclImplementationIsSelectable) {
  const Scene s = synthetic::Intersection();
  const FakeMap map = MapOf(s);
  CurbTrackerOptions o;
  o.implementation = NdtImplementation::kPcl;
  const plugin::FrameResult r = TrackWithOffset(s, map, {0.3, 0.4, 2 * kDeg}, o);
  ASSERT_TRUE(r.accepted) << Report(r);
  EXPECT_TRUE(r.stats.count("pcl_probability"));
  EXPECT_LT(ErrorOf(s, r).head<2>().norm(), 0.08) << Report(r);
}

TEST(CurbTracker, ReusesTheMapOfTheSameReference) {
  const Scene s = synthetic::Intersection();
  const FakeMap map = MapOf(s);
  CurbTracker tracker;
  const CurbObservation o = Observe(s);
  const Pose prior = synthetic::OffsetPrior(s.T_MB, 0.1, 0.1, 0.0);
  EXPECT_EQ(tracker.Track(o, prior, map).stats.at("cache_hit"), 0.0);
  EXPECT_EQ(tracker.Track(o, prior, map).stats.at("cache_hit"), 1.0);
  EXPECT_EQ(tracker.cache_hits(), 1);
  EXPECT_EQ(tracker.cache_misses(), 1);
}

// ---- failure suite ------------------------------------------------------------------------------

TEST(CurbTrackerFailure, TooLittleCurbObserved) {
  // Parked cars hide everything but a 6 m piece of the left curb: however many points the
  // sensor puts on it, 6 m of curb is below min_input_curb_m.
  const Scene s = synthetic::StraightRoad();
  const FakeMap map = MapOf(s);
  const std::vector<synthetic::Polyline> stub = {synthetic::Segment({2, 3.5}, {8, 3.5})};
  for (int count : {60, 2000}) {
    const CurbObservation few = Observe(s, count, 3, &stub);
    const plugin::FrameResult r = TrackWithOffset(s, map, {0, 0.2, 0}, {}, &few);
    PrintVerdict("too little curb observed", r);
    EXPECT_FALSE(r.accepted);
    EXPECT_TRUE(r.constraints.empty());
    EXPECT_NE(r.reason.find("too little curb observed"), std::string::npos) << Report(r);
    EXPECT_LT(r.stats.at("input_curb_m"), 10.0) << Report(r);
  }
  // 60 points spread over both curbs (a sparse sensor) are 60 m of curb: enough.
  const CurbObservation sparse = Observe(s, 60, 3);
  const plugin::FrameResult r = TrackWithOffset(s, map, {0, 0.2, 0}, {}, &sparse);
  EXPECT_TRUE(r.accepted) << Report(r);
  EXPECT_GT(r.stats.at("input_curb_m"), 40.0) << Report(r);
}

TEST(CurbTrackerFailure, TooLittleCurbInTheMap) {
  Scene s = synthetic::StraightRoad();
  FakeMap map;
  map.AddVertices(s.T_MB);
  Scene stub = s;
  stub.curbs = {synthetic::Segment({-2, 3.5}, {10, 3.5})};  // 12 m of mapped curb
  map.AddSplines(stub);
  const plugin::FrameResult r = TrackWithOffset(s, map, {0, 0.2, 0});
  PrintVerdict("too little curb in the map", r);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(r.reason.find("too little curb in the map cloud"), std::string::npos) << Report(r);
  EXPECT_NEAR(r.stats.at("map_curb_m"), 12.0, 2.0) << Report(r);
}

TEST(CurbTrackerFailure, CurbsHiddenByParkedCars) {
  // Both sides lined with parked cars (4.5 m long, 1 m gaps, 1.8 m wide): the detector reports
  // the cars' lower edges 1.8 m into the road and curb fragments only in the gaps.
  const Scene s = synthetic::StraightRoad();
  const FakeMap map = MapOf(s);
  std::vector<synthetic::Polyline> seen;
  for (int side : {-1, 1}) {
    for (double x = -40; x < 40; x += 5.5) {
      seen.push_back(synthetic::Segment({x, side * (3.5 - 1.8)}, {x + 4.5, side * (3.5 - 1.8)}));
      seen.push_back(synthetic::Segment({x + 4.5, side * 3.5}, {x + 5.5, side * 3.5}));
    }
  }
  const CurbObservation o = Observe(s, 2000, 5, &seen);
  const plugin::FrameResult r = TrackWithOffset(s, map, {0.0, 0.3, 1 * kDeg}, {}, &o);
  PrintVerdict("parked cars", r);
  EXPECT_FALSE(r.accepted) << Report(r);
  EXPECT_NE(r.reason.find("below P_min"), std::string::npos) << Report(r);
}

TEST(CurbTrackerFailure, ConstructionSiteMovedTheCurb) {
  // The right curb was moved 2.5 m outwards; the left one replaced by a temporary, jagged
  // kerb 1 m further out. The map still has the old curbs.
  const Scene s = synthetic::StraightRoad();
  const FakeMap map = MapOf(s);
  std::vector<synthetic::Polyline> now;
  now.push_back(synthetic::Segment({-40, -6.0}, {40, -6.0}));
  synthetic::Polyline jagged;
  for (double x = -40; x <= 40; x += 1.0) jagged.emplace_back(x, 4.5 + ((int(x) % 2) ? 0.6 : -0.6));
  now.push_back(jagged);
  const CurbObservation o = Observe(s, 2000, 6, &now);
  const plugin::FrameResult r = TrackWithOffset(s, map, {0.0, 0.0, 0.0}, {}, &o);
  PrintVerdict("construction site", r);
  EXPECT_FALSE(r.accepted) << Report(r);
  EXPECT_NE(r.reason.find("below P_min"), std::string::npos) << Report(r);
  // The partial-map rule does not rescue it: what covers the map scores too low.
  EXPECT_LT(r.stats.at("score_overlap"), 1.6) << Report(r);
}

TEST(CurbTracker, ScoresThePointsOverMappedCurbsWhenTheMapCoversPartOfTheView) {
  // The mapping session saw the curbs only up to 5 m ahead of this pose (trees, the end of its
  // drive); now the vehicle sees 30 m on both sides. The alignment is right, but half of the
  // input has no map curb under it: Magnusson's mean over all points drops below P_min, the
  // mean over the covered points does not.
  const Scene s = synthetic::StraightRoad();
  Scene mapped = s;
  const double x_end = s.T_MB.translation().x() + 5.0;
  for (auto& curb : mapped.curbs) {
    synthetic::Polyline kept;
    for (const auto& p : curb) {
      if (p.x() < x_end) kept.push_back(p);
    }
    curb = kept;
  }
  const FakeMap map = MapOf(mapped);
  const plugin::FrameResult r = TrackWithOffset(s, map, {0.0, 0.2, 1 * kDeg});
  PrintVerdict("map covers part of the view", r);
  ASSERT_TRUE(r.accepted) << Report(r);
  EXPECT_GT(r.stats.at("overlap"), 0.4) << Report(r);
  EXPECT_LT(r.stats.at("overlap"), 0.8) << Report(r);
  EXPECT_GT(r.stats.at("score_overlap"), r.stats.at("score_all_points")) << Report(r);
  const Eigen::Vector3d e = ErrorOf(s, r);
  EXPECT_LT(std::abs(e.y()), 0.03) << Report(r);
  // With P_min above its all-points score, the partial-map rule accepts it and says so...
  CurbTrackerOptions high;
  high.sanity.min_score = r.stats.at("score") + 0.01;
  const plugin::FrameResult h = TrackWithOffset(s, map, {0.0, 0.2, 1 * kDeg}, high);
  ASSERT_TRUE(h.accepted) << Report(h);
  EXPECT_NE(h.reason.find("partial map: score"), std::string::npos) << h.reason;
  // ...and requiring more overlap than there is rejects it.
  CurbTrackerOptions strict;
  strict.sanity.min_overlap = 0.9;
  strict.sanity.min_score = r.stats.at("score") + 0.01;
  const plugin::FrameResult q = TrackWithOffset(s, map, {0.0, 0.2, 1 * kDeg}, strict);
  EXPECT_FALSE(q.accepted);
  EXPECT_NE(q.reason.find("a partial map needs 90 %"), std::string::npos) << q.reason;
}

TEST(CurbTrackerFailure, WrongStreetPrior) {
  // The vehicle drives a wide street with a side road (curbs at +-6 m) 40 m north of a narrow
  // street (+-3.5 m); the prior puts it on the narrow one.
  const Scene narrow = synthetic::StraightRoad(3.5);
  Scene wide = synthetic::StraightRoad(6.0);
  wide.curbs.clear();
  wide.curbs.push_back(synthetic::Segment({-80, 46}, {80, 46}));
  wide.curbs.push_back(synthetic::Segment({-80, 34}, {-4, 34}));
  wide.curbs.push_back(synthetic::Segment({4, 34}, {80, 34}));
  wide.curbs.push_back(synthetic::Segment({-4, 34}, {-4, 10}));
  wide.curbs.push_back(synthetic::Segment({4, 34}, {4, 10}));
  wide.T_MB = Pose::FromXYZYaw(0, 40, 0, 0);
  FakeMap map;
  map.AddVertices(narrow.T_MB);
  map.AddVertices(wide.T_MB);
  Scene both = narrow;
  both.curbs.insert(both.curbs.end(), wide.curbs.begin(), wide.curbs.end());
  map.AddSplines(both);
  const CurbObservation o = Observe(wide, 2000, 8);
  CurbTracker tracker;
  const plugin::FrameResult r = tracker.Track(o, Pose::FromXYZYaw(0.0, 0.3, 0, 0.01), map);
  PrintVerdict("wrong-street prior", r);
  EXPECT_FALSE(r.accepted) << Report(r);
  EXPECT_TRUE(r.constraints.empty());
  // ... and the same frame with the right prior is accepted.
  const plugin::FrameResult ok = tracker.Track(o, Pose::FromXYZYaw(0.0, 40.3, 0, 0.01), map);
  PrintVerdict("same frame, right prior", ok);
  EXPECT_TRUE(ok.accepted) << Report(ok);
}

TEST(CurbTrackerFailure, NoReferenceNearThePriorOrAgainstTheYawLimit) {
  const Scene s = synthetic::StraightRoad();
  const FakeMap map = MapOf(s);
  CurbTracker tracker;
  const CurbObservation o = Observe(s);
  plugin::FrameResult r = tracker.Track(o, Pose::FromXYZYaw(0, 200, 0, 0), map);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(r.reason.find("no map vertex within r_lookup"), std::string::npos) << Report(r);
  r = tracker.Track(o, Pose::FromXYZYaw(0, 0, 0, 90 * kDeg), map);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(r.reason.find("yaw limit"), std::string::npos) << Report(r);
}

TEST(ReferenceRetrieval, EitherDirectionAcceptsTheStreetDrivenTheOtherWay) {
  const Scene s = synthetic::StraightRoad();
  const FakeMap map = MapOf(s);
  const Pose reverse = s.T_MB * Pose::FromXYZYaw(0.3, 0.0, 0.0, M_PI - 5 * kDeg);
  const Pose crossing = s.T_MB * Pose::FromXYZYaw(0.3, 0.0, 0.0, 90 * kDeg);
  ReferenceRetrievalOptions o;
  EXPECT_TRUE(o.either_direction);  // the default: curbs are geometry
  o.either_direction = false;
  const Reference paper = ReferenceRetrieval(o).Find(reverse, map);
  EXPECT_FALSE(paper.found);  // the paper's limit: 175 deg off
  EXPECT_GT(paper.rejected_by_yaw, 0);
  o.either_direction = true;
  const Reference both = ReferenceRetrieval(o).Find(reverse, map);
  ASSERT_TRUE(both.found) << both.reason;
  EXPECT_NEAR(both.yaw_difference_rad, 5 * kDeg, 1e-6);
  // A crossing street stays out either way.
  EXPECT_FALSE(ReferenceRetrieval(o).Find(crossing, map).found);
}

// A parked truck between the reference vertex's sensor and the left curb: Visible answers like
// an occupancy layer would (hidden when the segment to the point, less the 0.6 m clearance at its
// end, crosses the truck's box).
struct WalledCurbMap : FakeMap {
  explicit WalledCurbMap(const FakeMap& m) : FakeMap(m) {}
  bool wall = true;
  mozard::testing::Wall box{Eigen::Vector3d{4.0, 1.8, 0.0}, Eigen::Vector3d{14.0, 2.8, 3.0}};
  bool Hidden(const Eigen::Vector3d& from, const Eigen::Vector3d& to) const { return box.Hides(from, to); }
  void Visible(const Eigen::Vector3d& sensor_M, const std::vector<Eigen::Vector3d>& points_M,
               std::vector<std::uint8_t>* visible) const override {
    visible->assign(points_M.size(), 1);
    for (std::size_t i = 0; i < points_M.size(); ++i)
      if (wall && Hidden(sensor_M, points_M[i])) (*visible)[i] = 0;
  }
};

TEST(ReferenceRetrieval, ATruckBetweenTheSensorAndTheCurbDropsItsSamplesFromTheMapCloud) {
  const Scene s = synthetic::StraightRoad();
  WalledCurbMap map(MapOf(s));
  ReferenceRetrievalOptions o;
  EXPECT_FALSE(o.drop_hidden);  // the default
  const ReferenceRetrieval plain(o);
  o.drop_hidden = true;
  const ReferenceRetrieval hiding(o);
  const Reference ref = hiding.Find(s.T_MB, map);
  ASSERT_TRUE(ref.found) << ref.reason;
  const ReferenceCloud all = plain.Cloud(ref, map);
  const ReferenceCloud seen = hiding.Cloud(ref, map);
  const Eigen::Vector3d sensor = ref.vertex.T_MB * Eigen::Vector3d(0, 0, o.sensor_height_m);
  int behind = 0;
  for (const Eigen::Vector3f& p : all.points_M) behind += map.Hidden(sensor, p.cast<double>()) ? 1 : 0;
  EXPECT_GT(behind, 10);
  EXPECT_EQ(seen.hidden_points, behind);
  EXPECT_EQ(seen.points_M.size() + static_cast<std::size_t>(behind), all.points_M.size());
  for (const Eigen::Vector3f& p : seen.points_M) EXPECT_FALSE(map.Hidden(sensor, p.cast<double>()));
  // Without the truck nothing is left out.
  map.wall = false;
  const ReferenceCloud open = hiding.Cloud(ref, map);
  EXPECT_EQ(open.hidden_points, 0);
  EXPECT_EQ(open.points_M.size(), all.points_M.size());
}

// ---- information ---------------------------------------------------------------------------------

TEST(PlanarInformation, ZeroesWeakDirectionsAndRotatesIntoTheBodyFrame) {
  Eigen::Matrix3d info = Eigen::Vector3d(0.1, 400.0, 2000.0).asDiagonal();
  ConstraintInformation ci = PlanarInformationToConstraint(info, {}, 0.002, 10.0);
  EXPECT_TRUE(ci.unobserved[0]);
  EXPECT_FALSE(ci.unobserved[1]);
  EXPECT_EQ(ci.degenerate_directions, 1);
  EXPECT_EQ(ci.weakest_direction, "body x");
  EXPECT_DOUBLE_EQ(ci.information(0, 0), 0.0);
  EXPECT_NEAR(ci.information(1, 1), 400.0, 1e-9);
  EXPECT_NEAR(ci.information(5, 5), 2000.0, 1e-9);
  // With A's yaw of 90 deg, A's y axis is T_est's -x: lateral information of A lands on body x.
  info = Eigen::Vector3d(1e-4, 400.0, 2000.0).asDiagonal();
  ci = PlanarInformationToConstraint(info, {0, 0, M_PI / 2}, 0.002, 10.0);
  EXPECT_NEAR(ci.information(0, 0), 400.0, 1e-6);
  EXPECT_NEAR(ci.information(1, 1), 0.0, 1e-6);
  EXPECT_EQ(ci.weakest_direction, "body y");
}

TEST(CurbTrackerOptions, ReadsTheTrackingBlock) {
  config::Section root;
  std::string error;
  ASSERT_TRUE(config::Section::LoadString(
      "tracking:\n  outlier_ratio: 0.2\n  ndt:\n    implementation: pcl\n    resolution: 1.5\n"
      "  retrieval:\n    r_lookup: 20\n  sanity:\n    min_score: 0.9\n",
      "c.yaml", &root, &error));
  CurbTrackerOptions o;
  config::Section t = root.Child("tracking");
  ReadOptions(t, &o);
  ASSERT_TRUE(root.Finish(&error)) << error;
  EXPECT_EQ(o.implementation, NdtImplementation::kPcl);
  EXPECT_DOUBLE_EQ(o.outlier_ratio, 0.2);
  EXPECT_DOUBLE_EQ(o.ndt.resolution_m, 1.5);
  EXPECT_DOUBLE_EQ(o.retrieval.r_lookup_m, 20.0);
  EXPECT_DOUBLE_EQ(o.sanity.min_score, 0.9);

  ASSERT_TRUE(config::Section::LoadString("tracking:\n  ndt:\n    implementation: fast\n", "c.yaml",
                                          &root, &error));
  config::Section t2 = root.Child("tracking");
  ReadOptions(t2, &o);
  EXPECT_FALSE(root.Finish(&error));
  EXPECT_NE(error.find("c.yaml:3:"), std::string::npos) << error;
  EXPECT_NE(error.find("'ours' or 'pcl'"), std::string::npos) << error;

  // The shipped config file reads cleanly.
  ASSERT_TRUE(config::Section::LoadFile(std::string(MOZARD_SOURCE_DIR) + "/config/curbstones.yaml",
                                        &root, &error))
      << error;
  CurbTrackerOptions shipped;
  config::Section t3 = root.Child("tracking");
  ReadOptions(t3, &shipped);
  for (const std::string& key : root.Keys()) {
    if (key != "tracking") root.Skip(key);  // other blocks belong to map building / detection
  }
  ASSERT_TRUE(root.Finish(&error)) << error;
  EXPECT_TRUE(t3.Has("ndt"));
}

}  // namespace
}  // namespace mozard::curbstones
