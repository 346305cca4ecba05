// The failure suite of wrong locks (issue 20): a symmetric street entered with a reversed
// heading, a parallel street 8 m away, a curb a lane away from another. Each scene is tracked
// from a grid of priors around the wrong (and the right) pose with a GNSS-grade prior
// covariance: no accepted frame may be more than 0.5 m off (in the directions its constraint
// fixes). Positive controls: with a tracked
// prior (small covariance) the right pose is accepted, so the test cannot pass by rejecting all.

#include "mozard/curbstones/ambiguity.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include <Eigen/Eigenvalues>

#include "fake_map.h"
#include "mozard/core/config.h"
#include "mozard/curbstones/curb_tracker.h"
#include "mozard/core/linalg.h"
#include "synthetic_curbs.h"

namespace mozard::curbstones {
namespace {

using synthetic::FakeMap;
using synthetic::Polyline;
using synthetic::Scene;
using synthetic::kDeg;
using synthetic::MapOf;
using synthetic::Segment;

constexpr double kLane = 3.5;

Matrix6d Covariance(double sigma_xy, double sigma_yaw) {
  Vector6d s;
  s << sigma_xy, sigma_xy, 0.5, 0.03, 0.03, sigma_yaw;
  return s.cwiseAbs2().asDiagonal();
}

struct Tally {
  int frames = 0, accepted = 0, wrong = 0, ambiguous = 0;
  double worst_m = 0.0;
};

/// Tracks `s` from priors around `start` (a grid of +-0.3 m along, +-0.4 m lateral, +-2 deg)
/// and counts the accepted frames farther than 0.5 m from the truth.
Tally TrackFrom(const Scene& s, const FakeMap& map, const Pose& start, const Matrix6d& covariance,
          const std::vector<Polyline>* seen = nullptr, bool ambiguity_test = true,
          const AmbiguityOptions* ambiguity = nullptr) {
  Tally t;
  CurbTrackerOptions options;
  if (ambiguity) options.ambiguity = *ambiguity;
  options.ambiguity.enabled = ambiguity_test;
  CurbTracker tracker(options);
  for (double dx : {-0.3, 0.3}) {
    for (double dy : {-0.4, 0.0, 0.4}) {
      for (double dyaw : {-2 * kDeg, 2 * kDeg}) {
        CurbObservation o;
        o.stamp = Stamp(42 + t.frames);
        o.points_B = synthetic::Detection(s, s.T_MB, 2000, 30.0, 0.03, 7 + t.frames, seen);
        const Pose prior = start * Pose::FromXYZYaw(dx, dy, 0, dyaw);
        const plugin::FrameResult r = tracker.Track(o, prior, map, &covariance);
        ++t.frames;
        if (r.reason.rfind("ambiguous", 0) == 0) ++t.ambiguous;
        if (!r.accepted) continue;
        ++t.accepted;
        // Off in the directions the constraint fixes (along a straight curb its x is the prior's).
        const plugin::PoseConstraint& c = r.constraints.poses.at(0);
        const Eigen::Vector3d e = synthetic::PlanarError(s.T_MB, c.T_MB);
        const auto es = linalg::EigenSymmetric(Eigen::Matrix2d(c.information.topLeftCorner<2, 2>()));
        double off2 = 0.0;
        for (int i = 0; i < 2; ++i) {
          if (es.values[i] > 1e-6 * es.values[1]) {
            off2 += std::pow(es.vectors.col(i).dot(e.head<2>()), 2);
          }
        }
        const double off = std::sqrt(off2);
        t.worst_m = std::max(t.worst_m, off);
        if (off > 0.5) ++t.wrong;
      }
    }
  }
  return t;
}

void Print(const char* name, const Tally& t) {
  std::printf("[ failure  ] %-58s %2d frames: %2d accepted, %2d more than 0.5 m off (worst %.2f m), "
              "%2d ambiguous\n",
              name, t.frames, t.accepted, t.wrong, t.worst_m, t.ambiguous);
}

/// The vehicle in the right lane of a symmetric street (curbs at +-3.5 m).
Scene RightLane() {
  Scene s = synthetic::StraightRoad(kLane);
  s.T_MB = Pose::FromXYZYaw(0, -kLane / 2, 0, 0);
  return s;
}

TEST(FailureSuite, SymmetricStreetEnteredWithAReversedHeading) {
  const Scene s = RightLane();
  const FakeMap map = MapOf(s);
  // The mirror: the other lane, turned by 180 deg; the curbs fit it exactly.
  const Pose mirror = Pose::FromXYZYaw(0, kLane / 2, 0, M_PI);
  // A heading the prior does not know (the map's vertex said one way, the car drives the other).
  const Matrix6d unknown_heading = Covariance(2.5, M_PI / 2);
  Tally t = TrackFrom(s, map, mirror, unknown_heading, nullptr, /*ambiguity_test=*/false);
  Print("symmetric street, reversed prior, no ambiguity test", t);
  EXPECT_GT(t.wrong, 0);  // the lock the issue saw: the other lane, accepted
  t = TrackFrom(s, map, mirror, unknown_heading);
  Print("symmetric street, reversed prior", t);
  EXPECT_EQ(t.wrong, 0);
  EXPECT_GT(t.ambiguous, 0);
  t = TrackFrom(s, map, s.T_MB, unknown_heading);
  Print("symmetric street, right prior, heading unknown", t);
  EXPECT_EQ(t.wrong, 0);
  // Positive control: a heading known to 3 deg (from the motion) excludes the mirror.
  t = TrackFrom(s, map, s.T_MB, Covariance(2.5, 0.05));
  Print("symmetric street, right prior, heading known", t);
  EXPECT_EQ(t.wrong, 0);
  EXPECT_EQ(t.accepted, t.frames);
}

TEST(FailureSuite, AParallelStreetEightMetresAway) {
  Scene s = RightLane();
  s.name = "parallel";
  for (double y : {8.0 - kLane, 8.0 + kLane}) s.curbs.push_back(Segment({-80, y}, {80, y}));
  const FakeMap map = MapOf(s);
  const Matrix6d gnss = Covariance(2.5, 0.05);
  // A GNSS fix (multipath) on the other street.
  Tally t = TrackFrom(s, map, s.T_MB * Pose::FromXYZYaw(0, 8.0, 0, 0), gnss, nullptr, false);
  Print("parallel street 8 m away, prior on it, no ambiguity test", t);
  EXPECT_GT(t.wrong, 0);
  t = TrackFrom(s, map, s.T_MB * Pose::FromXYZYaw(0, 8.0, 0, 0), gnss);
  Print("parallel street 8 m away, prior on it", t);
  EXPECT_EQ(t.wrong, 0);
  t = TrackFrom(s, map, s.T_MB, gnss);
  Print("parallel street 8 m away, right prior", t);
  EXPECT_EQ(t.wrong, 0);
  EXPECT_GT(t.accepted, 0);
}

TEST(FailureSuite, AGnssFixTenMetresOffUnderAReportedTwoAndAHalf) {
  // The robustness sweep's wrong lock (GNSS bias 4 m per axis, 2.5 m reported): the fix puts the
  // car a street's width beside the truth, where one observed curb lies on the map's other curb
  // (a 10.5 m wide street, the car in its right lane).
  Scene s = synthetic::StraightRoad(3 * kLane / 2);
  s.T_MB = Pose::FromXYZYaw(0, -kLane / 2, 0, 0);
  const FakeMap map = MapOf(s);
  const Matrix6d gnss = Covariance(2.5, 0.05);
  const Pose off = s.T_MB * Pose::FromXYZYaw(0, 3 * kLane, 0, 0);
  // Searched only as far as the reported sigma allows (session 4's test: offsets 3.5 and 7 m,
  // the prior as reported), the half match is accepted: the lock the sweep found.
  AmbiguityOptions narrow;
  narrow.lateral_offsets_m = {3.5, 7.0};
  narrow.loose_prior_scale = 1.0;
  Tally t = TrackFrom(s, map, off, gnss, nullptr, true, &narrow);
  Print("GNSS fix 10.5 m off, searched within its reported sigma", t);
  EXPECT_GT(t.wrong, 0);
  // Searched as a loose prior: the right alignment is among the hypotheses, scores twice the
  // half match and is adopted: found, not only the wrong one refused.
  t = TrackFrom(s, map, off, gnss);
  Print("GNSS fix 10.5 m off", t);
  EXPECT_EQ(t.wrong, 0);
  EXPECT_EQ(t.accepted, t.frames);
  // Off by more than the search reaches with nothing matching at the fix: rejected, not adopted.
  t = TrackFrom(s, map, s.T_MB * Pose::FromXYZYaw(0, 20.0, 0, 0), gnss);
  Print("GNSS fix 20 m off, nothing matches there", t);
  EXPECT_EQ(t.accepted, 0);
}

TEST(FailureSuite, ACurbALaneAwayFromAnother) {
  // A second curb a lane beyond the right one (a bus lane's island); only the right curb is seen
  // (parked cars hide the left one).
  Scene s = RightLane();
  s.curbs.push_back(Segment({-80, -2 * kLane}, {80, -2 * kLane}));
  const FakeMap map = MapOf(s);
  const std::vector<Polyline> seen = {s.curbs[1]};  // y = -3.5
  const Matrix6d gnss = Covariance(2.5, 0.05);
  Tally t = TrackFrom(s, map, s.T_MB * Pose::FromXYZYaw(0, -kLane, 0, 0), gnss, &seen, false);
  Print("curb a lane away, prior a lane off, no ambiguity test", t);
  EXPECT_GT(t.wrong, 0);
  t = TrackFrom(s, map, s.T_MB * Pose::FromXYZYaw(0, -kLane, 0, 0), gnss, &seen);
  Print("curb a lane away, prior a lane off", t);
  EXPECT_EQ(t.wrong, 0);
  EXPECT_GT(t.ambiguous, 0);
  t = TrackFrom(s, map, s.T_MB, gnss, &seen);
  Print("curb a lane away, right prior (GNSS-grade)", t);
  EXPECT_EQ(t.wrong, 0);
  // Positive control: a tracked prior (0.3 m) excludes the other curb.
  t = TrackFrom(s, map, s.T_MB, Covariance(0.3, 0.02), &seen);
  Print("curb a lane away, right prior (tracked)", t);
  EXPECT_EQ(t.wrong, 0);
  EXPECT_EQ(t.accepted, t.frames);
}

TEST(Ambiguity, RivalsOnlyWhereThePriorAllowsThem) {
  AmbiguityOptions o;
  const bool unobserved[3] = {true, false, false};
  int calls = 0;
  auto same = [&](const PlanarCorrection&, PlanarCorrection* out, double* score) {
    ++calls;
    *out = PlanarCorrection{0.0, 0.0, 0.0};
    *score = 2.0;
  };
  // A tracked prior: no rival start is plausible, nothing is aligned.
  const Matrix6d tracked = Covariance(0.05, 0.01);
  AmbiguityResult r = CheckAmbiguity(o, {}, 2.0, unobserved, &tracked, 0.15, 0.0175, same);
  EXPECT_EQ(calls, 0);
  EXPECT_EQ(r.starts_skipped, 17);  // 4 offsets x 2 sides, turned and not, and turned alone
  EXPECT_FALSE(r.ambiguous);
  // No covariance: the gate floors, likewise.
  r = CheckAmbiguity(o, {}, 2.0, unobserved, nullptr, 0.15, 0.0175, same);
  EXPECT_EQ(calls, 0);
  // GNSS-grade position, known heading: the four lateral starts; they converge back.
  const Matrix6d gnss = Covariance(2.5, 0.05);
  r = CheckAmbiguity(o, {}, 2.0, unobserved, &gnss, 0.15, 0.0175, same);
  EXPECT_EQ(calls, 4);
  EXPECT_FALSE(r.ambiguous);
  // A rival a lane away scoring 90 %: ambiguous, and the reason says which start found it.
  auto rival = [](const PlanarCorrection& start, PlanarCorrection* out, double* score) {
    *out = start;
    *score = start.y > 3.0 && start.y < 4.0 ? 1.8 : 0.5;
  };
  r = CheckAmbiguity(o, {}, 2.0, unobserved, &gnss, 0.15, 0.0175, rival);
  EXPECT_TRUE(r.ambiguous);
  EXPECT_NEAR(r.best_rival_ratio, 0.9, 1e-12);
  EXPECT_NE(r.reason.find("lateral +3.5 m"), std::string::npos) << r.reason;
  // A rival along the unobserved direction (a straight curb) is the solution itself.
  auto along = [](const PlanarCorrection&, PlanarCorrection* out, double* score) {
    *out = PlanarCorrection{5.0, 0.0, 0.0};
    *score = 2.0;
  };
  EXPECT_FALSE(CheckAmbiguity(o, {}, 2.0, unobserved, &gnss, 0.15, 0.0175, along).ambiguous);
  // Turned at the same position (the centre of a symmetric street): the yaw is unresolved.
  const Matrix6d no_heading = Covariance(2.5, M_PI);
  auto turned = [](const PlanarCorrection& start, PlanarCorrection* out, double* score) {
    *out = PlanarCorrection{0.0, 0.0, start.yaw};
    *score = 2.0;
  };
  r = CheckAmbiguity(o, {}, 2.0, unobserved, &no_heading, 0.15, 0.0175, turned);
  EXPECT_FALSE(r.ambiguous);
  EXPECT_TRUE(r.yaw_unresolved);
}

TEST(Ambiguity, AClearlyBetterRivalIsAdoptedAndANearTieIsAmbiguous) {
  AmbiguityOptions o;
  const bool unobserved[3] = {true, false, false};
  const Matrix6d loose = Covariance(6.0, 0.05);
  // The start 10.5 m to the right finds an alignment scoring twice the prior's: adopted.
  auto better = [](const PlanarCorrection& start, PlanarCorrection* out, double* score) {
    *out = start;
    *score = start.y < -10.0 && start.y > -11.0 ? 2.0 : 0.4;
  };
  AmbiguityResult r = CheckAmbiguity(o, {}, 1.0, unobserved, &loose, 0.15, 0.0175, better);
  EXPECT_FALSE(r.ambiguous) << r.reason;
  EXPECT_TRUE(r.better_rival);
  EXPECT_NEAR(r.rival.y, -10.5, 1e-12);
  EXPECT_NEAR(r.rival_score, 2.0, 1e-12);
  EXPECT_NEAR(r.best_rival_ratio, 0.5, 1e-12);  // the runner-up (the prior's) over the winner
  EXPECT_NE(r.reason.find("adopted the alignment from lateral -10.5 m"), std::string::npos)
      << r.reason;
  // The solution from the prior failed (score 0): the rival still wins.
  r = CheckAmbiguity(o, {}, 0.0, unobserved, &loose, 0.15, 0.0175, better);
  EXPECT_TRUE(r.better_rival);
  // Two rivals, 7 m apart, both beating the prior but within 80 % of each other: ambiguous.
  auto tie = [](const PlanarCorrection& start, PlanarCorrection* out, double* score) {
    *out = start;
    *score = std::abs(start.y + 10.5) < 0.1 ? 2.0 : std::abs(start.y + 3.5) < 0.1 ? 1.7 : 0.4;
  };
  r = CheckAmbiguity(o, {}, 1.0, unobserved, &loose, 0.15, 0.0175, tie);
  EXPECT_TRUE(r.ambiguous);
  EXPECT_FALSE(r.better_rival);
  EXPECT_NEAR(r.rival.y, -10.5, 1e-12);
  // Nothing converges anywhere (every score 0): nothing to adopt, nothing ambiguous.
  auto none = [](const PlanarCorrection& start, PlanarCorrection* out, double* score) {
    *out = start;
    *score = 0.0;
  };
  r = CheckAmbiguity(o, {}, 0.0, unobserved, &loose, 0.15, 0.0175, none);
  EXPECT_FALSE(r.ambiguous);
  EXPECT_FALSE(r.better_rival);
}

TEST(Ambiguity, ALoosePriorIsSearchedWider) {
  AmbiguityOptions o;
  const Matrix6d tracked = Covariance(0.3, 0.02), gnss = Covariance(2.5, 0.05);
  EXPECT_FALSE(IsLoosePrior(o, tracked));
  EXPECT_TRUE(IsLoosePrior(o, gnss));
  EXPECT_EQ(SearchCovariance(o, tracked), tracked);
  EXPECT_NEAR(SearchCovariance(o, gnss)(0, 0), 2.5 * 2.5 * 2.5 * 2.5, 1e-9);
  EXPECT_NEAR(SearchCovariance(o, gnss)(5, 5), 0.05 * 0.05 * 2.5 * 2.5, 1e-12);
  // A GNSS fix reporting 2.5 m: the 10.5 m and 14 m starts are tried only when scaled.
  int calls = 0;
  auto count = [&](const PlanarCorrection&, PlanarCorrection* out, double* score) {
    ++calls;
    *out = PlanarCorrection{};
    *score = 2.0;
  };
  const bool unobserved[3] = {true, false, false};
  CheckAmbiguity(o, {}, 2.0, unobserved, &gnss, 0.15, 0.0175, count);
  EXPECT_EQ(calls, 4);
  calls = 0;
  const Matrix6d wide = SearchCovariance(o, gnss);
  CheckAmbiguity(o, {}, 2.0, unobserved, &wide, 0.15, 0.0175, count);
  EXPECT_EQ(calls, 8);
  // Off: the prior as it is.
  o.enabled = false;
  EXPECT_EQ(SearchCovariance(o, gnss), gnss);
}

TEST(AmbiguityOptions, ReadAndRefuseBadValues) {
  config::Section root;
  std::string error;
  ASSERT_TRUE(config::Section::LoadString(
      "ambiguity: {lateral_offsets: [3.0], score_ratio: 0.9, reversed: false}\n", "t.yaml", &root,
      &error));
  config::Section s = root.Child("ambiguity");
  AmbiguityOptions o;
  ReadOptions(s, &o);
  ASSERT_TRUE(root.Finish(&error)) << error;
  EXPECT_EQ(o.lateral_offsets_m, std::vector<double>{3.0});
  EXPECT_DOUBLE_EQ(o.score_ratio, 0.9);
  EXPECT_FALSE(o.reversed);
  ASSERT_TRUE(config::Section::LoadString("ambiguity: {score_ratio: 1.5, wat: 1}\n", "t.yaml",
                                          &root, &error));
  s = root.Child("ambiguity");
  ReadOptions(s, &o);
  EXPECT_FALSE(root.Finish(&error));
  EXPECT_NE(error.find("score_ratio"), std::string::npos) << error;
  EXPECT_NE(error.find("wat"), std::string::npos) << error;
  ASSERT_TRUE(config::Section::LoadString(
      "ambiguity: {loose_prior_sigma: 2.0, loose_prior_scale: 3.0}\n", "t.yaml", &root, &error));
  s = root.Child("ambiguity");
  o = AmbiguityOptions();
  ReadOptions(s, &o);
  ASSERT_TRUE(root.Finish(&error)) << error;
  EXPECT_DOUBLE_EQ(o.loose_prior_sigma_m, 2.0);
  EXPECT_DOUBLE_EQ(o.loose_prior_scale, 3.0);
  ASSERT_TRUE(config::Section::LoadString("ambiguity:\n  loose_prior_scale: 0.5\n", "t.yaml",
                                          &root, &error));
  s = root.Child("ambiguity");
  ReadOptions(s, &o);
  EXPECT_FALSE(root.Finish(&error));
  EXPECT_NE(error.find("loose_prior_scale"), std::string::npos) << error;
  EXPECT_NE(error.find("t.yaml"), std::string::npos) << error;
}

}  // namespace
}  // namespace mozard::curbstones
