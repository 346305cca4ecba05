#pragma once
/// \file Subcommands of the `mozard` tool. Each module registers its commands from its own folder:
///
///   // sim/cli/sim_command.cpp (compiled into an OBJECT library listed with mozard_add_command)
///   MOZARD_COMMAND(sim, "Generate the synthetic city and its sessions", [](CLI::App& app) {
///     auto opts = std::make_shared<SimArgs>();
///     app.add_option("--out", opts->out, "...")->required();
///     return [opts]() { return RunSim(*opts); };   // returns the process exit code
///   });
///
/// Exit codes shared by all commands: 0 success, 1 the job failed, 2 bad command line (CLI11),
/// 3 bad input data (a file that is missing, malformed or of the wrong kind).

#include <functional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

namespace mozard::cli {

inline constexpr int kExitOk = 0;
inline constexpr int kExitFailed = 1;
inline constexpr int kExitUsage = 2;
inline constexpr int kExitBadInput = 3;

using Runner = std::function<int()>;
using Setup = std::function<Runner(CLI::App&)>;

struct CommandInfo {
  std::string name;
  std::string description;
  Setup setup;
};

inline std::vector<CommandInfo>& Registry() {
  static std::vector<CommandInfo> registry;
  return registry;
}

struct CommandRegistration {
  CommandRegistration(const char* name, const char* description, Setup setup) {
    Registry().push_back({name, description, std::move(setup)});
  }
};

}  // namespace mozard::cli

#define MOZARD_COMMAND(ident, description, setup) \
  static ::mozard::cli::CommandRegistration mozard_command_##ident(#ident, description, setup)
