// `mozard demo`: the main job (see demo.h).
#include <iostream>
#include <memory>

#include "demo.h"
#include "mozard/core/command.h"
#include "mozard/core/progress.h"
#include "sweep.h"

namespace {

struct Args {
  mozard::demo::DemoOptions options;
  bool sweep = false;
  bool out_given = false;
  mozard::demo::SweepOptions sweep_options;
};

int RunSweep(const Args& args) {
  mozard::demo::SweepOptions o = args.sweep_options;
  if (args.out_given) o.out_dir = args.options.out_dir;
  o.config_path = args.options.config_path;
  o.seed = args.options.seed;
  o.verbose = args.options.verbose;
  if (args.options.km > 0) o.km = args.options.km;
  mozard::demo::SweepResult result;
  std::string error;
  mozard::cli::Progress progress(std::cout, mozard::cli::ConsoleProgressOptions("mozard demo --sweep"));
  const bool ok = mozard::demo::RunSweep(o, &progress, &result, &error);
  progress.Close();
  if (!ok) {
    std::cerr << "mozard demo --sweep: " << error << "\n";
    if (!result.log_path.empty()) std::cerr << "log: " << result.log_path << "\n";
    return mozard::cli::kExitFailed;
  }
  std::cout << "\n" << result.Table() << "\nreport: " << result.report_path << "\nlog:    " << result.log_path
            << "\n";
  return mozard::cli::kExitOk;
}

int Run(const Args& args) {
  if (args.sweep) return RunSweep(args);
  mozard::demo::DemoResult result;
  std::string error;
  mozard::cli::Progress progress(std::cout, mozard::cli::ConsoleProgressOptions("mozard demo"));
  const bool ok = mozard::demo::RunDemo(args.options, &progress, &result, &error);
  progress.Close();
  if (!ok) {
    std::cerr << "mozard demo: " << error << "\n";
    if (!result.log_path.empty()) std::cerr << "log: " << result.log_path << "\n";
    return mozard::cli::kExitFailed;
  }
  std::cout << "\n" << result.Table();
  std::cout << "report: " << result.html_path << "\n        " << result.report_path << "\njson:   " << result.json_path
            << "\nlog:    " << result.log_path << "\n";
  return mozard::cli::kExitOk;
}

}  // namespace

MOZARD_COMMAND(demo, "Run the multi-session experiment (Table I) on the synthetic city", [](CLI::App& app) {
  auto args = std::make_shared<Args>();
  app.add_option("--out", args->options.out_dir, "Output folder (replaced when written by an earlier demo)")
      ->capture_default_str();
  app.add_flag("--quick", args->options.quick, "A small city (about a minute; CI runs this)");
  app.add_flag("-v,--verbose", args->options.verbose,
               "The localizer's info logs on the console too (they always go to OUT/demo.log)");
  app.add_option("--json", args->options.json_path, "Also write the report's JSON here");
  app.add_option("--config", args->options.config_path,
                 "Localizer config (default: config/localizer.yaml when present, else built-in defaults)");
  app.add_option("--seed", args->options.seed, "City seed")->capture_default_str();
  app.add_option("--km", args->options.km, "Road length [km] (default 3, quick 0.8)");
  app.add_option("--sessions", args->options.sessions, "Sessions, 2..10 (default 5, quick 3)");
  app.add_option("--lidar", args->options.lidar,
                 "The sessions' LiDAR: hdl64, vlp32 or a YAML file (docs/simulation.md); none: no scans and "
                 "no MOZARD run with poles")
      ->capture_default_str();
  app.add_option("--lidar-rate", args->options.lidar_rate_hz, "LiDAR scans per second written (10 / n)")
      ->capture_default_str();
  app.add_option("--lidar-mix", args->options.lidar_mixes,
                 "With scans: a mix of LiDAR plugins run as one more system MOZARD+<mix> (names joined by '+': "
                 "poles, road_markings, poles+road_markings; repeatable; all: every mix, the rows of Table I "
                 "per modality). Default: all LiDAR plugins together");
  app.add_flag("--sweep", args->sweep,
               "Robustness sweep instead of Table I: MOZARD against each sensor knob of the "
               "simulator (1 km cities; report in sweep-out/ unless --out)");
  app.add_option("--knob", args->sweep_options.knobs,
                 "With --sweep: only these knobs (repeatable; default all)");
  app.add_option("--sensors", args->sweep_options.sensors_path,
                 "With --sweep: the sensor settings the knobs vary from (a mozard sim --sensors file)");
  app.add_option("--threads", args->sweep_options.threads,
                 "With --sweep: settings run in parallel (default 2)");
  CLI::Option* out = app.get_option("--out");
  return [=]() {  // [=]: a capture list with a comma would split the macro's arguments
    args->out_given = out->count() > 0;
    return Run(*args);
  };
});
