// `mozard sim`: generate the synthetic city and its sessions.
#include <cstdio>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>

#include "mozard/core/command.h"
#include "mozard/core/progress.h"
#include "mozard/sim/simulator.h"

namespace {

struct SimArgs {
  std::string out;
  std::uint64_t seed = 1;
  double km = 3.0;
  int sessions = 5;
  int reversed = 0;
  int turnaround = 0;
  int threads = 2;
  std::string sensors;
  std::string lidar;
  bool no_curbs = false;
};

int RunSim(const SimArgs& args) {
  mozard::sim::CityOptions options;
  options.seed = args.seed;
  options.km = args.km;
  options.sessions = args.sessions;
  options.reversed_sessions = args.reversed;
  options.turnaround_sessions = args.turnaround;
  std::string error;
  if (!args.sensors.empty() && !mozard::sim::LoadNoiseOptions(args.sensors, &options.noise, &error)) {
    std::cerr << "mozard sim: " << error << "\n";
    return mozard::cli::kExitUsage;
  }
  if (!args.lidar.empty()) {
    mozard::sim::LidarOptions lidar = options.noise.lidar.value_or(mozard::sim::LidarOptions());
    if (!mozard::sim::LoadLidarOptions(args.lidar, &lidar, &error)) {
      std::cerr << "mozard sim: " << error << "\n";
      return mozard::cli::kExitUsage;
    }
    options.noise.lidar = lidar;
  }
  options.curbs = !args.no_curbs;
  if (!options.curbs && !options.noise.lidar) {
    std::cerr << "mozard sim: --no-curbs leaves the sessions without curbs and without scans; give "
                 "--lidar hdl64|vlp32|FILE.yaml (or a lidar: block in --sensors) too\n";
    return mozard::cli::kExitUsage;
  }
  if (!options.IsValid(&error)) {
    std::cerr << "mozard sim: " << error << "\n";
    return mozard::cli::kExitUsage;
  }
  // On a terminal a live block with the sessions being written; otherwise one line per session.
  mozard::cli::Progress progress(std::cout, mozard::cli::ConsoleProgressOptions("mozard sim", "sessions"));
  progress.SetTotal(options.sessions);
  char km[32];
  std::snprintf(km, sizeof(km), "%.1f km", options.km);
  progress.Stage("world", km);
  const mozard::sim::City city = mozard::sim::GenerateCity(options);
  progress.Stage("sessions", std::to_string(options.sessions) + " into " + args.out);
  std::mutex mutex;
  std::map<int, int> ids;  // session number -> progress id
  const auto on_session = [&](const mozard::sim::SessionPlan& plan, const mozard::sim::SessionSummary* done) {
    std::unique_lock<std::mutex> lock(mutex);
    if (!done) {
      ids[plan.number] = progress.Begin(plan.name);
      return;
    }
    const int id = ids[plan.number];
    lock.unlock();
    progress.End(id, done->BriefReport());
  };
  mozard::sim::SimSummary summary;
  const bool ok = mozard::sim::WriteCity(city, args.out, &summary, &error, args.threads, on_session);
  progress.Close();
  if (!ok) {
    std::cerr << "mozard sim: " << error << "\n";
    return mozard::cli::kExitFailed;
  }
  std::cout << summary.FullReport();
  return mozard::cli::kExitOk;
}

}  // namespace

MOZARD_COMMAND(sim, "Generate the synthetic city (world.json) and its sessions s1..sN", [](CLI::App& app) {
  auto args = std::make_shared<SimArgs>();
  app.add_option("--out", args->out, "Output directory (sessions must not exist yet)")->required();
  app.add_option("--seed", args->seed, "Random seed (the city and every session are deterministic)");
  app.add_option("--km", args->km, "Length of the driven road [km], 0.3..20 (default 3)");
  app.add_option("--sessions", args->sessions, "Number of sessions, months apart (default 5)");
  app.add_option("--reversed", args->reversed,
                 "The last N sessions drive the routes the other way (default 0)");
  app.add_option("--turnaround", args->turnaround,
                 "The N sessions before those turn around at the roundabout (default 0)");
  app.add_option("--threads", args->threads,
                 "Sessions generated in parallel; with fewer sessions than threads, the rest cast "
                 "each session's LiDAR scans in parallel (default 2; same output)");
  app.add_option("--sensors", args->sensors,
                 "Sensor settings (YAML, keys of docs/simulation.md \"Sensor settings\"; e.g. "
                 "config/sim_sensors.yaml): curb density, range, dropout, noise, clutter, GNSS");
  app.add_option("--lidar", args->lidar,
                 "Also write raw LiDAR scans lidar/<stamp>.bin, ray cast against the world: a preset "
                 "(hdl64, vlp32) or a YAML file of LiDAR keys (docs/simulation.md \"LiDAR scans\"; "
                 "replaces a lidar: block of --sensors)");
  app.add_flag("--no-curbs", args->no_curbs,
               "Do not write the simulated curb detections (curbs/): sessions of scans only, for "
               "mozard detect-curbs --session");
  return [args]() { return RunSim(*args); };
});
