// `mozard demo`: the main job (see demo.h).
#include <cstdio>
#include <iostream>
#include <memory>

#include "demo.h"
#include "mozard/core/command.h"

namespace {

struct Args {
  mozard::demo::DemoOptions options;
};

int Run(const Args& args) {
  mozard::demo::DemoResult result;
  std::string error;
  if (!mozard::demo::RunDemo(args.options, &result, &error)) {
    std::cerr << "mozard demo: " << error << "\n";
    return mozard::cli::kExitFailed;
  }
  std::cout << "\n" << result.Table();
  std::cout << "report: " << result.report_path << "\njson:   " << result.json_path << "\n";
  return mozard::cli::kExitOk;
}

}  // namespace

MOZARD_COMMAND(demo, "Run the multi-session experiment (Table I) on the synthetic city", [](CLI::App& app) {
  auto args = std::make_shared<Args>();
  app.add_option("--out", args->options.out_dir, "Output folder (replaced when written by an earlier demo)")
      ->capture_default_str();
  app.add_flag("--quick", args->options.quick, "A small city (about a minute; CI runs this)");
  app.add_option("--json", args->options.json_path, "Also write the report's JSON here");
  app.add_option("--config", args->options.config_path,
                 "Localizer config (default: config/localizer.yaml when present, else built-in defaults)");
  app.add_option("--seed", args->options.seed, "City seed")->capture_default_str();
  app.add_option("--km", args->options.km, "Road length [km] (default 3, quick 0.8)");
  app.add_option("--sessions", args->options.sessions, "Sessions, 2..10 (default 5, quick 3)");
  return [args]() { return Run(*args); };
});
