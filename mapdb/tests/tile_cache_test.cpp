// TileCache: same answers as the store, hits and misses, the byte budget, prefetching ahead, and
// reloading after another connection commits.
#include "mozard/mapdb/tile_cache.h"

#include "pg_server.h"
#include "test_util.h"

namespace mozard::mapdb {
namespace {

using test::Ids;
using test::Landmark;
using test::Road;
using test::Spline;
using test::TempDir;

std::string MakeMapAt(const std::string& path, int sessions) {
  MapStore s;
  MapCreateOptions o;
  o.tile_size_m = 20.0;
  std::string error;
  EXPECT_TRUE(s.Create(path, o, &error)) << error;
  for (int k = 0; k < sessions; ++k) {
    SessionWriter w(&s);
    std::vector<VertexId> ids;
    EXPECT_TRUE(w.AddSession(test::Rec("s" + std::to_string(k)), Road(0, 2.0 * k, 0, 300), nullptr,
                             &ids, &error));
    for (int i = 0; i < 300; i += 3) {
      w.AddCurbSpline(Spline(i, 2.0 * k + 3, 7.0));  // spans tile borders
      w.AddLandmark(Landmark(i + 0.5, 2.0 * k - 4));
      GenericElement g;
      g.layer = "poles";
      g.box_min = {i + 0.1, 2.0 * k + 6, 0};
      g.box_max = {i + 0.3, 2.0 * k + 6.2, 4};
      g.data = {static_cast<std::uint8_t>(i % 256)};
      w.AddGeneric(g);
    }
    EXPECT_TRUE(w.Commit(&error)) << error;
  }
  return path;
}

std::string MakeMap(const TempDir& dir, int sessions = 2) {
  return MakeMapAt(dir.File("m.mzmap"), sessions);
}

/// The cache on either backend: an SQLite file or a database of the tests' PostgreSQL server.
class CacheOnBackends : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    if (GetParam() == "postgresql" && !test::PgTestServer::Get().ok()) {
      GTEST_SKIP() << test::PgTestServer::Get().skip_reason();
    }
  }
  std::string MakeMap(const TempDir& dir, int sessions = 2) {
    return MakeMapAt(GetParam() == "postgresql" ? test::PgTestServer::Get().NewDatabase()
                                                : dir.File("m.mzmap"),
                     sessions);
  }
};
INSTANTIATE_TEST_SUITE_P(Backends, CacheOnBackends, ::testing::Values("sqlite", "postgresql"),
                         [](const auto& info) { return info.param; });

TEST_P(CacheOnBackends, AnswersLikeTheStore) {
  TempDir dir;
  const std::string path = MakeMap(dir);
  MapStore store;
  std::string error;
  ASSERT_TRUE(store.Open(path, OpenMode::kReadOnly, &error));
  TileCache cache;
  ASSERT_TRUE(cache.Open(path, {}, &error)) << error;
  for (double x : {0.0, 19.99, 20.0, 45.5, 150.0, 310.0}) {
    for (double r : {0.5, 5.0, 30.0, 100.0}) {
      ElementQuery q;
      q.disc = {x, 1.0, r};
      QueryResult a, b;
      ASSERT_TRUE(store.Query(q, &a, &error));
      ASSERT_TRUE(cache.Query(q, &b, &error)) << error;
      EXPECT_EQ(Ids(a.curb_splines), Ids(b.curb_splines)) << x << " " << r;
      EXPECT_EQ(Ids(a.landmarks), Ids(b.landmarks)) << x << " " << r;
      EXPECT_EQ(Ids(a.generic), Ids(b.generic)) << x << " " << r;
      std::vector<MapVertex> va;
      ASSERT_TRUE(store.VerticesInDisc(q.disc, {}, &va, &error));
      EXPECT_EQ(Ids(va), Ids(cache.Vertices(q.disc)));
      EXPECT_EQ(Ids(a.landmarks), Ids(cache.Landmarks(q.disc)));
      EXPECT_EQ(Ids(a.generic), Ids(cache.Generic("poles", q.disc)));
    }
  }
  ElementQuery q;
  q.disc = {100, 0, 30};
  q.sessions = {SessionId(2)};
  q.layers = {layers::kLandmarks};
  QueryResult a, b;
  ASSERT_TRUE(store.Query(q, &a, &error));
  ASSERT_TRUE(cache.Query(q, &b, &error));
  EXPECT_FALSE(a.landmarks.empty());
  EXPECT_EQ(Ids(a.landmarks), Ids(b.landmarks));
  EXPECT_TRUE(b.curb_splines.empty());
}

template <typename T>
std::vector<std::int64_t> ViewIds(const std::vector<const T*>& v) {
  std::vector<std::int64_t> ids;
  for (const T* e : v) ids.push_back(e->id.value);
  std::sort(ids.begin(), ids.end());
  return ids;
}

TEST_P(CacheOnBackends, ViewsAnswerLikeTheStoreForEveryIndexGrid) {
  TempDir dir;
  const std::string path = MakeMap(dir, 3);
  MapStore store;
  std::string error;
  ASSERT_TRUE(store.Open(path, OpenMode::kReadOnly, &error));
  for (int cells : {1, 3, 8, 64}) {
    TileCacheOptions o;
    o.index_cells = cells;
    TileCache cache;
    ASSERT_TRUE(cache.Open(path, o, &error)) << error;
    for (double x : {0.0, 2.5, 19.99, 20.0, 37.3, 150.0, 299.0}) {
      for (double y : {-4.0, 1.0, 6.1}) {
        for (double r : {0.0, 0.3, 2.0, 9.0, 45.0}) {
          for (const std::vector<std::string>& layers :
               {std::vector<std::string>{}, std::vector<std::string>{layers::kCurbSplines},
                std::vector<std::string>{"poles", layers::kLandmarks}}) {
            ElementQuery q;
            q.disc = {x, y, r};
            q.layers = layers;
            if (cells == 3 && r == 9.0) q.sessions = {SessionId(2)};
            QueryResult a;
            QueryView v;
            ASSERT_TRUE(store.Query(q, &a, &error));
            ASSERT_TRUE(cache.View(q, &v, &error)) << error;
            EXPECT_EQ(Ids(a.curb_splines), ViewIds(v.curb_splines)) << cells << " " << x << " " << r;
            EXPECT_EQ(Ids(a.landmarks), ViewIds(v.landmarks)) << cells << " " << x << " " << r;
            EXPECT_EQ(Ids(a.generic), ViewIds(v.generic)) << cells << " " << x << " " << r;
            EXPECT_EQ(a.size(), v.size());
          }
        }
      }
    }
  }
  TileCacheOptions bad;
  bad.index_cells = 0;
  TileCache c;
  EXPECT_FALSE(c.Open(path, bad, &error));
  EXPECT_NE(error.find("index_cells"), std::string::npos);
}

TEST(TileCache, AViewKeepsItsTilesWhenTheCacheDropsThem) {
  TempDir dir;
  const std::string path = MakeMap(dir, 1);
  TileCacheOptions o;
  o.layers = {layers::kLandmarks};
  TileCache cache;
  std::string error;
  ASSERT_TRUE(cache.Open(path, o, &error));
  QueryView v;
  ASSERT_TRUE(cache.View({{50, 0, 30}, {layers::kLandmarks}, {}}, &v, &error)) << error;
  ASSERT_FALSE(v.landmarks.empty());
  const std::vector<std::int64_t> ids = ViewIds(v.landmarks);
  {
    MapStore w;
    ASSERT_TRUE(w.Open(path, OpenMode::kReadWrite, &error)) << error;
    SessionWriter sw(&w);
    ASSERT_TRUE(sw.AddSession(test::Rec("new"), Road(0, 0, 0, 3), nullptr, nullptr, &error));
    sw.AddLandmark(Landmark(50, 1));
    ASSERT_TRUE(sw.Commit(&error)) << error;
  }
  EXPECT_TRUE(cache.ReloadIfChanged());
  EXPECT_EQ(cache.stats().tiles, 0);
  EXPECT_EQ(ViewIds(v.landmarks), ids);  // still readable
  for (const VisualLandmark* l : v.landmarks) EXPECT_EQ(l->descriptors.size(), 32u);
  // Layers the cache does not hold: a view cannot serve them, a copying query can.
  EXPECT_FALSE(cache.View({{50, 0, 30}, {}, {}}, &v, &error));
  EXPECT_NE(error.find("does not hold"), std::string::npos);
  QueryResult r;
  ASSERT_TRUE(cache.Query({{50, 0, 30}, {layers::kCurbSplines}, {}}, &r, &error)) << error;
  EXPECT_FALSE(r.curb_splines.empty());
}

TEST(TileCache, ATileIsLoadedOnceWhenAQueryAndThePrefetcherWantItTogether) {
  TempDir dir;
  const std::string path = MakeMap(dir, 2);
  MapStore store;
  std::string error;
  ASSERT_TRUE(store.Open(path, OpenMode::kReadOnly, &error));
  for (int round = 0; round < 20; ++round) {
    TileCacheOptions o;
    o.prefetch_radius_m = 30.0;
    o.min_lookahead_m = 60.0;
    TileCache cache;
    ASSERT_TRUE(cache.Open(path, o, &error));
    const double x = 10.0 + 13.0 * round;
    cache.UpdateVehicle(x, 0, 0.0, 10.0);
    // Right away: the tiles are queued, being loaded, or there already.
    ElementQuery q;
    q.disc = {x + 5.0 * (round % 4), 0, 20};
    QueryResult a, b;
    ASSERT_TRUE(cache.Query(q, &b, &error)) << error;
    ASSERT_TRUE(store.Query(q, &a, &error));
    EXPECT_EQ(Ids(a.landmarks), Ids(b.landmarks));
    EXPECT_EQ(Ids(a.curb_splines), Ids(b.curb_splines));
    cache.WaitForPrefetch();
    const TileCacheStats s = cache.stats();
    // Every tile held was loaded exactly once: by the prefetcher, or by a query that did not
    // wait for the prefetcher.
    EXPECT_EQ(s.prefetched + s.misses - s.waits, s.tiles) << s.BriefReport();
    EXPECT_EQ(s.evicted, 0);
  }
}

TEST(TileCache, CountsHitsAndMissesAndKeepsTheBudget) {
  TempDir dir;
  const std::string path = MakeMap(dir);
  TileCacheOptions o;
  o.background_thread = false;
  TileCache cache;
  std::string error;
  ASSERT_TRUE(cache.Open(path, o, &error));
  cache.Landmarks({50, 0, 5});  // tiles (2,-1), (2,0)
  TileCacheStats s = cache.stats();
  EXPECT_EQ(s.misses, 2);
  EXPECT_EQ(s.hits, 0);
  cache.Landmarks({50, 0, 5});
  s = cache.stats();
  EXPECT_EQ(s.misses, 2);
  EXPECT_EQ(s.hits, 2);
  EXPECT_GT(s.bytes, 0);
  const std::int64_t per_tile = s.bytes / 2;

  TileCache small;
  o.byte_budget = per_tile * 3;
  ASSERT_TRUE(small.Open(path, o, &error));
  for (double x = 10; x < 300; x += 20) small.Landmarks({x, 1, 1});
  s = small.stats();
  EXPECT_LE(s.bytes, o.byte_budget);
  EXPECT_GT(s.evicted, 0);
  EXPECT_LE(s.tiles, 4);
  // Results stay right after evictions.
  EXPECT_EQ(small.Landmarks({10, 0, 50}).size(), cache.Landmarks({10, 0, 50}).size());
}

TEST(TileCache, PrefetchesAlongTheDirectionOfTravel) {
  TempDir dir;
  const std::string path = MakeMap(dir);
  TileCacheOptions o;
  o.prefetch_radius_m = 10.0;
  o.lookahead_s = 4.0;
  o.min_lookahead_m = 0.0;
  TileCache cache;
  std::string error;
  ASSERT_TRUE(cache.Open(path, o, &error));
  cache.UpdateVehicle(50, 0, 0.0, 25.0);  // 100 m ahead along +x
  cache.WaitForPrefetch();
  TileCacheStats s = cache.stats();
  EXPECT_GT(s.prefetched, 5);
  EXPECT_EQ(s.misses, 0);
  cache.Landmarks({140, 0, 5});  // 90 m ahead: already there
  s = cache.stats();
  EXPECT_EQ(s.misses, 0);
  EXPECT_GT(s.hits, 0);
  cache.Landmarks({20, 0, 1});  // behind: not prefetched beyond the radius
  EXPECT_GT(cache.stats().misses, 0);
}

TEST_P(CacheOnBackends, ReloadsWhenAnotherConnectionCommits) {
  TempDir dir;
  const std::string path = MakeMap(dir, 1);
  TileCache cache;
  std::string error;
  ASSERT_TRUE(cache.Open(path, {}, &error));
  const std::size_t before = cache.Landmarks({50, 0, 30}).size();
  EXPECT_FALSE(cache.ReloadIfChanged());
  {
    MapStore w;
    ASSERT_TRUE(w.Open(path, OpenMode::kReadWrite, &error)) << error;
    SessionWriter sw(&w);
    ASSERT_TRUE(sw.AddSession(test::Rec("new"), Road(0, 0, 0, 3), nullptr, nullptr, &error));
    sw.AddLandmark(Landmark(50, 1));
    ASSERT_TRUE(sw.Commit(&error)) << error;
  }
  EXPECT_TRUE(cache.ReloadIfChanged());
  EXPECT_EQ(cache.Landmarks({50, 0, 30}).size(), before + 1);
  EXPECT_EQ(cache.stats().reloads, 1);
  GeoReference g;
  EXPECT_FALSE(cache.GetGeoReference(&g));
  TileCacheOptions bad;
  bad.byte_budget = 0;
  TileCache c2;
  EXPECT_FALSE(c2.Open(path, bad, &error));
  EXPECT_NE(error.find("byte_budget"), std::string::npos);
}

}  // namespace
}  // namespace mozard::mapdb
