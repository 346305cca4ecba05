#include "mozard/curbstones/ndt.h"

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include "mozard/core/config.h"
#include "mozard/core/linalg.h"
#include "synthetic_curbs.h"

namespace mozard::curbstones {
namespace {

using synthetic::Scene;
using synthetic::kDeg;


struct Case {
  Scene scene;
  double x, y, yaw;  // body-frame offset of the prior
};

NdtMap BuildMap(const Scene& s, const NdtOptions& o = NdtOptions()) {
  NdtMap map;
  std::string error;
  EXPECT_TRUE(map.Build(synthetic::MapCloud(s, 50.0), o, &error)) << error;
  return map;
}

Eigen::Vector3d AlignError(const Case& c, NdtSummary* out = nullptr) {
  const NdtMap map = BuildMap(c.scene);
  const auto input = synthetic::Detection(c.scene, c.scene.T_MB, 2000, 30.0, 0.03, 7);
  const Pose prior = synthetic::OffsetPrior(c.scene.T_MB, c.x, c.y, c.yaw);
  const Ndt ndt;
  const NdtSummary s = ndt.Align(map, input, prior);
  if (out) *out = s;
  return synthetic::PlanarError(c.scene.T_MB, prior * s.correction.ToPose());
}

TEST(NdtMap, BuildsRegularizedCellsAndRejectsBadInput) {
  NdtMap map;
  std::string error;
  EXPECT_FALSE(map.Build({}, NdtOptions(), &error));
  EXPECT_NE(error.find("no map points"), std::string::npos);
  // A line of points: every cell's covariance is clamped so its information stays finite.
  ASSERT_TRUE(map.Build(synthetic::MapCloud(synthetic::StraightRoad(), 20.0), NdtOptions(), &error));
  EXPECT_GT(map.num_cells(), 60);
  for (const NdtMap::Cell& cell : map.cells()) {
    auto es = linalg::EigenSymmetric(Eigen::Matrix2d(cell.information));
    EXPECT_GT(es.values.minCoeff(), 0.0);
    EXPECT_LE(es.values.maxCoeff() / es.values.minCoeff(), 100.0 + 1e-6);
  }
  NdtOptions tiny;
  tiny.max_grid_cells = 10;
  EXPECT_FALSE(map.Build(synthetic::MapCloud(synthetic::StraightRoad(), 20.0), tiny, &error));
  EXPECT_NE(error.find("max_grid_cells"), std::string::npos);
}

TEST(Ndt, AnalyticDerivativesMatchFiniteDifferences) {
  const Scene s = synthetic::Curve();
  const NdtMap map = BuildMap(s);
  const auto input = synthetic::Detection(s, s.T_MB, 500, 30.0, 0.03, 3);
  // A tilted prior: the derivatives must hold for any rotation of the source frame.
  const Pose prior = synthetic::OffsetPrior(s.T_MB, 0.2, -0.3, 0.02) *
                     Pose::FromXYZRPY(0, 0, 0, 0.03, -0.02, 0);
  const Ndt ndt;
  const PlanarCorrection c{0.1, 0.05, 0.01};
  Eigen::Vector3d g;
  Eigen::Matrix3d H;
  ndt.Cost(map, input, prior, c, &g, &H);
  const double h = 1e-6;
  for (int i = 0; i < 3; ++i) {
    Eigen::Vector3d d = Eigen::Vector3d::Zero();
    d[i] = h;
    auto at = [&](const Eigen::Vector3d& v) {
      return PlanarCorrection{c.x + v.x(), c.y + v.y(), c.yaw + v.z()};
    };
    Eigen::Vector3d gp, gm;
    const double fp = ndt.Cost(map, input, prior, at(d), &gp);
    const double fm = ndt.Cost(map, input, prior, at(-d), &gm);
    EXPECT_NEAR((fp - fm) / (2 * h), g[i], 1e-4 * std::max(1.0, std::abs(g[i]))) << "gradient " << i;
    const Eigen::Vector3d col = (gp - gm) / (2 * h);
    for (int j = 0; j < 3; ++j) {
      EXPECT_NEAR(col[j], H(j, i), 1e-3 * std::max(1.0, std::abs(H(j, i)))) << "hessian " << j << i;
    }
  }
}

TEST(Ndt, RecoversLateralAndYawOffsetsOnAStraightRoad) {
  NdtSummary s;
  const Eigen::Vector3d e = AlignError({synthetic::StraightRoad(), 0.0, 0.5, 3 * kDeg}, &s);
  EXPECT_TRUE(s.converged) << s.BriefReport();
  EXPECT_LT(std::abs(e.y()), 0.03) << s.BriefReport();
  EXPECT_LT(std::abs(e.z()), 0.2 * kDeg) << s.BriefReport();
  EXPECT_GT(s.score, 1.0) << s.BriefReport();
}

TEST(Ndt, RecoversAllOffsetsOnCurveIntersectionAndRoundabout) {
  for (const Scene& scene : {synthetic::Curve(), synthetic::Intersection(), synthetic::Roundabout()}) {
    NdtSummary s;
    const Eigen::Vector3d e = AlignError({scene, 0.8, 0.5, 3 * kDeg}, &s);
    EXPECT_TRUE(s.converged) << scene.name << ": " << s.BriefReport();
    EXPECT_LT(std::abs(e.x()), 0.05) << scene.name << ": " << s.BriefReport();
    EXPECT_LT(std::abs(e.y()), 0.03) << scene.name << ": " << s.BriefReport();
    EXPECT_LT(std::abs(e.z()), 0.2 * kDeg) << scene.name << ": " << s.BriefReport();
  }
}

TEST(Ndt, StraightRoadGivesNoAlongRoadInformation) {
  NdtSummary s;
  AlignError({synthetic::StraightRoad(), 0.0, 0.2, 0.0}, &s);
  // Lateral (body y) is what the curbs fix; along the road there is only the cells' regularized
  // extent, at least ~50x less.
  EXPECT_LT(s.information(0, 0), 0.02 * s.information(1, 1)) << s.information;
  NdtSummary curve;
  AlignError({synthetic::Roundabout(), 0.0, 0.2, 0.0}, &curve);
  EXPECT_GT(curve.information(0, 0), 0.1 * curve.information(1, 1)) << curve.information;
}

TEST(Ndt, ScoreDropsForAWrongAlignment) {
  const Scene s = synthetic::StraightRoad();
  const NdtMap map = BuildMap(s);
  const auto input = synthetic::Detection(s, s.T_MB, 1000, 30.0, 0.03, 5);
  const Ndt ndt;
  const auto good = ndt.PointScores(map, input, s.T_MB, {});
  const auto bad = ndt.PointScores(map, input, s.T_MB, {0.0, 0.7, 0.0});
  double sg = 0, sb = 0;
  for (double v : good) sg += v;
  for (double v : bad) sb += v;
  EXPECT_GT(sg, 3.0 * sb);
}

TEST(NdtOptions, ReadsAndValidates) {
  config::Section root;
  std::string error;
  ASSERT_TRUE(config::Section::LoadString("ndt:\n  resolution: 2.0\n  max_iterations: 10\n",
                                          "t.yaml", &root, &error));
  NdtOptions o;
  config::Section s = root.Child("ndt");
  ReadOptions(s, &o);
  ASSERT_TRUE(root.Finish(&error)) << error;
  EXPECT_DOUBLE_EQ(o.resolution_m, 2.0);
  EXPECT_EQ(o.max_iterations, 10);
  ASSERT_TRUE(config::Section::LoadString("ndt:\n  outlier_ratio: 1.5\n", "t.yaml", &root, &error));
  config::Section s2 = root.Child("ndt");
  ReadOptions(s2, &o);
  EXPECT_FALSE(root.Finish(&error));
  EXPECT_NE(error.find("t.yaml:2:"), std::string::npos) << error;
  EXPECT_NE(error.find("outlier_ratio"), std::string::npos) << error;
}

}  // namespace
}  // namespace mozard::curbstones
