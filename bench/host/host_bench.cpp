// Benchmarks of the localization host (docs/benchmarks.md):
//   1. graph update time (AddNode + constraints + Solve + covariance of the newest pose), p50/p99,
//      for windows of 10, 20 and 50 poses, with the constraint mix of a curbs + visual frame;
//   2. with --map MAP --session DIR: replay frames/s per plugin mix (the full Localizer).
// Usage: host_bench [--updates N] [--map MAP.db --session DIR [--mixes a,b;c;...]]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <ceres/ceres.h>
#include <spdlog/spdlog.h>

#include "mozard/mapdb/tile_cache.h"
#include "mozard/server/pose_graph.h"
#include "mozard/server/replay.h"

namespace {

using namespace mozard;
using Clock = std::chrono::steady_clock;

/// CPU time of this thread [ms]: what one core spends, whatever the machine's load.
double ThreadCpuMs() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t i = std::min(v.size() - 1, static_cast<size_t>(p * (v.size() - 1) + 0.5));
  return v[i];
}

/// A reprojection-like cost (what the visual plugin adds): a landmark seen by a camera looking
/// along the body x axis, normalized coordinates scaled by a focal length of 500 px.
struct Bearing {
  Eigen::Vector3d landmark_M, bearing_C;
  template <typename T>
  bool operator()(const T* p, const T* q, T* r) const {
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t(p);
    const Eigen::Map<const Eigen::Quaternion<T>> R(q);
    const Eigen::Matrix<T, 3, 1> l = R.conjugate() * (landmark_M.cast<T>() - t);
    const Eigen::Matrix<T, 3, 1> c(-l.y(), -l.z(), l.x());
    r[0] = T(500.0) * (c.x() / c.z() - T(bearing_C.x() / bearing_C.z()));
    r[1] = T(500.0) * (c.y() / c.z() - T(bearing_C.y() / bearing_C.z()));
    return true;
  }
};

struct GraphRun {
  std::vector<double> cpu, wall, solve, cov, iterations, error_m;
  std::vector<Pose> newest;  ///< per update, to compare configurations on the same input
};

/// One frame per update: AddNode (odometry; marginalization once the window is full), a curb-like
/// rank-deficient pose constraint (lateral 5 cm, yaw 0.01 rad, with that noise) and
/// `landmarks_per_frame` reprojection-like autodiff costs (0.5 px noise, Huber), then Optimize().
/// The same random input for every configuration (fixed seed).
GraphRun RunGraph(const server::PoseGraphOptions& o, int updates, int landmarks_per_frame) {
  server::PoseGraph graph(o);
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0.0, 1.0);
  PoseWithCovariance prior;
  Vector6d s;
  s << 1, 1, 0.3, 0.02, 0.02, 0.1;
  prior.covariance = s.cwiseAbs2().asDiagonal();
  graph.Initialize(Stamp(0), prior);
  const Pose step = Pose::FromXYZYaw(1.0, 0.0, 0.0, 0.01);
  Vector6d q;
  q << 0.03, 0.03, 0.06, 0.002, 0.002, 0.004;
  const Covariance6d Q = q.cwiseAbs2().asDiagonal();
  Pose truth;
  GraphRun run;
  const auto loss = std::make_shared<ceres::HuberLoss>(2.0);
  for (int k = 1; k <= updates + o.window_size; ++k) {
    truth = truth * step;
    const Stamp t(k * 100000000LL);
    // Inputs first (outside the timed part): what the plugins hand over.
    plugin::PoseConstraint c;  // a curb alignment: lateral + heading
    c.stamp = t;
    c.T_MB = truth * Pose::FromXYZYaw(0.0, 0.05 * n(rng), 0.0, 0.01 * n(rng));
    c.information = Matrix6d::Zero();
    c.information(1, 1) = 1 / (0.05 * 0.05);
    c.information(5, 5) = 1 / (0.01 * 0.01);
    std::vector<plugin::CostConstraint> costs;
    for (int i = 0; i < landmarks_per_frame; ++i) {
      Bearing b;
      b.landmark_M = truth * Eigen::Vector3d(10 + 20 * std::abs(n(rng)), 5 * n(rng), 2 + n(rng));
      // a camera looking along x: camera z = body x; 0.5 px noise at f = 500 px
      const Eigen::Vector3d l_B = truth.inverse() * b.landmark_M;
      b.bearing_C = Eigen::Vector3d(-l_B.y() / l_B.x() + n(rng) * 0.001,
                                    -l_B.z() / l_B.x() + n(rng) * 0.001, 1.0);
      plugin::CostConstraint cc;
      cc.stamp = t;
      cc.kind = "reprojection";
      cc.cost = std::make_shared<ceres::AutoDiffCostFunction<Bearing, 2, 3, 4>>(new Bearing(b));
      cc.loss = loss;
      costs.push_back(std::move(cc));
    }
    const auto t0 = Clock::now();
    const double c0 = ThreadCpuMs();
    graph.AddNode(t, step, Q);
    graph.AddPoseConstraint(c);
    for (const auto& cc : costs) graph.AddCostConstraint(cc);
    const server::GraphUpdateSummary u = graph.Optimize();
    const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    const double cpu_ms = ThreadCpuMs() - c0;
    if (k > o.window_size) {  // the window is full: steady state
      run.wall.push_back(ms);
      run.cpu.push_back(cpu_ms);
      run.solve.push_back(u.solve_ms);
      run.cov.push_back(u.covariance_ms);
      run.iterations.push_back(u.iterations);
      run.error_m.push_back((graph.Newest().pose.translation() - truth.translation()).norm());
      run.newest.push_back(graph.Newest().pose);
    }
  }
  return run;
}

double MaxDeviation(const GraphRun& a, const GraphRun& b) {
  double d = 0;
  for (size_t i = 0; i < std::min(a.newest.size(), b.newest.size()); ++i) {
    d = std::max(d, (a.newest[i].translation() - b.newest[i].translation()).norm());
  }
  return d;
}

void PrintRun(const char* label, int window, int landmarks, const GraphRun& r, const GraphRun* base) {
  std::printf("%-34s %4d %5d | %7.3f %7.3f | %7.3f %7.3f | %6.3f %6.3f | %4.1f | %7.4f",
              label, window, landmarks, Percentile(r.cpu, 0.5), Percentile(r.cpu, 0.99),
              Percentile(r.wall, 0.5), Percentile(r.wall, 0.99), Percentile(r.solve, 0.5),
              Percentile(r.cov, 0.5), Percentile(r.iterations, 0.5), Percentile(r.error_m, 0.5));
  if (base) {
    std::printf(" | %5.2fx %9.2e", Percentile(base->cpu, 0.5) / Percentile(r.cpu, 0.5),
                MaxDeviation(r, *base));
  }
  std::printf("\n");
}

void PrintHeader() {
  std::printf("%-34s %4s %5s | %15s | %15s | %13s | %4s | %7s | %s\n", "configuration", "win",
              "reproj", "CPU p50    p99", "wall p50   p99", "solve   cov", "iter", "err_m",
              "speedup(CPU p50) max|dp| vs baseline [m]");
}

void BenchGraphs(int updates) {
  server::PoseGraphOptions baseline;  // the first version (session 1)
  baseline.analytic_jacobians = false;
  baseline.linear_solver = "sparse_normal_cholesky";
  baseline.covariance_method = "sparse";
  const server::PoseGraphOptions current;  // the defaults
  std::printf("graph update, %d updates per row with a full window; times in ms (thread CPU, wall); "
              "solve/cov = p50 wall of Optimize's parts; err_m = p50 |position - truth|\n",
              updates);
  std::printf("baseline: autodiff factors, sparse_normal_cholesky, sparse LDLT covariance; "
              "current: defaults (%s Jacobians, %s, %s covariance); target <= 2 ms for 20 poses\n",
              current.analytic_jacobians ? "analytic" : "autodiff", current.linear_solver.c_str(),
              current.covariance_method.c_str());
  PrintHeader();
  for (int window : {10, 20, 50}) {
    for (int landmarks : {0, 20}) {
      server::PoseGraphOptions b = baseline, c = current;
      b.window_size = c.window_size = window;
      const GraphRun rb = RunGraph(b, updates, landmarks);
      const GraphRun rc = RunGraph(c, updates, landmarks);
      PrintRun("baseline", window, landmarks, rb, nullptr);
      PrintRun("current", window, landmarks, rc, &rb);
    }
  }
  // What each ingredient does, and the linear solvers, at window 20 with 20 reprojections.
  std::printf("\ningredients and linear solvers (window 20, 20 reprojections per frame):\n");
  PrintHeader();
  server::PoseGraphOptions b = baseline;
  b.window_size = 20;
  const GraphRun rb = RunGraph(b, updates, 20);
  PrintRun("baseline", 20, 20, rb, nullptr);
  {
    server::PoseGraphOptions o = b;
    o.covariance_method = "chain";
    PrintRun("baseline + chain covariance", 20, 20, RunGraph(o, updates, 20), &rb);
    o.analytic_jacobians = true;
    PrintRun("  + analytic Jacobians", 20, 20, RunGraph(o, updates, 20), &rb);
  }
  for (const char* solver : {"sparse_normal_cholesky", "dense_normal_cholesky", "dense_qr",
                             "dense_schur", "sparse_schur"}) {
    server::PoseGraphOptions o = current;
    o.window_size = 20;
    o.linear_solver = solver;
    const std::string label = std::string("current, ") + solver;
    PrintRun(label.c_str(), 20, 20, RunGraph(o, updates, 20), &rb);
  }
  for (int iterations : {2, 5}) {
    server::PoseGraphOptions o = current;
    o.window_size = 20;
    o.max_iterations = iterations;
    const std::string label = "current, max_iterations " + std::to_string(iterations);
    PrintRun(label.c_str(), 20, 20, RunGraph(o, updates, 20), &rb);
  }
}

std::vector<std::string> Split(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, sep)) out.push_back(item);
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  int updates = 300;
  std::string map_path, session, mixes = "curbstones;visual_keypoints;curbstones,visual_keypoints";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--updates" && i + 1 < argc) updates = std::atoi(argv[++i]);
    else if (a == "--map" && i + 1 < argc) map_path = argv[++i];
    else if (a == "--session" && i + 1 < argc) session = argv[++i];
    else if (a == "--mixes" && i + 1 < argc) mixes = argv[++i];
    else {
      std::fprintf(stderr, "usage: host_bench [--updates N] [--map MAP --session DIR [--mixes a,b;c]]\n");
      return 2;
    }
  }
  spdlog::set_level(spdlog::level::warn);
  BenchGraphs(updates);
  if (map_path.empty() || session.empty()) {
    std::printf("replay: skipped (give --map MAP --session DIR)\n");
    return 0;
  }
  for (const std::string& mix : Split(mixes, ';')) {
    mapdb::TileCache map;
    mapdb::TileCacheOptions co;
    co.background_thread = false;
    std::string error;
    if (!map.Open(map_path, co, &error)) {
      std::fprintf(stderr, "%s\n", error.c_str());
      return 3;
    }
    server::ReplayOptions o;
    o.session_dir = session;
    o.plugins = Split(mix, ',');
    server::ReplaySummary s;
    if (!server::RunReplay(o, map, &s, &error)) {
      std::fprintf(stderr, "replay %s: %s\n", mix.c_str(), error.c_str());
      return 1;
    }
    std::printf("replay [%s]: %lld frames in %.2f s = %.1f frames/s (%.1f frames/s in the localizer), "
                "%.1f%% localized\n",
                mix.c_str(), static_cast<long long>(s.frames), s.wall_s, s.frames_per_s(),
                s.processing_s > 0 ? s.frames / s.processing_s : 0.0,
                s.frames > 0 ? 100.0 * s.localizer.localized_frames / s.frames : 0.0);
  }
  return 0;
}
