// MapStore: creation and opening errors, round trips of every element type, every query,
// transactions, removal, statistics, the integrity check and migrations.
#include "mozard/mapdb/map_store.h"

#include <sqlite3.h>

#include <atomic>
#include <chrono>
#include <fstream>
#include <thread>
#include <random>

#include "mozard/mapdb/codec.h"
#include "mozard/mapdb/extract.h"
#include "store_impl.h"
#include "pg.h"
#include "pg_server.h"
#include "test_util.h"
#include "v2_map.h"

namespace mozard::mapdb {
namespace {

using test::Ids;
using test::Landmark;
using test::Road;
using test::Spline;
using test::TempDir;

MapStore NewMap(const std::string& path, double tile = 50.0) {
  MapStore store;
  MapCreateOptions o;
  o.tile_size_m = tile;
  o.name = "test";
  o.geo_reference = GeoReference{49.0, 8.4, 110.0};
  std::string error;
  EXPECT_TRUE(store.Create(path, o, &error)) << error;
  return store;
}

SessionId AddRoad(MapStore& store, const std::string& name, double y, int n,
                  std::vector<VertexId>* ids_out = nullptr) {
  SessionWriter w(&store);
  SessionId id;
  std::vector<VertexId> ids;
  std::string error;
  EXPECT_TRUE(w.AddSession(test::Rec(name, "2019-08-21", {"sunny"}), Road(0, y, 0, n, 1.0), &id,
                           &ids, &error))
      << error;
  for (int i = 0; i + 4 < n; i += 5) {
    CurbSpline s = Spline(i, y + 3);
    s.source_vertex = ids[static_cast<std::size_t>(i)];
    w.AddCurbSpline(s);
    w.AddLandmark(Landmark(i, y + 5));
  }
  EXPECT_TRUE(w.Commit(&error)) << error;
  if (ids_out) *ids_out = ids;
  return id;
}

void RawExec(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  char* msg = nullptr;
  EXPECT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &msg), SQLITE_OK) << (msg ? msg : "");
  sqlite3_free(msg);
  sqlite3_close(db);
}

/// The store's tests run on both backends: an SQLite file and a database of the tests' own
/// PostgreSQL server (pg_server.h; skipped with the reason when it is not installed).
class Store : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    if (pg() && !test::PgTestServer::Get().ok()) {
      GTEST_SKIP() << test::PgTestServer::Get().skip_reason();
    }
  }
  bool pg() const { return GetParam() == "postgresql"; }
  /// A new map location: a file of the test's folder, or a new database.
  std::string Location(const std::string& file) {
    return pg() ? test::PgTestServer::Get().NewDatabase() : dir_.File(file);
  }

 private:
  TempDir dir_;
};

INSTANTIATE_TEST_SUITE_P(Backends, Store, ::testing::Values("sqlite", "postgresql"),
                         [](const auto& info) { return info.param; });

TEST_P(Store, CreateAndReopenKeepsMetadata) {
  const std::string path = Location("m.mzmap");
  { MapStore s = NewMap(path, 75.0); }
  MapStore s;
  std::string error;
  ASSERT_TRUE(s.Open(path, OpenMode::kReadOnly, &error)) << error;
  EXPECT_EQ(s.info().schema_version, kSchemaVersion);
  EXPECT_EQ(s.info().tile_size_m, 75.0);
  EXPECT_EQ(s.info().name, "test");
  ASSERT_TRUE(s.info().geo_reference.has_value());
  EXPECT_EQ(s.info().geo_reference->latitude_deg, 49.0);
  EXPECT_EQ(s.TileOf(-0.1, 74.9).ix, -1);
  EXPECT_EQ(s.TileOf(-0.1, 74.9).iy, 0);
  std::vector<std::string> layers;
  ASSERT_TRUE(s.Layers(&layers, &error));
  EXPECT_EQ(layers, (std::vector<std::string>{"curb_points", "curb_splines", "landmarks"}));
}

TEST(MapStore, CreateRefusesExistingFileBadOptionsAndMissingDirectory) {
  TempDir dir;
  const std::string path = dir.File("m.mzmap");
  { MapStore s = NewMap(path); }
  MapStore s;
  std::string error;
  EXPECT_FALSE(s.Create(path, {}, &error));
  EXPECT_EQ(s.status(), OpenStatus::kExists);
  EXPECT_FALSE(s.Create(dir.File("no/such/dir.mzmap"), {}, &error));
  EXPECT_EQ(s.status(), OpenStatus::kMissingFile);
  MapCreateOptions bad;
  bad.tile_size_m = 0;
  EXPECT_FALSE(s.Create(dir.File("x.mzmap"), bad, &error));
  EXPECT_NE(error.find("tile_size_m"), std::string::npos);
}

TEST(MapStore, OpenReportsMissingNotAMapAndNewerSchema) {
  TempDir dir;
  MapStore s;
  std::string error;
  EXPECT_FALSE(s.Open(dir.File("missing.mzmap"), OpenMode::kReadOnly, &error));
  EXPECT_EQ(s.status(), OpenStatus::kMissingFile);
  EXPECT_NE(error.find("missing.mzmap"), std::string::npos);

  const std::string junk = dir.File("junk.mzmap");
  std::ofstream(junk) << "this is not a database, just some text that is long enough........"
                         "................................................................";
  EXPECT_FALSE(s.Open(junk, OpenMode::kReadWrite, &error));
  EXPECT_EQ(s.status(), OpenStatus::kNotAMap) << error;

  const std::string other = dir.File("other.sqlite");
  RawExec(other, "CREATE TABLE t(x)");
  EXPECT_FALSE(s.Open(other, OpenMode::kReadOnly, &error));
  EXPECT_EQ(s.status(), OpenStatus::kNotAMap) << error;

  const std::string newer = dir.File("newer.mzmap");
  { MapStore m = NewMap(newer); }
  RawExec(newer, "UPDATE schema_version SET version = 99");
  EXPECT_FALSE(s.Open(newer, OpenMode::kReadOnly, &error));
  EXPECT_EQ(s.status(), OpenStatus::kNewerSchema);
  EXPECT_NE(error.find("99"), std::string::npos);
}

TEST_P(Store, EveryElementTypeRoundTrips) {
  MapStore s = NewMap(Location("m.mzmap"));
  SessionWriter w(&s);
  SessionId sid;
  std::vector<VertexId> vids;
  std::string error;
  const auto road = Road(1000.5, -2000.25, 0.3, 10);
  ASSERT_TRUE(
      w.AddSession(test::Rec("a", "2020-01-02", {"rain", "night"}), road, &sid, &vids, &error))
      << error;
  ASSERT_EQ(vids.size(), 10u);
  CurbSpline spline = Spline(1001.0, -1997.0);
  spline.source_vertex = vids[2];
  w.AddCurbSpline(spline);
  const ElementId spline_id = w.last_element_id();
  CurbSpline odd = Spline(1001.0, -1996.0);
  odd.knots = {0, 0, 0, 0, 0.3, 1, 1, 1, 1};  // not uniform: stored knot by knot
  w.AddCurbSpline(odd);
  CurbPoints points;
  points.source_vertex = vids[3];
  points.points = {{1002.f, -1998.f, 0.1f}, {1002.5f, -1998.2f, 0.12f}};
  w.AddCurbPoints(points);
  VisualLandmark lm = Landmark(1003.0, -1999.0, 42);
  lm.descriptors.resize(64, 9);  // two descriptors
  w.AddLandmark(lm);
  GenericElement g;
  g.layer = "poles";
  g.box_min = {1004, -2001, 0};
  g.box_max = {1004.2, -2000.8, 5};
  g.data = {1, 2, 3, 4, 5};
  w.AddGeneric(g);
  EXPECT_TRUE(w.ok()) << w.error();
  ASSERT_TRUE(w.Commit(&error)) << error;

  std::vector<SessionRecord> sessions;
  ASSERT_TRUE(s.Sessions(&sessions, &error));
  ASSERT_EQ(sessions.size(), 1u);
  EXPECT_EQ(sessions[0].name, "a");
  EXPECT_EQ(sessions[0].date, "2020-01-02");
  EXPECT_EQ(sessions[0].conditions, (std::vector<std::string>{"rain", "night"}));
  EXPECT_EQ(sessions[0].vertex_count, 10);
  EXPECT_EQ(sessions[0].element_count, 5);

  std::vector<MapVertex> vertices;
  ASSERT_TRUE(s.SessionVertices(sid, &vertices, &error));
  ASSERT_EQ(vertices.size(), road.size());
  for (std::size_t i = 0; i < road.size(); ++i) {
    EXPECT_EQ(vertices[i].stamp, road[i].stamp);
    EXPECT_EQ(vertices[i].session, sid);
    EXPECT_TRUE(vertices[i].T_MB.isApprox(road[i].T_MB, 1e-12));
  }

  QueryResult r;
  ASSERT_TRUE(s.SessionElements(sid, {}, &r, &error)) << error;
  ASSERT_EQ(r.curb_splines.size(), 2u);
  std::sort(r.curb_splines.begin(), r.curb_splines.end(),
            [](const auto& a, const auto& b) { return a.id < b.id; });
  ASSERT_EQ(r.curb_splines[1].knots.size(), odd.knots.size());
  for (std::size_t i = 0; i < odd.knots.size(); ++i) {
    EXPECT_EQ(r.curb_splines[1].knots[i], static_cast<double>(static_cast<float>(odd.knots[i])));
  }
  const CurbSpline& rs = r.curb_splines[0];
  EXPECT_EQ(rs.id, spline_id);
  EXPECT_EQ(rs.session, sid);
  EXPECT_EQ(rs.source_vertex, vids[2]);
  EXPECT_EQ(rs.degree, 3);
  ASSERT_EQ(rs.control_points.size(), spline.control_points.size());
  for (std::size_t i = 0; i < rs.control_points.size(); ++i) {
    EXPECT_LT((rs.control_points[i] - spline.control_points[i]).norm(), 1e-5);
  }
  ASSERT_EQ(rs.knots.size(), spline.knots.size());
  for (std::size_t i = 0; i < rs.knots.size(); ++i) EXPECT_NEAR(rs.knots[i], spline.knots[i], 1e-7);

  ASSERT_EQ(r.curb_points.size(), 1u);
  EXPECT_EQ(r.curb_points[0].points, points.points);
  EXPECT_EQ(r.curb_points[0].source_vertex, vids[3]);

  ASSERT_EQ(r.landmarks.size(), 1u);
  EXPECT_EQ(r.landmarks[0].position, lm.position);
  EXPECT_EQ(r.landmarks[0].descriptors, lm.descriptors);
  EXPECT_EQ(r.landmarks[0].descriptor_bytes, 32);
  EXPECT_EQ(r.landmarks[0].observation_count, 3);
  EXPECT_FALSE(r.landmarks[0].source_vertex.valid());

  ASSERT_EQ(r.generic.size(), 1u);
  EXPECT_EQ(r.generic[0].layer, "poles");
  EXPECT_EQ(r.generic[0].data, g.data);
  EXPECT_EQ(r.generic[0].box_min, g.box_min);
  EXPECT_EQ(r.generic[0].box_max, g.box_max);

  std::vector<std::string> layers;
  ASSERT_TRUE(s.Layers(&layers, &error));
  EXPECT_NE(std::find(layers.begin(), layers.end(), "poles"), layers.end());
}

TEST_P(Store, DiscQueryFiltersByGeometryLayerAndSession) {
  MapStore s = NewMap(Location("m.mzmap"));
  const SessionId a = AddRoad(s, "a", 0.0, 100);
  const SessionId b = AddRoad(s, "b", 1000.0, 100);
  std::string error;
  QueryResult r;
  ElementQuery q;
  q.disc = {50.0, 4.0, 10.0};
  ASSERT_TRUE(s.Query(q, &r, &error)) << error;
  // Landmarks at (i, 5) for i in {0,5,..}: within 10 m of (50, 4): 41..59 -> 45, 50, 55.
  EXPECT_EQ(r.landmarks.size(), 3u);
  for (const auto& l : r.landmarks) EXPECT_EQ(l.session, a);
  // Splines [i, i+4] x [3, 3.4]: boxes meeting the disc: i in 40..55.
  EXPECT_EQ(r.curb_splines.size(), 4u);
  q.layers = {layers::kLandmarks};
  ASSERT_TRUE(s.Query(q, &r, &error));
  EXPECT_EQ(r.landmarks.size(), 3u);
  EXPECT_TRUE(r.curb_splines.empty());
  q.layers = {"no_such_layer"};
  ASSERT_TRUE(s.Query(q, &r, &error));
  EXPECT_EQ(r.size(), 0u);
  q.layers = {};
  q.sessions = {b};
  ASSERT_TRUE(s.Query(q, &r, &error));
  EXPECT_EQ(r.size(), 0u);
  q.disc = {50.0, 1004.0, 10.0};
  ASSERT_TRUE(s.Query(q, &r, &error));
  EXPECT_EQ(r.landmarks.size(), 3u);
  // The disc meets the square around a box but not the box: (0,5) landmark, disc at (-7,12) r 9.
  q.sessions = {};
  q.disc = {-7.0, 12.0, 9.0};
  q.layers = {layers::kLandmarks};
  ASSERT_TRUE(s.Query(q, &r, &error));
  EXPECT_TRUE(r.landmarks.empty());
  q.disc.radius = 9.9;  // distance from (-7,12) to (0,5) is 9.899
  ASSERT_TRUE(s.Query(q, &r, &error));
  EXPECT_EQ(r.landmarks.size(), 1u);
  q.disc.radius = -1;
  EXPECT_FALSE(s.Query(q, &r, &error));
}

TEST_P(Store, BoxesAreConservativeFarFromTheOrigin) {
  MapStore s = NewMap(Location("m.mzmap"));
  SessionWriter w(&s);
  std::string error;
  ASSERT_TRUE(w.AddSession(test::Rec("far"), Road(123456.789, -98765.4321, 0, 2), nullptr, nullptr,
                           &error));
  w.AddLandmark(Landmark(123456.7891234, -98765.4321987));
  ASSERT_TRUE(w.Commit(&error)) << error;
  QueryResult r;
  ElementQuery q;
  q.disc = {123456.7891234, -98765.4321987 + 1e-6, 1e-6};  // touches the point exactly
  ASSERT_TRUE(s.Query(q, &r, &error));
  EXPECT_EQ(r.landmarks.size(), 1u);
  std::vector<MapVertex> v;
  ASSERT_TRUE(s.VerticesInDisc({123456.789, -98765.4321, 1e-9}, {}, &v, &error));
  EXPECT_EQ(v.size(), 1u);
  CheckReport report;
  ASSERT_TRUE(s.Check(&report, &error));
  EXPECT_TRUE(report.ok);
}

TEST_P(Store, NearVerticesAppliesRadiusYawAndOrder) {
  MapStore s = NewMap(Location("m.mzmap"));
  std::string error;
  {
    SessionWriter w(&s);
    ASSERT_TRUE(w.AddSession(test::Rec("east"), Road(0, 0, 0.0, 21), nullptr, nullptr, &error));
    ASSERT_TRUE(w.Commit(&error));
  }
  SessionId west;
  {
    SessionWriter w(&s);
    ASSERT_TRUE(w.AddSession(test::Rec("west"), Road(20, 0.5, M_PI, 21), &west, nullptr, &error));
    ASSERT_TRUE(w.Commit(&error));
  }
  VertexQuery q;
  q.x = 10.2;
  q.y = 0.0;
  q.radius = 2.0;
  std::vector<MapVertex> v;
  ASSERT_TRUE(s.NearVertices(q, &v, &error));
  EXPECT_EQ(v.size(), 8u);  // east 9,10,11,12; west at x 9,10,11,12 (y 0.5)
  for (std::size_t i = 1; i < v.size(); ++i) {
    const auto& a = v[i - 1].T_MB.translation();
    const auto& b = v[i].T_MB.translation();
    EXPECT_LE(std::hypot(a.x() - q.x, a.y()), std::hypot(b.x() - q.x, b.y()) + 1e-12);
  }
  q.yaw = 0.0;
  q.max_yaw_difference = 0.5;
  ASSERT_TRUE(s.NearVertices(q, &v, &error));
  EXPECT_EQ(v.size(), 4u);
  for (const auto& x : v) EXPECT_NEAR(x.T_MB.yaw(), 0.0, 1e-9);
  q.yaw = 3.0;
  q.max_results = 2;
  ASSERT_TRUE(s.NearVertices(q, &v, &error));
  ASSERT_EQ(v.size(), 2u);
  EXPECT_EQ(v[0].session, west);
  EXPECT_NEAR(v[0].T_MB.translation().x(), 10.0, 1e-9);
}

TEST_P(Store, TileQueryReturnsEverythingMeetingTheTile) {
  MapStore s = NewMap(Location("m.mzmap"), 50.0);
  AddRoad(s, "a", 0.0, 100);
  std::string error;
  QueryResult r;
  ASSERT_TRUE(s.QueryTile({0, 0}, {}, &r, &error));
  // Splines start at 0,5,...,95; those meeting [0,50]: starts 0..50 (50 touches the edge) -> 11.
  EXPECT_EQ(r.curb_splines.size(), 11u);
  EXPECT_EQ(r.landmarks.size(), 11u);
  ASSERT_TRUE(s.QueryTile({1, 0}, {layers::kCurbSplines}, &r, &error));
  EXPECT_EQ(r.curb_splines.size(), 10u);  // starts 50..95 (46 ends at 50: none, 45 ends at 49)
  EXPECT_TRUE(r.landmarks.empty());
  std::vector<TileKey> tiles;
  ASSERT_TRUE(s.Tiles(&tiles, &error));
  EXPECT_EQ(tiles.size(), 2u);
}

TEST_P(Store, AWriterWithoutCommitLeavesNothing) {
  MapStore s = NewMap(Location("m.mzmap"));
  std::string error;
  {
    SessionWriter w(&s);
    ASSERT_TRUE(w.AddSession(test::Rec("gone"), Road(0, 0, 0, 5), nullptr, nullptr, &error));
    w.AddLandmark(Landmark(1, 1));
    GenericElement g;
    g.layer = "temporary_layer";
    g.box_max = {1, 1, 1};
    w.AddGeneric(g);
  }
  std::vector<SessionRecord> sessions;
  ASSERT_TRUE(s.Sessions(&sessions, &error));
  EXPECT_TRUE(sessions.empty());
  std::vector<std::string> layers;
  ASSERT_TRUE(s.Layers(&layers, &error));
  EXPECT_EQ(layers.size(), 3u);  // the layer registered in the transaction is gone too
  CheckReport report;
  ASSERT_TRUE(s.Check(&report, &error));
  EXPECT_TRUE(report.ok);
}

TEST_P(Store, AFailedAddMakesCommitFailAndRollsBack) {
  MapStore s = NewMap(Location("m.mzmap"));
  std::vector<VertexId> other_ids;
  AddRoad(s, "other", 0, 10, &other_ids);
  std::string error;
  SessionWriter w(&s);
  ASSERT_TRUE(w.AddSession(test::Rec("bad"), Road(0, 10, 0, 5), nullptr, nullptr, &error));
  w.AddLandmark(Landmark(1, 1));
  CurbSpline wrong = Spline(0, 0);
  wrong.source_vertex = other_ids[0];  // a vertex of another session
  w.AddCurbSpline(wrong);
  EXPECT_FALSE(w.ok());
  EXPECT_NE(w.error().find("not a vertex of this session"), std::string::npos);
  w.AddLandmark(Landmark(2, 2));  // ignored after the failure
  EXPECT_FALSE(w.Commit(&error));
  SessionRecord r;
  EXPECT_FALSE(s.FindSession("bad", &r, &error));
  EXPECT_TRUE(s.FindSession("other", &r, &error));

  // Invalid elements are refused with a message.
  {
    SessionWriter w2(&s);
    ASSERT_TRUE(w2.AddSession(test::Rec("bad2"), Road(0, 10, 0, 5), nullptr, nullptr, &error));
    CurbSpline few;
    few.control_points = {{0, 0, 0}};
    w2.AddCurbSpline(few);
    EXPECT_FALSE(w2.ok());
  }
  SessionWriter w3(&s);
  std::string e3;
  EXPECT_FALSE(w3.AddSession(test::Rec("other"), Road(0, 0, 0, 2), nullptr, nullptr, &e3));
  EXPECT_NE(e3.find("already"), std::string::npos);
}

TEST_P(Store, UpdateLandmarkAddsObservationsAndDescriptors) {
  MapStore s = NewMap(Location("m.mzmap"));
  AddRoad(s, "a", 0, 10);
  std::string error;
  QueryResult r;
  ElementQuery q;
  q.disc = {0, 5, 0.5};
  ASSERT_TRUE(s.Query(q, &r, &error));
  ASSERT_EQ(r.landmarks.size(), 1u);
  const LandmarkId id = r.landmarks[0].id;
  SessionWriter w(&s);
  ASSERT_TRUE(w.AddSession(test::Rec("b"), Road(0, 0, 0, 3), nullptr, nullptr, &error));
  w.UpdateLandmark(id, 2, std::vector<std::uint8_t>(32, 1));
  EXPECT_TRUE(w.ok()) << w.error();
  w.UpdateLandmark(LandmarkId(987654), 1, {});
  EXPECT_FALSE(w.ok());
  w.Rollback();
  SessionWriter w2(&s);
  ASSERT_TRUE(w2.AddSession(test::Rec("b"), Road(0, 0, 0, 3), nullptr, nullptr, &error));
  w2.UpdateLandmark(id, 2, std::vector<std::uint8_t>(32, 1));
  ASSERT_TRUE(w2.Commit(&error)) << error;
  ASSERT_TRUE(s.Query(q, &r, &error));
  ASSERT_EQ(r.landmarks.size(), 1u);
  EXPECT_EQ(r.landmarks[0].observation_count, 5);
  EXPECT_EQ(r.landmarks[0].descriptors.size(), 64u);
}

// Large enough that PostgreSQL sends its queued rows several times within the session (4 MiB
// batches) and takes element ids in several chunks; the landmark re-observed in the same session
// is still queued when UpdateLandmark reads it.
TEST_P(Store, ALargeSessionWithUpdatesOfItsOwnLandmarksRoundTrips) {
  MapStore s = NewMap(Location("m.mzmap"));
  std::string error;
  SessionWriter w(&s);
  std::vector<VertexId> vertex_ids;
  const auto road = Road(0, 0, 0, 3000, 1.0);
  ASSERT_TRUE(w.AddSession(test::Rec("big"), road, nullptr, &vertex_ids, &error)) << error;
  ASSERT_EQ(vertex_ids.size(), road.size());
  std::map<std::int64_t, VisualLandmark> written;
  std::set<std::int64_t> ids;
  for (int i = 0; i < 30000; ++i) {
    VisualLandmark l = Landmark(0.1 * i, 4.0 + (i % 7));
    l.descriptors.assign(32 * (1 + i % 4), static_cast<std::uint8_t>(i));
    l.source_vertex = vertex_ids[static_cast<std::size_t>(i / 10)];
    w.AddLandmark(l);
    ASSERT_TRUE(w.ok()) << w.error();
    const std::int64_t id = w.last_element_id().value;
    ASSERT_TRUE(ids.insert(id).second) << "id " << id << " given twice";
    if (i % 5000 == 4999) {
      w.UpdateLandmark(LandmarkId(id), 2, std::vector<std::uint8_t>(32, 7));
      ASSERT_TRUE(w.ok()) << w.error();
      l.observation_count += 2;
      l.descriptors.insert(l.descriptors.end(), 32, 7);
    }
    written[id] = l;
  }
  ASSERT_TRUE(w.Commit(&error)) << error;
  QueryResult r;
  ElementQuery q;
  q.disc = {1500, 7, 2000};
  ASSERT_TRUE(s.Query(q, &r, &error)) << error;
  ASSERT_EQ(r.landmarks.size(), written.size());
  for (const VisualLandmark& l : r.landmarks) {
    const auto it = written.find(l.id.value);
    ASSERT_NE(it, written.end()) << l.id.value;
    EXPECT_EQ(l.position, it->second.position);
    EXPECT_EQ(l.descriptors, it->second.descriptors) << l.id.value;
    EXPECT_EQ(l.observation_count, it->second.observation_count) << l.id.value;
    EXPECT_EQ(l.source_vertex, it->second.source_vertex) << l.id.value;
  }
  std::vector<MapVertex> vertices;
  ASSERT_TRUE(s.SessionVertices(r.landmarks[0].session, &vertices, &error)) << error;
  ASSERT_EQ(vertices.size(), road.size());
  for (std::size_t i = 0; i < road.size(); ++i) {
    EXPECT_EQ(vertices[i].id, vertex_ids[i]);
    EXPECT_EQ(vertices[i].T_MB.translation(), road[i].T_MB.translation());
  }
  CheckReport report;
  ASSERT_TRUE(s.Check(&report, &error)) << error;
  EXPECT_TRUE(report.ok) << (report.problems.empty() ? "" : report.problems[0]);
}

TEST_P(Store, RemoveSessionRemovesEverythingOfItOnly) {
  MapStore s = NewMap(Location("m.mzmap"));
  const SessionId a = AddRoad(s, "a", 0, 100);
  const SessionId b = AddRoad(s, "b", 2, 100);
  std::string error;
  ASSERT_TRUE(s.RemoveSession(a, &error)) << error;
  EXPECT_FALSE(s.RemoveSession(a, &error));
  EXPECT_NE(error.find("no session"), std::string::npos);
  QueryResult r;
  ElementQuery q;
  q.disc = {50, 0, 100};
  ASSERT_TRUE(s.Query(q, &r, &error));
  EXPECT_EQ(r.landmarks.size(), 20u);
  for (const auto& l : r.landmarks) EXPECT_EQ(l.session, b);
  std::vector<MapVertex> v;
  ASSERT_TRUE(s.VerticesInDisc(q.disc, {}, &v, &error));
  EXPECT_EQ(v.size(), 100u);
  CheckReport report;
  ASSERT_TRUE(s.Check(&report, &error));
  EXPECT_TRUE(report.ok) << (report.problems.empty() ? "" : report.problems[0]);
}

TEST_P(Store, StatsCountLayersBytesAndKilometres) {
  MapStore s = NewMap(Location("m.mzmap"));
  AddRoad(s, "a", 0, 1001);    // 1 km
  AddRoad(s, "b", 0.5, 1001);  // the same road again
  MapStats stats;
  std::string error;
  ASSERT_TRUE(s.Stats(&stats, &error)) << error;
  ASSERT_EQ(stats.sessions.size(), 2u);
  EXPECT_NEAR(stats.sessions[0].trajectory_km, 1.0, 1e-9);
  EXPECT_NEAR(stats.trajectory_km, 2.0, 1e-9);
  EXPECT_NEAR(stats.road_km, 1.0, 0.02);
  EXPECT_NEAR(stats.sessions[0].road_km, 1.0, 0.02);
  EXPECT_NEAR(stats.sessions[1].road_km, 1.0, 0.02);  // its own road, though another had it
  EXPECT_EQ(stats.vertices, 2002);
  EXPECT_TRUE(stats.bytes_measured);  // Debian's SQLite has dbstat
  for (const auto& l : stats.layers) {
    if (l.layer == layers::kCurbSplines || l.layer == layers::kLandmarks) {
      EXPECT_EQ(l.elements, 400);
      // Payload: exactly the codec's size of what AddRoad wrote.
      std::int64_t expected = 0;
      for (double y : {0.0, 0.5}) {
        for (int i = 0; i + 4 < 1001; i += 5) {
          expected += l.layer == layers::kCurbSplines ? EncodedSize(Spline(i, y + 3))
                                                      : EncodedSize(Landmark(i, y + 5));
        }
      }
      EXPECT_EQ(l.payload_bytes, expected);
      // Rows cost something beyond the payload: ids, indexes, the layer's R*Tree pages.
      EXPECT_GT(l.bytes, l.payload_bytes + 400 * 20);
    } else {
      EXPECT_EQ(l.elements, 0);
    }
  }
  EXPECT_GT(stats.file_bytes, 0);
  EXPECT_GT(stats.tiles, 0);
}

TEST_P(Store, ASessionDrivingARoadThereAndBackCoversItOnce) {
  MapStore s = NewMap(Location("m.mzmap"));
  std::vector<MapVertex> path = Road(0, 0, 0, 501);      // 500 m east
  std::vector<MapVertex> back = Road(500, 1.0, M_PI, 501);  // and back, a lane over
  for (auto& v : back) v.stamp = Stamp(v.stamp.ns + 100000000000ll);
  path.insert(path.end(), back.begin(), back.end());
  std::vector<MapVertex> other = Road(0, 300, 0, 201);  // 200 m of another road
  std::string error;
  for (const auto& [name, vertices] : {std::pair{std::string("loop"), path},
                                       std::pair{std::string("other"), other}}) {
    SessionWriter w(&s);
    ASSERT_TRUE(w.AddSession(test::Rec(name), vertices, nullptr, nullptr, &error)) << error;
    ASSERT_TRUE(w.Commit(&error)) << error;
  }
  MapStats stats;
  ASSERT_TRUE(s.Stats(&stats, &error)) << error;
  ASSERT_EQ(stats.sessions.size(), 2u);
  EXPECT_NEAR(stats.sessions[0].trajectory_km, 1.001, 0.002);  // 500 + 1 + 500 m
  EXPECT_NEAR(stats.sessions[0].road_km, 0.5, 0.01);
  EXPECT_NEAR(stats.sessions[1].road_km, 0.2, 0.01);
  EXPECT_NEAR(stats.road_km, 0.7, 0.015);
}

TEST(MapStore, CheckFindsBrokenIndexesAndIncompleteSessions) {
  TempDir dir;
  const std::string path = dir.File("m.mzmap");
  {
    MapStore s = NewMap(path);
    AddRoad(s, "a", 0, 50);
  }
  std::string error;
  {
    MapStore s;
    ASSERT_TRUE(s.Open(path, OpenMode::kReadOnly, &error));
    CheckReport report;
    ASSERT_TRUE(s.Check(&report, &error));
    EXPECT_TRUE(report.ok);
  }
  RawExec(path,
          "DELETE FROM element_box_1 WHERE id = (SELECT min(id) FROM element_box_1);"
          "UPDATE element_box_3 SET min_x = min_x + 1, max_x = max_x + 1"
          " WHERE id = (SELECT max(id) FROM element_box_3);"
          "PRAGMA foreign_keys = OFF; DELETE FROM vertices WHERE id = 7;");
  MapStore s;
  ASSERT_TRUE(s.Open(path, OpenMode::kReadOnly, &error));
  CheckReport report;
  ASSERT_TRUE(s.Check(&report, &error));
  EXPECT_FALSE(report.ok);
  std::string all;
  for (const auto& p : report.problems) all += p + "\n";
  EXPECT_NE(all.find("no R*Tree box"), std::string::npos) << all;
  EXPECT_NE(all.find("does not contain"), std::string::npos) << all;
  EXPECT_NE(all.find("incomplete"), std::string::npos) << all;
  EXPECT_NE(all.find("R*Tree boxes have no"), std::string::npos) << all;  // vertex 7's box
}

TEST(MapStore, OldSchemaIsMigratedOnReadWriteOpen) {
  TempDir dir;
  const std::string path = dir.File("v1.mzmap");
  {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
    std::string error;
    ASSERT_TRUE(internal::Migrate(db, 0, 1, &error)) << error;
    ASSERT_TRUE(
        internal::Exec(db,
                       "INSERT INTO meta VALUES ('format','mozard-map'),('tile_size_m','100'),"
                       "('origin_x','0'),('origin_y','0'),('name','old'),('created','2020');"
                       "INSERT INTO sessions(id,name,date,conditions,added,vertex_count) VALUES "
                       "(1,'s','','[]','',1);"
                       "INSERT INTO tiles(id,ix,iy) VALUES (1,0,0);"
                       "INSERT INTO vertices(session_id,stamp_ns,x,y,z,qx,qy,qz,qw,tile_id)"
                       " VALUES (1,5,3,4,0,0,0,0.7071067811865476,0.7071067811865476,1);",
                       &error))
        << error;
    sqlite3_close(db);
  }
  MapStore s;
  std::string error;
  EXPECT_FALSE(s.Open(path, OpenMode::kReadOnly, &error));
  EXPECT_NE(error.find("migration"), std::string::npos) << error;
  ASSERT_TRUE(s.Open(path, OpenMode::kReadWrite, &error)) << error;
  EXPECT_EQ(s.info().schema_version, 3);
  VertexQuery q;
  q.x = 3, q.y = 4, q.radius = 0.5, q.yaw = M_PI / 2, q.max_yaw_difference = 0.01;
  std::vector<MapVertex> v;
  ASSERT_TRUE(s.NearVertices(q, &v, &error)) << error;
  EXPECT_EQ(v.size(), 1u);
  CheckReport report;
  ASSERT_TRUE(s.Check(&report, &error));
  EXPECT_TRUE(report.ok) << (report.problems.empty() ? "" : report.problems[0]);
}

/// A spline whose format 1 decoding (anchor + f32 offsets) pokes out of the float-rounded box of
/// its exact geometry, the box versions 1 and 2 stored: the migration must widen that box.
CurbSpline PokingOutOfItsVersion2Box() {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-0.2, 0.0);
  for (int attempt = 0; attempt < 100000; ++attempt) {
    CurbSpline s = Spline(10.123456, 20.654321);  // not on the 1 mm grid: format 1 keeps it
    for (auto& p : s.control_points) p.y() += u(rng), p.z() = u(rng);
    double exact[6], got[6];
    BoundingBox(s, exact);
    const auto bytes = internal::EncodeSplineV1(s);
    CurbSpline d;
    if (!internal::DecodeSpline(bytes.data(), bytes.size(), &d)) break;
    BoundingBox(d, got);
    for (int i = 0; i < 3; ++i) {
      if (got[i] < internal::FloatDown(exact[i]) || got[i + 3] > internal::FloatUp(exact[i + 3])) {
        return s;
      }
    }
  }
  ADD_FAILURE() << "no spline found that pokes out of its box";
  return Spline(10.123456, 20.654321);
}

TEST(MapStore, Version2MapIsMigratedToOneRTreePerLayerAndItsOldPayloadsStayReadable) {
  TempDir dir;
  const std::string path = dir.File("v2.mzmap");
  const CurbSpline spline = PokingOutOfItsVersion2Box();
  CurbPoints points;
  points.points = {{11.1234f, 21.5678f, 0.1f}, {12.f, 22.f, 0.2f}};
  VisualLandmark landmark = Landmark(13, 23, 5);
  GenericElement generic;
  generic.layer = "poles";
  generic.box_min = {14, 24, 0};
  generic.box_max = {14.5, 24.5, 3};
  generic.data = {9, 8, 7};
  test::WriteVersion2Map(path, spline, points, landmark, generic);

  MapStore s;
  std::string error;
  EXPECT_FALSE(s.Open(path, OpenMode::kReadOnly, &error));  // needs the migration first
  ASSERT_TRUE(s.Open(path, OpenMode::kReadWrite, &error)) << error;
  EXPECT_EQ(s.info().schema_version, 3);
  CheckReport report;
  ASSERT_TRUE(s.Check(&report, &error)) << error;
  EXPECT_TRUE(report.ok) << (report.problems.empty() ? "" : report.problems[0]);
  s.Close();
  // The shared R*Tree is gone; each layer has its own with its rows.
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  auto count = [&](const std::string& sql) {
    internal::Statement st(db, sql, &error);
    return st.ok() && st.Step() == SQLITE_ROW ? st.Int(0) : -1;
  };
  EXPECT_EQ(count("SELECT count(*) FROM sqlite_master WHERE name = 'element_box'"), 0);
  for (int layer = 1; layer <= 4; ++layer) {
    EXPECT_EQ(count("SELECT count(*) FROM element_box_" + std::to_string(layer)), 1) << layer;
  }
  sqlite3_close(db);

  ASSERT_TRUE(s.Open(path, OpenMode::kReadOnly, &error)) << error;
  QueryResult r;
  ElementQuery q;
  q.disc = {12, 22, 10};
  ASSERT_TRUE(s.Query(q, &r, &error)) << error;
  ASSERT_EQ(r.curb_splines.size(), 1u);
  for (std::size_t i = 0; i < spline.control_points.size(); ++i) {
    EXPECT_LT((r.curb_splines[0].control_points[i] - spline.control_points[i]).norm(), 1e-5);
  }
  ASSERT_EQ(r.curb_points.size(), 1u);
  EXPECT_EQ(r.curb_points[0].points, points.points);  // format 1: the floats as written
  ASSERT_EQ(r.landmarks.size(), 1u);
  EXPECT_EQ(r.landmarks[0].descriptors, landmark.descriptors);
  EXPECT_EQ(r.landmarks[0].observation_count, 3);
  ASSERT_EQ(r.generic.size(), 1u);
  EXPECT_EQ(r.generic[0].layer, "poles");
  EXPECT_EQ(r.generic[0].data, generic.data);
  q.layers = {"poles"};
  ASSERT_TRUE(s.Query(q, &r, &error)) << error;
  EXPECT_EQ(r.size(), 1u);
  s.Close();
  // New sessions go to the per-layer trees in the new formats, next to the old ones.
  ASSERT_TRUE(s.Open(path, OpenMode::kReadWrite, &error)) << error;
  AddRoad(s, "new", 0, 20);
  ASSERT_TRUE(s.Check(&report, &error)) << error;
  EXPECT_TRUE(report.ok) << (report.problems.empty() ? "" : report.problems[0]);
  ASSERT_TRUE(s.RemoveSession(SessionId(1), &error)) << error;
  ASSERT_TRUE(s.Check(&report, &error)) << error;
  EXPECT_TRUE(report.ok) << (report.problems.empty() ? "" : report.problems[0]);
  q.layers = {};
  q.disc.radius = 30;
  ASSERT_TRUE(s.Query(q, &r, &error)) << error;
  EXPECT_TRUE(r.generic.empty());
  EXPECT_FALSE(r.curb_splines.empty());
}

TEST_P(Store, APluginLayerGetsItsOwnRTreeAndARolledBackRegistrationLeavesNone) {
  const std::string path = Location("m.mzmap");
  MapStore s = NewMap(path);
  std::string error;
  GenericElement g;
  g.layer = "signs";
  g.box_min = {1, 1, 0};
  g.box_max = {2, 2, 1};
  g.data = {1};
  {
    SessionWriter w(&s);
    ASSERT_TRUE(w.AddSession(test::Rec("gone"), Road(0, 0, 0, 3), nullptr, nullptr, &error));
    w.AddGeneric(g);
    ASSERT_TRUE(w.ok()) << w.error();
  }  // rolled back
  std::vector<std::string> layers;
  ASSERT_TRUE(s.Layers(&layers, &error));
  EXPECT_EQ(std::count(layers.begin(), layers.end(), "signs"), 0);
  // A reader opened before the layer existed sees it after the writer commits.
  MapStore reader;
  ASSERT_TRUE(reader.Open(path, OpenMode::kReadOnly, &error)) << error;
  {
    SessionWriter w(&s);
    ASSERT_TRUE(w.AddSession(test::Rec("kept"), Road(0, 0, 0, 3), nullptr, nullptr, &error));
    w.AddGeneric(g);
    w.AddLandmark(Landmark(1.5, 1.5));
    ASSERT_TRUE(w.Commit(&error)) << error;
  }
  ElementQuery q;
  q.disc = {1.5, 1.5, 1};
  q.layers = {"signs"};
  QueryResult r;
  ASSERT_TRUE(reader.Query(q, &r, &error)) << error;
  ASSERT_EQ(r.generic.size(), 1u);
  EXPECT_TRUE(r.landmarks.empty());
  q.layers = {};
  ASSERT_TRUE(reader.Query(q, &r, &error)) << error;
  EXPECT_EQ(r.size(), 2u);
  CheckReport report;
  ASSERT_TRUE(reader.Check(&report, &error)) << error;
  EXPECT_TRUE(report.ok) << (report.problems.empty() ? "" : report.problems[0]);
  bool noted = false;
  for (const auto& n : report.notes) {
    noted = noted || n.find(pg() ? "GiST" : "R*Tree") != std::string::npos;
  }
  EXPECT_TRUE(noted);
}

/// What a query gives, independent of ids: one line per element and vertex, with the session's
/// name, sorted.
std::vector<std::string> Content(const MapStore& store, const Disc& disc) {
  std::vector<SessionRecord> sessions;
  std::string error;
  EXPECT_TRUE(store.Sessions(&sessions, &error)) << error;
  std::map<std::int64_t, std::string> name;
  for (const auto& s : sessions) name[s.id.value] = s.name;
  QueryResult r;
  ElementQuery q;
  q.disc = disc;
  EXPECT_TRUE(store.Query(q, &r, &error)) << error;
  std::vector<std::string> lines;
  char buf[96];
  auto points = [&](std::string line, const auto& pts) {
    for (const auto& p : pts) {
      std::snprintf(buf, sizeof(buf), " %.4f,%.4f,%.4f", double(p[0]), double(p[1]), double(p[2]));
      line += buf;
    }
    return line;
  };
  for (const auto& e : r.curb_splines) {
    std::string line = points("spline " + name[e.session.value], e.control_points);
    for (double k : e.knots) line += " " + std::to_string(k);
    lines.push_back(line + (e.source_vertex.valid() ? " v" : ""));
  }
  for (const auto& e : r.curb_points) lines.push_back(points("points " + name[e.session.value], e.points));
  for (const auto& e : r.landmarks) {
    lines.push_back(points("landmark " + name[e.session.value], std::vector<Eigen::Vector3d>{e.position}) +
                    " obs " + std::to_string(e.observation_count) + " d " +
                    std::to_string(e.descriptors.size()) + (e.source_vertex.valid() ? " v" : ""));
  }
  for (const auto& e : r.generic) {
    lines.push_back(points("generic " + e.layer + " " + name[e.session.value],
                           std::vector<Eigen::Vector3d>{e.box_min, e.box_max}) +
                    " bytes " + std::to_string(e.data.size()));
  }
  std::vector<MapVertex> vertices;
  EXPECT_TRUE(store.VerticesInDisc(disc, {}, &vertices, &error)) << error;
  for (const auto& v : vertices) {
    lines.push_back(points("vertex " + name[v.session.value],
                           std::vector<Eigen::Vector3d>{v.T_MB.translation()}) +
                    " t " + std::to_string(v.stamp.ns));
  }
  std::sort(lines.begin(), lines.end());
  return lines;
}

TEST_P(Store, AnExtractOfABoxAnswersQueriesInsideItLikeTheSource) {
  MapStore s = NewMap(Location("m.mzmap"));
  AddRoad(s, "a", 0.0, 200);
  AddRoad(s, "b", 30.0, 200);
  {
    SessionWriter w(&s);
    std::string error;
    ASSERT_TRUE(w.AddSession(test::Rec("poles"), Road(0, 10, 0, 200), nullptr, nullptr, &error));
    for (int i = 0; i < 200; i += 10) {
      GenericElement g;
      g.layer = "poles";
      g.box_min = {i + 0.1, 12, 0};
      g.box_max = {i + 0.3, 12.2, 4};
      g.data = {static_cast<std::uint8_t>(i)};
      w.AddGeneric(g);
    }
    ASSERT_TRUE(w.Commit(&error)) << error;
  }
  TempDir out_dir;
  const std::string out = out_dir.File("extract.mzmap");
  ExtractSummary summary;
  OpenStatus status;
  std::string error;
  ASSERT_TRUE(ExtractMap(s, {40, -10, 120, 40}, out, &summary, &status, &error)) << error;
  EXPECT_EQ(summary.sessions, 3);
  MapStore e;
  ASSERT_TRUE(e.Open(out, OpenMode::kReadOnly, &error)) << error;
  EXPECT_EQ(e.info().tile_size_m, s.info().tile_size_m);
  ASSERT_TRUE(e.info().geo_reference.has_value());
  for (const Disc& d : {Disc{80, 15, 25}, Disc{45, 0, 5}, Disc{115, 35, 5}, Disc{60, 3, 0.5}}) {
    const auto a = Content(s, d);
    EXPECT_FALSE(a.empty());
    EXPECT_EQ(Content(e, d), a) << d.x << " " << d.y << " " << d.radius;
  }
  // Nothing far outside the box; the extract checks clean.
  EXPECT_TRUE(Content(e, {10, 3, 8}).size() < Content(s, {10, 3, 8}).size());
  EXPECT_TRUE(Content(e, {190, 3, 5}).empty());
  CheckReport report;
  ASSERT_TRUE(e.Check(&report, &error)) << error;
  EXPECT_TRUE(report.ok) << (report.problems.empty() ? "" : report.problems[0]);
  // Bad input: an existing file, a bad box; nothing is left behind.
  EXPECT_FALSE(ExtractMap(s, {40, -10, 120, 40}, out, &summary, &status, &error));
  EXPECT_EQ(status, OpenStatus::kExists);
  EXPECT_FALSE(ExtractMap(s, {40, -10, 20, 40}, out_dir.File("b.mzmap"), &summary, &status, &error));
  EXPECT_NE(error.find("box"), std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(out_dir.File("b.mzmap")));
}

TEST_P(Store, AnExtractAlongARouteAnswersQueriesInsideTheCorridorLikeTheSource) {
  MapStore s = NewMap(Location("m.mzmap"));
  AddRoad(s, "a", 0.0, 200);
  AddRoad(s, "b", 30.0, 200);
  TempDir out_dir;
  const std::string out = out_dir.File("route.mzmap");
  ExtractRoute route;
  route.points = {{20, 0}, {150, 0}, {150, 60}};  // along road a, then across road b
  route.corridor_m = 10;
  ExtractSummary summary;
  OpenStatus status;
  std::string error;
  ASSERT_TRUE(ExtractMap(s, route, out, &summary, &status, &error)) << error;
  EXPECT_EQ(summary.sessions, 2);
  MapStore e;
  ASSERT_TRUE(e.Open(out, OpenMode::kReadOnly, &error)) << error;
  // Discs inside the corridor: the same content.
  for (const Disc& d : {Disc{60, 3, 5}, Disc{148, 30, 8}, Disc{25, 0, 4}, Disc{145, 33, 4}}) {
    const auto a = Content(s, d);
    EXPECT_FALSE(a.empty()) << d.x << " " << d.y;
    EXPECT_EQ(Content(e, d), a) << d.x << " " << d.y << " " << d.radius;
  }
  // Road b away from the route is not in the extract.
  EXPECT_FALSE(Content(s, {60, 32, 2}).empty());
  EXPECT_TRUE(Content(e, {60, 32, 2}).empty());
  CheckReport report;
  ASSERT_TRUE(e.Check(&report, &error)) << error;
  EXPECT_TRUE(report.ok) << (report.problems.empty() ? "" : report.problems[0]);
  route.points.resize(1);
  EXPECT_FALSE(ExtractMap(s, route, out_dir.File("x.mzmap"), &summary, &status, &error));
  EXPECT_NE(error.find("route"), std::string::npos);
}

TEST(MapStore, CheckFindsABoxInTheWrongLayersTree) {
  TempDir dir;
  const std::string path = dir.File("m.mzmap");
  {
    MapStore s = NewMap(path);
    AddRoad(s, "a", 0, 10);
  }
  // Move a landmark's box into the spline tree.
  RawExec(path,
          "INSERT INTO element_box_1 SELECT * FROM element_box_3 WHERE id = "
          "(SELECT min(id) FROM element_box_3);"
          "DELETE FROM element_box_3 WHERE id = (SELECT min(id) FROM element_box_3);");
  MapStore s;
  std::string error;
  ASSERT_TRUE(s.Open(path, OpenMode::kReadOnly, &error)) << error;
  CheckReport report;
  ASSERT_TRUE(s.Check(&report, &error)) << error;
  EXPECT_FALSE(report.ok);
  std::string all;
  for (const auto& p : report.problems) all += p + "\n";
  EXPECT_NE(all.find("have no element (of their layer)"), std::string::npos) << all;
  EXPECT_NE(all.find("elements have no R*Tree box"), std::string::npos) << all;
}

TEST(MapStore, ReadersSeeTheLastCommitWhileAWriterWritesAndLockedWritersReportIt) {
  TempDir dir;
  const std::string path = dir.File("m.mzmap");
  MapStore writer = NewMap(path);
  AddRoad(writer, "first", 0, 20);
  MapStore reader;
  std::string error;
  ASSERT_TRUE(reader.Open(path, OpenMode::kReadOnly, &error)) << error;
  SessionWriter w(&writer);
  ASSERT_TRUE(w.AddSession(test::Rec("second"), Road(0, 5, 0, 20), nullptr, nullptr, &error));
  std::vector<SessionRecord> sessions;
  ASSERT_TRUE(reader.Sessions(&sessions, &error)) << error;
  EXPECT_EQ(sessions.size(), 1u);
  // A second writer times out with kLocked.
  MapStore other;
  ConnectionOptions quick;
  quick.busy_timeout_ms = 50;
  ASSERT_TRUE(other.Open(path, OpenMode::kReadWrite, &error, quick)) << error;
  SessionWriter blocked(&other);
  EXPECT_FALSE(blocked.AddSession(test::Rec("third"), Road(0, 9, 0, 3), nullptr, nullptr, &error));
  EXPECT_EQ(other.status(), OpenStatus::kLocked) << error;
  EXPECT_FALSE(other.RemoveSession(SessionId(1), &error));
  EXPECT_EQ(other.status(), OpenStatus::kLocked);
  const std::int64_t before = reader.DataVersion();
  ASSERT_TRUE(w.Commit(&error)) << error;
  EXPECT_NE(reader.DataVersion(), before);
  ASSERT_TRUE(reader.Sessions(&sessions, &error));
  EXPECT_EQ(sessions.size(), 2u);
}

}  // namespace
}  // namespace mozard::mapdb

namespace mozard::mapdb {
namespace {

// Bad locations of the PostgreSQL backend: each gives the store's status and a message that
// names the location without its password.
TEST(PostgresStore, UnreachableWrongPasswordNoSchemaAndExistingMapAreClearErrors) {
  auto& server = test::PgTestServer::Get();
  if (!server.ok()) GTEST_SKIP() << server.skip_reason();
  MapStore s;
  std::string error;
  // No server on that port (the test server's port + 1 is not ours; 1 is reserved and closed).
  const std::string nowhere = "postgresql://mozard:hunter2@127.0.0.1:1/x?connect_timeout=2";
  EXPECT_FALSE(s.Open(nowhere, OpenMode::kReadOnly, &error));
  EXPECT_EQ(s.status(), OpenStatus::kMissingFile);
  EXPECT_NE(error.find("cannot reach the server"), std::string::npos) << error;
  EXPECT_NE(error.find("postgresql://mozard:***@127.0.0.1:1/x"), std::string::npos) << error;
  EXPECT_EQ(error.find("hunter2"), std::string::npos) << error;

  const std::string db = server.NewDatabase();
  const std::string wrong = server.Url(db.substr(db.rfind('/') + 1), "not-the-password");
  EXPECT_FALSE(s.Open(wrong, OpenMode::kReadWrite, &error));
  EXPECT_EQ(s.status(), OpenStatus::kMissingFile);
  EXPECT_NE(error.find("authentication failed"), std::string::npos) << error;
  EXPECT_EQ(error.find("not-the-password"), std::string::npos) << error;
  EXPECT_FALSE(s.Create(wrong, {}, &error));
  EXPECT_EQ(error.find("not-the-password"), std::string::npos) << error;

  EXPECT_FALSE(s.Open(server.Url("no_such_database"), OpenMode::kReadOnly, &error));
  EXPECT_EQ(s.status(), OpenStatus::kMissingFile);
  EXPECT_NE(error.find("no_such_database"), std::string::npos) << error;

  // A database without the schema is not a map; after Create it is, and a second Create refuses.
  EXPECT_FALSE(s.Open(db, OpenMode::kReadOnly, &error));
  EXPECT_EQ(s.status(), OpenStatus::kNotAMap);
  EXPECT_NE(error.find("not a MOZARD map"), std::string::npos) << error;
  EXPECT_EQ(error.find(test::PgTestServer::kPassword), std::string::npos) << error;
  ASSERT_TRUE(s.Create(db, {}, &error)) << error;
  MapStore again;
  EXPECT_FALSE(again.Create(db, {}, &error));
  EXPECT_EQ(again.status(), OpenStatus::kExists);

  // A newer schema is refused; a read-only open cannot write.
  std::string why;
  ASSERT_TRUE(test::PgTestServer::Exec(db, "UPDATE schema_version SET version = 99", &why)) << why;
  EXPECT_FALSE(again.Open(db, OpenMode::kReadOnly, &error));
  EXPECT_EQ(again.status(), OpenStatus::kNewerSchema);
  ASSERT_TRUE(test::PgTestServer::Exec(db, "UPDATE schema_version SET version = 3", &why)) << why;
  ASSERT_TRUE(again.Open(db, OpenMode::kReadOnly, &error)) << error;
  SessionWriter w(&again);
  EXPECT_FALSE(w.AddSession(test::Rec("a"), Road(0, 0, 0, 3), nullptr, nullptr, &error));
}

// The rows of a session go to the server in batches (COPY): a batch the server refuses (here: a
// layer table another connection holds locked past the busy timeout) fails the session with the
// location and the reason, and leaves nothing of it.
TEST(PostgresStore, ARefusedBatchFailsTheSessionAndLeavesNothing) {
  auto& server = test::PgTestServer::Get();
  if (!server.ok()) GTEST_SKIP() << server.skip_reason();
  const std::string db = server.NewDatabase();
  { MapStore created = NewMap(db); }
  MapStore s;
  std::string error;
  ConnectionOptions c;
  c.busy_timeout_ms = 300;
  ASSERT_TRUE(s.Open(db, OpenMode::kReadWrite, &error, c)) << error;
  PGconn* admin = PQconnectdb(db.c_str());
  ASSERT_EQ(PQstatus(admin), CONNECTION_OK);
  const std::string table = "elements_" + std::to_string(s.impl()->layers_by_name.at(layers::kLandmarks).id);
  auto exec = [&](const std::string& sql) {
    PGresult* r = PQexec(admin, sql.c_str());
    EXPECT_EQ(PQresultStatus(r), PGRES_COMMAND_OK) << PQerrorMessage(admin);
    PQclear(r);
  };
  exec("BEGIN");
  exec("LOCK TABLE " + table + " IN ACCESS EXCLUSIVE MODE");
  SessionWriter w(&s);
  ASSERT_TRUE(w.AddSession(test::Rec("locked"), Road(0, 0, 0, 20), nullptr, nullptr, &error))
      << error;
  for (int i = 0; i < 10; ++i) w.AddLandmark(Landmark(i, 5));
  EXPECT_FALSE(w.Commit(&error));
  EXPECT_EQ(s.status(), OpenStatus::kLocked);
  EXPECT_NE(error.find("adding elements of layer 'landmarks'"), std::string::npos) << error;
  EXPECT_NE(error.find("lock"), std::string::npos) << error;
  EXPECT_NE(error.find("postgresql://mozard:***@"), std::string::npos) << error;
  EXPECT_EQ(error.find(test::PgTestServer::kPassword), std::string::npos) << error;
  exec("ROLLBACK");
  PQfinish(admin);
  std::vector<SessionRecord> sessions;
  ASSERT_TRUE(s.Sessions(&sessions, &error)) << error;
  EXPECT_TRUE(sessions.empty());
  // The connection is usable again: the same session goes in now.
  SessionWriter again(&s);
  ASSERT_TRUE(again.AddSession(test::Rec("locked"), Road(0, 0, 0, 20), nullptr, nullptr, &error))
      << error;
  for (int i = 0; i < 10; ++i) again.AddLandmark(Landmark(i, 5));
  ASSERT_TRUE(again.Commit(&error)) << error;
  QueryResult r;
  ElementQuery q;
  q.disc = {5, 5, 20};
  ASSERT_TRUE(s.Query(q, &r, &error)) << error;
  EXPECT_EQ(r.landmarks.size(), 10u);
}

// Concurrent writers on PostgreSQL: writers in different regions proceed in parallel; writers
// that re-observe the same landmarks are serialized, so no observation is lost.
TEST(PostgresStore, ConcurrentWritersProceedInParallelAndLoseNothing) {
  auto& server = test::PgTestServer::Get();
  if (!server.ok()) GTEST_SKIP() << server.skip_reason();
  const std::string db = server.NewDatabase();
  MapStore base = NewMap(db);
  std::string error;
  std::vector<LandmarkId> shared;  // observed by the base session, re-observed by all others
  {
    SessionWriter w(&base);
    ASSERT_TRUE(w.AddSession(test::Rec("base"), Road(0, 0, 0, 40), nullptr, nullptr, &error));
    for (int i = 0; i < 20; ++i) {
      w.AddLandmark(Landmark(2.0 * i, 5.0));
      shared.push_back(LandmarkId(w.last_element_id().value));
    }
    ASSERT_TRUE(w.Commit(&error)) << error;
  }
  auto open = [&](MapStore* s) {
    std::string e;
    ASSERT_TRUE(s->Open(db, OpenMode::kReadWrite, &e)) << e;
  };
  const std::vector<std::uint8_t> extra(32, 9);
  {
    // Different regions: B commits while A's transaction is open.
    MapStore a, b;
    open(&a);
    open(&b);
    SessionWriter wa(&a), wb(&b);
    ASSERT_TRUE(wa.AddSession(test::Rec("A"), Road(1000, 0, 0, 10), nullptr, nullptr, &error));
    wa.AddCurbSpline(Spline(1000, 3));
    ASSERT_TRUE(wb.AddSession(test::Rec("B"), Road(2000, 0, 0, 10), nullptr, nullptr, &error));
    wb.AddCurbSpline(Spline(2000, 3));
    ASSERT_TRUE(wb.Commit(&error)) << error;
    ASSERT_TRUE(wa.Commit(&error)) << error;
  }
  {
    // The same landmark: D cannot finish while C holds it; after C's commit D adds to it.
    MapStore c, d;
    open(&c);
    open(&d);
    SessionWriter wc(&c);
    ASSERT_TRUE(wc.AddSession(test::Rec("C"), Road(0, 1, 0, 5), nullptr, nullptr, &error));
    wc.UpdateLandmark(shared[0], 1, extra);
    ASSERT_TRUE(wc.ok()) << wc.error();
    std::atomic<bool> done{false};
    bool d_ok = false;
    std::string d_error;
    std::thread t([&] {
      SessionWriter wd(&d);
      d_ok = wd.AddSession(test::Rec("D"), Road(0, 2, 0, 5), nullptr, nullptr, &d_error);
      wd.UpdateLandmark(shared[0], 1, extra);
      d_ok = d_ok && wd.Commit(&d_error);
      done = true;
    });
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    EXPECT_FALSE(done.load());  // waiting for C's lock
    ASSERT_TRUE(wc.Commit(&error)) << error;
    t.join();
    EXPECT_TRUE(d_ok) << d_error;
  }
  // Four writers at once, each in its own region, all re-observing the 20 shared landmarks.
  constexpr int kWriters = 4, kSplines = 50;
  std::atomic<int> ready{0};
  std::vector<std::string> errors(kWriters);
  std::vector<std::thread> threads;
  for (int k = 0; k < kWriters; ++k) {
    threads.emplace_back([&, k] {
      MapStore s;
      std::string& e = errors[static_cast<std::size_t>(k)];
      if (!s.Open(db, OpenMode::kReadWrite, &e)) return;
      SessionWriter w(&s);
      const double x0 = 3000.0 + 1000.0 * k;
      if (!w.AddSession(test::Rec("w" + std::to_string(k)), Road(x0, 0, 0, 100), nullptr,
                        nullptr, &e)) {
        return;
      }
      ready++;
      while (ready.load() < kWriters) std::this_thread::yield();  // all transactions open
      for (int i = 0; i < kSplines; ++i) w.AddCurbSpline(Spline(x0 + 2.0 * i, 3));
      // Each writer re-observes them in its own order (no deadlock: one shared-state lock).
      for (int i = 0; i < 20; ++i) {
        w.UpdateLandmark(shared[static_cast<std::size_t>((i + 5 * k) % 20)], 1,
                         std::vector<std::uint8_t>(32, static_cast<std::uint8_t>(k)));
      }
      if (!w.Commit(&e)) return;
      e = "ok";
    });
  }
  for (auto& t : threads) t.join();
  for (const auto& e : errors) EXPECT_EQ(e, "ok");
  std::vector<SessionRecord> sessions;
  ASSERT_TRUE(base.Sessions(&sessions, &error)) << error;
  EXPECT_EQ(sessions.size(), 9u);
  QueryResult r;
  ASSERT_TRUE(base.SessionElements(sessions[0].id, {layers::kLandmarks}, &r, &error)) << error;
  ASSERT_EQ(r.landmarks.size(), 20u);
  for (const auto& l : r.landmarks) {
    const int extra_observations = kWriters + (l.id == shared[0] ? 2 : 0);
    EXPECT_EQ(l.observation_count, 3 + extra_observations) << l.id.value;
    EXPECT_EQ(l.descriptors.size(), 32u * static_cast<std::size_t>(1 + extra_observations));
  }
  for (int k = 0; k < kWriters; ++k) {
    SessionRecord rec;
    ASSERT_TRUE(base.FindSession("w" + std::to_string(k), &rec, &error));
    ASSERT_TRUE(base.SessionElements(rec.id, {}, &r, &error)) << error;
    EXPECT_EQ(r.curb_splines.size(), static_cast<std::size_t>(kSplines));
  }
  CheckReport report;
  ASSERT_TRUE(base.Check(&report, &error)) << error;
  EXPECT_TRUE(report.ok) << (report.problems.empty() ? "" : report.problems[0]);
}

TEST(PostgresStore, RedactLocationHidesPasswords) {
  EXPECT_EQ(internal::RedactLocation("postgresql://u:secret@h:5432/db"),
            "postgresql://u:***@h:5432/db");
  EXPECT_EQ(internal::RedactLocation("postgresql://h/db?user=u&password=secret&sslmode=require"),
            "postgresql://h/db?user=u&password=***&sslmode=require");
  EXPECT_EQ(internal::RedactLocation("postgresql://u@h/db"), "postgresql://u@h/db");
  EXPECT_EQ(internal::RedactLocation("/maps/a:b@c.mzmap"), "/maps/a:b@c.mzmap");
}

}  // namespace
}  // namespace mozard::mapdb
