// The marking map: payload codec, strokes and polylines from cells, map building from a session
// of scans on disk, multi-session merge, broken scan files.
#include <filesystem>
#include <fstream>
#include <set>

#include <unistd.h>

#include <gtest/gtest.h>

#include "mozard/core/session.h"
#include "mozard/mapdb/codec.h"
#include "mozard/road_markings/geometry.h"
#include "mozard/road_markings/marking_map.h"
#include "synthetic_markings.h"

namespace mozard::road_markings {
namespace {

namespace fs = std::filesystem;
using testing::Strip;

/// Cells of painted strips on a `cell` grid (their centres), each seen by `observations` scans.
std::vector<MarkingCell> Cells(const std::vector<Strip>& strips, double cell = 0.1, int observations = 5) {
  std::vector<MarkingCell> out;
  std::set<std::pair<long, long>> seen;
  for (const Strip& s : strips) {
    const Eigen::Vector2d lo = s.a.cwiseMin(s.b) - Eigen::Vector2d::Constant(s.width);
    const Eigen::Vector2d hi = s.a.cwiseMax(s.b) + Eigen::Vector2d::Constant(s.width);
    for (long ix = static_cast<long>(std::floor(lo.x() / cell)); ix <= static_cast<long>(hi.x() / cell); ++ix) {
      for (long iy = static_cast<long>(std::floor(lo.y() / cell)); iy <= static_cast<long>(hi.y() / cell); ++iy) {
        const Eigen::Vector2d c((ix + 0.5) * cell, (iy + 0.5) * cell);
        if (!s.Contains(c) || !seen.insert({ix, iy}).second) continue;
        out.push_back({Eigen::Vector3d(c.x(), c.y(), 0.0), observations});
      }
    }
  }
  return out;
}

TEST(MarkingCodec, RoundTripAndEveryTruncationRefused) {
  MarkingElement e;
  e.kind = MarkingElement::Kind::kLine;
  e.width_m = 0.15f;
  e.observations = 7;
  e.open_end = true;
  e.vertices = {{1e6 + 0.123, -2e5 + 0.456, 61.2}, {1e6 + 10.5, -2e5 + 0.5, 61.3}, {1e6 + 19.9, -2e5 + 1.0, 61.25}};
  const std::vector<std::uint8_t> data = EncodeMarking(e);
  EXPECT_LE(data.size(), 40u);  // 1 mm varints: ~7 bytes for the first vertex, ~4 per 10 m step
  MarkingElement d;
  std::string error;
  ASSERT_TRUE(DecodeMarking(data, &d, &error)) << error;
  EXPECT_EQ(d.kind, e.kind);
  EXPECT_FLOAT_EQ(d.width_m, 0.15f);
  EXPECT_EQ(d.observations, 7);
  EXPECT_FALSE(d.open_start);
  EXPECT_TRUE(d.open_end);
  ASSERT_EQ(d.vertices.size(), 3u);
  for (int i = 0; i < 3; ++i) EXPECT_LE((d.vertices[i] - e.vertices[i]).cwiseAbs().maxCoeff(), 0.0005 + 1e-9);
  EXPECT_EQ(EncodeMarking(d), data);  // the stored form re-encodes to the same bytes
  for (std::size_t n = 0; n < data.size(); ++n) {
    std::vector<std::uint8_t> cut(data.begin(), data.begin() + static_cast<std::ptrdiff_t>(n));
    EXPECT_FALSE(DecodeMarking(cut, &d, &error)) << n;
  }
  std::vector<std::uint8_t> longer = data;
  longer.push_back(0);
  EXPECT_FALSE(DecodeMarking(longer, &d, &error));
  EXPECT_NE(error.find("1 bytes after the last vertex"), std::string::npos) << error;
  std::vector<std::uint8_t> bad = data;
  bad[0] = 9;
  EXPECT_FALSE(DecodeMarking(bad, &d, &error));
  EXPECT_NE(error.find("unsupported format 9"), std::string::npos) << error;
  bad = data;
  bad[1] = 5;
  EXPECT_FALSE(DecodeMarking(bad, &d, &error));
  EXPECT_NE(error.find("unknown kind 5"), std::string::npos) << error;
  // The generic element's box holds the strip (conservatively).
  const GenericElement g = ToGeneric(e, SessionId(3), VertexId());
  EXPECT_EQ(g.layer, kLayer);
  EXPECT_LE(g.box_min.y(), -2e5 + 0.456 - 0.075);
  EXPECT_GE(g.box_max.x(), 1e6 + 19.9 + 0.075);
  EXPECT_EQ(mapdb::EncodedSize(g), static_cast<std::int64_t>(52 + data.size()));
}

TEST(MarkingParameterization, DashesStopLineCrossingAndLines) {
  std::vector<Strip> strips = {
      {{0, 0}, {3, 0}, 0.15},          // a dash
      {{9, 0}, {12, 0}, 0.15},         // the next dash
      {{-20, -3.5}, {25, -3.5}, 0.15},  // an edge line, 45 m ...
      {{14, -0.2}, {14, -3.4}, 0.4},    // ... with a stop line touching it
  };
  for (int k = 0; k < 5; ++k) strips.push_back({{30, 1.0 * k - 2}, {33, 1.0 * k - 2}, 0.5});  // zebra bars
  MarkingMapOptions o;
  MarkingMapSummary summary;
  const std::vector<MarkingElement> elements = ParameterizeMarkings(Cells(strips), o, &summary);
  int patches = 0, lines = 0;
  double line_length = 0;
  for (const MarkingElement& e : elements) {
    if (e.kind == MarkingElement::Kind::kLine) {
      ++lines, line_length += e.Length();
      EXPECT_LE(e.Length(), o.max_element_length_m + 1e-6);
      EXPECT_NEAR(e.width_m, 0.15, 0.06);
      for (const auto& v : e.vertices) EXPECT_NEAR(v.y(), -3.5, 0.05);
      continue;
    }
    ++patches;
    // Each patch is one of the short strips: its ends within 0.15 m of the strip's.
    bool matched = false;
    for (const Strip& s : strips) {
      if ((s.b - s.a).norm() > 6) continue;
      const Eigen::Vector2d a = e.vertices.front().head<2>(), b = e.vertices.back().head<2>();
      // (the stop line's end within the edge line's width belongs to the edge line)
      const bool same = ((a - s.a).norm() < 0.25 && (b - s.b).norm() < 0.25) ||
                        ((a - s.b).norm() < 0.25 && (b - s.a).norm() < 0.25);
      if (same) {
        matched = true;
        EXPECT_NEAR(e.width_m, s.width, 0.12) << s.a.transpose();
      }
    }
    EXPECT_TRUE(matched) << e.vertices.front().transpose() << " -> " << e.vertices.back().transpose();
  }
  EXPECT_EQ(patches, 2 + 1 + 5) << summary.BriefReport();
  EXPECT_EQ(lines, 3);  // 45 m in pieces of at most 20 m
  EXPECT_NEAR(line_length, 45.0, 0.5);
  // The pieces of the line: open ends between them, closed at the line's own ends.
  int open = 0;
  for (const MarkingElement& e : elements) open += e.open_start + e.open_end;
  EXPECT_EQ(open, 4);
}

// ---- multi-session merge: dashes recovered -----------------------------------------------------

// The longest patch of `elements` within 0.3 m of the strip a-b, and how much of a-b it spans.
double SpannedBy(const std::vector<MarkingElement>& elements, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  double best = 0;
  const Eigen::Vector2d u = (b - a).normalized();
  for (const MarkingElement& e : elements) {
    if (e.kind != MarkingElement::Kind::kPatch) continue;
    double lo = 1e9, hi = -1e9;
    bool on = true;
    for (const auto& v : e.vertices) {
      const Eigen::Vector2d d = v.head<2>() - a;
      on = on && std::abs(u.x() * d.y() - u.y() * d.x()) < 0.3;
      lo = std::min(lo, d.dot(u)), hi = std::max(hi, d.dot(u));
    }
    if (on) best = std::max(best, std::min(hi, (b - a).norm()) - std::max(lo, 0.0));
  }
  return best;
}

TEST(MarkingMerge, DashesSplitOrCutShortInOneSessionAreRecoveredFromTheNext) {
  MarkingMapOptions o;
  // Session 1 saw the first dash in two pieces (a 0.6 m gap: a car's shadow), the second cut
  // short by 1 m, missed the third, and the edge line whole.
  const std::vector<Strip> first = {
      {{0, 0}, {1.2, 0}, 0.15}, {{1.8, 0}, {3, 0}, 0.15},  // dash 1, split
      {{9, 0}, {11, 0}, 0.15},                             // dash 2, 2 of 3 m
      {{-5, -3.5}, {25, -3.5}, 0.15},                      // the edge line
  };
  MarkingMapSummary s1;
  const std::vector<MarkingElement> map1 = ParameterizeMarkings(Cells(first), o, &s1);
  ASSERT_EQ(s1.patches, 3) << s1.BriefReport();
  EXPECT_LT(SpannedBy(map1, {0, 0}, {3, 0}), 1.5);
  // Session 2 sees the three dashes whole and the edge line.
  const std::vector<Strip> whole = {
      {{0, 0}, {3, 0}, 0.15}, {{9, 0}, {12, 0}, 0.15}, {{18, 0}, {21, 0}, 0.15}, {{-5, -3.5}, {25, -3.5}, 0.15}};
  MarkingMapSummary s2;
  const std::vector<MarkingElement> added = MergeWithMap(Cells(whole), map1, o, &s2);
  EXPECT_EQ(s2.patches_recovered, 2) << s2.BriefReport();  // dashes 1 and 2, stored whole
  EXPECT_EQ(s2.patches_merged, 0) << s2.BriefReport();
  EXPECT_EQ(s2.lines, 0) << s2.BriefReport();               // the edge line was mapped
  EXPECT_GT(s2.cells_merged, 250) << s2.BriefReport();
  ASSERT_EQ(added.size(), 3u) << s2.BriefReport();
  for (const MarkingElement& e : added) EXPECT_EQ(e.kind, MarkingElement::Kind::kPatch);
  std::vector<MarkingElement> map2 = map1;
  map2.insert(map2.end(), added.begin(), added.end());
  // The map (both sessions) now spans each dash whole, and in the gap of the split one the
  // distance to paint is zero.
  EXPECT_GT(SpannedBy(map2, {0, 0}, {3, 0}), 2.8);
  EXPECT_GT(SpannedBy(map2, {9, 0}, {12, 0}), 2.8);
  EXPECT_GT(SpannedBy(map2, {18, 0}, {21, 0}), 2.8);
  double gap = 1e9;
  for (const auto& e : map2) gap = std::min(gap, DistanceToMarking({1.5, 0}, e));
  EXPECT_EQ(gap, 0.0);
  // Session 3 adds nothing: the map has all of it; and a session that sees only part of a dash
  // the map has whole adds nothing either.
  MarkingMapSummary s3;
  EXPECT_TRUE(MergeWithMap(Cells(whole), map2, o, &s3).empty()) << s3.BriefReport();
  EXPECT_EQ(s3.patches_merged, 3) << s3.BriefReport();
  EXPECT_EQ(s3.patches, 0) << s3.BriefReport();
  MarkingMapSummary s4;
  EXPECT_TRUE(MergeWithMap(Cells({{{19, 0}, {20.5, 0}, 0.15}}), map2, o, &s4).empty()) << s4.BriefReport();
  // Without a map, everything is new.
  MarkingMapSummary s5;
  MergeWithMap(Cells(whole), {}, o, &s5);
  EXPECT_EQ(s5.patches, 3) << s5.BriefReport();
  EXPECT_EQ(s5.patches_merged + s5.patches_recovered, 0) << s5.BriefReport();
}

// ---- map building from a session on disk -------------------------------------------------------

TEST(MarkingMapBuilding, SessionOfScansGivesTheMarkingsAndASecondSessionMerges) {
  const std::vector<Strip> strips = testing::Street(-40, 100, 50.0);
  testing::SessionFixture f = testing::WriteSession("build", strips, 0, 60);
  ASSERT_TRUE(f.error.empty()) << f.error;
  session::SessionReader reader;
  std::string error;
  ASSERT_TRUE(reader.Open(f.dir.string(), &error)) << error;
  plugin::MapBuildInput input;
  input.session = &reader;
  input.vertices = f.vertices;
  input.session_id = SessionId(1);
  testing::RecordingSink sink;
  MarkingMapSummary summary;
  ASSERT_TRUE(BuildMarkingLayer(input, f.rig, {}, {}, &sink, &summary, &error)) << error;
  SCOPED_TRACE(summary.BriefReport());
  EXPECT_EQ(summary.scans, 13);
  EXPECT_EQ(summary.scans_used, 13);
  ASSERT_GT(sink.generic.size(), 5u);
  // Every element lies on a true strip, and the dashes near the drive are there.
  std::vector<MarkingElement> elements;
  for (const GenericElement& g : sink.generic) {
    MarkingElement e;
    ASSERT_TRUE(DecodeMarking(g.data, &e, &error)) << error;
    EXPECT_EQ(g.session, SessionId(1));
    for (const auto& v : e.vertices) {
      double best = 1e9;
      for (const Strip& s : strips) best = std::min(best, PointSegmentDistance(v.head<2>(), s.a, s.b));
      EXPECT_LT(best, 0.15) << v.transpose();
    }
    elements.push_back(e);
  }
  int dashes_found = 0, dashes = 0;
  for (const Strip& s : strips) {
    if ((s.b - s.a).norm() != 3.0 || s.a.x() < 5 || s.b.x() > 70) continue;
    ++dashes;
    for (const MarkingElement& e : elements)
      if (e.kind == MarkingElement::Kind::kPatch &&
          (e.vertices.front().head<2>() - s.a).norm() + (e.vertices.back().head<2>() - s.b).norm() < 0.4)
        ++dashes_found;
  }
  EXPECT_GE(dashes, 6);
  // Dashes ahead are sampled by rings across them; those that ended up with ends more than
  // 0.2 m off (or split) are the rest (measured: 4 of 7).
  EXPECT_GE(dashes_found, dashes / 2);
  EXPECT_GT(summary.stored_bytes, 0);
  EXPECT_GT(16.0 * summary.marking_points / summary.stored_bytes, 100.0);  // compact

  // A second session over the same street: what the map has is left out.
  testing::SessionFixture f2 = testing::WriteSession("merge", strips, 5, 65, -1.6);
  ASSERT_TRUE(f2.error.empty()) << f2.error;
  session::SessionReader reader2;
  ASSERT_TRUE(reader2.Open(f2.dir.string(), &error)) << error;
  testing::MemoryMap existing(sink.generic);
  input.session = &reader2;
  input.vertices = f2.vertices;
  input.session_id = SessionId(2);
  input.existing = &existing;
  testing::RecordingSink sink2;
  MarkingMapSummary summary2;
  ASSERT_TRUE(BuildMarkingLayer(input, f2.rig, {}, {}, &sink2, &summary2, &error)) << error;
  // Cells on the map's lines are dropped before clustering; patches the map covers are left out
  // whole after it (a dash it had only in part is stored whole: MergeWithMap).
  EXPECT_GT(summary2.cells_merged, 0.5 * summary2.cells_kept) << summary2.BriefReport();
  EXPECT_EQ(summary2.lines, 0) << summary2.BriefReport();
  EXPECT_GT(summary2.patches_merged, summary2.patches_recovered) << summary2.BriefReport();
  double new_length = 0;
  for (const GenericElement& g : sink2.generic) {
    MarkingElement e;
    ASSERT_TRUE(DecodeMarking(g.data, &e, &error));
    new_length += e.Length();
  }
  // Only the stretch the first session did not see well (x > 60 + range) adds markings.
  EXPECT_LT(new_length, 0.5 * (summary.line_length_m + summary.patch_length_m)) << summary2.BriefReport();
  fs::remove_all(f.dir);
  fs::remove_all(f2.dir);
}

TEST(MarkingMapBuilding, BrokenScanFilesAreRefusedWithFileAndReason) {
  const std::vector<Strip> strips = testing::Street(-40, 40);
  testing::SessionFixture f = testing::WriteSession("broken", strips, 0, 10);
  ASSERT_TRUE(f.error.empty()) << f.error;
  session::SessionReader reader;
  std::string error;
  ASSERT_TRUE(reader.Open(f.dir.string(), &error)) << error;
  ASSERT_FALSE(reader.lidar_stamps().empty());
  const fs::path bin = f.dir / "lidar" / (ToString(reader.lidar_stamps()[1]) + ".bin");
  plugin::MapBuildInput input;
  input.session = &reader;
  input.vertices = f.vertices;
  testing::RecordingSink sink;
  auto write = [&](const std::string& bytes) {
    std::ofstream(bin, std::ios::binary | std::ios::trunc) << bytes;
  };
  struct Case {
    std::string bytes, expect;
  };
  const float nan_point[4] = {1, std::nanf(""), 0, 0};
  const std::vector<Case> cases = {
      {std::string(20, '\0'), "truncated"},
      {std::string(), "no points"},
      {std::string(reinterpret_cast<const char*>(nan_point), 16), "point 0 is not finite"},
  };
  for (const Case& c : cases) {
    write(c.bytes);
    EXPECT_FALSE(BuildMarkingLayer(input, f.rig, {}, {}, &sink, nullptr, &error));
    EXPECT_NE(error.find(bin.string()), std::string::npos) << error;
    EXPECT_NE(error.find(c.expect), std::string::npos) << error;
  }
  fs::remove_all(f.dir);
}

TEST(MarkingMapBuilding, InterpolatesBetweenVertices) {
  std::vector<MapVertex> v(2);
  v[0].stamp = Stamp(1'000'000'000);
  v[0].T_MB = Pose::FromXYZYaw(0, 0, 0, 0);
  v[1].stamp = Stamp(1'400'000'000);
  v[1].T_MB = Pose::FromXYZYaw(4, 0, 0, 0.2);
  Pose T;
  ASSERT_TRUE(InterpolateVertexPose(v, Stamp(1'100'000'000), 0.1, 0.5, &T));
  EXPECT_NEAR(T.translation().x(), 1.0, 1e-9);
  EXPECT_NEAR(T.yaw(), 0.05, 1e-9);
  EXPECT_FALSE(InterpolateVertexPose(v, Stamp(1'200'000'000), 0.1, 0.3, &T));  // gap too long, none near
  EXPECT_TRUE(InterpolateVertexPose(v, Stamp(1'450'000'000), 0.1, 0.3, &T));   // nearest
  EXPECT_FALSE(InterpolateVertexPose(v, Stamp(1'600'000'000), 0.1, 0.5, &T));
}

}  // namespace
}  // namespace mozard::road_markings
