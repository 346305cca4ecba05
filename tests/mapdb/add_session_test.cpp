// AddSessionToMap: raw curb points from a real session directory, plugin builders, all-or-nothing.
#include "mozard/mapdb/add_session.h"

#include "session_fixture.h"
#include "test_util.h"

namespace mozard::mapdb {
namespace {

using test::TempDir;

MapStore NewMap(const std::string& path) {
  MapStore s;
  std::string error;
  MapCreateOptions o;
  o.tile_size_m = 25;
  EXPECT_TRUE(s.Create(path, o, &error)) << error;
  return s;
}

TEST(AddSessionToMap, StoresVerticesAndVoxelizedCurbPointsTiedToTheirVertex) {
  TempDir dir;
  const std::string sdir = dir.File("drive");
  test::WriteSession(sdir, "drive-1", 40);
  session::SessionReader reader;
  std::string error;
  ASSERT_TRUE(reader.Open(sdir, &error)) << error;
  MapStore store = NewMap(dir.File("m.mzmap"));
  AddSessionSummary summary;
  ASSERT_TRUE(AddSessionToMap(store, reader, reader.ground_truth(), {}, {}, &summary, &error))
      << error;
  EXPECT_EQ(summary.vertices, 40);
  EXPECT_EQ(summary.curb_observations_used, 20);
  EXPECT_EQ(summary.elements, 20);
  EXPECT_EQ(summary.curb_points_stored, 20 * 80);
  SessionRecord rec;
  ASSERT_TRUE(store.FindSession("drive-1", &rec, &error));
  EXPECT_EQ(rec.conditions, (std::vector<std::string>{"sunny", "dry"}));
  std::vector<MapVertex> vertices;
  ASSERT_TRUE(store.SessionVertices(rec.id, &vertices, &error));
  QueryResult r;
  ASSERT_TRUE(store.SessionElements(rec.id, {layers::kCurbPoints}, &r, &error));
  ASSERT_EQ(r.curb_points.size(), 20u);
  for (const auto& c : r.curb_points) {
    auto v = std::find_if(vertices.begin(), vertices.end(),
                          [&](const MapVertex& x) { return x.id == c.source_vertex; });
    ASSERT_NE(v, vertices.end());
    const double x0 = v->T_MB.translation().x();
    for (const auto& p : c.points) {
      EXPECT_GE(p.x(), x0 - 2.0 - 1e-4);
      EXPECT_LE(p.x(), x0 + 2.0);
      EXPECT_NEAR(std::abs(p.y()), 3.5, 1e-5);
      EXPECT_NEAR(p.z(), -1.6, 1e-5);
    }
  }
  // The same session again is refused and changes nothing.
  EXPECT_FALSE(AddSessionToMap(store, reader, reader.ground_truth(), {}, {}, &summary, &error));
  EXPECT_NE(error.find("already"), std::string::npos);
  AddSessionOptions renamed;
  renamed.name = "drive-1-again";
  renamed.min_vertex_spacing_m = 5.0;
  ASSERT_TRUE(AddSessionToMap(store, reader, reader.ground_truth(), {}, renamed, &summary, &error));
  EXPECT_EQ(summary.vertices, 9);  // 0,5,...,35 and the last one
}

TEST(AddSessionToMap, RefusesASessionInAnotherGeoFrameAndKeepsTheMap) {
  TempDir dir;
  const GeoReference map_origin{52.4227, 10.7865, 60.0};
  MapStore store;
  std::string error;
  MapCreateOptions o;
  o.tile_size_m = 25;
  o.geo_reference = map_origin;
  ASSERT_TRUE(store.Create(dir.File("m.mzmap"), o, &error)) << error;
  // Same origin: accepted. 1e-4 deg of latitude (11 m) away: refused, nothing stored.
  test::WriteSession(dir.File("same"), "same", 10, true, map_origin);
  test::WriteSession(dir.File("other"), "other", 10, true,
                     GeoReference{52.4228, 10.7865, 60.0});
  session::SessionReader same, other;
  ASSERT_TRUE(same.Open(dir.File("same"), &error)) << error;
  ASSERT_TRUE(other.Open(dir.File("other"), &error)) << error;
  AddSessionSummary summary;
  ASSERT_TRUE(AddSessionToMap(store, same, same.ground_truth(), {}, {}, &summary, &error)) << error;
  EXPECT_FALSE(AddSessionToMap(store, other, other.ground_truth(), {}, {}, &summary, &error));
  EXPECT_NE(error.find("session.yaml: geo_reference"), std::string::npos) << error;
  EXPECT_NE(error.find("11.1"), std::string::npos) << error;
  SessionRecord rec;
  EXPECT_FALSE(store.FindSession("other", &rec, &error));
  EXPECT_TRUE(store.FindSession("same", &rec, &error)) << error;
}

TEST(AddSessionToMap, SkipsCurbsFarFromAnyPoseAndRejectsBadPoses) {
  TempDir dir;
  const std::string sdir = dir.File("drive");
  test::WriteSession(sdir, "d", 40);
  session::SessionReader reader;
  std::string error;
  ASSERT_TRUE(reader.Open(sdir, &error)) << error;
  MapStore store = NewMap(dir.File("m.mzmap"));
  auto half = reader.ground_truth();
  half.resize(20);  // curbs at poses 22..38 are more than 0.2 s after the last pose (19)
  AddSessionSummary summary;
  ASSERT_TRUE(AddSessionToMap(store, reader, half, {}, {}, &summary, &error)) << error;
  EXPECT_EQ(summary.curb_observations_used, 11);
  EXPECT_EQ(summary.curb_observations_skipped, 9);
  auto twice = reader.ground_truth();
  twice.push_back(twice.back());
  AddSessionOptions o;
  o.name = "other";
  EXPECT_FALSE(AddSessionToMap(store, reader, twice, {}, o, &summary, &error));
  EXPECT_NE(error.find("twice"), std::string::npos);
  EXPECT_FALSE(AddSessionToMap(store, reader, {}, {}, o, &summary, &error));
  o.voxel_size_m = 0;
  EXPECT_FALSE(AddSessionToMap(store, reader, half, {}, o, &summary, &error));
  EXPECT_NE(error.find("voxel_size_m"), std::string::npos);
}

/// A map builder as a modality plugin writes it: splines per curb observation, a generic layer,
/// and a re-observation of the landmark the previous session left.
class TestBuilder : public plugin::ModalityPlugin {
 public:
  bool fail = false;
  std::size_t existing_landmarks = 0;
  std::string name() const override { return "test_builder"; }
  std::vector<plugin::MeasurementType> consumes() const override { return {}; }
  std::vector<plugin::LayerRequest> map_layers() const override { return {}; }
  bool Configure(config::Section&, std::string*) override { return true; }
  bool SetRig(const SensorRig&, std::string*) override { return true; }
  plugin::FrameResult Process(const plugin::Measurement&, const plugin::Prior&,
                              const plugin::MapAccess&) override {
    return {};
  }
  std::string MapBuildReport() const override {
    return "re-observed " + std::to_string(existing_landmarks) + " landmarks";
  }
  bool BuildMapLayers(const plugin::MapBuildInput& in, plugin::MapLayerSink* sink,
                      std::string* error) override {
    const auto lms = in.existing->Landmarks({10, 0, 100});
    existing_landmarks = lms.size();
    for (const auto& l : lms) sink->UpdateLandmark(l.id, 1, {});
    for (const auto& v : in.vertices) {
      CurbSpline s = test::Spline(v.T_MB.translation().x(), 3.5);
      s.source_vertex = v.id;
      sink->AddCurbSpline(s);
    }
    VisualLandmark l = test::Landmark(10, 2);
    l.source_vertex = in.vertices.front().id;
    sink->AddLandmark(l);
    GenericElement g;
    g.layer = "test_poles";
    g.box_min = {1, 1, 0};
    g.box_max = {1.2, 1.2, 3};
    g.data = {42};
    sink->AddGeneric(g);
    if (fail) *error = "the test says no";
    return !fail;
  }
};

TEST(AddSessionToMap, PluginsBuildTheLayersInOneTransaction) {
  TempDir dir;
  test::WriteSession(dir.File("a"), "a", 10);
  test::WriteSession(dir.File("b"), "b", 10);
  session::SessionReader a, b;
  std::string error;
  ASSERT_TRUE(a.Open(dir.File("a"), &error)) << error;
  ASSERT_TRUE(b.Open(dir.File("b"), &error)) << error;
  MapStore store = NewMap(dir.File("m.mzmap"));
  TestBuilder builder;
  AddSessionSummary summary;
  ASSERT_TRUE(AddSessionToMap(store, a, a.ground_truth(), {&builder}, {}, &summary, &error))
      << error;
  EXPECT_EQ(builder.existing_landmarks, 0u);  // its own landmark is not "existing"
  EXPECT_EQ(summary.elements, 12);
  EXPECT_EQ(summary.builders, (std::vector<std::string>{"test_builder"}));
  ASSERT_TRUE(AddSessionToMap(store, b, b.ground_truth(), {&builder}, {}, &summary, &error))
      << error;
  EXPECT_EQ(builder.existing_landmarks, 1u);
  // The builder's own account comes with the summary.
  EXPECT_EQ(summary.builder_reports, (std::vector<std::string>{"re-observed 1 landmarks"}));
  EXPECT_NE(summary.BriefReport().find("\n  test_builder: re-observed 1 landmarks"),
            std::string::npos)
      << summary.BriefReport();
  QueryResult r;
  ElementQuery q;
  q.disc = {10, 2, 0.1};
  ASSERT_TRUE(store.Query(q, &r, &error));
  ASSERT_EQ(r.landmarks.size(), 2u);
  std::sort(r.landmarks.begin(), r.landmarks.end(),
            [](const auto& x, const auto& y) { return x.id < y.id; });
  EXPECT_EQ(r.landmarks[0].observation_count, 4);  // 3 + 1 re-observation by session b

  // A failing builder leaves nothing behind.
  test::WriteSession(dir.File("c"), "c", 10);
  session::SessionReader c;
  ASSERT_TRUE(c.Open(dir.File("c"), &error));
  builder.fail = true;
  EXPECT_FALSE(AddSessionToMap(store, c, c.ground_truth(), {&builder}, {}, &summary, &error));
  EXPECT_NE(error.find("the test says no"), std::string::npos);
  SessionRecord rec;
  EXPECT_FALSE(store.FindSession("c", &rec, &error));
  ASSERT_TRUE(store.Query(q, &r, &error));
  EXPECT_EQ(r.landmarks.size(), 2u);
  CheckReport report;
  ASSERT_TRUE(store.Check(&report, &error));
  EXPECT_TRUE(report.ok);
}

TEST(AddSessionToMap, AnEmptyMapTakesTheFirstSessionsGeoReference) {
  // `mozard-map create MAP` (no --geo) then add-session of a geo-referenced session: without the
  // session's geo-reference the map could not place a GNSS fix, and no localizer initializes.
  TempDir dir;
  const GeoReference origin{52.4227, 10.7865, 60.0};
  test::WriteSession(dir.File("first"), "first", 10, true, origin);
  test::WriteSession(dir.File("other"), "other", 10, true, GeoReference{52.4228, 10.7865, 60.0});
  test::WriteSession(dir.File("plain"), "plain", 10, true);
  session::SessionReader first, other, plain;
  std::string error;
  ASSERT_TRUE(first.Open(dir.File("first"), &error)) << error;
  ASSERT_TRUE(other.Open(dir.File("other"), &error)) << error;
  ASSERT_TRUE(plain.Open(dir.File("plain"), &error)) << error;
  {
    MapStore store = NewMap(dir.File("m.mzmap"));
    ASSERT_FALSE(store.info().geo_reference);
    // A failed add (its builder fails in the transaction) takes nothing, the geo-reference neither.
    TestBuilder failing;
    failing.fail = true;
    AddSessionSummary summary;
    EXPECT_FALSE(AddSessionToMap(store, first, first.ground_truth(), {&failing}, {}, &summary, &error));
    EXPECT_FALSE(store.info().geo_reference);
    MapStore peek;
    ASSERT_TRUE(peek.Open(dir.File("m.mzmap"), OpenMode::kReadOnly, &error)) << error;
    EXPECT_FALSE(peek.info().geo_reference);
    ASSERT_TRUE(AddSessionToMap(store, first, first.ground_truth(), {}, {}, &summary, &error)) << error;
    EXPECT_TRUE(summary.adopted_geo_reference);
    EXPECT_TRUE(summary.note.empty()) << summary.note;
    EXPECT_NE(summary.BriefReport().find("took the session's geo-reference"), std::string::npos);
    ASSERT_TRUE(store.info().geo_reference);
    EXPECT_EQ(store.info().geo_reference->latitude_deg, origin.latitude_deg);
    EXPECT_EQ(store.info().geo_reference->longitude_deg, origin.longitude_deg);
    EXPECT_EQ(store.info().geo_reference->altitude_m, origin.altitude_m);
    // From then on the map's frame is that one: a session 11 m off is refused.
    EXPECT_FALSE(AddSessionToMap(store, other, other.ground_truth(), {}, {}, &summary, &error));
    EXPECT_NE(error.find("session.yaml: geo_reference"), std::string::npos) << error;
  }
  MapStore reopened;
  ASSERT_TRUE(reopened.Open(dir.File("m.mzmap"), OpenMode::kReadOnly, &error)) << error;
  ASSERT_TRUE(reopened.info().geo_reference);  // stored, not only in memory
  EXPECT_EQ(reopened.info().geo_reference->latitude_deg, origin.latitude_deg);

  // A map whose sessions have no geo-reference does not take a later session's (its frame is
  // another): the session is added, with a note that says how to get a usable map.
  MapStore store = NewMap(dir.File("n.mzmap"));
  AddSessionSummary summary;
  ASSERT_TRUE(AddSessionToMap(store, plain, plain.ground_truth(), {}, {}, &summary, &error)) << error;
  EXPECT_FALSE(summary.adopted_geo_reference);
  EXPECT_NE(summary.note.find("neither the map nor the session has a geo-reference"), std::string::npos)
      << summary.note;
  ASSERT_TRUE(AddSessionToMap(store, first, first.ground_truth(), {}, {}, &summary, &error)) << error;
  EXPECT_FALSE(summary.adopted_geo_reference);
  EXPECT_FALSE(store.info().geo_reference);
  EXPECT_NE(summary.note.find("create the map with --geo 52.4227000 10.7865000 60.00"), std::string::npos)
      << summary.note;
}

TEST(VoxelizePoints, KeepsOneCentroidPerVoxel) {
  const std::vector<Eigen::Vector3f> in = {
      {0.01f, 0.01f, 0.0f}, {0.03f, 0.05f, 0.0f}, {0.15f, 0.0f, 0.0f}, {-0.05f, 0.0f, 0.0f}};
  const auto out = VoxelizePoints(in, 0.1);
  ASSERT_EQ(out.size(), 3u);
  EXPECT_NEAR(out[0].x(), 0.02f, 1e-6);
  EXPECT_NEAR(out[0].y(), 0.03f, 1e-6);
  EXPECT_NEAR(out[1].x(), 0.15f, 1e-6);
  EXPECT_NEAR(out[2].x(), -0.05f, 1e-6);
}

}  // namespace
}  // namespace mozard::mapdb
