#include "sweep.h"

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <thread>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "mozard/core/config.h"
#include "mozard/eval/evaluation.h"
#include "mozard/mapdb/map_store.h"
#include "mozard/mapdb/tile_cache.h"
#include "mozard/server/replay.h"
#include "mozard/sim/simulator.h"
#include "mozard/core/console_log.h"
#include "pipeline.h"
#include "svg.h"

namespace fs = std::filesystem;

namespace mozard::demo {
namespace {

constexpr const char* kMarker = ".mozard-sweep";
constexpr const char* kCurbPlugin = "curbstones";

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

bool Fail(std::string* error, const std::string& text) {
  if (error) *error = text;
  return false;
}

/// Sets the knob `name` of `noise` to `value` (names as in the sensor file).
bool SetKnob(const std::string& name, double value, sim::NoiseOptions* noise, std::string* error) {
  config::Section section;
  const std::string yaml = name + ": " + Fmt("%.17g", value) + "\n";
  if (!config::Section::LoadString(yaml, "sweep", &section, error)) return false;
  sim::ReadOptions(section, noise);
  return section.Finish(error);
}

/// The value of the knob `name` in `noise`.
double KnobValue(const std::string& name, const sim::NoiseOptions& noise) {
  config::Section section;
  std::string error;
  double value = 0.0;
  if (config::Section::LoadString(sim::NoiseOptionsYaml(noise), "sensors", &section, &error)) {
    section.Get(name, &value);
  }
  return value;
}

std::string PointDir(const SweepPoint& p) {
  return p.is_default ? "default" : p.knob + "=" + Fmt("%g", p.value);
}

/// One setting: city, map from s1, s2 localized with MOZARD, evaluated; `progress_id` is
/// advanced with the share of s2 replayed.
bool RunPoint(const SweepOptions& options, const std::string& config_path, const fs::path& dir,
              const sim::NoiseOptions& noise, Progress* progress, int progress_id, SweepPoint* point,
              std::string* error) {
  const auto t0 = std::chrono::steady_clock::now();
  sim::CityOptions co;
  co.seed = options.seed;
  co.km = options.km;
  co.sessions = 2;
  co.noise = noise;
  if (!co.IsValid(error)) return false;
  const sim::City city = sim::GenerateCity(co);
  sim::SimSummary sim_summary;
  if (!sim::WriteCity(city, (dir / "city").string(), &sim_summary, error, 1)) return false;
  session::SessionReader s1, s2;
  if (!s1.Open((dir / "city" / "s1").string(), error)) return false;
  if (!s2.Open((dir / "city" / "s2").string(), error)) return false;
  for (const auto& s : sim_summary.sessions) {
    if (s.name == "s2" && !s2.curb_stamps().empty()) {
      point->curb_points_per_frame =
          static_cast<double>(s.curb_points) / static_cast<double>(s2.curb_stamps().size());
    }
  }

  server::LocalizerConfig config;
  if (!LoadConfig(config_path, {"visual_keypoints", kCurbPlugin}, &config, error)) return false;
  std::vector<plugin::PluginHandle> builders;
  if (!MakeBuilders(config, s1.info().rig, &builders, error)) return false;
  const std::string map_path = (dir / "map.db").string();
  {
    mapdb::MapStore store;
    mapdb::MapCreateOptions mo;
    mo.geo_reference = s1.info().geo_reference;
    mo.name = "mozard sweep " + PointDir(*point);
    if (!store.Create(map_path, mo, error)) return false;
  }
  if (!AddToMap(map_path, s1, s1.ground_truth(), builders, error)) return false;

  mapdb::TileCacheOptions cache_options;
  cache_options.background_thread = false;
  mapdb::TileCache cache;
  if (!cache.Open(map_path, cache_options, error)) return false;
  server::ReplayOptions ro;
  ro.session_dir = s2.directory();
  ro.tum_path = (dir / "MOZARD.tum").string();
  ro.frames_path = (dir / "MOZARD.frames.jsonl").string();
  std::vector<eval::FrameStatus> frames, curb_frames;
  const auto& reference = s2.ground_truth();
  const Stamp drive_start = reference.empty() ? Stamp() : reference.front().stamp;
  const double drive_s = reference.empty() ? 0.0 : (reference.back().stamp - drive_start).ToSeconds();
  auto on_frame = [&](const server::FrameReport& r) {
    frames.push_back({r.stamp, r.localized});
    if (drive_s > 0) progress->Advance(progress_id, (r.stamp - drive_start).ToSeconds() / drive_s);
    bool curb = false;
    for (const auto& p : r.plugins) curb = curb || (p.plugin == kCurbPlugin && p.accepted);
    curb_frames.push_back({r.stamp, curb});
  };
  server::ReplaySummary rs;
  if (!server::RunReplay(ro, config, cache, &rs, error, on_frame)) return false;
  std::vector<session::StampedPose> estimate;
  if (!session::ReadTum(ro.tum_path, &estimate, error)) return false;
  if (estimate.empty()) {
    // Never initialized: nothing localized (a result, not a failure of the sweep).
    point->seconds = Seconds(t0);
    return true;
  }
  eval::EvalResult result, curbs;
  if (!eval::Evaluate(estimate, s2.ground_truth(), &frames, {}, &result, error)) return false;
  if (!eval::Evaluate(estimate, s2.ground_truth(), &curb_frames, {}, &curbs, error)) return false;
  point->recall = result.recall;
  point->curb_recall = curbs.recall;
  point->lateral_p50_m = result.lateral_m.median;
  point->lateral_p90_m = result.lateral_m.p90;
  point->wrong_lateral = result.wrong_lateral;
  point->planar_p50_m = result.planar_m.median;
  point->seconds = Seconds(t0);
  return true;
}

bool PrepareOutput(const fs::path& dir, std::string* error) {
  std::error_code ec;
  if (fs::exists(dir, ec) && !fs::is_empty(dir, ec)) {
    if (!fs::exists(dir / kMarker, ec)) {
      return Fail(error, dir.string() + ": exists, is not empty and was not written by a sweep; "
                                        "choose another --out");
    }
    fs::remove_all(dir, ec);
    if (ec) return Fail(error, dir.string() + ": cannot remove the old sweep: " + ec.message());
  }
  fs::create_directories(dir, ec);
  if (ec) return Fail(error, dir.string() + ": cannot create: " + ec.message());
  std::ofstream(dir / kMarker) << "written by mozard demo --sweep\n";
  return true;
}

/// Recall and lateral error against one knob's values.
bool KnobPlot(const SweepKnob& knob, const std::vector<SweepPoint>& points, const std::string& path,
              std::string* error) {
  std::vector<const SweepPoint*> mine;
  for (const auto& p : points) {
    if (p.knob == knob.name) mine.push_back(&p);
  }
  const int n = static_cast<int>(mine.size());
  Svg svg(620, 360, 0, std::max(1, n), 0, 100, false, 60);
  svg.Axes(knob.label, "recall [%] (green: MOZARD, orange: curbs accepted)", 0, std::max(1, n), 0, 100,
           /*x_ticks=*/false);
  double worst_lateral = 0.05;
  for (const auto* p : mine) worst_lateral = std::max(worst_lateral, p->lateral_p50_m);
  std::vector<std::pair<double, double>> recall, curb, lateral;
  for (int i = 0; i < n; ++i) {
    const double x = i + 0.5;
    recall.push_back({x, 100 * mine[i]->recall});
    curb.push_back({x, 100 * mine[i]->curb_recall});
    lateral.push_back({x, 100 * mine[i]->lateral_p50_m / worst_lateral});
    svg.Dot(x, 100 * mine[i]->recall, 3.5, "#1a9850");
    svg.Dot(x, 100 * mine[i]->curb_recall, 3.0, "#f28e2b");
    svg.Dot(x, 100 * mine[i]->lateral_p50_m / worst_lateral, 3.0, "#4e79a7");
    svg.Text(svg.X(x), 330, Fmt("%g", mine[i]->value) + (mine[i]->is_default ? " (base)" : ""),
             "middle");
  }
  svg.Polyline(recall, "#1a9850", 1.5);
  svg.Polyline(curb, "#f28e2b", 1.2);
  svg.Polyline(lateral, "#4e79a7", 1.2, 0.8);
  svg.Text(70, 20, "blue: lateral median, " + Fmt("%.3f m", worst_lateral) + " at the top", "start",
           "#4e79a7");
  return svg.Save(path, error);
}

std::string Row(const SweepPoint& p) {
  return "| " + p.knob + " | " + Fmt("%g", p.value) + (p.is_default ? " (base)" : "") + " | " +
         Fmt("%.0f", p.curb_points_per_frame) + " | " + Fmt("%.2f %%", 100 * p.recall) + " | " +
         Fmt("%.2f %%", 100 * p.curb_recall) + " | " + Fmt("%.3f", p.lateral_p50_m) + " | " +
         Fmt("%.3f", p.lateral_p90_m) + " | " + Fmt("%.3f", p.planar_p50_m) + " | " +
         std::to_string(p.wrong_lateral) + " |\n";
}

}  // namespace

const std::vector<SweepKnob>& SweepKnobs() {
  static const std::vector<SweepKnob> knobs = {
      {"curb_points_per_m", "curb detections per metre of curb (0: per LiDAR azimuth step)",
       {0, 0.5, 1.5, 4, 12}},
      {"lidar_range_m", "curb detection range [m]", {20, 10, 30}},
      {"curb_detection_probability", "curb detection probability (1 - dropout)", {0.9, 0.6, 0.3}},
      {"curb_sigma_m", "curb point noise sigma [m]", {0.03, 0.08, 0.15}},
      {"curb_false_positives", "random false curb points per frame", {15, 60, 200}},
      {"curb_clutter_near_curb", "false points per frame beside curbs", {0, 20, 60}},
      {"gnss_white_sigma", "GNSS white noise sigma per axis [m]", {0.5, 2, 5}},
      {"gnss_bias_sigma", "GNSS bias sigma per axis [m]", {1.5, 4, 8}},
  };
  return knobs;
}

bool SweepOptions::IsValid(std::string* error) const {
  if (out_dir.empty()) return Fail(error, "out: must not be empty");
  if (!(km >= 0.3 && km <= 5)) return Fail(error, "km: must be in [0.3, 5] for a sweep");
  if (threads < 1 || threads > 64) return Fail(error, "threads: must be in [1, 64]");
  for (const auto& k : knobs) {
    bool known = false;
    for (const auto& s : SweepKnobs()) known = known || s.name == k;
    if (!known) {
      std::string names;
      for (const auto& s : SweepKnobs()) names += (names.empty() ? "" : ", ") + s.name;
      return Fail(error, "sweep: unknown knob '" + k + "' (known: " + names + ")");
    }
  }
  return true;
}

std::string SweepResult::Table() const {
  std::string out =
      "| knob | value | curb points per frame | MOZARD recall | curb accepted | lateral p50 [m] | "
      "lateral p90 [m] | planar p50 [m] | localized > 0.5 m lateral |\n"
      "| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
  for (const auto& p : points) out += Row(p);
  return out;
}

bool RunSweep(const SweepOptions& options, Progress* progress, SweepResult* result, std::string* error) {
  if (!options.IsValid(error)) return false;
  const auto t0 = std::chrono::steady_clock::now();
  const fs::path out(options.out_dir);
  if (!PrepareOutput(out, error)) return false;
  *result = SweepResult();
  result->log_path = (out / "sweep.log").string();
  cli::ScopedConsoleLog log;
  if (!log.Open(result->log_path, options.verbose, progress, error)) return false;
  std::string config_path = options.config_path;
  if (config_path.empty() && fs::exists("config/localizer.yaml")) config_path = "config/localizer.yaml";

  // The settings: the default once, then every other value of every chosen knob.
  sim::NoiseOptions base_noise;
  if (!options.sensors_path.empty() &&
      !sim::LoadNoiseOptions(options.sensors_path, &base_noise, error)) {
    return false;
  }
  std::vector<SweepPoint> points;
  std::vector<sim::NoiseOptions> settings;
  SweepPoint base;
  base.knob = "default";
  base.is_default = true;
  points.push_back(base);
  settings.push_back(base_noise);
  std::vector<const SweepKnob*> chosen;
  for (const auto& knob : SweepKnobs()) {
    bool take = options.knobs.empty();
    for (const auto& k : options.knobs) take = take || k == knob.name;
    if (!take) continue;
    chosen.push_back(&knob);
    for (std::size_t i = 1; i < knob.values.size(); ++i) {
      SweepPoint p;
      p.knob = knob.name;
      p.value = knob.values[i];
      sim::NoiseOptions noise = base_noise;
      if (!SetKnob(knob.name, p.value, &noise, error)) return false;
      points.push_back(p);
      settings.push_back(noise);
    }
  }

  progress->SetTotal(static_cast<int>(points.size()));
  progress->Stage("sweep", std::to_string(points.size()) + " settings, " + Fmt("%.1f km", options.km) + " each");
  std::atomic<std::size_t> next{0};
  std::mutex mutex;
  std::string first_error;
  auto worker = [&]() {
    for (std::size_t i = next++; i < points.size(); i = next++) {
      std::string why;
      const int id = progress->Begin(PointDir(points[i]));
      if (!RunPoint(options, config_path, out / PointDir(points[i]), settings[i], progress, id, &points[i],
                    &why)) {
        std::lock_guard<std::mutex> lock(mutex);
        if (first_error.empty()) first_error = PointDir(points[i]) + ": " + why;
        next = points.size();
        return;
      }
      char line[200];
      std::snprintf(line, sizeof(line), "%-34s recall %6.2f %%  curbs %6.2f %%  lateral p50 %.3f m  (%.0f s)",
                    PointDir(points[i]).c_str(), 100 * points[i].recall, 100 * points[i].curb_recall,
                    points[i].lateral_p50_m, points[i].seconds);
      progress->End(id, line);
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < std::min<int>(options.threads, static_cast<int>(points.size())); ++t) {
    pool.emplace_back(worker);
  }
  worker();
  for (auto& t : pool) t.join();
  if (!first_error.empty()) return Fail(error, first_error);

  // Each knob's rows: its default value is the default run.
  for (const SweepKnob* knob : chosen) {
    SweepPoint d = points[0];
    d.knob = knob->name;
    d.value = KnobValue(knob->name, base_noise);
    std::vector<SweepPoint> rows = {d};
    for (const auto& p : points) {
      if (p.knob == knob->name) rows.push_back(p);
    }
    result->points.insert(result->points.end(), rows.begin(), rows.end());
  }
  result->total_s = Seconds(t0);

  std::ofstream md(out / "sweep.md");
  md << "# MOZARD robustness sweep\n\nEach row: a " << Fmt("%.1f", options.km)
     << " km simulated city (seed " << options.seed
     << ") with two sessions; the map from s1 with its reference poses, s2 localized by MOZARD "
        "(visual keypoints + curbs) with the config "
     << (config_path.empty() ? std::string("built-in defaults") : config_path)
     << "; one sensor setting changed at a time from "
     << (options.sensors_path.empty() ? std::string("the simulator's defaults (docs/simulation.md)")
                                      : "the settings of " + options.sensors_path)
     << " (the first row of each knob is that base, whatever its value of the knob). Curb accepted = share of the drive whose frames had an accepted "
        "curb alignment.\n\n"
     << result->Table() << "\n";
  for (const SweepKnob* knob : chosen) {
    const std::string svg = knob->name + ".svg";
    if (!KnobPlot(*knob, result->points, (out / svg).string(), error)) return false;
    md << "![" << knob->name << "](" << svg << ")\n\n";
  }
  md << "Total " << Fmt("%.0f", result->total_s) << " s.\n";
  nlohmann::json j = nlohmann::json::array();
  for (const auto& p : result->points) {
    j.push_back({{"knob", p.knob}, {"value", p.value}, {"default", p.is_default},
                 {"curb_points_per_frame", p.curb_points_per_frame}, {"recall", p.recall},
                 {"curb_recall", p.curb_recall}, {"lateral_p50_m", p.lateral_p50_m},
                 {"lateral_p90_m", p.lateral_p90_m}, {"planar_p50_m", p.planar_p50_m},
                 {"wrong_lateral", p.wrong_lateral}});
  }
  std::ofstream(out / "sweep.json") << j.dump(1) << "\n";
  if (!md) return Fail(error, (out / "sweep.md").string() + ": cannot write");
  result->report_path = (out / "sweep.md").string();
  if (log.repeated_warnings() > 0)
    progress->Print(std::to_string(log.repeated_warnings()) + " repeated warnings only in " + result->log_path);
  return true;
}

}  // namespace mozard::demo
