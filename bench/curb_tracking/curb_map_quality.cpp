// bench_curb_map: the curb map-building step on a simulated session, with what became of every
// sub-cluster (spline or raw points, and why), per road type of the simulated city.
//
//   mozard sim --out /tmp/x --km 3 --sessions 1
//   bench_curb_map --session /tmp/x/s1 --km 3 [--seed 1] [--config config/curbstones.yaml]
//                  [--list] [--dump CP.csv]   (CP.csv: spline index, x, y, z per control point)
//
// The vertices are the session's ground-truth poses (as the demo builds its base map). The city
// is regenerated in-process from --km and --seed (sim::GenerateCity is deterministic) to tell
// each sub-cluster's road type from its centre: roundabout (within the outer circle + 6 m),
// intersection (within 20 m of a trunk/side-street junction), curve (the nearest true curb turns
// by more than 10 degrees over +-8 m), else straight. Not a unit test: prints a table.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "mozard/curbstones/parameterization.h"
#include "mozard/sim/simulator.h"

namespace {

using namespace mozard;

struct CollectingSink : plugin::MapLayerSink {
  std::vector<CurbSpline> splines;
  std::vector<CurbPoints> points;
  void AddCurbSpline(const CurbSpline& s) override { splines.push_back(s); }
  void AddCurbPoints(const CurbPoints& p) override { points.push_back(p); }
  void AddLandmark(const VisualLandmark&) override {}
  void UpdateLandmark(LandmarkId, int, const std::vector<std::uint8_t>&) override {}
  void AddGeneric(const GenericElement&) override {}
};

const char* kTypes[] = {"straight", "curve", "intersection", "roundabout"};

int RoadType(const sim::World& w, const Eigen::Vector2d& c) {
  const sim::Roundabout& r = w.roundabout;
  if ((c - r.center).norm() < r.outer_radius + 6.0) return 3;
  for (const auto& in : w.intersections) {
    Eigen::Vector2d p;
    w.trunk.At(in.s, &p, nullptr);
    if ((c - p).norm() < 20.0) return 2;
  }
  // The nearest true curb point and its turn over +-8 m (0.5 m spacing: 16 points).
  const sim::Curb* best = nullptr;
  size_t best_i = 0;
  double best_d = 1e300;
  for (const auto& curb : w.curbs) {
    for (size_t i = 0; i < curb.points.size(); ++i) {
      const double d = (curb.points[i].head<2>() - c).squaredNorm();
      if (d < best_d) best_d = d, best = &curb, best_i = i;
    }
  }
  if (!best || best->points.size() < 3) return 0;
  const size_t n = best->points.size();
  const size_t a = best_i >= 16 ? best_i - 16 : 0, b = std::min(n - 1, best_i + 16);
  const size_t a1 = std::min(a + 2, n - 1), b0 = b >= 2 ? b - 2 : 0;
  const Eigen::Vector2d ta = (best->points[a1] - best->points[a]).head<2>().normalized();
  const Eigen::Vector2d tb = (best->points[b] - best->points[b0]).head<2>().normalized();
  const double turn = std::acos(std::clamp(ta.dot(tb), -1.0, 1.0)) * 180.0 / M_PI;
  return turn > 10.0 ? 1 : 0;
}

struct Tally {
  int segments = 0, splines = 0, fallbacks = 0, voxels = 0, fallback_voxels = 0;
  std::int64_t bytes = 0, spline_bytes = 0, fallback_bytes = 0, voxel_bytes = 0;
  std::map<std::string, std::pair<int, int>> reasons;  // reason -> segments, voxels
  std::vector<double> goodness;
  double sq = 0;
  int sq_n = 0;
};

int Usage() {
  std::fprintf(stderr,
               "usage: bench_curb_map --session DIR [--km 3] [--seed 1] [--config FILE] [--list] [--dump CP.csv]\n");
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  std::string session_dir, config_path;
  double km = 3.0;
  std::uint64_t seed = 1;
  bool list = false;
  std::string dump_path;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> const char* { return i + 1 < argc ? argv[++i] : nullptr; };
    const char* v = nullptr;
    if (a == "--session" && (v = next())) {
      session_dir = v;
    } else if (a == "--km" && (v = next())) {
      km = std::atof(v);
    } else if (a == "--seed" && (v = next())) {
      seed = std::strtoull(v, nullptr, 10);
    } else if (a == "--config" && (v = next())) {
      config_path = v;
    } else if (a == "--dump" && (v = next())) {
      dump_path = v;
    } else if (a == "--list") {
      list = true;
    } else {
      return Usage();
    }
  }
  if (session_dir.empty()) return Usage();

  std::string error;
  curbstones::CurbMapOptions options;
  if (!config_path.empty()) {
    config::Section root;
    if (!config::Section::LoadFile(config_path, &root, &error)) {
      std::fprintf(stderr, "%s\n", error.c_str());
      return 3;
    }
    config::Section map = root.Child("map");
    curbstones::ReadOptions(map, &options);
    for (const char* skip : {"detector", "tracking"}) {
      if (root.Has(skip)) root.Skip(skip);
    }
    if (!root.Finish(&error)) {
      std::fprintf(stderr, "%s\n", error.c_str());
      return 3;
    }
  }
  session::SessionReader session;
  if (!session.Open(session_dir, &error)) {
    std::fprintf(stderr, "%s\n", error.c_str());
    return 3;
  }
  if (!session.has_ground_truth()) {
    std::fprintf(stderr, "%s: no ground_truth.tum\n", session_dir.c_str());
    return 3;
  }
  plugin::MapBuildInput input;
  input.session = &session;
  input.session_id = SessionId(1);
  std::int64_t next_id = 1;
  for (const auto& p : session.ground_truth()) {
    MapVertex v;
    v.id = VertexId(next_id++);
    v.stamp = p.stamp;
    v.T_MB = p.pose;
    input.vertices.push_back(v);
  }
  sim::CityOptions co;
  co.km = km;
  co.seed = seed;
  co.sessions = 1;
  if (!co.IsValid(&error)) {
    std::fprintf(stderr, "city options: %s\n", error.c_str());
    return 2;
  }
  const sim::City city = sim::GenerateCity(co);

  CollectingSink sink;
  curbstones::CurbMapSummary summary;
  if (!curbstones::BuildCurbLayers(input, options, &sink, &summary, &error)) {
    std::fprintf(stderr, "%s\n", error.c_str());
    return 1;
  }
  const auto& ps = summary.parameterization;
  if (!dump_path.empty()) {  // spline control points, one per line: spline index, x, y, z [m, M]
    std::FILE* f = std::fopen(dump_path.c_str(), "w");
    if (!f) {
      std::fprintf(stderr, "%s: cannot write\n", dump_path.c_str());
      return 3;
    }
    for (std::size_t i = 0; i < sink.splines.size(); ++i) {
      for (const auto& c : sink.splines[i].control_points) {
        std::fprintf(f, "%zu,%.6f,%.6f,%.6f\n", i, c.x(), c.y(), c.z());
      }
    }
    std::fclose(f);
  }
  std::printf("%s\n", summary.BriefReport().c_str());

  Tally by_type[4], all;
  for (const auto& r : ps.segment_reports) {
    const int type = RoadType(city.world, r.centre_M);
    for (Tally* t : {&by_type[type], &all}) {
      ++t->segments;
      t->voxels += r.voxels;
      t->bytes += r.bytes;
      t->voxel_bytes += r.voxel_bytes;
      if (r.spline) {
        ++t->splines;
        t->spline_bytes += r.bytes;
        t->goodness.push_back(r.goodness);
        t->sq += r.rms_m * r.rms_m * r.voxels;
        t->sq_n += r.voxels;
      } else {
        ++t->fallbacks;
        t->fallback_voxels += r.voxels;
        t->fallback_bytes += r.bytes;
        auto& reason = t->reasons[r.fallback_reason];
        ++reason.first;
        reason.second += r.voxels;
      }
    }
    if (list) {
      std::printf("  %-12s (%8.1f, %8.1f) %4d vox %5.1f x %4.2f m%s: ", kTypes[type], r.centre_M.x(),
                  r.centre_M.y(), r.voxels, r.length_m, r.width_m, r.wide ? " wide" : "");
      if (r.spline) {
        std::printf("spline n=%d GS %.2f RMS %.3f %lld B\n", r.control_points, r.goodness, r.rms_m,
                    static_cast<long long>(r.bytes));
      } else {
        std::printf("raw (%s, GS %.2f) %lld B\n", r.fallback_reason.c_str(), r.goodness,
                    static_cast<long long>(r.bytes));
      }
    }
  }
  // vs_f32: the voxel means as a float xyz cloud (12 B per point) / stored; vs_vox: the voxel
  // means in the store's own encoding / stored (like for like).
  std::printf("\n%-12s %5s %6s %6s %7s %8s %9s %9s %8s %8s %7s %7s  %s\n", "road type", "segs",
              "spline", "raw", "voxels", "raw_vox", "voxel_B", "stored_B", "vs_f32", "vs_vox",
              "GS_med", "RMS_m", "fallbacks");
  auto row = [](const char* name, Tally& t) {
    std::sort(t.goodness.begin(), t.goodness.end());
    const double gs_med = t.goodness.empty() ? 0.0 : t.goodness[t.goodness.size() / 2];
    std::string reasons;
    for (const auto& [k, v] : t.reasons) {
      reasons += fmt::format("{}{}: {} ({} vox)", reasons.empty() ? "" : ", ", k, v.first, v.second);
    }
    const double f32 = double(t.voxels) * curbstones::ParameterizationSummary::kFloatPointBytes;
    std::printf("%-12s %5d %6d %6d %7d %8d %9lld %9lld %7.1fx %7.1fx %7.2f %7.3f  %s\n", name,
                t.segments, t.splines, t.fallbacks, t.voxels, t.fallback_voxels,
                static_cast<long long>(t.voxel_bytes), static_cast<long long>(t.bytes),
                t.bytes > 0 ? f32 / double(t.bytes) : 0.0,
                t.bytes > 0 ? double(t.voxel_bytes) / double(t.bytes) : 0.0, gs_med,
                t.sq_n > 0 ? std::sqrt(t.sq / t.sq_n) : 0.0, reasons.c_str());
  };
  for (int k = 0; k < 4; ++k) row(kTypes[k], by_type[k]);
  row("all", all);
  std::printf("overall: %lld B stored (splines %lld, raw %lld); the segments' voxel means raw: "
              "%lld B: %.1fx (as float xyz: %.1fx); all %d input points raw: %lld B: %.0fx\n",
              static_cast<long long>(ps.spline_bytes + ps.fallback_bytes),
              static_cast<long long>(ps.spline_bytes), static_cast<long long>(ps.fallback_bytes),
              static_cast<long long>(ps.voxel_bytes), ps.CompressionVsVoxels(),
              ps.CompressionVsFloatVoxels(), ps.input_points,
              static_cast<long long>(ps.raw_bytes),
              double(ps.raw_bytes) / double(std::max<std::int64_t>(1, ps.spline_bytes + ps.fallback_bytes)));
  return 0;
}
