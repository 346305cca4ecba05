// mapdb benchmark: generates a street-network map (default 100 km of road, 10 sessions,
// 1e6 landmarks, 1e5 curb splines), then measures radius queries (30 m, 100 m) through the tile
// cache and uncached (R*Tree), next to a baseline that finds elements through the B-tree index of
// their tile instead of the R*Tree; inserts per second, file size and bytes per km per layer.
//
//   mapdb_bench [--km 100] [--sessions 10] [--out /tmp/mapdb_bench.mzmap] [--queries 2000]
//               [--speed 10] [--time-scale 20] [--keep] [--reuse]
//
// The drive through the tile cache is paced: one query per metre at --speed m/s, run
// --time-scale times faster than real time (0: as fast as the queries go, which outruns any
// prefetcher). Queries that missed the cache (loaded a tile in the caller) are reported apart.
#include <sqlite3.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "mozard/mapdb/map_store.h"
#include "mozard/mapdb/tile_cache.h"

namespace mozard::mapdb {
namespace {

using Clock = std::chrono::steady_clock;

/// CPU time of this thread [us]: what a query costs, whatever else runs on the machine.
double ThreadCpuUs() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) * 1e6 + static_cast<double>(t.tv_nsec) * 1e-3;
}

double Seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

struct Args {
  double km = 100.0;
  int sessions = 10;
  double landmarks_per_m = 1.0;   ///< per session and metre of road
  double spline_length_m = 20.0;  ///< curb splines on both sides of every street
  double vertex_spacing_m = 2.0;
  double tile_size_m = 100.0;
  int queries = 2000;
  double speed_mps = 10.0;   ///< the simulated vehicle
  double time_scale = 20.0;  ///< the drive runs this many times faster than real time; 0: no pacing
  std::string out = "/tmp/mapdb_bench.mzmap";
  bool keep = false;
  bool reuse = false;
};

/// A square grid of streets: n lines east-west and n north-south, each `length` long.
struct Streets {
  int n = 0;
  double length = 0, spacing = 0;
  /// A point `s` metres along street `i` (i < n: east-west at y = i * spacing; else north-south).
  Eigen::Vector2d At(int i, double s, double* heading) const {
    if (i < n) {
      *heading = 0.0;
      return {s, i * spacing};
    }
    *heading = M_PI / 2;
    return {(i - n) * spacing, s};
  }
};

Streets MakeStreets(double km) {
  // 2 n lines of length L = (n - 1) * spacing; pick n so that blocks are ~130 m.
  Streets s;
  s.spacing = 130.0;
  s.n = std::max(2, static_cast<int>(std::round(0.5 + std::sqrt(km * 1000.0 / (2 * s.spacing)))));
  s.length = km * 1000.0 / (2.0 * s.n);
  s.spacing = s.length / (s.n - 1);
  return s;
}

struct Percentiles {
  double p50 = 0, p99 = 0, max = 0, mean = 0;
  std::size_t n = 0;
};

std::string LoadAverage() {
  std::FILE* f = std::fopen("/proc/loadavg", "r");
  char buf[128] = "?";
  if (f) {
    if (!std::fgets(buf, sizeof(buf), f)) buf[0] = 0;
    std::fclose(f);
  }
  std::string s(buf);
  while (!s.empty() && (s.back() == '\n')) s.pop_back();
  return s;
}

/// Zigzag varint (the map's payload format 2).
bool ReadSigned(const std::uint8_t*& p, const std::uint8_t* end, std::int64_t* v) {
  std::uint64_t u = 0;
  for (int shift = 0; shift < 64 && p < end; shift += 7) {
    const std::uint8_t b = *p++;
    u |= static_cast<std::uint64_t>(b & 0x7f) << shift;
    if (!(b & 0x80)) {
      *v = static_cast<std::int64_t>(u >> 1) ^ -static_cast<std::int64_t>(u & 1);
      return true;
    }
  }
  return false;
}

Percentiles Summarize(std::vector<double> us) {
  Percentiles p;
  if (us.empty()) return p;
  std::sort(us.begin(), us.end());
  p.n = us.size();
  p.max = us.back();
  p.p50 = us[us.size() / 2];
  p.p99 =
      us[std::min(us.size() - 1, static_cast<std::size_t>(0.99 * static_cast<double>(us.size())))];
  for (double u : us) p.mean += u;
  p.mean /= static_cast<double>(us.size());
  return p;
}

/// Baseline: elements found through the B-tree index of their tile (tile of the box centre), with
/// the tiles around the disc widened by one tile for elements that stick out.
class TileIndexBaseline {
 public:
  bool Open(const std::string& path, double tile, std::string* error) {
    tile_ = tile;
    if (sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK ||
        sqlite3_prepare_v2(
            db_,
            "SELECT e.id, e.layer_id, e.data FROM tiles t JOIN elements e ON"
            " e.tile_id = t.id WHERE t.ix BETWEEN ?1 AND ?2 AND t.iy BETWEEN ?3 AND ?4",
            -1, &st_, nullptr) != SQLITE_OK) {
      *error = sqlite3_errmsg(db_);
      return false;
    }
    sqlite3_exec(db_, "PRAGMA cache_size = -16384", nullptr, nullptr, nullptr);
    return true;
  }
  ~TileIndexBaseline() {
    sqlite3_finalize(st_);
    sqlite3_close(db_);
  }
  /// Counts elements whose decoded position lies within the disc plus the margin of a spline.
  std::size_t Query(const Disc& d) {
    auto idx = [&](double v) { return static_cast<std::int64_t>(std::floor(v / tile_)); };
    sqlite3_bind_int64(st_, 1, idx(d.x - d.radius) - 1);
    sqlite3_bind_int64(st_, 2, idx(d.x + d.radius) + 1);
    sqlite3_bind_int64(st_, 3, idx(d.y - d.radius) - 1);
    sqlite3_bind_int64(st_, 4, idx(d.y + d.radius) + 1);
    std::size_t n = 0;
    while (sqlite3_step(st_) == SQLITE_ROW) {
      const auto* p = static_cast<const std::uint8_t*>(sqlite3_column_blob(st_, 2));
      const int size = sqlite3_column_bytes(st_, 2);
      double x = 0, y = 0;
      if (size >= 4 && p[0] == 2) {  // format 2 spline: u8 x3 header, varint n, first point (mm)
        const std::uint8_t* q = p + 3;
        const std::uint8_t* end = p + size;
        std::int64_t n = 0, qx = 0, qy = 0;
        if (!ReadSigned(q, end, &n) || !ReadSigned(q, end, &qx) || !ReadSigned(q, end, &qy)) {
          continue;
        }
        x = 1e-3 * static_cast<double>(qx);
        y = 1e-3 * static_cast<double>(qy);
      } else {
        if (size < 28) continue;
        // Format 1: a double position after 4 (landmark) or 12 (spline) bytes.
        const int off = sqlite3_column_int64(st_, 1) == 3 ? 4 : 12;
        std::memcpy(&x, p + off, 8);
        std::memcpy(&y, p + off + 8, 8);
      }
      if (std::hypot(x - d.x, y - d.y) <= d.radius + 25.0) ++n;
    }
    sqlite3_reset(st_);
    return n;
  }

 private:
  sqlite3* db_ = nullptr;
  sqlite3_stmt* st_ = nullptr;
  double tile_ = 100;
};

int Run(const Args& a) {
  std::printf(
      "mapdb benchmark: %.0f km of road, %d sessions, %.2f landmarks/m/session, "
      "%.0f m curb splines, tile %.0f m, file %s\n",
      a.km, a.sessions, a.landmarks_per_m, a.spline_length_m, a.tile_size_m, a.out.c_str());
  const bool reuse = a.reuse && std::filesystem::exists(a.out);
  if (!reuse) {
    std::filesystem::remove(a.out);
    std::filesystem::remove(a.out + "-wal");
    std::filesystem::remove(a.out + "-shm");
  }
  const Streets streets = MakeStreets(a.km);
  std::string error;
  MapStore store;
  MapCreateOptions co;
  co.tile_size_m = a.tile_size_m;
  co.name = "bench";
  if (reuse ? !store.Open(a.out, OpenMode::kReadWrite, &error) : !store.Create(a.out, co, &error)) {
    std::fprintf(stderr, "%s\n", error.c_str());
    return 1;
  }
  // ---- generation
  // --------------------------------------------------------------------------------
  std::mt19937_64 rng(42);
  std::normal_distribution<double> noise(0.0, 0.03);
  std::uniform_real_distribution<double> side(5.0, 15.0), height(0.5, 8.0);
  std::int64_t elements = 0, vertices = 0, spline_pieces = 0;
  std::int64_t n_landmarks = 0, n_splines = 0;
  const auto t0 = Clock::now();
  for (int k = 0; k < (reuse ? 0 : a.sessions); ++k) {
    SessionWriter w(&store);
    std::vector<MapVertex> path;
    for (int i = 0; i < 2 * streets.n; ++i) {
      const bool reverse = i % 2 == 1;
      for (double s = 0; s <= streets.length; s += a.vertex_spacing_m) {
        double heading;
        const double along = reverse ? streets.length - s : s;
        const Eigen::Vector2d p = streets.At(i, along, &heading);
        MapVertex v;
        v.stamp = Stamp(static_cast<std::int64_t>(path.size()) * 100000000ll);
        v.T_MB =
            Pose::FromXYZYaw(p.x() + 0.3 * k, p.y() + 0.3 * k, 0, heading + (reverse ? M_PI : 0));
        path.push_back(v);
      }
    }
    std::vector<VertexId> ids;
    if (!w.AddSession(
            SessionRecord{
                SessionId(), "bench-" + std::to_string(k), "2019-08-21", {"synthetic"}, "", 0, 0},
            path, nullptr, &ids, &error)) {
      std::fprintf(stderr, "%s\n", error.c_str());
      return 1;
    }
    vertices += static_cast<std::int64_t>(path.size());
    const double per_vertex = a.vertex_spacing_m;
    for (int i = 0; i < 2 * streets.n; ++i) {
      double heading;
      const std::size_t first =
          static_cast<std::size_t>(i) *
          static_cast<std::size_t>(std::floor(streets.length / per_vertex) + 1);
      // Curb splines on both sides.
      for (double s = 0; s + a.spline_length_m <= streets.length + 1e-9; s += a.spline_length_m) {
        for (double off : {-4.0, 4.0}) {
          CurbSpline c;
          c.degree = 3;
          const int n_cp = 7;
          for (int j = 0; j < n_cp; ++j) {
            const Eigen::Vector2d p =
                streets.At(i, s + a.spline_length_m * j / (n_cp - 1), &heading);
            const Eigen::Vector2d normal(-std::sin(heading), std::cos(heading));
            const Eigen::Vector2d q = p + (off + noise(rng)) * normal;
            c.control_points.emplace_back(q.x(), q.y(), -0.1 + noise(rng));
          }
          c.knots = {0, 0, 0, 0, 0.25, 0.5, 0.75, 1, 1, 1, 1};
          const std::size_t vi =
              std::min(path.size() - 1, first + static_cast<std::size_t>(s / per_vertex));
          c.source_vertex = ids[vi];
          w.AddCurbSpline(c);
          ++n_splines;
          spline_pieces += n_cp - c.degree;
        }
      }
      // Landmarks beside the street.
      const int n_lm = static_cast<int>(streets.length * a.landmarks_per_m);
      for (int j = 0; j < n_lm; ++j) {
        const double s = (j + 0.5) / a.landmarks_per_m;
        const Eigen::Vector2d p = streets.At(i, s, &heading);
        const Eigen::Vector2d normal(-std::sin(heading), std::cos(heading));
        const Eigen::Vector2d q = p + (j % 2 ? 1.0 : -1.0) * side(rng) * normal;
        VisualLandmark l;
        l.position = {q.x(), q.y(), height(rng)};
        l.descriptor_bytes = 32;
        l.descriptors.resize(32);
        for (auto& b : l.descriptors) b = static_cast<std::uint8_t>(rng());
        l.observation_count = 2 + j % 5;
        const std::size_t vi =
            std::min(path.size() - 1, first + static_cast<std::size_t>(s / per_vertex));
        l.source_vertex = ids[vi];
        w.AddLandmark(l);
        ++n_landmarks;
      }
    }
    elements += w.elements_written();
    if (!w.Commit(&error)) {
      std::fprintf(stderr, "commit: %s\n", error.c_str());
      return 1;
    }
    std::printf("  session %d written (%.1f s so far)\n", k, Seconds(t0, Clock::now()));
    std::fflush(stdout);
  }
  const double gen_s = Seconds(t0, Clock::now());
  MapStats stats;
  if (!store.Stats(&stats, &error)) {
    std::fprintf(stderr, "%s\n", error.c_str());
    return 1;
  }
  if (reuse) {
    std::printf("  reusing the map in %s (generation not timed)\n", a.out.c_str());
    vertices = stats.vertices;
    for (const auto& l : stats.layers) {
      if (l.layer == layers::kLandmarks) n_landmarks = l.elements;
      if (l.layer == layers::kCurbSplines) n_splines = l.elements, spline_pieces = 4 * l.elements;
    }
  }
  store.Close();

  // ---- queries
  // -----------------------------------------------------------------------------------
  MapStore reader;
  if (!reader.Open(a.out, OpenMode::kReadOnly, &error)) {
    std::fprintf(stderr, "%s\n", error.c_str());
    return 1;
  }
  TileIndexBaseline baseline;
  if (!baseline.Open(a.out, a.tile_size_m, &error)) {
    std::fprintf(stderr, "baseline: %s\n", error.c_str());
    return 1;
  }
  // Query positions: a drive along the streets, one query per metre (what the daemon does), with
  // 1 m lateral noise; the same positions for every variant.
  std::vector<Disc> drive;
  std::vector<double> yaw;
  {
    std::uniform_int_distribution<int> street(0, 2 * streets.n - 1);
    while (static_cast<int>(drive.size()) < a.queries) {
      const int i = street(rng);
      for (double s = 0; s < streets.length && static_cast<int>(drive.size()) < a.queries;
           s += 1.0) {
        double h;
        const Eigen::Vector2d p = streets.At(i, s, &h);
        drive.push_back({p.x() + noise(rng) * 30, p.y() + noise(rng) * 30, 0});
        yaw.push_back(h);
      }
    }
  }
  struct Row {
    std::string what;
    double radius;
    Percentiles p;
    double results;
    Percentiles cpu;
  };
  std::vector<Row> rows;
  const std::string load_before = LoadAverage();
  for (double radius : {30.0, 100.0}) {
    for (const std::vector<std::string>& layer_set :
         {std::vector<std::string>{}, std::vector<std::string>{layers::kCurbSplines}}) {
      const std::string lname = layer_set.empty() ? "all layers" : layer_set[0];
      // Uncached: the R*Tree query straight on the file.
      std::vector<double> us, cpu;
      double n = 0;
      for (const Disc& d0 : drive) {
        ElementQuery q;
        q.disc = {d0.x, d0.y, radius};
        q.layers = layer_set;
        QueryResult r;
        const auto s = Clock::now();
        const double c = ThreadCpuUs();
        reader.Query(q, &r, &error);
        cpu.push_back(ThreadCpuUs() - c);
        us.push_back(Seconds(s, Clock::now()) * 1e6);
        n += static_cast<double>(r.size());
      }
      rows.push_back({"uncached R*Tree, " + lname, radius, Summarize(us),
                      n / static_cast<double>(drive.size()), Summarize(cpu)});
      // Through the tile cache, driving along with prefetching on the background thread; for
      // all layers also as a zero-copy view.
      for (bool view : {false, true}) {
        if (view && !layer_set.empty()) continue;
        TileCache cache;
        TileCacheOptions o;
        o.prefetch_radius_m = radius + a.tile_size_m;
        if (!cache.Open(a.out, o, &error)) {
          std::fprintf(stderr, "%s\n", error.c_str());
          return 1;
        }
        std::vector<double> hit_us, hit_cpu, miss_us, miss_cpu;
        us.clear();
        cpu.clear();
        n = 0;
        const double step_s = 1.0 / a.speed_mps;  // the drive's queries are 1 m apart
        Clock::time_point start;
        for (std::size_t i = 0; i < drive.size(); ++i) {
          cache.UpdateVehicle(drive[i].x, drive[i].y, yaw[i], a.speed_mps);
          if (i == 0) {
            cache.WaitForPrefetch();  // a warm start, as after the daemon's initialization
            start = Clock::now();
          } else if (a.time_scale > 0) {
            std::this_thread::sleep_until(
                start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(
                            static_cast<double>(i) * step_s / a.time_scale)));
          }
          ElementQuery q;
          q.disc = {drive[i].x, drive[i].y, radius};
          q.layers = layer_set;
          QueryResult r;
          QueryView v;
          const std::int64_t misses_before = cache.stats().misses;
          const auto s = Clock::now();
          const double c = ThreadCpuUs();
          if (view) {
            cache.View(q, &v, &error);
          } else {
            cache.Query(q, &r, &error);
          }
          const double cpu_us = ThreadCpuUs() - c;
          const double wall_us = Seconds(s, Clock::now()) * 1e6;
          const bool missed = cache.stats().misses != misses_before;
          cpu.push_back(cpu_us);
          us.push_back(wall_us);
          (missed ? miss_cpu : hit_cpu).push_back(cpu_us);
          (missed ? miss_us : hit_us).push_back(wall_us);
          n += static_cast<double>(view ? v.size() : r.size());
        }
        const TileCacheStats cs = cache.stats();
        const std::string kind = view ? "tile cache view (no copy), " : "tile cache, ";
        char what[200];
        std::snprintf(what, sizeof(what), "%s%s: all (%.1f%% tiles hit)", kind.c_str(),
                      lname.c_str(),
                      100.0 * static_cast<double>(cs.hits) /
                          std::max<double>(1.0, static_cast<double>(cs.hits + cs.misses)));
        const double mean_n = n / static_cast<double>(drive.size());
        rows.push_back({what, radius, Summarize(us), mean_n, Summarize(cpu)});
        std::snprintf(what, sizeof(what), "  ... %zu queries that hit", hit_us.size());
        rows.push_back({what, radius, Summarize(hit_us), mean_n, Summarize(hit_cpu)});
        std::snprintf(what, sizeof(what), "  ... %zu queries that missed (%lld waited)",
                      miss_us.size(), static_cast<long long>(cs.waits));
        rows.push_back({what, radius, Summarize(miss_us), mean_n, Summarize(miss_cpu)});
        std::printf("  %s%s %.0f m: %s\n", kind.c_str(), lname.c_str(), radius,
                    cs.BriefReport().c_str());
      }
    }
    // Baseline: tile B-tree index (all layers).
    std::vector<double> us, cpu;
    double n = 0;
    for (const Disc& d0 : drive) {
      const auto s = Clock::now();
      const double c = ThreadCpuUs();
      n += static_cast<double>(baseline.Query({d0.x, d0.y, radius}));
      cpu.push_back(ThreadCpuUs() - c);
      us.push_back(Seconds(s, Clock::now()) * 1e6);
    }
    rows.push_back({"baseline: tile B-tree index, all layers", radius, Summarize(us),
                    n / static_cast<double>(drive.size()), Summarize(cpu)});
  }

  // ---- report
  // ------------------------------------------------------------------------------------
  std::printf(
      "\nmap: %lld vertices, %lld landmarks, %lld curb splines (%lld cubic pieces), "
      "%.1f km of road (union of paths), %.1f km driven\n",
      static_cast<long long>(vertices), static_cast<long long>(n_landmarks),
      static_cast<long long>(n_splines), static_cast<long long>(spline_pieces), stats.road_km,
      stats.trajectory_km);
  if (reuse) {
    std::printf("generation: not timed (reused), file %.1f MiB\n",
                static_cast<double>(stats.file_bytes) / (1 << 20));
  } else {
    std::printf("generation: %.1f s, %.0f elements/s (%.0f rows/s with vertices), file %.1f MiB\n",
                gen_s, static_cast<double>(elements) / gen_s,
                static_cast<double>(elements + vertices) / gen_s,
                static_cast<double>(stats.file_bytes) / (1 << 20));
  }
  std::printf("\nload average before the queries: %s, after: %s\n", load_before.c_str(),
              LoadAverage().c_str());
  std::printf("drive through the cache: %.1f m/s, %gx real time%s\n", a.speed_mps, a.time_scale,
              a.time_scale > 0 ? "" : " (0: unpaced)");
  std::printf("\n%-56s %8s %9s %9s %9s %9s %9s %9s %8s\n",
              "radius query (wall = elapsed, cpu = thread)", "radius", "wall p50", "wall p99",
              "wall max", "cpu p50", "cpu p99", "cpu max", "results");
  for (const auto& r : rows) {
    if (r.p.n == 0) {
      std::printf("%-56s %6.0f m %9s\n", r.what.c_str(), r.radius, "-");
      continue;
    }
    std::printf("%-56s %6.0f m %9.1f %9.1f %9.1f %9.1f %9.1f %9.1f %8.1f\n", r.what.c_str(),
                r.radius, r.p.p50, r.p.p99, r.p.max, r.cpu.p50, r.cpu.p99, r.cpu.max, r.results);
  }
  std::printf("(times in microseconds)\n");
  std::printf("\nbytes %s: payload plus each row's share of the file's pages\n",
              stats.bytes_measured ? "measured" : "ESTIMATED (no dbstat)");
  std::printf("%-16s %12s %14s %14s %14s %16s %18s\n", "layer", "elements", "payload", "bytes",
              "bytes/element", "bytes/km road", "bytes/km driven");
  for (const auto& l : stats.layers) {
    std::printf("%-16s %12lld %14lld %14lld %14.1f %16.0f %18.0f\n", l.layer.c_str(),
                static_cast<long long>(l.elements), static_cast<long long>(l.payload_bytes),
                static_cast<long long>(l.bytes),
                l.elements ? static_cast<double>(l.bytes) / static_cast<double>(l.elements) : 0.0,
                static_cast<double>(l.bytes) / stats.road_km,
                static_cast<double>(l.bytes) / stats.trajectory_km);
  }
  std::int64_t vertex_bytes = 0;
  for (const auto& ss : stats.sessions) {
    std::int64_t layer_bytes = 0;
    for (const auto& l : ss.layers) layer_bytes += l.bytes;
    vertex_bytes += ss.bytes - layer_bytes;
  }
  std::printf("%-16s %12lld %14s %14lld %14.1f %16.0f %18.0f\n", "(vertices)",
              static_cast<long long>(stats.vertices), "-", static_cast<long long>(vertex_bytes),
              stats.vertices ? static_cast<double>(vertex_bytes) / stats.vertices : 0.0,
              static_cast<double>(vertex_bytes) / stats.road_km,
              static_cast<double>(vertex_bytes) / stats.trajectory_km);
  std::printf(
      "\ntargets: p99 <= 1000 us for 30 m through the cache, <= 5000 us uncached; "
      "curb layer <= 20 KB per km of road (for one session's curbs: bytes/km driven)\n");
  if (!a.keep && !a.reuse) {
    std::filesystem::remove(a.out);
    std::filesystem::remove(a.out + "-wal");
    std::filesystem::remove(a.out + "-shm");
  }
  return 0;
}

}  // namespace
}  // namespace mozard::mapdb

int main(int argc, char** argv) {
  mozard::mapdb::Args a;
  CLI::App app{"mapdb benchmark"};
  app.add_option("--km", a.km, "Road length of the street network [km]")
      ->check(CLI::PositiveNumber);
  app.add_option("--sessions", a.sessions, "Sessions (each drives every street)")
      ->check(CLI::PositiveNumber);
  app.add_option("--landmarks-per-m", a.landmarks_per_m, "Landmarks per metre and session")
      ->check(CLI::PositiveNumber);
  app.add_option("--spline-length", a.spline_length_m, "Curb spline length [m]")
      ->check(CLI::PositiveNumber);
  app.add_option("--vertex-spacing", a.vertex_spacing_m, "Vertex spacing [m]")
      ->check(CLI::PositiveNumber);
  app.add_option("--tile-size", a.tile_size_m, "Tile size [m]")->check(CLI::PositiveNumber);
  app.add_option("--queries", a.queries, "Queries per variant")->check(CLI::PositiveNumber);
  app.add_option("--speed", a.speed_mps, "Speed of the drive through the cache [m/s]")
      ->check(CLI::PositiveNumber);
  app.add_option("--time-scale", a.time_scale,
                 "The drive runs this many times faster than real time (0: unpaced)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--out", a.out, "Map file to generate (removed afterwards unless --keep)");
  app.add_flag("--keep", a.keep, "Keep the generated map");
  app.add_flag("--reuse", a.reuse, "Use the map at --out when it exists (implies --keep)");
  CLI11_PARSE(app, argc, argv);
  return mozard::mapdb::Run(a);
}
