// `mozard`: one tool, many subcommands (sim, eval, demo, replay, detect-curbs, import, feed, ...).
// Each subcommand lives in its module's folder and registers itself (mozard/core/command.h).
#include <algorithm>
#include <iostream>

#include "mozard/core/command.h"

int main(int argc, char** argv) {
  CLI::App app{"MOZARD: multi-modal map-based localization (visual keypoints + curbstones + odometry)"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string("mozard ") + MOZARD_VERSION);
  auto& registry = mozard::cli::Registry();
  std::sort(registry.begin(), registry.end(),
            [](const auto& a, const auto& b) { return a.name < b.name; });
  std::vector<std::pair<CLI::App*, mozard::cli::Runner>> runners;
  for (const auto& command : registry) {
    CLI::App* sub = app.add_subcommand(command.name, command.description);
    runners.emplace_back(sub, command.setup(*sub));
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? 0 : mozard::cli::kExitUsage;
  }
  for (auto& [sub, run] : runners) {
    if (sub->parsed()) return run();
  }
  return mozard::cli::kExitUsage;
}
