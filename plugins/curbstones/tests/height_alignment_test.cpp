// Height alignment: z, roll and pitch of the curb constraint from curb-top heights.
#include "mozard/curbstones/height_alignment.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

namespace mozard::curbstones {
namespace {

// Two curbs 7 m apart along x on a road that climbs 3 % (pitch) and leans 1 % (roll), tops at
// ground + 0.12 m. Points every 0.1 m in the map (M).
double Ground(double x, double y) { return 2.0 + 0.03 * x + 0.01 * y; }

std::vector<Eigen::Vector3f> MapCurbs(bool both_sides, double x0 = -30, double x1 = 30) {
  std::vector<Eigen::Vector3f> pts;
  for (double x = x0; x <= x1; x += 0.1) {
    for (double y : {-3.5, 3.5}) {
      if (!both_sides && y > 0) continue;
      pts.emplace_back(float(x), float(y), float(Ground(x, y) + 0.12));
    }
  }
  return pts;
}

// The vehicle's curb detections in its body frame, from the true pose T_MB.
std::vector<Eigen::Vector3f> Detections(const Pose& T_MB, bool both_sides, double noise,
                                        std::uint32_t seed = 7) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n(0.0, noise);
  std::vector<Eigen::Vector3f> pts;
  const Pose T_BM = T_MB.inverse();
  for (double x = -20; x <= 20; x += 0.25) {
    for (double y : {-3.5, 3.5}) {
      if (!both_sides && y > 0) continue;
      const Eigen::Vector3d p_M(T_MB.translation().x() + x, y, Ground(T_MB.translation().x() + x, y) + 0.12 + n(rng));
      pts.push_back((T_BM * p_M).cast<float>());
    }
  }
  return pts;
}

Pose TruePose() {
  const double x = 3.0, y = 0.0;
  return Pose::FromXYZRPY(x, y, Ground(x, y) + 0.5, std::atan(0.01), -std::atan(0.03), 0.0);
}

TEST(HeightAlignment, RecoversHeightRollAndPitchFromBothCurbs) {
  const HeightField field(MapCurbs(true), 0.5);
  const Pose truth = TruePose();
  const auto points = Detections(truth, true, 0.01);
  // The prior is 0.8 m too high, 1.5 deg off in roll and 1 deg in pitch.
  const Pose prior = truth.Boxplus((Vector6d() << 0, 0, 0.8, 0.026, -0.017, 0).finished());
  HeightAlignmentOptions o;
  const HeightAlignment h = AlignHeights(field, points, prior, o);
  ASSERT_TRUE(h.observed) << h.reason;
  EXPECT_EQ(h.degenerate_directions, 0);
  const Pose corrected = prior.Boxplus(h.Perturbation());
  const Vector6d err = corrected.Boxminus(truth);
  EXPECT_NEAR(err[2], 0.0, 0.03) << "z";
  EXPECT_NEAR(err[3], 0.0, 0.003) << "roll";
  EXPECT_NEAR(err[4], 0.0, 0.003) << "pitch";
  // Information on the three height directions, none elsewhere.
  EXPECT_GT(h.information(0, 0), 0.0);
  EXPECT_GT(h.information(1, 1), 0.0);
  EXPECT_GT(h.information(2, 2), 0.0);
  EXPECT_LT(h.rms_m, 0.03);
}

TEST(HeightAlignment, OneStraightCurbLeavesRollUnobserved) {
  const HeightField field(MapCurbs(false), 0.5);
  const Pose truth = TruePose();
  const auto points = Detections(truth, false, 0.01);
  const Pose prior = truth.Boxplus((Vector6d() << 0, 0, 0.3, 0.0, 0.01, 0).finished());
  const HeightAlignment h = AlignHeights(field, points, prior, HeightAlignmentOptions());
  ASSERT_TRUE(h.observed) << h.reason;
  EXPECT_EQ(h.degenerate_directions, 1);
  // Roll is mixed with z along a line at y = -3.5: the unobserved direction has no information,
  // so the information matrix is singular...
  EXPECT_LT(std::abs(h.information.determinant()),
            1e-9 * h.information.norm() * h.information.norm() * h.information.norm());
  // ...and pitch is still recovered.
  const Vector6d err = prior.Boxplus(h.Perturbation()).Boxminus(truth);
  EXPECT_NEAR(err[4], 0.0, 0.003) << "pitch";
}

TEST(HeightAlignment, OutliersOnParkedCarsAreIgnored) {
  const HeightField field(MapCurbs(true), 0.5);
  const Pose truth = TruePose();
  auto points = Detections(truth, true, 0.01);
  // 20 % of the detections are 0.6 m higher (the roof edge of parked cars over the curb).
  for (std::size_t i = 0; i < points.size(); i += 5) points[i].z() += 0.6f;
  const Pose prior = truth.Boxplus((Vector6d() << 0, 0, -0.4, 0, 0, 0).finished());
  const HeightAlignment h = AlignHeights(field, points, prior, HeightAlignmentOptions());
  ASSERT_TRUE(h.observed) << h.reason;
  EXPECT_LT(h.inliers, h.pairs);
  const Vector6d err = prior.Boxplus(h.Perturbation()).Boxminus(truth);
  EXPECT_NEAR(err[2], 0.0, 0.03);
}

TEST(HeightAlignment, SaysWhyWhenNothingIsObserved) {
  const Pose truth = TruePose();
  const auto points = Detections(truth, true, 0.01);
  HeightAlignmentOptions o;
  EXPECT_FALSE(AlignHeights(HeightField(), points, truth, o).observed);
  // Map curbs elsewhere: no input point has a map cell.
  const HeightField far(MapCurbs(true, 500, 560), 0.5);
  const HeightAlignment h = AlignHeights(far, points, truth, o);
  EXPECT_FALSE(h.observed);
  EXPECT_EQ(h.pairs, 0);
  EXPECT_FALSE(h.reason.empty());
  o.enabled = false;
  EXPECT_FALSE(AlignHeights(HeightField(MapCurbs(true), 0.5), points, truth, o).observed);
}

TEST(HeightAlignment, OptionsAreValidated) {
  HeightAlignmentOptions o;
  std::string error;
  EXPECT_TRUE(o.IsValid(&error));
  o.sigma_m = 0.0;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_EQ(error.rfind("sigma:", 0), 0u) << error;
  o = HeightAlignmentOptions();
  o.min_cells = 1;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_EQ(error.rfind("min_cells:", 0), 0u) << error;
}

}  // namespace
}  // namespace mozard::curbstones
