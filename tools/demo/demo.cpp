#include "demo.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <future>
#include <map>
#include <sstream>
#include <unordered_map>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "mozard/core/config.h"
#include "mozard/mapdb/add_session.h"
#include "mozard/mapdb/map_store.h"
#include "mozard/mapdb/tile_cache.h"
#include "mozard/plugin_registry.h"
#include "mozard/server/localizer.h"
#include "mozard/server/replay.h"
#include "mozard/sim/simulator.h"
#include "mozard/core/console_log.h"
#include "pipeline.h"
#include "report.h"
#include "svg.h"

namespace fs = std::filesystem;

namespace mozard::demo {
namespace {

constexpr const char* kMarker = ".mozard-demo";
constexpr const char* kCurbPlugin = "curbstones";
constexpr const char* kVisualPlugin = "visual_keypoints";
/// A session joins the map with the poses of its localized frames whose horizontal 1-sigma is
/// below this [m]; dead-reckoned or lost stretches are left out, so they cannot corrupt the map.
constexpr double kMaxJoinSigmaM = 0.3;

bool Fail(std::string* error, const std::string& text) {
  if (error) *error = text;
  return false;
}

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

// Clears what an earlier demo left in `dir`; refuses a folder with files of someone else.
bool PrepareOutput(const fs::path& dir, std::string* error) {
  std::error_code ec;
  if (fs::exists(dir, ec)) {
    if (!fs::is_directory(dir, ec)) return Fail(error, dir.string() + ": exists and is not a directory");
    if (!fs::is_empty(dir, ec) && !fs::exists(dir / kMarker, ec))
      return Fail(error, dir.string() +
                             ": exists, is not empty and was not written by `mozard demo`; choose "
                             "another --out");
    for (const auto& entry : fs::directory_iterator(dir, ec)) fs::remove_all(entry.path(), ec);
  }
  fs::create_directories(dir / "runs", ec);
  if (ec) return Fail(error, dir.string() + ": cannot create: " + ec.message());
  std::ofstream(dir / kMarker) << "written by mozard demo; the next run replaces this folder's contents\n";
  return true;
}

ModuleTiming Timing(const std::string& module, std::vector<double> ms) {
  ModuleTiming t;
  t.module = module;
  t.calls = static_cast<std::int64_t>(ms.size());
  if (ms.empty()) return t;
  double sum = 0;
  for (double v : ms) sum += v;
  t.mean_ms = sum / static_cast<double>(ms.size());
  t.p50_ms = eval::Percentile(ms, 50);
  t.p99_ms = eval::Percentile(ms, 99);
  return t;
}

struct System {
  std::string name;
  std::vector<std::string> plugins;
  server::LocalizerConfig config;
};

std::string RunLabel(const std::string& system, int map_sessions, const std::string& session) {
  return system + " " + MapLabel(map_sessions) + " on " + session;
}

// One line for the console when a run is done.
std::string RunLine(const RunResult& r) {
  double lost_m = 0;
  for (const auto& l : r.lost) lost_m += l.length_m;
  return RunLabel(r.system, r.map_sessions, r.session_name) + (r.route == "standard" ? "" : " (" + r.route + ")") +
         ": recall " + Fmt("%.2f %%", 100 * r.eval.recall) + ", planar " +
         Fmt("%.3f m", r.eval.planar_m.median) + ", lateral " + Fmt("%.3f m", r.eval.lateral_m.median) +
         " (medians), " + std::to_string(r.lost.size()) + " stretches lost (" + Fmt("%.0f m", lost_m) + "), " +
         Fmt("%.0f s", r.replay_wall_s);
}

// One replay + evaluation; `progress_id` is advanced with the share of the drive replayed.
bool Localize(const System& system, const mapdb::TileCache& map, const session::SessionReader& session,
              const std::vector<char>& open_stretch, int map_sessions, int session_number,
              const fs::path& run_dir, Progress* progress, int progress_id, RunResult* run, RunTrace* trace,
              std::string* error) {
  server::ReplayOptions ro;
  ro.session_dir = session.directory();
  ro.tum_path = (run_dir / (system.name + ".tum")).string();
  ro.frames_path = (run_dir / (system.name + ".frames.jsonl")).string();
  std::vector<eval::FrameStatus> frames, curb_frames, visual_frames;
  std::map<std::string, std::vector<double>> module_ms;
  std::vector<FrameOutcome> outcomes;
  trace->system = system.name;
  trace->frames.clear();
  const auto& reference = session.ground_truth();
  const Stamp drive_start = reference.empty() ? Stamp() : reference.front().stamp;
  const double drive_s = reference.empty() ? 0.0 : (reference.back().stamp - drive_start).ToSeconds();
  auto on_frame = [&](const server::FrameReport& r) {
    frames.push_back({r.stamp, r.localized});
    FrameOutcome outcome{r.stamp, r.localized, server::ToString(r.state), {}};
    if (!r.localized) {
      for (const auto& p : r.plugins)
        if (!p.accepted && !p.reason.empty()) outcome.reasons.push_back(p.plugin + ": " + p.reason);
      if (outcome.reasons.empty() && !r.event.empty()) outcome.reasons.push_back(r.event);
    }
    outcomes.push_back(std::move(outcome));
    if (drive_s > 0) progress->Advance(progress_id, (r.stamp - drive_start).ToSeconds() / drive_s);
    bool curb = false, visual = false;
    for (const auto& p : r.plugins) {
      module_ms[p.plugin].push_back(p.milliseconds);
      if (p.plugin == kCurbPlugin) curb = p.accepted;
      if (p.plugin == kVisualPlugin) visual = p.accepted;
    }
    curb_frames.push_back({r.stamp, curb});
    visual_frames.push_back({r.stamp, visual});
    if (r.graph.nodes > 0) module_ms["pose_graph"].push_back(r.graph.solve_ms + r.graph.covariance_ms);
    module_ms["frame_total"].push_back(r.total_ms);
    if (r.has_pose && r.localized) {
      const auto& c = r.T_MB.covariance;
      if (std::sqrt(c(0, 0) + c(1, 1)) < kMaxJoinSigmaM) {
        if (!trace->localized.empty() && trace->localized.back().stamp == r.stamp) trace->localized.pop_back();
        trace->localized.push_back({r.stamp, r.T_MB.pose});
      }
    }
    if (r.has_pose)
      trace->frames.push_back({r.stamp, r.T_MB.pose.translation().x(), r.T_MB.pose.translation().y(),
                               curb, visual, r.localized});
  };
  server::ReplaySummary rs;
  if (!server::RunReplay(ro, system.config, map, &rs, error, on_frame)) return false;
  std::vector<session::StampedPose> estimate;
  if (!session::ReadTum(ro.tum_path, &estimate, error)) return false;
  if (estimate.empty())
    return Fail(error, system.name + " produced no pose on " + session.info().name +
                           " (never initialized): see " + ro.frames_path);
  run->system = system.name;
  run->map_sessions = map_sessions;
  run->map_label = MapLabel(map_sessions);
  run->session = session_number;
  run->session_name = session.info().name;
  run->replay_wall_s = rs.wall_s;
  run->frames_per_s = rs.frames_per_s();
  eval::EvalOptions eo;
  if (!eval::Evaluate(estimate, reference, &frames, eo, &run->eval, error)) return false;
  eval::EvalResult part;
  std::string why_not;  // a modality's or a stretch's evaluation may have nothing to evaluate
  if (eval::Evaluate(estimate, reference, &curb_frames, eo, &part, error)) run->curb_recall = part.recall;
  if (eval::Evaluate(estimate, reference, &visual_frames, eo, &part, error)) run->visual_recall = part.recall;
  // The stretches without facades: the reference poses there and the estimates at them.
  std::vector<session::StampedPose> open_reference, open_estimate;
  for (std::size_t i = 0; i < reference.size() && i < open_stretch.size(); ++i)
    if (open_stretch[i]) open_reference.push_back(reference[i]);
  for (const auto& e : estimate) {
    const auto it = std::lower_bound(reference.begin(), reference.end(), e.stamp,
                                     [](const session::StampedPose& p, Stamp s) { return p.stamp < s; });
    const std::size_t i = static_cast<std::size_t>(it - reference.begin());
    if (i < open_stretch.size() && it->stamp == e.stamp && open_stretch[i]) open_estimate.push_back(e);
  }
  run->open_eval = eval::EvalResult();
  if (!open_reference.empty() && !open_estimate.empty())
    eval::Evaluate(open_estimate, open_reference, &frames, eo, &run->open_eval, &why_not);
  run->timings.clear();
  for (auto& [module, ms] : module_ms) run->timings.push_back(Timing(module, ms));
  std::stable_sort(outcomes.begin(), outcomes.end(),
                   [](const FrameOutcome& a, const FrameOutcome& b) { return a.stamp < b.stamp; });
  run->lost = FindLostStretches(outcomes, reference, run->eval.frame_hold_s, kMinLostStretchM);
  trace->reference = reference;
  trace->estimate = estimate;
  spdlog::info("demo: {:6} map {} on {}: {}", system.name, run->map_label, run->session_name,
               run->eval.BriefReport());
  return true;
}

}  // namespace

std::vector<char> OpenStretches(const sim::World& world, const std::vector<session::StampedPose>& reference) {
  constexpr double kCell = 10.0, kMaxDistance = 20.0;
  const auto& trunk = world.trunk;
  std::unordered_map<std::int64_t, std::vector<std::size_t>> grid;
  auto key = [](std::int64_t x, std::int64_t y) { return x * 1000003LL + y; };
  auto cell = [&](double v) { return static_cast<std::int64_t>(std::floor(v / kCell)); };
  for (std::size_t i = 0; i < trunk.points.size(); ++i)
    grid[key(cell(trunk.points[i].x()), cell(trunk.points[i].y()))].push_back(i);
  std::vector<char> open(reference.size(), 0);
  for (std::size_t k = 0; k < reference.size(); ++k) {
    const Eigen::Vector2d p = reference[k].pose.translation().head<2>();
    double best = kMaxDistance * kMaxDistance;
    long nearest = -1;
    for (std::int64_t dy = -2; dy <= 2; ++dy)
      for (std::int64_t dx = -2; dx <= 2; ++dx) {
        const auto it = grid.find(key(cell(p.x()) + dx, cell(p.y()) + dy));
        if (it == grid.end()) continue;
        for (std::size_t i : it->second) {
          const double d2 = (trunk.points[i] - p).squaredNorm();
          if (d2 < best) best = d2, nearest = static_cast<long>(i);
        }
      }
    if (nearest < 0) continue;
    const sim::ZoneType zone = world.ZoneAt(trunk.s[nearest]);
    open[k] = zone == sim::ZoneType::kPark || zone == sim::ZoneType::kField || zone == sim::ZoneType::kBare;
  }
  return open;
}

bool ParseLidarMixes(const std::vector<std::string>& lidar_mixes, std::vector<std::vector<std::string>>* mixes,
                     std::string* error) {
  mixes->clear();
  auto add = [&](std::vector<std::string> mix, const std::string& given) {
    if (std::find(mixes->begin(), mixes->end(), mix) != mixes->end())
      return Fail(error, "lidar mix '" + given + "': given twice (as " + LidarSystemName(mix) + ")");
    mixes->push_back(std::move(mix));
    return true;
  };
  if (lidar_mixes.empty()) return add(kLidarPlugins, "");
  const std::size_t n = kLidarPlugins.size();
  for (const auto& given : lidar_mixes) {
    if (given == "all") {
      // Every non-empty subset, the smaller ones first, each in kLidarPlugins' order.
      std::vector<std::vector<std::string>> all;
      for (std::size_t bits = 1; bits < (std::size_t{1} << n); ++bits) {
        std::vector<std::string> mix;
        for (std::size_t i = 0; i < n; ++i)
          if (bits & (std::size_t{1} << i)) mix.push_back(kLidarPlugins[i]);
        all.push_back(mix);
      }
      std::stable_sort(all.begin(), all.end(), [](const auto& a, const auto& b) { return a.size() < b.size(); });
      for (auto& mix : all)
        if (!add(std::move(mix), given)) return false;
      continue;
    }
    std::vector<char> in(n, 0);
    std::size_t start = 0;
    while (true) {
      const std::size_t plus = given.find('+', start);
      const std::string name = given.substr(start, plus == std::string::npos ? std::string::npos : plus - start);
      const auto it = std::find(kLidarPlugins.begin(), kLidarPlugins.end(), name);
      if (name.empty())
        return Fail(error, "lidar mix '" + given + "': an empty plugin name (names are joined by '+')");
      if (it == kLidarPlugins.end()) {
        std::string known;
        for (const auto& k : kLidarPlugins) known += (known.empty() ? "" : ", ") + k;
        return Fail(error, "lidar mix '" + given + "': '" + name + "' is not a LiDAR plugin (" + known + ", or all)");
      }
      const std::size_t i = static_cast<std::size_t>(it - kLidarPlugins.begin());
      if (in[i]) return Fail(error, "lidar mix '" + given + "': '" + name + "' twice");
      in[i] = 1;
      if (plus == std::string::npos) break;
      start = plus + 1;
    }
    std::vector<std::string> mix;
    for (std::size_t i = 0; i < n; ++i)
      if (in[i]) mix.push_back(kLidarPlugins[i]);
    if (!add(std::move(mix), given)) return false;
  }
  return true;
}

std::string LidarSystemName(const std::vector<std::string>& mix) {
  std::string name = "MOZARD";
  for (const auto& p : mix) name += "+" + p;
  return name;
}

bool DemoOptions::IsValid(std::string* error) const {
  if (out_dir.empty()) return Fail(error, "out: must not be empty");
  if (km < 0) return Fail(error, "km: must be >= 0 (0 = default)");
  if (sessions != 0 && (sessions < 2 || sessions > 10)) return Fail(error, "sessions: must be 2..10 (0 = default)");
  if (lidar.empty()) return Fail(error, "lidar: must be hdl64, vlp32, a YAML file or none");
  if (!(lidar_rate_hz >= 0)) return Fail(error, "lidar_rate: must be >= 0 (0 = the preset's)");
  std::vector<std::vector<std::string>> mixes;
  if (!ParseLidarMixes(lidar_mixes, &mixes, error)) return false;
  if (lidar == "none" && !lidar_mixes.empty())
    return Fail(error, "lidar mix: given with lidar none (the LiDAR plugins need the sessions' scans)");
  return true;
}

bool RunDemo(const DemoOptions& options, Progress* progress, DemoResult* result, std::string* error) {
  if (!options.IsValid(error)) return false;
  const auto t0 = std::chrono::steady_clock::now();
  const fs::path out(options.out_dir);
  if (!PrepareOutput(out, error)) return false;
  *result = DemoResult();
  result->log_path = (out / "demo.log").string();
  cli::ScopedConsoleLog log;
  if (!log.Open(result->log_path, options.verbose, progress, error)) return false;

  // 1. The city.
  sim::CityOptions co;
  co.seed = options.seed;
  co.km = options.km > 0 ? options.km : (options.quick ? 0.8 : 3.0);
  const int standard_sessions = options.sessions > 0 ? options.sessions : (options.quick ? 3 : 5);
  co.reversed_sessions = 1;    // the routes driven the other way
  co.turnaround_sessions = 1;  // turns around at the roundabout
  co.sessions = standard_sessions + co.reversed_sessions + co.turnaround_sessions;
  const bool with_lidar = options.lidar != "none" && !kLidarPlugins.empty();
  if (with_lidar) {
    sim::LidarOptions lidar;
    if (!sim::LoadLidarOptions(options.lidar, &lidar, error)) return false;
    if (options.lidar_rate_hz > 0) lidar.scan_rate_hz = options.lidar_rate_hz;
    std::string bad;
    if (!lidar.IsValid(&bad)) return Fail(error, "--lidar-rate: " + bad);
    co.noise.lidar = lidar;
  }
  std::string why;
  if (!co.IsValid(&why)) return Fail(error, "city options: " + why);
  // Runs: every later session on the base map, then each standard session on the maps before it.
  int total_runs = co.sessions - 1;
  for (int m = 2; m < standard_sessions; ++m) total_runs += standard_sessions - m;
  std::vector<std::vector<std::string>> mixes;
  if (with_lidar && !ParseLidarMixes(options.lidar_mixes, &mixes, error)) return false;
  const int system_count = 2 + static_cast<int>(mixes.size());
  progress->SetTotal(total_runs * system_count);
  progress->Stage("simulation", Fmt("%.1f km, ", co.km) + std::to_string(co.sessions) + " sessions");
  const sim::City city = sim::GenerateCity(co);
  sim::SimSummary sim_summary;
  if (!sim::WriteCity(city, (out / "city").string(), &sim_summary, error, 2)) return false;
  result->sim_s = Seconds(t0);
  for (const auto& s : sim_summary.sessions) result->lidar_scans += s.lidar_scans;
  spdlog::info("demo: city of {:.1f} km with {} sessions in {:.1f} s", sim_summary.trunk_length_m / 1000,
               co.sessions, result->sim_s);

  std::vector<session::SessionReader> sessions(co.sessions);
  for (int i = 0; i < co.sessions; ++i)
    if (!sessions[i].Open((out / "city" / ("s" + std::to_string(i + 1))).string(), error)) return false;

  // 2. Configuration of both systems, and the map builders.
  std::string config_path = options.config_path;
  if (config_path.empty() && fs::exists("config/localizer.yaml")) config_path = "config/localizer.yaml";
  std::vector<System> systems = {{"MOZARD", {kVisualPlugin, kCurbPlugin}, {}},
                                 {"VIZARD", {kVisualPlugin}, {}}};
  // One system per mix of LiDAR plugins (a row of Table I each); the map gets the layers of every
  // plugin of the run: MOZARD's and those of every mix.
  System mapping_system{"map", {kVisualPlugin, kCurbPlugin}, {}};
  for (const auto& mix : mixes) {
    System lidar_system{LidarSystemName(mix), {kVisualPlugin, kCurbPlugin}, {}};
    for (const auto& name : mix) lidar_system.plugins.push_back(name);
    systems.push_back(lidar_system);
  }
  for (const auto& name : kLidarPlugins)
    for (const auto& mix : mixes)
      if (std::find(mix.begin(), mix.end(), name) != mix.end()) {
        mapping_system.plugins.push_back(name);
        break;
      }
  for (auto& s : systems)
    if (!LoadConfig(config_path, s.plugins, &s.config, error)) return false;
  if (!LoadConfig(config_path, mapping_system.plugins, &mapping_system.config, error)) return false;
  std::vector<plugin::PluginHandle> builders;
  if (!MakeBuilders(mapping_system.config, sessions[0].info().rig, &builders, error)) return false;
  std::vector<std::vector<char>> open_stretches;
  for (const auto& s : sessions) open_stretches.push_back(OpenStretches(city.world, s.ground_truth()));

  // 3. The base map from session 1 with its reference poses.
  progress->Stage("mapping", "the base map from s1");
  const auto tm = std::chrono::steady_clock::now();
  const std::string map_path = (out / "map.db").string();
  {
    mapdb::MapStore store;
    mapdb::MapCreateOptions mo;
    mo.geo_reference = sessions[0].info().geo_reference;
    mo.name = "mozard demo city (seed " + std::to_string(co.seed) + ")";
    if (!store.Create(map_path, mo, error)) return false;
  }
  if (!AddToMap(map_path, sessions[0], sessions[0].ground_truth(), builders, error)) return false;
  result->mapping_s += Seconds(tm);

  // 4. Table I: each map against every later session, then the next session joins the map.
  std::vector<RunTrace> traces;
  //    The direction sessions (numbers above standard_sessions) run against the base map only.
  for (int m = 1; m < standard_sessions; ++m) {
    // The two systems run side by side (one thread each, 2 cores), each with its own tile cache.
    // Tiles load on demand in the replay's thread: a background prefetcher would make the order
    // of query results (and so the runs) depend on timing.
    mapdb::TileCacheOptions cache_options;
    cache_options.background_thread = false;
    std::vector<mapdb::TileCache> caches(systems.size());
    for (auto& cache : caches)
      if (!cache.Open(map_path, cache_options, error)) return false;
    std::vector<session::StampedPose> next_poses;
    progress->Stage("localization", "on the map " + MapLabel(m));
    const int last = m == 1 ? co.sessions : standard_sessions;
    for (int k = m + 1; k <= last; ++k) {
      const fs::path run_dir = out / "runs" / ("map" + std::to_string(m)) / ("s" + std::to_string(k));
      fs::create_directories(run_dir);
      const auto tl = std::chrono::steady_clock::now();
      std::vector<RunResult> runs(systems.size());
      std::vector<RunTrace> run_traces(systems.size());
      std::vector<std::string> errors(systems.size());
      std::vector<std::future<bool>> jobs;
      std::vector<int> ids;
      for (size_t i = 0; i < systems.size(); ++i) {
        const int id = progress->Begin(RunLabel(systems[i].name, m, sessions[k - 1].info().name));
        ids.push_back(id);
        jobs.push_back(std::async(std::launch::async, [&, i, id] {  // id by value: `ids` grows
          return Localize(systems[i], caches[i], sessions[k - 1], open_stretches[k - 1], m, k, run_dir, progress,
                          id, &runs[i], &run_traces[i], &errors[i]);
        }));
      }
      for (size_t i = 0; i < systems.size(); ++i)
        if (!jobs[i].get()) return Fail(error, errors[i]);  // the other job's future waits for it
      result->localization_s += Seconds(tl);
      for (size_t i = 0; i < systems.size(); ++i) {
        if (systems[i].name == "MOZARD" && k == m + 1) next_poses = run_traces[i].localized;
        runs[i].route = sim::ToString(city.sessions[k - 1].route);
        progress->End(ids[i], RunLine(runs[i]));
        run_traces[i].map_sessions = m;
        run_traces[i].session = k;
        // Keep the traces the plots need: every run on the base map.
        if (m == 1) traces.push_back(std::move(run_traces[i]));
        result->runs.push_back(std::move(runs[i]));
      }
    }
    for (auto& cache : caches) cache.Close();
    if (m + 1 < standard_sessions) {
      const auto ta = std::chrono::steady_clock::now();
      progress->Stage("mapping", sessions[m].info().name + " joins the map");
      if (!AddToMap(map_path, sessions[m], next_poses, builders, error)) return false;
      result->mapping_s += Seconds(ta);
    }
  }
  result->total_s = Seconds(t0);

  // 5. Report.
  progress->Stage("report");
  result->report_path = (out / "report.md").string();
  result->html_path = (out / "report.html").string();
  result->json_path = (out / "report.json").string();
  if (!WriteReport(*result, city, traces, out.string(), error)) return false;
  std::ofstream(result->json_path) << result->ToJson() << "\n";
  if (!options.json_path.empty()) {
    std::ofstream j(options.json_path);
    if (!j) return Fail(error, options.json_path + ": cannot write");
    j << result->ToJson() << "\n";
  }
  if (log.repeated_warnings() > 0)
    progress->Print(std::to_string(log.repeated_warnings()) + " repeated warnings only in " + result->log_path);
  return true;
}

}  // namespace mozard::demo
