// Merging sessions' curbs: points along existing curbs are left out, those of moved, new and
// longer curbs are kept; and the map-building step does it when a session is added to a map.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>

#include <gtest/gtest.h>

#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "mozard/curbstones/bspline.h"
#include "mozard/curbstones/parameterization.h"
#include "fake_map.h"
#include "recording_sink.h"
#include "mozard/curbstones/session_merge.h"

namespace mozard::curbstones {
namespace {

namespace fs = std::filesystem;

/// The tests' in-memory curb map (fake_map.h), counting the spline queries.
class CurbMap : public synthetic::FakeMap {
 public:
  mutable int queries = 0;
  std::vector<CurbSpline> CurbSplines(const Disc& disc) const override {
    ++queries;
    return FakeMap::CurbSplines(disc);
  }
};

/// A straight curb spline along x from x0 to x1 at lateral offset y (a control point every 4 m).
CurbSpline StraightSpline(double x0, double x1, double y, double z = 0.1) {
  CurbSpline s;
  const int n = std::max(4, int(std::round((x1 - x0) / 4.0)) + 1);
  for (int i = 0; i < n; ++i) s.control_points.emplace_back(x0 + (x1 - x0) * i / (n - 1), y, z);
  s.knots = ClampedUniformKnots(n, 3);
  return s;
}

std::vector<Eigen::Vector3d> Samples(const CurbSpline& s) {
  std::vector<Eigen::Vector3f> f;
  SplineSampler().Sample(s, &f);
  std::vector<Eigen::Vector3d> out;
  for (const auto& p : f) out.push_back(p.cast<double>());
  return out;
}

double Coverage(const std::vector<Eigen::Vector3d>& points, const plugin::MapAccess& map,
                double distance, double chunk = 50.0) {
  if (points.empty()) return 0.0;
  const std::vector<bool> covered = CoveredByExisting(points, map, distance, chunk);
  EXPECT_EQ(covered.size(), points.size());
  return double(std::count(covered.begin(), covered.end(), true)) / double(points.size());
}

TEST(CurbMerge, PointsAlongExistingCurbsAreCovered) {
  CurbMap map;
  map.splines.push_back(StraightSpline(0, 40, 4.0));
  EXPECT_DOUBLE_EQ(Coverage(Samples(StraightSpline(2, 38, 4.05)), map, 0.2), 1.0);
  EXPECT_DOUBLE_EQ(Coverage(Samples(StraightSpline(2, 38, 5.0)), map, 0.2), 0.0);  // moved 1 m
  EXPECT_NEAR(Coverage(Samples(StraightSpline(20, 60, 4.0)), map, 0.2), 0.5, 0.03);  // half beyond
  // Heights count too: a curb 0.5 m above (another level) is not the same curb.
  EXPECT_DOUBLE_EQ(Coverage(Samples(StraightSpline(2, 38, 4.0, 0.6)), map, 0.2), 0.0);
  // Chunking does not change the answer (chunks of 3 m: many small queries).
  const auto along = Samples(StraightSpline(-30, 70, 4.1));
  EXPECT_EQ(CoveredByExisting(along, map, 0.2, 3.0), CoveredByExisting(along, map, 0.2, 50.0));
  EXPECT_GT(map.queries, 20);
  // Raw fallback points are existing curbs as well; an empty map covers nothing.
  CurbMap raw;
  CurbPoints set;
  for (double x = 0; x <= 10; x += 0.3) set.points.emplace_back(float(x), 4.f, 0.1f);
  raw.point_sets.push_back(set);
  EXPECT_GT(Coverage(Samples(StraightSpline(1, 9, 4.1)), raw, 0.2), 0.95);
  EXPECT_DOUBLE_EQ(Coverage(Samples(StraightSpline(1, 9, 4.1)), CurbMap(), 0.2), 0.0);
  EXPECT_TRUE(CoveredByExisting({}, raw, 0.2).empty());
  // A non-finite point is never covered (and breaks nothing).
  const std::vector<bool> nan = CoveredByExisting(
      {Eigen::Vector3d(std::nan(""), 4, 0.1), Eigen::Vector3d(5, 4, 0.1)}, raw, 0.2);
  EXPECT_FALSE(nan[0]);
  EXPECT_TRUE(nan[1]);
  // 150 km from the map's origin it works the same (float samples: ~1 cm steps there), and an
  // absurd coordinate (cell indices beyond int) is simply not covered.
  CurbMap far;
  far.splines.push_back(StraightSpline(1.5e5, 1.5e5 + 40, -1e5));
  EXPECT_DOUBLE_EQ(Coverage({Eigen::Vector3d(1.5e5 + 20, -1e5 + 0.1, 0.1)}, far, 0.2), 1.0);
  EXPECT_DOUBLE_EQ(Coverage({Eigen::Vector3d(1.5e5 + 20, -1e5 + 1, 0.1)}, far, 0.2), 0.0);
  EXPECT_DOUBLE_EQ(Coverage({Eigen::Vector3d(1e12, -1e12, 0.1)}, far, 0.2), 0.0);
}

TEST(CurbMerge, OptionsFromTheMapBlock) {
  config::Section root;
  std::string error;
  ASSERT_TRUE(config::Section::LoadString(
      "map:\n  merge:\n    enabled: true\n    distance: 0.3\n", "c.yaml",
      &root, &error));
  CurbMapOptions o;
  config::Section m = root.Child("map");
  ReadOptions(m, &o);
  ASSERT_TRUE(root.Finish(&error)) << error;
  EXPECT_TRUE(o.merge.enabled);
  EXPECT_DOUBLE_EQ(o.merge.distance_m, 0.3);

  for (const char* bad : {"map:\n  merge:\n    distance: 2.5\n",
                          "map:\n  merge:\n    distance: -1\n",
                          "map:\n  merge:\n    enabeld: true\n"}) {
    ASSERT_TRUE(config::Section::LoadString(bad, "c.yaml", &root, &error));
    CurbMapOptions b;
    config::Section bm = root.Child("map");
    ReadOptions(bm, &b);
    EXPECT_FALSE(root.Finish(&error)) << bad;
    EXPECT_NE(error.find("c.yaml:3:"), std::string::npos) << error;
  }
}

// ---- the map-building step: a second session over the same street --------------------------------

using testing::RecordingSink;

/// A session driving along x at 5 m/s past a curb at y = curb_y (seen within 15 m at 10 Hz) that
/// ends at x = curb_end.
std::vector<MapVertex> WriteSession(const std::string& dir, double curb_y, unsigned seed,
                                    double curb_end = 1e9) {
  session::SessionInfo info;
  info.name = "curbs";
  info.date = "2019-08-21";
  info.rig.has_lidar = true;
  info.rig.T_BL = Pose::FromXYZYaw(0.0, 0.0, 1.7, 0.0);
  session::SessionWriter writer;
  std::string error;
  EXPECT_TRUE(writer.Create(dir, info, &error)) << error;
  std::mt19937 rng(seed);
  std::normal_distribution<float> noise(0.f, 0.03f);
  std::vector<MapVertex> vertices;
  for (int k = 0; k < 80; ++k) {
    MapVertex v;
    v.id = VertexId(1000 * seed + k);
    v.stamp = Stamp(100000000LL * k);
    v.T_MB = Pose::FromXYZYaw(0.5 * k, 0.0, 0.0, 0.0);
    vertices.push_back(v);
    CurbObservation obs;
    obs.stamp = v.stamp;
    for (double s = -15; s <= 15; s += 0.2) {
      if (0.5 * k + s > curb_end) break;
      obs.points_B.emplace_back(float(s) + noise(rng), float(curb_y) + noise(rng), 0.1f + noise(rng));
    }
    EXPECT_TRUE(writer.WriteCurbs(obs, &error)) << error;
  }
  return vertices;
}

TEST(CurbMerge, SecondSessionOverTheSameStreetAddsNothing) {
  const fs::path root = fs::temp_directory_path() / ("mozard_merge_" + std::to_string(::getpid()));
  fs::remove_all(root);
  CurbMapOptions options;
  options.merge.enabled = true;
  std::string error;
  auto build = [&](const std::string& name, double curb_y, unsigned seed, const CurbMap* existing,
                   RecordingSink* sink, CurbMapSummary* summary, double curb_end = 1e9) {
    const std::string dir = (root / name).string();
    plugin::MapBuildInput input;
    input.vertices = WriteSession(dir, curb_y, seed, curb_end);
    session::SessionReader reader;
    EXPECT_TRUE(reader.Open(dir, &error)) << error;
    input.session = &reader;
    input.session_id = SessionId(seed);
    input.existing = existing;
    EXPECT_TRUE(BuildCurbLayers(input, options, sink, summary, &error)) << error;
  };
  RecordingSink first, second, moved, longer, no_map;
  CurbMapSummary s1, s2, s3, s4, s5;
  build("s1", 4.0, 1, nullptr, &first, &s1, 30.0);  // the first session saw the curb up to x = 30
  ASSERT_GE(first.splines.size(), 2u);
  EXPECT_EQ(s1.merge.points_checked, 0);
  CurbMap map;
  map.splines = first.splines;
  map.point_sets = first.points;
  build("s2", 4.0, 2, &map, &second, &s2, 30.0);  // the same curb, other noise: nothing new
  std::cout << s2.BriefReport() << "\n";
  EXPECT_TRUE(second.splines.empty());
  EXPECT_TRUE(second.points.empty());
  EXPECT_GT(s2.merge.points_covered, 0.95 * s2.merge.points_checked);
  build("s3", 5.0, 3, &map, &moved, &s3, 30.0);  // the curb moved by 1 m: stored again
  EXPECT_EQ(moved.splines.size(), first.splines.size());
  EXPECT_EQ(s3.merge.points_covered, 0);
  build("s4", 4.0, 4, &map, &longer, &s4);  // sees the curb to x = 54: only the new part
  std::cout << s4.BriefReport() << "\n";
  ASSERT_FALSE(longer.splines.empty());
  for (const auto& spline : longer.splines) {
    for (const auto& q : Samples(spline)) EXPECT_GT(q.x(), 29.0);
  }
  options.merge.enabled = false;  // the paper's behaviour: every session's curbs
  build("s5", 4.0, 5, &map, &no_map, &s5, 30.0);
  EXPECT_EQ(no_map.splines.size(), first.splines.size());
  EXPECT_EQ(s5.merge.points_checked, 0);
  fs::remove_all(root);
}

}  // namespace
}  // namespace mozard::curbstones
