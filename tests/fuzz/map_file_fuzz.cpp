// A map file itself: the bytes of a .mzmap (mutated database pages) opened in memory
// (MapStore::OpenImage: the checks of Open, a migration of an old schema), then what
// `mozard-map check` runs (MapStore::Check) and the read path (sessions, layers, stats, radius
// and tile queries, vertices, reference retrieval, a session's elements).
#include <cmath>

#include "fuzz_target.h"
#include "mozard/mapdb/map_store.h"

MOZARD_FUZZ_TARGET(map_file) {
  using namespace mozard;
  using namespace mozard::mapdb;
  MapStore store;
  std::string error;
  if (!store.OpenImage(fuzz::Text(data, size), "fuzz.mzmap", &error)) {
    MOZARD_FUZZ_CHECK(!error.empty());
    MOZARD_FUZZ_CHECK(store.status() != OpenStatus::kOk);
    return 0;
  }
  CheckReport report;
  if (store.Check(&report, &error)) MOZARD_FUZZ_CHECK(report.ok == report.problems.empty());
  std::vector<SessionRecord> sessions;
  store.Sessions(&sessions, &error);
  std::vector<std::string> layers;
  store.Layers(&layers, &error);
  MapStats stats;
  store.Stats(&stats, &error);
  ElementQuery q;
  q.disc = {5, 5, 50};
  QueryResult r;
  if (store.Query(q, &r, &error)) {
    for (const auto& s : r.curb_splines) {
      MOZARD_FUZZ_CHECK(s.degree >= 1);
      MOZARD_FUZZ_CHECK(s.knots.size() == s.control_points.size() + static_cast<size_t>(s.degree) + 1);
    }
    for (const auto& l : r.landmarks) MOZARD_FUZZ_CHECK(l.descriptor_bytes > 0);
  }
  std::vector<TileKey> tiles;
  if (store.Tiles(&tiles, &error) && !tiles.empty()) {
    QueryResult t;
    store.QueryTile(tiles.front(), {}, &t, &error);
  }
  std::vector<MapVertex> vertices;
  store.VerticesInDisc(q.disc, {}, &vertices, &error);
  VertexQuery vq;
  vq.x = 5, vq.y = 5, vq.radius = 50;
  store.NearVertices(vq, &vertices, &error);
  for (const auto& s : sessions) {
    QueryResult e;
    store.SessionElements(s.id, {}, &e, &error);
    store.SessionVertices(s.id, &vertices, &error);
  }
  return 0;
}

#ifndef MOZARD_FUZZ_LIBFUZZER
// The seed corpus' map (tests/fuzz/corpus/map_file/small.mzmap): `mozard_fuzz_regress
// --write-map-seed FILE` writes it. Small pages keep the file (and every fuzz input) small.
#include <sqlite3.h>

namespace mozard::fuzz {

bool WriteMapSeed(const std::string& path, std::string* error) {
  using namespace mozard::mapdb;
  {
    MapStore store;
    MapCreateOptions options;
    options.tile_size_m = 20;
    options.name = "seed";
    if (!store.Create(path, options, error)) return false;
    for (int k = 0; k < 2; ++k) {
      SessionWriter w(&store);
      std::vector<MapVertex> road;
      for (int i = 0; i < 4; ++i) {
        MapVertex v;
        v.stamp = Stamp(1000000000LL * (i + 1));
        v.T_MB = Pose(Eigen::Quaterniond::Identity(), Eigen::Vector3d(5.0 * i, 3.0 * k, 0));
        road.push_back(v);
      }
      SessionRecord rec;
      rec.name = "s" + std::to_string(k);
      rec.conditions = {"sunny"};
      std::vector<VertexId> ids;
      SessionId id;
      if (!w.AddSession(rec, road, &id, &ids, error)) return false;
      CurbSpline s;
      s.degree = 3;
      for (int i = 0; i < 5; ++i) s.control_points.emplace_back(2.0 * i, 1.0 + k, 0.1);
      s.knots = {0, 0, 0, 0, 0.5, 1, 1, 1, 1};
      s.source_vertex = ids[0];
      w.AddCurbSpline(s);
      CurbPoints p;
      p.points = {Eigen::Vector3f(1, 2, 0), Eigen::Vector3f(1.5f, 2, 0)};
      p.source_vertex = ids[1];
      w.AddCurbPoints(p);
      VisualLandmark l;
      l.position = Eigen::Vector3d(4, 6, 2);
      l.descriptor_bytes = 4;
      l.descriptors = {1, 2, 3, 4};
      l.observation_count = 2;
      l.source_vertex = ids[2];
      w.AddLandmark(l);
      GenericElement g;
      g.layer = "poles";
      g.box_min = Eigen::Vector3d(7, 7, 0);
      g.box_max = Eigen::Vector3d(7.2, 7.2, 3);
      g.data = {9, 9};
      w.AddGeneric(g);
      if (!w.Commit(error)) return false;
    }
  }
  // Rewritten with 512-byte pages in rollback-journal mode (OpenImage reads either).
  sqlite3* db = nullptr;
  char* message = nullptr;
  const bool ok = sqlite3_open(path.c_str(), &db) == SQLITE_OK &&
                  sqlite3_exec(db, "PRAGMA journal_mode = DELETE; PRAGMA page_size = 512; VACUUM;",
                               nullptr, nullptr, &message) == SQLITE_OK;
  if (!ok) *error = path + ": " + (message ? message : sqlite3_errmsg(db));
  sqlite3_free(message);
  sqlite3_close(db);
  return ok;
}

}  // namespace mozard::fuzz
#endif
