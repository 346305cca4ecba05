// Benchmark: MOZARD's visual path on real KITTI stereo (two 1392x512 cameras), frame by frame as
// the host runs it: the plugin's Process on the images (feature extraction, landmark query,
// matching, pose) and the pose graph update with the frame's constraints (a 20-pose window with
// odometry edges, server::PoseGraph). Map from the even frames of the shared drive (OXTS poses),
// query = the odd frames; the prior is the graph's prediction with the odometry (OXTS velocities,
// +2 % speed, +0.3 deg/s yaw rate). Every variant runs in the same process, today's pipeline
// (sequential extraction, one reprojection factor per inlier) first, as the baseline.
//
//   kitti_visual_bench [--variants NAME,NAME,...] [--repeat N] [--frames] [--list]
//   (--frames: one line per frame and variant)
//
// Per stage p50 / p99 of the thread CPU time (what one core spends) and of the wall time; the
// load average before and after. Skips (exit 0) when the drive is absent.
#include <algorithm>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

#include "kitti_drive.h"
#include "mozard/server/pose_graph.h"
#include "mozard/visual/features.h"
#include "mozard/visual/map_builder.h"
#include "stage_clock.h"

namespace {

using namespace mozard;
using namespace mozard::visual;
namespace fs = std::filesystem;

std::string LoadAverage() {
  std::ifstream f("/proc/loadavg");
  std::string a, b, c;
  f >> a >> b >> c;
  return a + " " + b + " " + c;
}

double ProcessCpuMs() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

struct Variant {
  std::string name;
  std::string what;
  std::function<void(VisualKeypointsOptions*, server::PoseGraphOptions*)> set;
};

// Today's pipeline (before issue 21, as the KITTI tests ran it): 2000 ORB features per image on
// 8 pyramid levels of scale 1.2, extraction one image after the other, every inlier a
// reprojection factor.
void Baseline(VisualKeypointsOptions* o, server::PoseGraphOptions*) {
  o->features.max_features = 2000;
  o->features.pyramid_levels = 8;
  o->features.scale_factor = 1.2;
  o->extraction_threads = 1;
  o->graph.cost = "reprojection";
}

std::vector<Variant> Variants() {
  std::vector<Variant> v;
  v.push_back({"baseline", "today: 2000 ORB, sequential extraction, all inliers as factors", Baseline});
  v.push_back({"default", "the plugin's defaults (config/visual_keypoints.yaml)",
               [](VisualKeypointsOptions*, server::PoseGraphOptions*) {}});
  for (int n : {10, 20, 40, 80, 160}) {
    v.push_back({"subset" + std::to_string(n), std::to_string(n) + " spread reprojection factors per camera",
                 [n](VisualKeypointsOptions* o, server::PoseGraphOptions*) {
                   o->graph.cost = "reprojection_subset";
                   o->graph.factors_per_camera = n;
                 }});
  }
  v.push_back({"pose", "one pose constraint per frame (PnP estimate + information)",
               [](VisualKeypointsOptions* o, server::PoseGraphOptions*) { o->graph.cost = "pose"; }});
  v.push_back({"pose_always", "one pose constraint per frame, also with few inliers (pose_min_inliers 0)",
               [](VisualKeypointsOptions* o, server::PoseGraphOptions*) {
                 o->graph.cost = "pose";
                 o->graph.pose_min_inliers = 0;
               }});
  v.push_back({"pose40", "pose constraint from 40 inliers on (pose_min_inliers 40)",
               [](VisualKeypointsOptions* o, server::PoseGraphOptions*) {
                 o->graph.cost = "pose";
                 o->graph.pose_min_inliers = 40;
               }});
  v.push_back({"all", "every inlier a reprojection factor",
               [](VisualKeypointsOptions* o, server::PoseGraphOptions*) { o->graph.cost = "reprojection"; }});
  for (const char* solver : {"dense_normal_cholesky", "dense_schur", "dense_qr"}) {
    v.push_back({std::string("all_") + solver, std::string("all inliers as factors, linear solver ") + solver,
                 [solver](VisualKeypointsOptions* o, server::PoseGraphOptions* g) {
                   o->graph.cost = "reprojection";
                   g->linear_solver = solver;
                 }});
  }
  v.push_back({"threads1", "defaults, extraction in one thread",
               [](VisualKeypointsOptions* o, server::PoseGraphOptions*) { o->extraction_threads = 1; }});
  for (int fast : {10, 30}) {
    v.push_back({"fast" + std::to_string(fast), "defaults, ORB fast_threshold " + std::to_string(fast),
                 [fast](VisualKeypointsOptions* o, server::PoseGraphOptions*) {
                   o->features.fast_threshold = fast;
                 }});
  }
  for (int n : {1000, 2000, 3000}) {
    v.push_back({"orb" + std::to_string(n), "defaults, ORB max_features " + std::to_string(n),
                 [n](VisualKeypointsOptions* o, server::PoseGraphOptions*) { o->features.max_features = n; }});
  }
  struct Orb {
    const char* name;
    int levels;
    double scale;
    int grid_cols, grid_rows;
  };
  for (const Orb& orb : {Orb{"orbL8s12", 8, 1.2, 0, 0}, Orb{"orbL6s12", 6, 1.2, 0, 0}, Orb{"orbL4s14", 4, 1.4, 0, 0}, Orb{"orbL5s13grid", 5, 1.3, 12, 4},
                         Orb{"orbL5s13", 5, 1.3, 0, 0}, Orb{"orbL3s15", 3, 1.5, 0, 0},
                         Orb{"orbL8s12grid", 8, 1.2, 12, 4}, Orb{"orbL4s14grid", 4, 1.4, 12, 4},
                         Orb{"orbL4s14grid6x2", 4, 1.4, 6, 2}}) {
    char what[160];
    std::snprintf(what, sizeof(what), "defaults, ORB pyramid_levels %d, scale_factor %.1f, grid %d x %d", orb.levels,
                  orb.scale, orb.grid_cols, orb.grid_rows);
    v.push_back({orb.name, what, [orb](VisualKeypointsOptions* o, server::PoseGraphOptions*) {
                   o->features.pyramid_levels = orb.levels;
                   o->features.scale_factor = orb.scale;
                   o->features.grid_cols = orb.grid_cols;
                   o->features.grid_rows = orb.grid_rows;
                 }});
  }
  // The plugin's own extractor (FAST pyramid + steered BRIEF, docs/visual.md) beside OpenCV's ORB.
  for (const Orb& fb : {Orb{"fast_brief", 5, 1.3, 0, 0}, Orb{"fast_briefL4s14", 4, 1.4, 0, 0},
                        Orb{"fast_brief_grid", 5, 1.3, 12, 4}, Orb{"fast_briefL8s12", 8, 1.2, 0, 0}}) {
    char what[160];
    std::snprintf(what, sizeof(what), "defaults, detector fast_brief, %d levels x %.1f, grid %d x %d", fb.levels,
                  fb.scale, fb.grid_cols, fb.grid_rows);
    v.push_back({fb.name, what, [fb](VisualKeypointsOptions* o, server::PoseGraphOptions*) {
                   o->features.detector = "fast_brief";
                   o->features.pyramid_levels = fb.levels;
                   o->features.scale_factor = fb.scale;
                   o->features.grid_cols = fb.grid_cols;
                   o->features.grid_rows = fb.grid_rows;
                 }});
  }
  return v;
}

struct Series {
  std::vector<double> v;
  void Add(double x) { v.push_back(x); }
  double Quantile(double q) const {
    if (v.empty()) return 0.0;
    std::vector<double> s = v;
    std::sort(s.begin(), s.end());
    return s[std::min(s.size() - 1, static_cast<size_t>(q * static_cast<double>(s.size())))];
  }
};

struct Run {
  std::string name;
  int frames = 0, localized = 0, landmarks = 0;
  double inliers = 0;
  std::map<std::string, Series> series;  // per stage
  Series planar_error;
};

// A query frame: both images, its stamp and the OXTS pose there.
struct QueryFrame {
  Stamp stamp;
  std::vector<CameraFrame> frames;  // images only: the plugin extracts
  Pose T_true;
};

Run RunVariant(const Variant& variant, const session::SessionReader& map_session,
               const session::SessionReader& query_session, const std::vector<QueryFrame>& queries,
               std::map<std::string, testing::InMemoryMap>* maps, bool print_frames) {
  Run run;
  run.name = variant.name;
  VisualKeypointsOptions options;
  server::PoseGraphOptions graph_options;
  variant.set(&options, &graph_options);
  VisualKeypointsPlugin plugin;
  std::string error;
  if (!plugin.SetOptions(options, &error)) {
    std::fprintf(stderr, "%s: %s\n", variant.name.c_str(), error.c_str());
    return run;
  }
  // One map per feature setting (the map is built with the same extractor as the queries).
  const FeatureOptions& f = options.features;
  const std::string key = f.detector + "/" + std::to_string(f.max_features) + "/" + std::to_string(f.pyramid_levels) + "/" +
                          std::to_string(f.scale_factor) + "/" +
                          std::to_string(f.fast_threshold) + "/" + std::to_string(f.grid_cols) + "x" +
                          std::to_string(f.grid_rows);
  if (!maps->count(key)) {
    if (!testing::BuildLandmarkMap(plugin, map_session, &(*maps)[key], &error)) {
      std::fprintf(stderr, "map: %s\n", error.c_str());
      return run;
    }
    std::printf("  map %s: %s\n", key.c_str(), plugin.last_build_summary().BriefReport().c_str());
  }
  const testing::InMemoryMap& map = maps->at(key);
  if (!plugin.SetRig(query_session.info().rig, &error)) {
    std::fprintf(stderr, "rig: %s\n", error.c_str());
    return run;
  }
  server::PoseGraph graph(graph_options);
  Matrix6d growth_per_s = Matrix6d::Zero();
  growth_per_s.diagonal() << 0.2 * 0.2, 0.2 * 0.2, 0.1 * 0.1, 1e-4, 1e-4, 4e-4;
  Stamp last;
  for (const QueryFrame& q : queries) {
    if (!graph.initialized()) {
      // As from a GNSS fix and heading: 0.5 m and 1 degree off.
      PoseWithCovariance init;
      init.pose = q.T_true.Boxplus((Vector6d() << 0.3, 0.4, 0.0, 0.0, 0.0, 0.017).finished());
      init.covariance = Matrix6d::Zero();
      init.covariance.diagonal() << 1.0, 1.0, 0.25, 1e-3, 1e-3, 3e-3;
      graph.Initialize(q.stamp, init);
    } else {
      const Pose delta = testing::IntegrateOdometry(query_session.odometry(), last, q.stamp, 1.02, 0.005);
      graph.AddNode(q.stamp, delta, growth_per_s * (q.stamp - last).ToSeconds());
    }
    last = q.stamp;
    plugin::Prior prior;
    prior.stamp = q.stamp;
    prior.T_MB = graph.Newest();
    prior.valid = true;
    plugin::Measurement m;
    m.type = plugin::MeasurementType::kCameraFrames;
    m.stamp = q.stamp;
    m.camera_frames = &q.frames;
    const double process_cpu0 = ProcessCpuMs();
    const internal::StageClock plugin_clock;
    const plugin::FrameResult r = plugin.Process(m, prior, map);
    const double plugin_wall = plugin_clock.Wall();
    const double plugin_process_cpu = ProcessCpuMs() - process_cpu0;
    const internal::StageClock graph_clock;
    int added = 0;
    if (r.accepted) {
      for (const auto& c : r.constraints.poses) added += graph.AddPoseConstraint(c);
      for (const auto& c : r.constraints.costs) added += graph.AddCostConstraint(c);
    }
    graph.Optimize();
    const double graph_cpu = graph_clock.Cpu(), graph_wall = graph_clock.Wall();

    ++run.frames;
    const bool localized = r.accepted && added > 0;
    run.localized += localized;
    auto stat = [&](const char* k) {
      const auto it = r.stats.find(k);
      return it == r.stats.end() ? 0.0 : it->second;
    };
    run.landmarks += static_cast<int>(stat("landmarks"));
    run.inliers += stat("inliers");
    const double after_cpu = stat("after_extraction_cpu_ms") + graph_cpu;
    run.series["extract cpu / image"].Add(stat("extract_cpu_ms") / static_cast<double>(q.frames.size()));
    run.series["extract cpu, slowest image"].Add(stat("extract_cpu_max_ms"));
    run.series["extract wall (both images)"].Add(stat("extract_wall_ms"));
    run.series["landmark query cpu"].Add(stat("query_cpu_ms"));
    run.series["matching cpu"].Add(stat("match_cpu_ms"));
    run.series["pose (RANSAC+GN) cpu"].Add(stat("pose_cpu_ms"));
    run.series["constraints cpu"].Add(stat("constraints_cpu_ms"));
    run.series["graph update cpu"].Add(graph_cpu);
    run.series["graph update wall"].Add(graph_wall);
    run.series["after extraction cpu"].Add(after_cpu);
    run.series["after extraction wall"].Add(stat("after_extraction_wall_ms") + graph_wall);
    run.series["plugin process cpu (all threads)"].Add(plugin_process_cpu);
    run.series["frame wall (plugin + graph)"].Add(plugin_wall + graph_wall);
    const double planar = (graph.Newest().pose.translation() - q.T_true.translation()).head<2>().norm();
    if (localized) run.planar_error.Add(planar);
    if (print_frames)
      std::printf("    frame %.3f %s inliers %4.0f planar %.3f m (tracker %.3f m, prior %.3f m) after-extraction %.2f ms\n",
                  q.stamp.ToSeconds(), localized ? "localized" : "LOST     ", stat("inliers"), planar,
                  (plugin.last_summary().T_MB.translation() - q.T_true.translation()).head<2>().norm(),
                  (prior.T_MB.pose.translation() - q.T_true.translation()).head<2>().norm(), after_cpu);
  }
  return run;
}

void PrintRuns(const std::vector<Run>& runs) {
  if (runs.empty()) return;
  std::printf("\n%-34s", "ms, p50 / p99");
  for (const Run& r : runs) std::printf(" | %17s", r.name.c_str());
  std::printf("\n");
  for (const auto& [stage, unused] : runs.front().series) {
    (void)unused;
    std::printf("%-34s", stage.c_str());
    for (const Run& r : runs) {
      const auto it = r.series.find(stage);
      if (it == r.series.end()) {
        std::printf(" | %17s", "-");
      } else {
        std::printf(" | %7.2f / %7.2f", it->second.Quantile(0.5), it->second.Quantile(0.99));
      }
    }
    std::printf("\n");
  }
  std::printf("%-34s", "localized / frames");
  for (const Run& r : runs) std::printf(" | %10d / %4d", r.localized, r.frames);
  std::printf("\n%-34s", "inliers (mean)");
  for (const Run& r : runs) std::printf(" | %17.0f", r.frames ? r.inliers / r.frames : 0.0);
  std::printf("\n%-34s", "planar error vs OXTS p50 / p90 [cm]");
  for (const Run& r : runs)
    std::printf(" | %7.2f / %7.2f", 100 * r.planar_error.Quantile(0.5), 100 * r.planar_error.Quantile(0.9));
  std::printf("\n");
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> wanted = {"baseline", "default"};
  int repeat = 1;
  bool print_frames = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--list") {
      for (const Variant& v : Variants()) std::printf("%-24s %s\n", v.name.c_str(), v.what.c_str());
      return 0;
    } else if (a == "--variants" && i + 1 < argc) {
      wanted.clear();
      std::stringstream s(argv[++i]);
      for (std::string name; std::getline(s, name, ',');) wanted.push_back(name);
    } else if (a == "--frames") {
      print_frames = true;
    } else if (a == "--repeat" && i + 1 < argc) {
      repeat = std::atoi(argv[++i]);
    } else {
      std::fprintf(stderr,
                   "usage: kitti_visual_bench [--variants NAME,NAME,...] [--repeat N] [--frames] [--list]\n"
                   "unknown or incomplete argument '%s'\n", a.c_str());
      return 2;
    }
  }
  if (repeat < 1) {
    std::fprintf(stderr, "--repeat: must be >= 1\n");
    return 2;
  }
  const std::vector<Variant> all = Variants();
  std::vector<Variant> chosen;
  for (const std::string& name : wanted) {
    auto it = std::find_if(all.begin(), all.end(), [&](const Variant& v) { return v.name == name; });
    if (it == all.end()) {
      std::fprintf(stderr, "--variants: unknown variant '%s' (--list shows them)\n", name.c_str());
      return 2;
    }
    chosen.push_back(*it);
  }
  if (!testing::KittiDrivePresent()) {
    std::printf("kitti_visual_bench: skipped, the KITTI drive is absent (%s)\n", testing::KittiDrive().c_str());
    return 0;
  }
  std::printf("kitti_visual_bench: load average %s (nproc 2 shared)\n", LoadAverage().c_str());
  const fs::path tmp = fs::temp_directory_path() / ("mozard_kitti_bench_" + std::to_string(::getpid()));
  fs::remove_all(tmp);
  std::string error;
  session::SessionReader map_session, query_session;
  if (!testing::ImportEvenOdd(tmp, &map_session, &query_session, &error)) {
    std::fprintf(stderr, "import: %s\n", error.c_str());
    fs::remove_all(tmp);
    return 3;
  }
  // The query frames, images in memory (decoding PNGs is not the plugin's work).
  std::vector<QueryFrame> queries;
  std::map<Stamp, std::vector<std::string>> cameras_by_stamp;
  for (const auto& [camera, stamps] : query_session.image_stamps())
    for (Stamp s : stamps) cameras_by_stamp[s].push_back(camera);
  for (const auto& [stamp, cameras] : cameras_by_stamp) {
    QueryFrame q;
    q.stamp = stamp;
    if (!InterpolatePose(query_session.ground_truth(), stamp, 0.25, &q.T_true)) continue;
    for (const std::string& camera : cameras) {
      CameraFrame f;
      f.stamp = stamp;
      f.camera = camera;
      if (!ReadGrayImage(query_session.ImagePath(camera, stamp), &f.image, &error)) {
        std::fprintf(stderr, "%s\n", error.c_str());
        return 3;
      }
      q.frames.push_back(std::move(f));
    }
    queries.push_back(std::move(q));
  }
  std::printf("%zu query frames (%zu with an OXTS pose), 2 cameras\n", cameras_by_stamp.size(), queries.size());

  std::map<std::string, testing::InMemoryMap> maps;
  std::vector<Run> runs;
  for (int r = 0; r < repeat; ++r) {
    for (const Variant& v : chosen) {
      std::printf("- %s: %s\n", v.name.c_str(), v.what.c_str());
      std::fflush(stdout);
      runs.push_back(RunVariant(v, map_session, query_session, queries, &maps, print_frames));
    }
  }
  PrintRuns(runs);
  std::printf("load average after: %s\n", LoadAverage().c_str());
  fs::remove_all(tmp);
  return 0;
}
