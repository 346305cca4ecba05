// `mozard replay`: a recorded session through the Localizer (the daemon's code), against a map.
#include <algorithm>
#include <cmath>
#include <limits>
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
#include "mozard/mapdb/map_store.h"
#include "mozard/mapdb/tile_cache.h"
#include "mozard/occupancy/stale_tiles.h"
#include "mozard/occupancy/visibility.h"
#include "mozard/server/replay.h"

namespace {

struct ReplayArgs {
  std::string map;
  std::string plugins;
  std::string log_path;
  std::string stale_tiles;  // the re-mapping list (CSV, or JSON for *.json)
  bool no_visibility = false;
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

// The localized poses of the replay (frames with a map constraint), by stamp.
struct LocalizedPose {
  mozard::Stamp stamp;
  mozard::Pose T_MB;
};

// The stale-tile pass after the replay (docs/occupancy.md, "Stale tiles"): every scan of the
// session within 0.1 s of a localized frame, one per 2 m of travel, compared with the map's
// occupancy. False with a message when the session's scans cannot be read.
bool WriteStaleTiles(const std::string& session_dir, const std::vector<LocalizedPose>& poses,
                     const mozard::plugin::MapAccess& map, const std::string& path, std::string* summary,
                     std::string* error) {
  using namespace mozard;
  session::SessionReader reader;
  if (!reader.Open(session_dir, error)) return false;
  const SensorRig& rig = reader.info().rig;
  occupancy::OccupancyOptions build;
  occupancy::StaleTileDetector detector(build, occupancy::StaleTileOptions());
  Eigen::Vector3d last = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  std::size_t used = 0;
  for (Stamp stamp : reader.lidar_stamps()) {
    const auto it = std::lower_bound(poses.begin(), poses.end(), stamp,
                                     [](const LocalizedPose& p, Stamp s) { return p.stamp < s; });
    const LocalizedPose* best = nullptr;
    double dt = 0.1;
    for (auto c : {it, it == poses.begin() ? poses.end() : it - 1}) {
      if (c == poses.end()) continue;
      const double d = std::abs((c->stamp - stamp).ToSeconds());
      if (d <= dt) dt = d, best = &*c;
    }
    if (!best) continue;
    const Pose T_ML = best->T_MB * rig.T_BL;
    if (last.allFinite() && (T_ML.translation() - last).norm() < build.min_scan_spacing_m) continue;
    LidarScan scan;
    if (!reader.ReadLidar(stamp, &scan, error)) return false;
    last = T_ML.translation();
    occupancy::ScanInMap m;
    m.origin_M = T_ML.translation();
    m.stamp = stamp;
    m.points_M.reserve(scan.points_L.size());
    for (const LidarPoint& p : scan.points_L)
      if (std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z))
        m.points_M.push_back((T_ML * Eigen::Vector3d(p.x, p.y, p.z)).cast<float>());
    detector.AddScan(m, map);
    ++used;
  }
  for (const std::string& p : detector.problems()) std::fprintf(stderr, "mozard replay: --stale-tiles: %s\n", p.c_str());
  if (!detector.WriteList(path, error)) return false;
  const auto tiles = detector.Tiles();
  std::size_t stale = 0;
  for (const auto& t : tiles) stale += t.stale ? 1 : 0;
  *summary = std::to_string(stale) + " of " + std::to_string(tiles.size()) + " observed tiles stale (" +
             std::to_string(used) + " scans compared)";
  return true;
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
  // The map's occupancy layer: visibility for the plugins, and the stale-tile list.
  bool has_occupancy = false;
  {
    mapdb::MapStore store;
    std::vector<std::string> layers;
    if (store.Open(args.map, mapdb::OpenMode::kReadOnly, &error) && store.Layers(&layers, &error))
      has_occupancy = std::find(layers.begin(), layers.end(), occupancy::kOccupancyLayer) != layers.end();
  }
  if (!args.stale_tiles.empty() && !has_occupancy) {
    progress.Close();
    std::fprintf(stderr,
                 "mozard replay: --stale-tiles: %s has no occupancy layer to compare the scans with "
                 "(mozard-map add-session MAP SESSION --plugins occupancy)\n",
                 args.map.c_str());
    return cli::kExitBadInput;
  }
  std::unique_ptr<occupancy::OccupancyMapAccess> with_visibility;
  if (has_occupancy && !args.no_visibility) with_visibility = std::make_unique<occupancy::OccupancyMapAccess>(&map);
  const plugin::MapAccess& access = with_visibility ? static_cast<const plugin::MapAccess&>(*with_visibility) : map;
  std::vector<LocalizedPose> localized;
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
      if (r.localized && (localized.empty() || localized.back().stamp < r.stamp))
        localized.push_back({r.stamp, r.T_MB.pose});
    }
    if (has_span) progress.Advance(id, (r.stamp - first).ToSeconds() / drive_s);
    if (args.verbose) spdlog::info("{}", r.BriefReport());
  };
  if (!server::RunReplay(args.options, access, &summary, &error, on_frame)) {
    progress.Close();
    std::fprintf(stderr, "mozard replay: %s\n", error.c_str());
    return cli::kExitBadInput;
  }
  progress.End(id, name + ": " + summary.BriefReport());
  progress.Close();
  std::printf("%s\n", summary.localizer.FullReport().c_str());
  if (with_visibility) {
    const occupancy::VisibilityStats v = with_visibility->stats();
    std::printf("visibility: %zu queries, %zu rays, %zu hidden, %zu occupancy tiles fetched\n", v.queries, v.rays,
                v.hidden, v.tiles_fetched);
  }
  if (!args.stale_tiles.empty()) {
    std::string stale;
    if (!WriteStaleTiles(args.options.session_dir, localized, map, args.stale_tiles, &stale, &error)) {
      std::fprintf(stderr, "mozard replay: --stale-tiles: %s\n", error.c_str());
      return cli::kExitBadInput;
    }
    std::printf("stale tiles: %s: %s\n", args.stale_tiles.c_str(), stale.c_str());
  }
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
  app.add_option("--stale-tiles", args->stale_tiles,
                 "Write the re-mapping list: map tiles whose occupancy the drive contradicts (CSV; JSON "
                 "when FILE ends in .json; needs the map's occupancy layer)");
  app.add_flag("--no-visibility", args->no_visibility,
               "Do not offer the plugins the occupancy layer's visibility service (default: offered "
               "when the map has the layer)");
  app.add_flag("--realtime", args->options.realtime, "Replay at recorded speed (default: as fast as possible)");
  app.add_option("--speed", args->options.speed, "With --realtime: sensor seconds per wall second")
      ->check(CLI::PositiveNumber);
  app.add_option("--log", args->log_path,
                 "Write the localizer's log (state changes, warnings) to this file");
  app.add_flag("-v,--verbose", args->verbose,
               "The localizer's info log and one line per frame on the console too");
  return [args]() { return RunReplayCommand(*args); };
});
