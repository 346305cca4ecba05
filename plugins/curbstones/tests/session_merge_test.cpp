// Merging sessions' curbs: repeats of existing curbs are not stored again; moved, new and partly
// new curbs are; and the map-building step does it when a session is added to a map.
#include <cmath>
#include <filesystem>
#include <random>

#include <gtest/gtest.h>

#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "mozard/curbstones/bspline.h"
#include "mozard/curbstones/parameterization.h"
#include "mozard/curbstones/session_merge.h"

namespace mozard::curbstones {
namespace {

namespace fs = std::filesystem;

/// An in-memory map of curb elements (what plugin::MapAccess gives a map builder).
class CurbMap : public plugin::MapAccess {
 public:
  std::vector<CurbSpline> splines;
  std::vector<CurbPoints> point_sets;
  mutable int queries = 0;
  std::vector<MapVertex> Vertices(const Disc&) const override { return {}; }
  std::vector<CurbSpline> CurbSplines(const Disc& disc) const override {
    ++queries;
    std::vector<CurbSpline> out;
    for (const auto& s : splines) {
      for (const auto& c : s.control_points) {
        if (std::hypot(c.x() - disc.x, c.y() - disc.y) <= disc.radius + 30.0) {
          out.push_back(s);
          break;
        }
      }
    }
    return out;
  }
  std::vector<CurbPoints> CurbPointSets(const Disc& disc) const override {
    std::vector<CurbPoints> out;
    for (const auto& s : point_sets) {
      for (const auto& p : s.points) {
        if (std::hypot(p.x() - disc.x, p.y() - disc.y) <= disc.radius) {
          out.push_back(s);
          break;
        }
      }
    }
    return out;
  }
  std::vector<VisualLandmark> Landmarks(const Disc&) const override { return {}; }
  std::vector<GenericElement> Generic(const std::string&, const Disc&) const override { return {}; }
  bool GetGeoReference(GeoReference*) const override { return false; }
};

/// A straight curb spline along x from x0 to x1 at lateral offset y (a control point every 4 m).
CurbSpline Straight(double x0, double x1, double y, double z = 0.1) {
  CurbSpline s;
  const int n = std::max(4, int(std::round((x1 - x0) / 4.0)) + 1);
  for (int i = 0; i < n; ++i) s.control_points.emplace_back(x0 + (x1 - x0) * i / (n - 1), y, z);
  s.knots = ClampedUniformKnots(n, 3);
  return s;
}

std::vector<Eigen::Vector3f> Samples(const CurbSpline& s) {
  std::vector<Eigen::Vector3f> out;
  SplineSampler().Sample(s, &out);
  return out;
}

TEST(CurbMerge, CoverageOfSamplesByExistingCurbs) {
  CurbMap map;
  map.splines.push_back(Straight(0, 40, 4.0));
  EXPECT_DOUBLE_EQ(CoverageByExisting(Samples(Straight(2, 38, 4.05)), map, 0.2), 1.0);
  EXPECT_DOUBLE_EQ(CoverageByExisting(Samples(Straight(2, 38, 5.0)), map, 0.2), 0.0);
  const double half = CoverageByExisting(Samples(Straight(20, 60, 4.0)), map, 0.2);
  EXPECT_NEAR(half, 0.5, 0.03);
  // Heights count too: a curb 0.5 m above (another level) is not the same curb.
  EXPECT_DOUBLE_EQ(CoverageByExisting(Samples(Straight(2, 38, 4.0, 0.6)), map, 0.2), 0.0);
  // Raw fallback points are existing curbs as well.
  CurbMap raw;
  CurbPoints set;
  for (double x = 0; x <= 10; x += 0.3) set.points.emplace_back(float(x), 4.f, 0.1f);
  raw.point_sets.push_back(set);
  EXPECT_GT(CoverageByExisting(Samples(Straight(1, 9, 4.1)), raw, 0.2), 0.95);
  EXPECT_DOUBLE_EQ(CoverageByExisting({}, raw, 0.2), 0.0);
  EXPECT_DOUBLE_EQ(CoverageByExisting(Samples(Straight(1, 9, 4.1)), CurbMap(), 0.2), 0.0);
}

TEST(CurbMerge, DropsRepeatsKeepsMovedNewAndPartlyNewCurbs) {
  CurbMap map;
  map.splines.push_back(Straight(0, 40, 4.0));
  CurbPoints old_raw;
  for (double x = 100; x <= 106; x += 0.3) old_raw.points.emplace_back(float(x), -4.f, 0.1f);
  map.point_sets.push_back(old_raw);

  CurbLayers layers;
  layers.splines.push_back(Straight(1, 19, 4.06));   // repeat (the other session's fit)
  layers.splines.push_back(Straight(20, 38, 5.2));   // construction: the curb moved 1.2 m
  layers.splines.push_back(Straight(30, 60, 3.95));  // one third along, two thirds new
  layers.splines.push_back(Straight(0, 40, -4.0));   // the other side, not in the map
  CurbPoints repeat_raw = old_raw;
  for (auto& p : repeat_raw.points) p.y() += 0.05f;
  layers.point_sets.push_back(repeat_raw);
  CurbPoints new_raw;
  for (double x = 200; x <= 205; x += 0.3) new_raw.points.emplace_back(float(x), 0.f, 0.1f);
  layers.point_sets.push_back(new_raw);

  CurbMergeOptions off;
  CurbLayers untouched = layers;
  CurbMergeSummary s;
  MergeWithExisting(map, off, &untouched, &s);  // disabled: nothing happens
  EXPECT_EQ(untouched.splines.size(), 4u);
  EXPECT_EQ(s.splines_checked, 0);

  CurbMergeOptions on;
  on.enabled = true;
  MergeWithExisting(map, on, &layers, &s);
  EXPECT_EQ(s.splines_checked, 4);
  EXPECT_EQ(s.splines_merged, 1);
  EXPECT_EQ(s.point_sets_checked, 2);
  EXPECT_EQ(s.point_sets_merged, 1);
  EXPECT_GT(s.bytes_merged, 0);
  ASSERT_EQ(layers.splines.size(), 3u);
  EXPECT_NEAR(layers.splines[0].control_points[0].y(), 5.2, 1e-9);
  EXPECT_NEAR(layers.splines[1].control_points[0].x(), 30.0, 1e-9);
  EXPECT_NEAR(layers.splines[2].control_points[0].y(), -4.0, 1e-9);
  ASSERT_EQ(layers.point_sets.size(), 1u);
  EXPECT_FLOAT_EQ(layers.point_sets[0].points[0].x(), 200.f);
  EXPECT_NE(s.BriefReport().find("1 of 4 splines"), std::string::npos) << s.BriefReport();
}

TEST(CurbMerge, OptionsFromTheMapBlock) {
  config::Section root;
  std::string error;
  ASSERT_TRUE(config::Section::LoadString(
      "map:\n  merge:\n    enabled: true\n    distance: 0.3\n    min_coverage: 0.8\n", "c.yaml",
      &root, &error));
  CurbMapOptions o;
  config::Section m = root.Child("map");
  ReadOptions(m, &o);
  ASSERT_TRUE(root.Finish(&error)) << error;
  EXPECT_TRUE(o.merge.enabled);
  EXPECT_DOUBLE_EQ(o.merge.distance_m, 0.3);
  EXPECT_DOUBLE_EQ(o.merge.min_coverage, 0.8);

  for (const char* bad : {"map:\n  merge:\n    min_coverage: 1.5\n",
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

class RecordingSink : public plugin::MapLayerSink {
 public:
  void AddCurbSpline(const CurbSpline& s) override { splines.push_back(s); }
  void AddCurbPoints(const CurbPoints& p) override { points.push_back(p); }
  void AddLandmark(const VisualLandmark&) override {}
  void UpdateLandmark(LandmarkId, int, const std::vector<std::uint8_t>&) override {}
  void AddGeneric(const GenericElement&) override {}
  std::vector<CurbSpline> splines;
  std::vector<CurbPoints> points;
};

/// A session driving along x at 5 m/s past a curb at y = curb_y (seen within 15 m at 10 Hz).
std::vector<MapVertex> WriteSession(const std::string& dir, double curb_y, unsigned seed) {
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
                   RecordingSink* sink, CurbMapSummary* summary) {
    const std::string dir = (root / name).string();
    plugin::MapBuildInput input;
    input.vertices = WriteSession(dir, curb_y, seed);
    session::SessionReader reader;
    EXPECT_TRUE(reader.Open(dir, &error)) << error;
    input.session = &reader;
    input.session_id = SessionId(seed);
    input.existing = existing;
    EXPECT_TRUE(BuildCurbLayers(input, options, sink, summary, &error)) << error;
  };
  RecordingSink first, second, moved, no_map;
  CurbMapSummary s1, s2, s3, s4;
  build("s1", 4.0, 1, nullptr, &first, &s1);  // the first session: no map yet
  ASSERT_GE(first.splines.size(), 2u);
  EXPECT_EQ(s1.merge.splines_checked, 0);
  CurbMap map;
  map.splines = first.splines;
  map.point_sets = first.points;
  build("s2", 4.0, 2, &map, &second, &s2);  // the same curb, other noise
  std::cout << s2.BriefReport() << "\n";
  EXPECT_TRUE(second.splines.empty());
  EXPECT_EQ(s2.merge.splines_merged, s2.merge.splines_checked);
  EXPECT_GT(s2.merge.splines_merged, 0);
  build("s3", 5.0, 3, &map, &moved, &s3);  // the curb moved by 1 m: stored
  EXPECT_EQ(moved.splines.size(), first.splines.size());
  EXPECT_EQ(s3.merge.splines_merged, 0);
  options.merge.enabled = false;  // the paper's behaviour: every session's curbs
  build("s4", 4.0, 4, &map, &no_map, &s4);
  EXPECT_EQ(no_map.splines.size(), first.splines.size());
  fs::remove_all(root);
}

}  // namespace
}  // namespace mozard::curbstones
