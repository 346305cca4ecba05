#include "mozard/curbstones/parameterization.h"

#include <cmath>
#include <functional>
#include <random>

#include <gtest/gtest.h>

#include "mozard/core/config.h"
#include "mozard/curbstones/bspline.h"
#include "mozard/mapdb/codec.h"

namespace mozard::curbstones {
namespace {

// A curb as a session's accumulated detections: points every 5 cm along a centre line c(s),
// lateral noise (sigma), heights of a 12 cm curb face, each point tagged with a vertex every 5 m
// and with an observation (frame) per pass and metre.
using Curve = std::function<Eigen::Vector2d(double s)>;

std::vector<TaggedPoint> MakeCurb(const Curve& c, double length, double sigma, std::mt19937* rng,
                                  int passes = 3) {
  std::normal_distribution<double> noise(0.0, sigma);
  std::uniform_real_distribution<double> height(0.0, 0.12);
  std::vector<TaggedPoint> out;
  for (int pass = 0; pass < passes; ++pass) {
    for (double s = 0; s <= length; s += 0.05) {
      const Eigen::Vector2d p = c(s);
      const Eigen::Vector2d t = (c(s + 1e-3) - c(s - 1e-3)).normalized();
      const Eigen::Vector2d n(-t.y(), t.x());
      const Eigen::Vector2d q = p + noise(*rng) * n + 0.3 * noise(*rng) * t;
      out.push_back({Eigen::Vector3d(q.x(), q.y(), height(*rng) + 0.3 * noise(*rng)),
                     VertexId(int(s / 5.0)), pass * 100000 + int(s)});
    }
  }
  return out;
}

Curve Straight(double x0, double y0, double heading) {
  return [=](double s) {
    return Eigen::Vector2d(x0 + s * std::cos(heading), y0 + s * std::sin(heading));
  };
}
Curve Arc(double cx, double cy, double r, double a0) {
  return [=](double s) {
    return Eigen::Vector2d(cx + r * std::cos(a0 + s / r), cy + r * std::sin(a0 + s / r));
  };
}
// Two 15 m legs joined by a quarter circle of radius 4 (a street corner).
Curve Corner() {
  return [](double s) {
    const double r = 4.0, leg = 15.0, arc = M_PI_2 * r;
    if (s < leg) return Eigen::Vector2d(s, 0.0);
    if (s < leg + arc) {
      const double a = (s - leg) / r;
      return Eigen::Vector2d(leg + r * std::sin(a), r - r * std::cos(a));
    }
    return Eigen::Vector2d(leg + r, r + (s - leg - arc));
  };
}

struct Case {
  const char* name;
  Curve curve;
  double length;
};

std::vector<Case> Cases() {
  return {{"straight", Straight(0, 0, 0.3), 60.0},
          {"curved r=30", Arc(0, 0, 30.0, 0.0), 60.0},
          {"corner r=4", Corner(), 30.0 + M_PI_2 * 4.0},
          {"roundabout r=12", Arc(0, 0, 12.0, 0.0), 2 * M_PI * 12.0 - 0.05}};
}

ParameterizationSummary Parameterize(const std::vector<TaggedPoint>& pts, CurbLayers* layers) {
  ParameterizationSummary summary;
  std::string error;
  EXPECT_TRUE(CurbParameterization().Run(pts, layers, &summary, &error)) << error;
  return summary;
}

TEST(CurbParameterization, SyntheticCurbsBecomeAccurateCompactSplines) {
  for (const double sigma : {0.03, 0.08}) {
    for (const auto& c : Cases()) {
      std::mt19937 rng(7);
      const auto pts = MakeCurb(c.curve, c.length, sigma, &rng);
      CurbLayers layers;
      const ParameterizationSummary s = Parameterize(pts, &layers);
      SCOPED_TRACE(std::string(c.name) + " sigma " + std::to_string(sigma) + ": " +
                   s.FullReport());
      std::cout << c.name << " sigma=" << sigma << ": " << s.BriefReport()
                << " raw/stored " << double(s.raw_bytes) / (s.spline_bytes + s.fallback_bytes)
                << "x\n";
      EXPECT_EQ(s.clusters, 1);
      EXPECT_GE(s.splines, 1);
      EXPECT_EQ(s.fallbacks, 0);
      EXPECT_LT(s.rms_m, 0.05 + sigma);
      EXPECT_GT(s.goodness_min, 0.6);
      // Splines stay on the true curve: every sample within 3 sigma + 17 cm of the centre line
      // (0.25 control points per metre cut corners of radius 4 m by up to ~25 cm: a 17 m
      // sub-cluster that ends 2 m into the arc is not "wide" and gets 4 control points).
      std::vector<Eigen::Vector3f> samples;
      SplineSampler().Sample(layers.splines, Disc{0, 0, 1e6}, &samples);
      double worst = 0.0;
      for (const auto& q : samples) {
        double best = 1e9;
        for (double t = 0; t <= c.length; t += 0.02) {
          best = std::min(best, (c.curve(t) - q.head<2>().cast<double>()).norm());
        }
        worst = std::max(worst, best);
      }
      EXPECT_LT(worst, 3 * sigma + 0.17) << "worst deviation of a spline sample";
    }
  }
}

TEST(CurbParameterization, CompressionAgainstVoxelizedPoints) {
  // A 400 m street: two parallel curbs 7 m apart, observed on three passes.
  std::mt19937 rng(3);
  auto pts = MakeCurb(Straight(0, 0, 0.1), 400.0, 0.05, &rng);
  const auto other = MakeCurb(Straight(-7 * std::sin(0.1), 7 * std::cos(0.1), 0.1), 400.0, 0.05, &rng);
  pts.insert(pts.end(), other.begin(), other.end());
  CurbLayers layers;
  const ParameterizationSummary s = Parameterize(pts, &layers);
  std::cout << (getenv("CURB_VERBOSE") ? s.FullReport() : s.BriefReport()) << "\n";
  EXPECT_EQ(s.clusters, 2);
  EXPECT_EQ(s.fallbacks, 0);
  // Both sides in the map store's encoding (mapdb::EncodedSize: 1 mm grid, zigzag varint
  // deltas, implicit knots): measured 12.6x; a 20 m sub-cluster (the paper's cap) with 5 control
  // points takes ~31 B, its ~65 voxel means ~4.8 B each.
  EXPECT_GE(s.CompressionVsVoxels(), 10.0);
  std::int64_t spline_bytes = 0, voxel_bytes = 0, voxels = 0;
  for (const auto& spline : layers.splines) spline_bytes += mapdb::EncodedSize(spline);
  for (const auto& r : s.segment_reports) voxel_bytes += r.voxel_bytes, voxels += r.voxels;
  EXPECT_EQ(s.spline_bytes, spline_bytes);
  EXPECT_EQ(s.voxel_bytes, voxel_bytes);
  // Against the same voxel means as an uncompressed float xyz cloud (the issue's >= 20x target):
  // measured 35.3x.
  EXPECT_DOUBLE_EQ(s.CompressionVsFloatVoxels(), double(12 * voxels) / double(spline_bytes));
  EXPECT_GE(s.CompressionVsFloatVoxels(), 20.0);
}

TEST(CurbParameterization, BlobsFallBackToRawPoints) {
  // A parked car's outline seen as "curb": a 4.5 x 2 m rectangle, ratio ~2.2 < ... use a square.
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(0.0, 3.0);
  std::vector<TaggedPoint> pts;
  for (int i = 0; i < 400; ++i) {
    pts.push_back({Eigen::Vector3d(u(rng), u(rng), 0.1), VertexId(4), i % 20});  // 20 frames
  }
  CurbLayers layers;
  const ParameterizationSummary s = Parameterize(pts, &layers);
  EXPECT_EQ(s.splines, 0);
  EXPECT_EQ(s.fallbacks, 1);
  ASSERT_EQ(layers.point_sets.size(), 1u);
  EXPECT_EQ(layers.point_sets[0].source_vertex, VertexId(4));
  EXPECT_EQ(int(layers.point_sets[0].points.size()), s.voxels - s.sparse_voxels);
  EXPECT_EQ(s.segment_reports[0].fallback_reason, "ratio");
}

TEST(CurbParameterization, SparseVoxelsAreDroppedAsFalseDetections) {
  // A curb seen on three passes, and false detections scattered around it (one point each, as
  // the simulator's clutter and a detector's stray steps): with min_voxel_observations = 1 (the
  // paper's pipeline) they join the curb into wide clusters; the default drops them.
  std::mt19937 rng(21);
  auto pts = MakeCurb(Straight(0, 0, 0), 40.0, 0.03, &rng);
  std::uniform_real_distribution<double> ux(0.0, 40.0), uy(-6.0, 6.0), uz(0.0, 0.3);
  for (int i = 0; i < 600; ++i) {
    pts.push_back({Eigen::Vector3d(ux(rng), uy(rng), uz(rng)), VertexId(1), 1000000 + i});
  }
  CurbLayers with_clutter, cleaned;
  ParameterizationOptions paper;
  paper.min_voxel_observations = 1;
  ParameterizationSummary a, b;
  std::string error;
  ASSERT_TRUE(CurbParameterization(paper).Run(pts, &with_clutter, &a, &error)) << error;
  ASSERT_TRUE(CurbParameterization().Run(pts, &cleaned, &b, &error)) << error;
  std::cout << "clutter, min_voxel_observations 1: " << a.BriefReport() << "\n";
  std::cout << "clutter, default:            " << b.BriefReport() << "\n";
  EXPECT_EQ(a.sparse_voxels, 0);
  EXPECT_GE(b.sparse_voxels, 550);  // nearly every clutter point is alone in its voxel
  EXPECT_GT(a.fallback_points, a.voxels / 2);  // measured: every segment fell back ("ratio")
  EXPECT_EQ(b.fallbacks, 0);
  EXPECT_EQ(b.splines, 2);  // 40 m in two sub-clusters of 20 m
  EXPECT_LT(b.rms_m, 0.05);
}

TEST(CurbParameterization, SmallClustersAreDroppedAndSourceVertexIsTheMajority) {
  std::mt19937 rng(9);
  auto pts = MakeCurb(Straight(0, 0, 0), 12.0, 0.03, &rng);
  for (auto& p : pts) p.vertex = VertexId(p.p_M.x() < 8.0 ? 11 : 12);
  // An isolated detection (one voxel seen in 5 frames, so not sparse): a cluster below 3 voxels.
  for (int i = 0; i < 5; ++i) {
    pts.push_back({Eigen::Vector3d(50, 50 + 0.01 * i, 0), VertexId(1), 7000000 + i});
  }
  // A stray detection: 5 points of one frame in one voxel (sparse: one observation).
  for (int i = 0; i < 5; ++i) {
    pts.push_back({Eigen::Vector3d(-50, 50 + 0.01 * i, 0), VertexId(1), 8000000});
  }
  CurbLayers layers;
  const ParameterizationSummary s = Parameterize(pts, &layers);
  EXPECT_EQ(s.clusters, 2);
  EXPECT_EQ(s.dropped_voxels, 1);
  EXPECT_GE(s.sparse_voxels, 1);
  ASSERT_EQ(layers.splines.size(), 1u);
  EXPECT_EQ(layers.splines[0].source_vertex, VertexId(11));
  EXPECT_EQ(layers.splines[0].control_points.size(), 4u);  // 12 m * 0.25 -> 3, at least 4
}

TEST(CurbParameterization, DeterministicForASeed) {
  std::mt19937 rng(1);
  const auto pts = MakeCurb(Arc(0, 0, 20, 0), 40, 0.05, &rng);
  CurbLayers a, b;
  Parameterize(pts, &a);
  Parameterize(pts, &b);
  ASSERT_EQ(a.splines.size(), b.splines.size());
  for (size_t i = 0; i < a.splines.size(); ++i) {
    for (size_t j = 0; j < a.splines[i].control_points.size(); ++j) {
      EXPECT_EQ(a.splines[i].control_points[j], b.splines[i].control_points[j]);
    }
  }
}

TEST(CurbParameterization, EmptyInputAndInvalidOptions) {
  CurbLayers layers;
  ParameterizationSummary s;
  std::string error;
  EXPECT_TRUE(CurbParameterization().Run({}, &layers, &s, &error));
  EXPECT_EQ(s.segments, 0);
  ParameterizationOptions o;
  o.min_control_points = 3;
  EXPECT_FALSE(CurbParameterization(o).Run({}, &layers, &s, &error));
  EXPECT_EQ(error.rfind("min_control_points:", 0), 0u) << error;
}

TEST(GoodnessScore, PerfectAndPartialCoverage) {
  CurbSpline s;
  for (int i = 0; i < 4; ++i) s.control_points.emplace_back(10.0 * i / 3.0, 0, 0);
  s.knots = ClampedUniformKnots(4, 3);
  std::vector<Eigen::Vector3d> on, half;
  for (double x = 0; x <= 10.0; x += 0.1) on.emplace_back(x, 0.02, 0);
  for (double x = 0; x <= 5.0; x += 0.1) half.emplace_back(x, 0.02, 0);
  EXPECT_GT(GoodnessScore(s, on, 0.3, 0.3), 0.99);
  const double g = GoodnessScore(s, half, 0.3, 0.3);
  EXPECT_GT(g, 0.45);
  EXPECT_LT(g, 0.6);
  std::vector<Eigen::Vector3d> far{{0, 5, 0}, {5, 5, 0}};
  EXPECT_EQ(GoodnessScore(s, far, 0.3, 0.3), 0.0);
  EXPECT_NEAR(RmsDistance(s, on), 0.02, 1e-6);
}

TEST(AttachObservations, NearestVertexInTimeAndTheInterpolatedPose) {
  std::vector<MapVertex> vertices(3);
  for (int i = 0; i < 3; ++i) {
    vertices[i].id = VertexId(100 + i);
    vertices[i].stamp = Stamp(i * 1000000000LL);
    vertices[i].T_MB = Pose::FromXYZYaw(10.0 * i, 0, 0, M_PI_2);
  }
  std::vector<CurbObservation> obs(3);
  obs[0].stamp = Stamp(1400000000LL);  // -> vertex 101
  obs[0].points_B = {{1, 0, 0}};
  obs[1].stamp = Stamp(1600000000LL);  // -> vertex 102
  obs[1].points_B = {{1, 0, 0}, {0, 2, 0}};
  obs[2].stamp = Stamp(9000000000LL);  // too far from every vertex
  obs[2].points_B = {{1, 0, 0}};
  std::vector<TaggedPoint> out;
  AttachSummary s;
  AttachObservations(vertices, obs, AttachOptions(), &out, &s);
  EXPECT_EQ(s.observations, 3);
  EXPECT_EQ(s.attached, 2);
  EXPECT_EQ(s.dropped_far_in_time, 1);
  ASSERT_EQ(out.size(), 3u);
  // Between vertices 101 (x = 10) and 102 (x = 20), both heading +y: the pose at 1.4 s is x = 14.
  EXPECT_EQ(out[0].vertex, VertexId(101));
  EXPECT_LT((out[0].p_M - Eigen::Vector3d(14, 1, 0)).norm(), 1e-9);
  EXPECT_EQ(out[2].vertex, VertexId(102));
  EXPECT_LT((out[2].p_M - Eigen::Vector3d(14, 0, 0)).norm(), 1e-9);

  // Beyond the last vertex (within the offset): its pose, not extrapolated. Vertices further
  // apart than 2 max_time_offset_s: the nearest one's pose, not interpolated.
  out.clear();
  obs.resize(1);
  obs[0].stamp = Stamp(2300000000LL);
  obs[0].points_B = {{1, 0, 0}};
  AttachObservations(vertices, obs, AttachOptions(), &out, &s);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_LT((out[0].p_M - Eigen::Vector3d(20, 1, 0)).norm(), 1e-9);
  out.clear();
  obs[0].stamp = Stamp(1300000000LL);
  AttachOptions tight;
  tight.max_time_offset_s = 0.4;
  AttachObservations(vertices, obs, tight, &out, &s);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].vertex, VertexId(101));
  EXPECT_LT((out[0].p_M - Eigen::Vector3d(10, 1, 0)).norm(), 1e-9);
}

TEST(CurbMapOptions, ReadFromTheConfigFile) {
  config::Section root;
  std::string error;
  ASSERT_TRUE(config::Section::LoadFile(MOZARD_SOURCE_DIR "/config/curbstones.yaml", &root, &error))
      << error;
  config::Section map = root.Child("map");
  CurbMapOptions o;
  o.parameterization.voxel_leaf_m = -1;
  ReadOptions(map, &o);
  EXPECT_TRUE(map.ok());
  EXPECT_DOUBLE_EQ(o.parameterization.voxel_leaf_m, 0.30);
  EXPECT_DOUBLE_EQ(o.parameterization.cluster_tolerance_m, 2.0);
  EXPECT_DOUBLE_EQ(o.parameterization.max_subcluster_extent_m, 20.0);
  EXPECT_DOUBLE_EQ(o.parameterization.control_points_per_m, 0.25);
  EXPECT_EQ(o.parameterization.min_control_points, 4);
  EXPECT_EQ(o.parameterization.wide_control_points, 20);

  for (const char* yaml : {"map:\n  seed: 3\n  voxel_leaf_m: 0\n", "map:\n  seed: 3\n  cluster_tolerance: 2\n"}) {
    config::Section bad;
    ASSERT_TRUE(config::Section::LoadString(yaml, "bad.yaml", &bad, &error));
    config::Section m = bad.Child("map");
    CurbMapOptions defaults;
    ReadOptions(m, &defaults);
    EXPECT_FALSE(bad.Finish(&error));
    EXPECT_NE(error.find("bad.yaml:3:"), std::string::npos) << error;
    EXPECT_TRUE(error.find("voxel_leaf_m") != std::string::npos ||
                error.find("unknown key 'map.cluster_tolerance'") != std::string::npos)
        << error;
  }
}

}  // namespace
}  // namespace mozard::curbstones
