// `mozard replay`: a recorded session through the Localizer (the daemon's code), against a map.
#include <cstdio>
#include <memory>
#include <sstream>

#include <spdlog/spdlog.h>

#include "mozard/core/command.h"
#include "mozard/mapdb/tile_cache.h"
#include "mozard/server/replay.h"

namespace {

struct ReplayArgs {
  std::string map;
  std::string plugins;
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

int RunReplayCommand(ReplayArgs& args) {
  using namespace mozard;
  spdlog::set_level(args.verbose ? spdlog::level::debug : spdlog::level::info);
  args.options.plugins = SplitList(args.plugins);
  mapdb::TileCache map;
  mapdb::TileCacheOptions cache_options;
  cache_options.background_thread = false;  // deterministic: prefetching inside UpdateVehicle
  std::string error;
  if (!map.Open(args.map, cache_options, &error)) {
    std::fprintf(stderr, "mozard replay: %s\n", error.c_str());
    return cli::kExitBadInput;
  }
  server::ReplaySummary summary;
  const auto on_frame = [&map](const server::FrameReport& r) {
    if (r.has_pose) {
      const auto& t = r.T_MB.pose.translation();
      map.UpdateVehicle(t.x(), t.y(), r.T_MB.pose.yaw(), 0.0);
    }
    spdlog::debug("{}", r.BriefReport());
  };
  if (!server::RunReplay(args.options, map, &summary, &error, on_frame)) {
    std::fprintf(stderr, "mozard replay: %s\n", error.c_str());
    return cli::kExitBadInput;
  }
  std::printf("%s\n%s\n", summary.BriefReport().c_str(), summary.localizer.FullReport().c_str());
  return cli::kExitOk;
}

}  // namespace

MOZARD_COMMAND(replay, "Run a recorded session through the localizer against a map", [](CLI::App& app) {
  auto args = std::make_shared<ReplayArgs>();
  app.add_option("--map", args->map, "Map database (mozard-map create / add-session)")->required();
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
  app.add_flag("-v,--verbose", args->verbose, "Log every frame");
  return [args]() { return RunReplayCommand(*args); };
});
