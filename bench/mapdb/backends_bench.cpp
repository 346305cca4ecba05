// The map store on both backends, in one run: the same generated street map written to an SQLite
// file and to a PostgreSQL/PostGIS database; radius queries (30 m, all layers) uncached and
// through the tile cache; add-session throughput with 1, 2 and 4 parallel writers.
//
//   mapdb_backends_bench --pg postgresql://user:pw@127.0.0.1:5432/postgres [--km 10]
//                        [--sessions 10] [--queries 2000] [--dir /tmp]
//
// --pg names a server's maintenance database; the benchmark creates (and drops) its own
// databases there (the user needs CREATEDB; PostGIS must be installed). Times are wall clock
// (PostgreSQL's work is in the server process), so the load average is printed beside them.
#include <libpq-fe.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "bench_clock.h"
#include "mozard/mapdb/map_store.h"
#include "mozard/mapdb/tile_cache.h"

namespace mozard::mapdb {
namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

struct Args {
  std::string pg;
  double km = 10;
  int sessions = 10;
  int queries = 2000;
  std::string dir = "/tmp";
};

bool Sql(const std::string& url, const std::string& sql, std::string* error) {
  PGconn* c = PQconnectdb(url.c_str());
  bool ok = PQstatus(c) == CONNECTION_OK;
  if (ok) {
    PGresult* r = PQexec(c, sql.c_str());
    ok = PQresultStatus(r) == PGRES_COMMAND_OK;
    PQclear(r);
  }
  if (!ok) *error = PrintableLocation(url) + ": " + PQerrorMessage(c);
  PQfinish(c);
  return ok;
}

/// The URL of another database on the same server (the path after the authority replaced).
std::string DatabaseUrl(const std::string& base, const std::string& name) {
  const std::size_t scheme = base.find("://") + 3;
  const std::size_t slash = base.find('/', scheme);
  const std::size_t query = base.find('?', scheme);
  const std::string authority = base.substr(0, slash == std::string::npos ? query : slash);
  return authority + "/" + name + (query == std::string::npos ? "" : base.substr(query));
}

/// One session driving streets [first, last) (1 km each, 50 m apart) with a vertex every 2 m,
/// a landmark per metre and a curb spline every 20 m on each side.
bool AddSession(MapStore* store, const std::string& name, int first, int last, unsigned seed,
                std::int64_t* rows, std::string* error) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.05);
  std::vector<MapVertex> vertices;
  for (int s = first; s < last; ++s) {
    for (int i = 0; i < 500; ++i) {
      MapVertex v;
      v.stamp = Stamp(static_cast<std::int64_t>(vertices.size()) * 100000000ll);
      v.T_MB = Pose::FromXYZYaw(2.0 * i, 50.0 * s + noise(rng), 0, 0);
      vertices.push_back(v);
    }
  }
  SessionWriter w(store);
  SessionRecord record;
  record.name = name;
  std::vector<VertexId> ids;
  if (!w.AddSession(record, vertices, nullptr, &ids, error)) return false;
  for (int s = first; s < last; ++s) {
    const double y = 50.0 * s;
    for (int m = 0; m < 1000; ++m) {
      VisualLandmark l;
      l.position = {m + 0.5, y + (m % 2 ? 8.0 : -8.0) + noise(rng), 3.0};
      l.descriptor_bytes = 32;
      l.descriptors.assign(32, static_cast<std::uint8_t>(m));
      l.observation_count = 3;
      w.AddLandmark(l);
    }
    for (int m = 0; m < 1000; m += 20) {
      for (double side : {-4.0, 4.0}) {
        CurbSpline c;
        c.degree = 3;
        for (int k = 0; k < 6; ++k) c.control_points.emplace_back(m + 4.0 * k, y + side, 0.1);
        c.knots = {0, 0, 0, 0, 1.0 / 3, 2.0 / 3, 1, 1, 1, 1};
        c.source_vertex = ids[static_cast<std::size_t>((s - first) * 500 + m / 2)];
        w.AddCurbSpline(c);
      }
    }
  }
  *rows = static_cast<std::int64_t>(vertices.size()) + w.elements_written();
  return w.Commit(error);
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(p * static_cast<double>(v.size())))];
}

struct Row {
  std::string what;
  double sqlite_p50, sqlite_p99, pg_p50, pg_p99;
};

int Run(const Args& a) {
  const int streets = static_cast<int>(a.km);
  const std::string file = a.dir + "/mozard_backends_bench.mzmap";
  const std::string db_name = "mozard_backends_bench";
  const std::string pg = DatabaseUrl(a.pg, db_name);
  std::string error;
  std::filesystem::remove(file);
  Sql(a.pg, "DROP DATABASE IF EXISTS " + db_name, &error);
  if (!Sql(a.pg, "CREATE DATABASE " + db_name, &error)) {
    std::fprintf(stderr, "%s\n", error.c_str());
    return 1;
  }
  std::printf("backends benchmark: %d km of road, %d sessions, SQLite %s, PostgreSQL %s\n",
              streets, a.sessions, file.c_str(), PrintableLocation(pg).c_str());
  std::printf("load average at the start: %s\n", bench::LoadAverage().c_str());
  // ---- the same map on both backends
  double write_s[2] = {0, 0};
  std::int64_t rows = 0;
  const std::string locations[2] = {file, pg};
  for (int b = 0; b < 2; ++b) {
    MapStore store;
    MapCreateOptions o;
    o.tile_size_m = 100;
    if (!store.Create(locations[b], o, &error)) {
      std::fprintf(stderr, "%s\n", error.c_str());
      return 1;
    }
    const auto t0 = Clock::now();
    rows = 0;
    for (int k = 0; k < a.sessions; ++k) {
      std::int64_t n = 0;
      if (!AddSession(&store, "s" + std::to_string(k), 0, streets, 100u + k, &n, &error)) {
        std::fprintf(stderr, "%s\n", error.c_str());
        return 1;
      }
      rows += n;
    }
    write_s[b] = Seconds(t0, Clock::now());
  }
  std::printf("written: %lld rows per backend; SQLite %.1f s (%.0f rows/s), PostgreSQL %.1f s "
              "(%.0f rows/s)\n",
              static_cast<long long>(rows), write_s[0], rows / write_s[0], write_s[1],
              rows / write_s[1]);
  // ---- queries: 30 m discs at random places on the streets
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> ux(0, 1000);
  std::uniform_int_distribution<int> us(0, streets - 1);
  std::vector<Disc> discs;
  for (int i = 0; i < a.queries; ++i) discs.push_back({ux(rng), 50.0 * us(rng), 30.0});
  std::vector<Row> table;
  std::vector<double> times[2][2];  // backend, uncached / cached
  std::size_t found[2] = {0, 0};
  for (int b = 0; b < 2; ++b) {
    MapStore store;
    if (!store.Open(locations[b], OpenMode::kReadOnly, &error)) {
      std::fprintf(stderr, "%s\n", error.c_str());
      return 1;
    }
    for (const Disc& d : discs) {
      ElementQuery q;
      q.disc = d;
      QueryResult r;
      const auto t0 = Clock::now();
      if (!store.Query(q, &r, &error)) {
        std::fprintf(stderr, "%s\n", error.c_str());
        return 1;
      }
      times[b][0].push_back(Seconds(t0, Clock::now()) * 1e6);
      found[b] += r.size();
    }
    TileCache cache;
    TileCacheOptions co;
    co.background_thread = false;
    co.byte_budget = std::size_t(2) << 30;  // everything stays: the cached pass only hits
    if (!cache.Open(locations[b], co, &error)) {
      std::fprintf(stderr, "%s\n", error.c_str());
      return 1;
    }
    for (int pass = 0; pass < 2; ++pass) {
      for (const Disc& d : discs) {
        ElementQuery q;
        q.disc = d;
        QueryResult r;
        const auto t0 = Clock::now();
        if (!cache.Query(q, &r, &error)) {
          std::fprintf(stderr, "%s\n", error.c_str());
          return 1;
        }
        if (pass == 1) times[b][1].push_back(Seconds(t0, Clock::now()) * 1e6);
      }
    }
  }
  if (found[0] != found[1]) {
    std::fprintf(stderr, "the backends answered differently: %zu vs %zu elements\n", found[0],
                 found[1]);
    return 1;
  }
  table.push_back({"30 m query, all layers, uncached (R*Tree / GiST)", Percentile(times[0][0], 0.5),
                   Percentile(times[0][0], 0.99), Percentile(times[1][0], 0.5),
                   Percentile(times[1][0], 0.99)});
  table.push_back({"30 m query, all layers, tile cache (tiles held)", Percentile(times[0][1], 0.5),
                   Percentile(times[0][1], 0.99), Percentile(times[1][1], 0.5),
                   Percentile(times[1][1], 0.99)});
  std::printf("\n%-52s %10s %10s %10s %10s\n", "query (wall time, microseconds)", "SQLite p50",
              "SQLite p99", "PG p50", "PG p99");
  for (const Row& r : table) {
    std::printf("%-52s %10.1f %10.1f %10.1f %10.1f\n", r.what.c_str(), r.sqlite_p50, r.sqlite_p99,
                r.pg_p50, r.pg_p99);
  }
  std::printf("(%zu queries each, %.1f elements per query)\n", discs.size(),
              static_cast<double>(found[0]) / static_cast<double>(discs.size()));
  // ---- add-session throughput with 1, 2, 4 parallel writers (each its own 2 km region)
  std::printf("\n%-10s %22s %22s\n", "writers", "SQLite rows/s", "PostgreSQL rows/s");
  for (int writers : {1, 2, 4}) {
    double rate[2] = {0, 0};
    for (int b = 0; b < 2; ++b) {
      std::atomic<std::int64_t> written{0};
      std::atomic<bool> failed{false};
      std::vector<std::thread> threads;
      const auto t0 = Clock::now();
      for (int k = 0; k < writers; ++k) {
        threads.emplace_back([&, k] {
          MapStore s;
          ConnectionOptions c;
          c.busy_timeout_ms = 600000;  // SQLite: the writers take turns
          std::string e;
          std::int64_t n = 0;
          const int first = streets + 10 + 2 * (k + 4 * writers);
          if (!s.Open(locations[b], OpenMode::kReadWrite, &e, c) ||
              !AddSession(&s, "w" + std::to_string(writers) + "_" + std::to_string(k), first,
                          first + 2, 900u + k, &n, &e)) {
            std::fprintf(stderr, "writer %d: %s\n", k, e.c_str());
            failed = true;
          }
          written += n;
        });
      }
      for (auto& t : threads) t.join();
      if (failed) return 1;
      rate[b] = static_cast<double>(written.load()) / Seconds(t0, Clock::now());
    }
    std::printf("%-10d %22.0f %22.0f\n", writers, rate[0], rate[1]);
  }
  std::printf("\nload average at the end: %s\n", bench::LoadAverage().c_str());
  std::filesystem::remove(file);
  std::filesystem::remove(file + "-wal");
  std::filesystem::remove(file + "-shm");
  Sql(a.pg, "DROP DATABASE IF EXISTS " + db_name, &error);
  return 0;
}

}  // namespace
}  // namespace mozard::mapdb

int main(int argc, char** argv) {
  mozard::mapdb::Args a;
  CLI::App app{"The map store on SQLite and on PostgreSQL/PostGIS, side by side"};
  app.add_option("--pg", a.pg, "A PostgreSQL server's maintenance database URL")->required();
  app.add_option("--km", a.km, "Road length [km] (1 km streets)")->check(CLI::Range(1, 1000));
  app.add_option("--sessions", a.sessions, "Sessions (each drives every street)")
      ->check(CLI::Range(1, 100));
  app.add_option("--queries", a.queries, "Queries per variant")->check(CLI::PositiveNumber);
  app.add_option("--dir", a.dir, "Folder of the SQLite file")->check(CLI::ExistingDirectory);
  CLI11_PARSE(app, argc, argv);
  if (!mozard::mapdb::IsDatabaseUrl(a.pg)) {
    std::fprintf(stderr, "--pg: not a postgresql:// URL\n");
    return 2;
  }
  return mozard::mapdb::Run(a);
}
