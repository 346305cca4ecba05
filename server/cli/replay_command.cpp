// `mozard replay`: a recorded session through the Localizer (the daemon's code), against a map.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <sstream>

#include <spdlog/spdlog.h>

#include "mozard/core/command.h"
#include "mozard/core/console_log.h"
#include "mozard/core/progress.h"
#include "mozard/core/session.h"
#include "mozard/mapdb/tile_cache.h"
#include "mozard/server/replay.h"

namespace {

struct ReplayArgs {
  std::string map;
  std::string plugins;
  std::string log_path;
  bool verbose = false;
  mozard::server::ReplayOptions options;
};

std::vector<std::string> SplitList(const std::string& text) {
  std::vector<std::string> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    if (!item.empty()) out.push_back(item);
  }
  return out;
}

// The recorded time the session spans (odometry and GNSS, the streams every session has), for
// the share of the drive replayed; false when it has neither.
bool DriveSpan(const std::string& session_dir, mozard::Stamp* first, double* seconds) {
  mozard::session::SessionReader reader;
  std::string ignored;
  if (!reader.Open(session_dir, &ignored)) return false;
  std::vector<mozard::Stamp> ends;
  if (!reader.odometry().empty()) ends = {reader.odometry().front().stamp, reader.odometry().back().stamp};
  if (!reader.gnss().empty()) {
    ends.push_back(reader.gnss().front().stamp);
    ends.push_back(reader.gnss().back().stamp);
  }
  if (ends.empty()) return false;
  *first = *std::min_element(ends.begin(), ends.end());
  *seconds = (*std::max_element(ends.begin(), ends.end()) - *first).ToSeconds();
  return *seconds > 0;
}

int RunReplayCommand(ReplayArgs& args) {
  using namespace mozard;
  args.options.plugins = SplitList(args.plugins);
  // On a terminal a live line with the share of the drive replayed; otherwise one line when it
  // is done. The localizer's state changes go to --log (and with -v to the console too).
  cli::Progress progress(std::cout, cli::ConsoleProgressOptions("mozard replay", "sessions"));
  cli::ScopedConsoleLog log;
  std::string error;
  if (!log.Open(args.log_path, args.verbose, &progress, &error)) {
    progress.Close();
    std::fprintf(stderr, "mozard replay: --log: %s\n", error.c_str());
    return cli::kExitBadInput;
  }
  mapdb::TileCache map;
  mapdb::TileCacheOptions cache_options;
  cache_options.background_thread = false;  // deterministic: prefetching inside UpdateVehicle
  if (!map.Open(args.map, cache_options, &error)) {
    progress.Close();
    std::fprintf(stderr, "mozard replay: %s\n", error.c_str());
    return cli::kExitBadInput;
  }
  Stamp first;
  double drive_s = 0;
  const bool has_span = DriveSpan(args.options.session_dir, &first, &drive_s);
  progress.SetTotal(1);
  const std::string name = std::filesystem::path(args.options.session_dir).filename().string();
  progress.Stage("replay", name);
  const int id = progress.Begin(name);
  server::ReplaySummary summary;
  const auto on_frame = [&](const server::FrameReport& r) {
    if (r.has_pose) {
      const auto& t = r.T_MB.pose.translation();
      map.UpdateVehicle(t.x(), t.y(), r.T_MB.pose.yaw(), 0.0);
    }
    if (has_span) progress.Advance(id, (r.stamp - first).ToSeconds() / drive_s);
    if (args.verbose) spdlog::info("{}", r.BriefReport());
  };
  if (!server::RunReplay(args.options, map, &summary, &error, on_frame)) {
    progress.Close();
    std::fprintf(stderr, "mozard replay: %s\n", error.c_str());
    return cli::kExitBadInput;
  }
  progress.End(id, name + ": " + summary.BriefReport());
  progress.Close();
  std::printf("%s\n", summary.localizer.FullReport().c_str());
  if (!args.options.tum_path.empty()) std::printf("trajectory: %s\n", args.options.tum_path.c_str());
  if (!args.options.frames_path.empty()) std::printf("frames:     %s\n", args.options.frames_path.c_str());
  if (!args.log_path.empty()) std::printf("log:        %s\n", args.log_path.c_str());
  return cli::kExitOk;
}

}  // namespace

MOZARD_COMMAND(replay, "Run a recorded session through the localizer against a map", [](CLI::App& app) {
  auto args = std::make_shared<ReplayArgs>();
  app.add_option("--map", args->map, "Map database: a file or a postgresql:// URL (mozard-map create / add-session)")->required();
  app.add_option("--session", args->options.session_dir, "Session directory (docs/formats.md)")
      ->required();
  app.add_option("--plugins", args->plugins,
                 "Comma-separated plugins, in order (default: those of the config)");
  app.add_option("--config", args->options.config_path,
                 "Localizer config (e.g. config/localizer.yaml; default: built-in defaults)");
  app.add_option("--out", args->options.tum_path, "Estimated trajectory T_MB (TUM)");
  app.add_option("--frames", args->options.frames_path, "One JSON line per frame (docs/formats.md)");
  app.add_flag("--realtime", args->options.realtime, "Replay at recorded speed (default: as fast as possible)");
  app.add_option("--speed", args->options.speed, "With --realtime: sensor seconds per wall second")
      ->check(CLI::PositiveNumber);
  app.add_option("--log", args->log_path,
                 "Write the localizer's log (state changes, warnings) to this file");
  app.add_flag("-v,--verbose", args->verbose,
               "The localizer's info log and one line per frame on the console too");
  return [args]() { return RunReplayCommand(*args); };
});
