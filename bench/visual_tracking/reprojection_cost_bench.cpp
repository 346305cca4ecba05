// Benchmark: the visual plugin's reprojection cost (what every landmark match adds to the pose
// graph) with analytic Jacobians against the same function under ceres::AutoDiff, in one run on
// the same observations: time per Evaluate with Jacobians, and a pose solve like the graph's
// (500 observations of the synthetic surround rig, Huber loss, quaternion manifold, from a 0.3 m /
// 1 deg prior error). Thread CPU time (the machine may be shared).
//
//   reprojection_cost_bench [observations=2000] [repetitions=50]
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <memory>
#include <random>
#include <vector>

#include <ceres/ceres.h>

#include "mozard/visual/camera.h"
#include "reprojection_error.h"
#include "synthetic_rig.h"

namespace {

using namespace mozard;
using namespace mozard::visual;

double ThreadSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

struct Observation {
  int camera;
  Eigen::Vector3d p_M;
  Eigen::Vector2d uv;
};

using Factory = ceres::CostFunction* (*)(const CameraIntrinsics&, const Pose&,
                                         const Eigen::Vector3d&, const Eigen::Vector2d&, double);

}  // namespace

int main(int argc, char** argv) {
  const int n = argc > 1 ? std::max(10, std::atoi(argv[1])) : 2000;
  const int reps = argc > 2 ? std::max(3, std::atoi(argv[2])) : 50;
  const SensorRig rig = testing::SurroundRig();
  std::vector<Camera> cameras;
  for (const auto& m : rig.cameras) cameras.emplace_back(m);
  const Pose T_MB = Pose::FromXYZRPY(3.0, -1.0, 0.2, 0.01, -0.02, 0.4);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.5);
  std::vector<Observation> obs;
  while (static_cast<int>(obs.size()) < n) {
    const int c = static_cast<int>(obs.size()) % 4;
    const double depth = 4.0 + 20.0 * (U(rng) + 1.0) / 2.0;
    const Eigen::Vector3d p_C(0.8 * depth * U(rng), 0.6 * depth * U(rng), depth);
    Eigen::Vector2d uv;
    if (!cameras[c].Project(p_C, &uv)) continue;
    obs.push_back({c, T_MB * (cameras[c].T_BC() * p_C), uv + Eigen::Vector2d(noise(rng), noise(rng))});
  }

  const Factory factories[2] = {&internal::ReprojectionError::CreateAutoDiff,
                                &internal::ReprojectionError::Create};
  const char* names[2] = {"autodiff (baseline)", "analytic"};
  std::printf("reprojection cost, %d observations of the 4-camera fisheye rig, %d repetitions\n",
              n, reps);
  std::printf("%-20s %14s %14s\n", "", "Evaluate+J ns", "residual ns");
  double eval_ns[2] = {0, 0};
  for (int k = 0; k < 2; ++k) {
    std::vector<std::unique_ptr<ceres::CostFunction>> costs;
    for (const auto& o : obs) {
      costs.emplace_back(factories[k](cameras[o.camera].intrinsics(), cameras[o.camera].T_BC(),
                                      o.p_M, o.uv, 1.0));
    }
    double p[3] = {T_MB.translation().x(), T_MB.translation().y(), T_MB.translation().z()};
    double q[4] = {T_MB.rotation().x(), T_MB.rotation().y(), T_MB.rotation().z(), T_MB.rotation().w()};
    const double* params[2] = {p, q};
    double r[2], Jp[6], Jq[8];
    double* J[2] = {Jp, Jq};
    std::vector<double> with_j, without_j;
    double sink = 0;
    for (int rep = 0; rep < reps; ++rep) {
      double t0 = ThreadSeconds();
      for (const auto& c : costs) {
        c->Evaluate(params, r, J);
        sink += Jq[0];
      }
      with_j.push_back((ThreadSeconds() - t0) / n * 1e9);
      t0 = ThreadSeconds();
      for (const auto& c : costs) {
        c->Evaluate(params, r, nullptr);
        sink += r[0];
      }
      without_j.push_back((ThreadSeconds() - t0) / n * 1e9);
    }
    eval_ns[k] = Median(with_j);
    std::printf("%-20s %14.1f %14.1f%s\n", names[k], eval_ns[k], Median(without_j),
                sink == 12345.678 ? " " : "");
  }
  std::printf("speed-up of Evaluate with Jacobians: %.2fx\n\n", eval_ns[0] / eval_ns[1]);

  // A pose solve like the graph's, 500 observations.
  const int m = std::min(n, 500);
  Vector6d delta;
  delta << 0.18, -0.24, 0.06, 0.005, -0.003, 0.015;  // 0.3 m, ~1 deg
  const Pose start = T_MB.Boxplus(delta);
  std::printf("pose solve, %d observations, Huber 1 px, from a 0.3 m / 1 deg error:\n", m);
  std::printf("%-20s %12s %12s %6s %14s\n", "", "solve ms p50", "solve ms max", "iter",
              "error to truth");
  Eigen::Vector3d solved[2];
  double solve_ms[2] = {0, 0};
  for (int k = 0; k < 2; ++k) {
    std::vector<double> ms;
    int iterations = 0;
    for (int rep = 0; rep < std::max(3, reps / 5); ++rep) {
      double p[3] = {start.translation().x(), start.translation().y(), start.translation().z()};
      double q[4] = {start.rotation().x(), start.rotation().y(), start.rotation().z(),
                     start.rotation().w()};
      ceres::Problem::Options po;
      po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
      ceres::Problem problem(po);
      ceres::HuberLoss loss(1.0);
      for (int i = 0; i < m; ++i) {
        const auto& o = obs[i];
        problem.AddResidualBlock(factories[k](cameras[o.camera].intrinsics(),
                                              cameras[o.camera].T_BC(), o.p_M, o.uv, 1.0),
                                 &loss, p, q);
      }
      problem.SetManifold(q, new ceres::EigenQuaternionManifold);
      ceres::Solver::Options so;
      so.linear_solver_type = ceres::DENSE_QR;
      so.max_num_iterations = 20;
      so.num_threads = 1;
      ceres::Solver::Summary summary;
      const double t0 = ThreadSeconds();
      ceres::Solve(so, &problem, &summary);
      ms.push_back((ThreadSeconds() - t0) * 1e3);
      iterations = static_cast<int>(summary.iterations.size()) - 1;
      solved[k] = Eigen::Vector3d(p[0], p[1], p[2]);
    }
    solve_ms[k] = Median(ms);
    std::printf("%-20s %12.3f %12.3f %6d %12.4f m\n", names[k], solve_ms[k],
                *std::max_element(ms.begin(), ms.end()), iterations,
                (solved[k] - T_MB.translation()).norm());
  }
  std::printf("speed-up of the solve: %.2fx; the two solutions differ by %.2e m\n",
              solve_ms[0] / solve_ms[1], (solved[0] - solved[1]).norm());
  return 0;
}
