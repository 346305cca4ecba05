#include "mozard/curbstones/bspline.h"

#include <cmath>

#include <gtest/gtest.h>

namespace mozard::curbstones {
namespace {

CurbSpline Bezier() {
  CurbSpline s;
  s.degree = 3;
  s.control_points = {{0, 0, 0}, {1, 2, 0}, {3, 2, 0.5}, {4, 0, 0}};
  s.knots = ClampedUniformKnots(4, 3);
  return s;
}

// A spline through many control points on a circle of radius r (approximately a circle).
CurbSpline CircleLike(double r, int n) {
  CurbSpline s;
  for (int i = 0; i < n; ++i) {
    const double a = 1.5 * M_PI * i / (n - 1);
    s.control_points.emplace_back(r * std::cos(a), r * std::sin(a), 0.1);
  }
  s.knots = ClampedUniformKnots(n, 3);
  return s;
}

TEST(BSpline, KnotsAreClampedAndValid) {
  const auto k = ClampedUniformKnots(6, 3);
  ASSERT_EQ(k.size(), 10u);
  EXPECT_EQ(k[0], 0.0);
  EXPECT_EQ(k[3], 0.0);
  EXPECT_NEAR(k[4], 1.0 / 3.0, 1e-12);
  EXPECT_EQ(k[6], 1.0);
  EXPECT_EQ(k[9], 1.0);
  CurbSpline s = CircleLike(5, 6);
  std::string error;
  EXPECT_TRUE(IsValidSpline(s, &error)) << error;
  s.knots.pop_back();
  EXPECT_FALSE(IsValidSpline(s, &error));
  EXPECT_NE(error.find("knots"), std::string::npos);
  s = CircleLike(5, 6);
  s.knots[5] = 0.1;  // decreasing
  EXPECT_FALSE(IsValidSpline(s, &error));
  s = CircleLike(5, 3);
  EXPECT_FALSE(IsValidSpline(s, &error));
  EXPECT_NE(error.find("control_points"), std::string::npos);
}

TEST(BSpline, FourControlPointsIsBezier) {
  const CurbSpline s = Bezier();
  for (double u = 0.0; u <= 1.0; u += 0.05) {
    const double a = 1 - u;
    const Eigen::Vector3d expected = a * a * a * s.control_points[0] +
                                     3 * a * a * u * s.control_points[1] +
                                     3 * a * u * u * s.control_points[2] +
                                     u * u * u * s.control_points[3];
    EXPECT_LT((Evaluate(s, u) - expected).norm(), 1e-12) << u;
  }
  // Clamped: the ends interpolate the first and last control points; u outside is clamped.
  EXPECT_LT((Evaluate(s, -1.0) - s.control_points.front()).norm(), 1e-12);
  EXPECT_LT((Evaluate(s, 2.0) - s.control_points.back()).norm(), 1e-12);
}

TEST(BSpline, BasisIsPartitionOfUnity) {
  const CurbSpline s = CircleLike(3, 9);
  for (double u = 0.0; u <= 1.0; u += 0.01) {
    const int span = FindSpan(s.knots, 3, 9, u);
    ASSERT_GE(span, 3);
    ASSERT_LE(span, 8);
    double N[4];
    BasisFunctions(s.knots, 3, span, u, N);
    EXPECT_NEAR(N[0] + N[1] + N[2] + N[3], 1.0, 1e-12);
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (int j = 0; j < 4; ++j) c += N[j] * s.control_points[span - 3 + j];
    EXPECT_LT((c - Evaluate(s, u)).norm(), 1e-12);
  }
}

TEST(BSpline, DerivativeMatchesFiniteDifferences) {
  const CurbSpline s = CircleLike(4, 7);
  const double h = 1e-6;
  for (double u = 0.02; u < 0.98; u += 0.07) {
    const Eigen::Vector3d fd = (Evaluate(s, u + h) - Evaluate(s, u - h)) / (2 * h);
    EXPECT_LT((Derivative(s, u, 1) - fd).norm(), 1e-5 * (1 + fd.norm())) << u;
    const Eigen::Vector3d fd2 = (Derivative(s, u + h, 1) - Derivative(s, u - h, 1)) / (2 * h);
    EXPECT_LT((Derivative(s, u, 2) - fd2).norm(), 1e-4 * (1 + fd2.norm())) << u;
  }
  EXPECT_EQ(Derivative(s, 0.5, 4).norm(), 0.0);
}

TEST(BSpline, ArcLengthOfAStraightLine) {
  CurbSpline s;
  for (int i = 0; i < 6; ++i) s.control_points.emplace_back(2.0 * i * i / 5.0, 0, 0);  // uneven
  s.knots = ClampedUniformKnots(6, 3);
  EXPECT_NEAR(ArcLength(s), 10.0, 1e-6);
}

TEST(SplineSampler, SamplesAreUniformInArcLength) {
  const CurbSpline s = CircleLike(10, 20);
  SplineSamplerOptions options;
  options.spacing_m = 0.5;
  ASSERT_TRUE(options.IsValid(nullptr));
  std::vector<Eigen::Vector3f> pts;
  const int n = SplineSampler(options).Sample(s, &pts);
  const double length = ArcLength(s);
  EXPECT_NEAR(n, std::floor(length / 0.5) + 1, 1.0);
  for (size_t i = 1; i + 1 < pts.size(); ++i) {
    EXPECT_NEAR((pts[i] - pts[i - 1]).norm(), 0.5, 0.01) << i;  // chord ~ arc at r = 10
  }
  EXPECT_LT((pts.front().cast<double>() - s.control_points.front()).norm(), 1e-6);
  // The last sample is within half a spacing of the end (the end is added when it is farther).
  EXPECT_LE((pts.back().cast<double>() - s.control_points.back()).norm(), 0.25 + 1e-6);
}

TEST(SplineSampler, ClipsToTheDiscAndAgreesAcrossQueries) {
  const CurbSpline s = CircleLike(10, 20);
  const SplineSampler sampler;
  std::vector<Eigen::Vector3f> all, clipped;
  sampler.Sample(s, &all);
  const Disc disc{10.0, 0.0, 3.0};
  sampler.Sample(s, disc, &clipped);
  ASSERT_FALSE(clipped.empty());
  size_t inside = 0;
  for (const auto& q : all) inside += std::hypot(q.x() - 10.0, q.y()) <= 3.0;
  EXPECT_EQ(clipped.size(), inside);
  for (const auto& q : clipped) EXPECT_LE(std::hypot(q.x() - 10.0, q.y()), 3.0);
  // A far-away disc and an invalid spline give nothing.
  CurbSpline broken = s;
  broken.knots.clear();
  std::vector<Eigen::Vector3f> none;
  int invalid = 0;
  EXPECT_EQ(sampler.Sample({s, broken}, Disc{100, 100, 5}, &none, &invalid), 0);
  EXPECT_EQ(invalid, 1);
  EXPECT_EQ(sampler.Sample({s, broken}, disc, &none, &invalid), int(clipped.size()));
}

TEST(SplineSampler, ClipPointsKeepsTheDisc) {
  CurbPoints set;
  set.points = {{0, 0, 0}, {1, 0, 0}, {5, 0, 0}};
  std::vector<Eigen::Vector3f> out;
  EXPECT_EQ(ClipPoints({set}, Disc{0, 0, 2}, &out), 2);
}

TEST(SplineSampler, OptionsValidation) {
  SplineSamplerOptions o;
  o.spacing_m = 0;
  std::string error;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_EQ(error.rfind("spacing_m:", 0), 0u);
}

}  // namespace
}  // namespace mozard::curbstones
