#pragma once
/// \file The main job: the paper's iterative multi-session experiment (Table I) on the synthetic
/// city, MOZARD (visual + curbs) against VIZARD (visual only). See docs/evaluation.md.
///
///   1. generate the city (sim) with N sessions;
///   2. build the map from session 1 with its RTK reference poses (the base map);
///   3. for each map (S1), (S1;S2), ...: localize every later session with MOZARD and with VIZARD
///      (replay, the daemon's code), evaluate against the RTK reference, then add the next session
///      to the map with the poses MOZARD estimated for it;
///   4. print the table in the paper's layout and write report.md and report.html with plots, and
///      report.json.
/// While it runs, the logs go to out_dir/demo.log (mozard/core/console_log.h) and the console shows the
/// progress (mozard/core/progress.h).
/// Two more sessions, localized against the base map only and never joining it, get their own
/// Table I columns: one driving the routes the other way (reversed) and one turning around at
/// the roundabout (sim::CityOptions::reversed_sessions, turnaround_sessions).

#include <cstdint>
#include <string>
#include <vector>

#include "mozard/core/progress.h"
#include "mozard/eval/evaluation.h"

namespace mozard::sim {
struct World;
}

namespace mozard::demo {

/// Per reference pose: whether it lies on a stretch of the trunk without facades (zones park,
/// field and bare: no buildings on either side), where Table I's "without facades" columns are
/// evaluated. The nearest trunk point within 20 m decides (its zone by arc length); a pose
/// farther from the trunk (a side street) is not on such a stretch.
std::vector<char> OpenStretches(const sim::World& world, const std::vector<session::StampedPose>& reference);

struct DemoOptions {
  std::string out_dir = "demo-out";  ///< created; refused when it holds files not made by the demo
  bool quick = false;                ///< a small city: about a minute (CI runs it)
  std::string config_path;           ///< localizer config; "" = config/localizer.yaml if present
  std::string json_path;             ///< extra copy of report.json ("" = only out_dir/report.json)
  std::uint64_t seed = 1;
  double km = 0;                     ///< 0 = the mode's default (3 km; quick 0.8 km)
  int sessions = 0;                  ///< 0 = the mode's default (5; quick 3)
  bool verbose = false;              ///< info logs on the console too (always in demo.log)
  /// The sessions' LiDAR (sim::LoadLidarOptions: "hdl64", "vlp32" or a YAML file; "none": no
  /// scans and no MOZARD run with the LiDAR plugins, kLidarPlugins).
  std::string lidar = "vlp32";
  double lidar_rate_hz = 1.0;        ///< scans per second written (10 / n); the preset's when 0
  /// With scans: the mixes of LiDAR plugins (kLidarPlugins) that each run as one more system
  /// beside MOZARD and VIZARD, "MOZARD+<mix>": names joined by '+' ("poles", "road_markings",
  /// "poles+road_markings"), or "all" for every non-empty mix (a row of Table I each). Empty (the
  /// default): one system with all LiDAR plugins together.
  std::vector<std::string> lidar_mixes;

  bool IsValid(std::string* error) const;
};

/// The plugins that need the sessions' LiDAR scans. With scans, the demo runs one more system per
/// mix of them (DemoOptions::lidar_mixes), "MOZARD+<names joined by +>": MOZARD's plugins and
/// the mix; the map layers of every plugin of the run are built into the map for all. A LiDAR
/// plugin joins the demo by adding its name here.
inline const std::vector<std::string> kLidarPlugins = {"poles", "road_markings"};

/// The mixes of `lidar_mixes` (DemoOptions) as lists of plugin names in kLidarPlugins' order,
/// in the order given, "all" expanded to every non-empty mix (single plugins first); none given:
/// kLidarPlugins together. False with a message naming the mix when a name is not a
/// LiDAR plugin, a name repeats within a mix, a mix is empty or a mix is given twice.
bool ParseLidarMixes(const std::vector<std::string>& lidar_mixes, std::vector<std::vector<std::string>>* mixes,
                     std::string* error);

/// The system name of a mix: "MOZARD+poles+road_markings".
std::string LidarSystemName(const std::vector<std::string>& mix);

/// Runtime of one module over a run [ms per call].
struct ModuleTiming {
  std::string module;
  std::int64_t calls = 0;
  double mean_ms = 0, p50_ms = 0, p99_ms = 0;
};

/// A stretch of a drive without localization: reference travel not covered by a localized
/// frame (as the recall counts it: a localized frame covers EvalOptions::max_frame_hold_s).
struct LostStretch {
  double start_m = 0, length_m = 0;    ///< along the reference drive [m]
  double start_s = 0, duration_s = 0;  ///< since the reference's first pose [s]
  std::int64_t frames = 0;             ///< frames in it (none localized)
  std::string state;                   ///< the estimator's most frequent state in it
  /// The most frequent reason of its frames ("plugin: reason" of a rejection, or the frame's
  /// event), with numbers and parenthesized details left out so that like counts with like;
  /// "" when no frame gave one.
  std::string cause;
  std::string cause_example;           ///< one full reason of that kind
  std::int64_t cause_frames = 0;       ///< frames that gave it
};

/// One localization run: a system on a session against a map.
struct RunResult {
  std::string system;      ///< "MOZARD" or "VIZARD"
  int map_sessions = 0;    ///< the map holds sessions 1..map_sessions
  std::string map_label;   ///< "(s1;s2)"
  int session = 0;         ///< the localized session's number
  std::string session_name;
  std::string route = "standard";  ///< sim::Route of the session: standard, reversed, turnaround
  eval::EvalResult eval;
  /// The same on the stretches without facades (trunk zones park, field and bare: no buildings
  /// on either side), where the visual modality sees no landmarks.
  eval::EvalResult open_eval;
  double curb_recall = 0, visual_recall = 0;  ///< recall counting one modality's frames only
  std::vector<ModuleTiming> timings;
  double replay_wall_s = 0;
  double frames_per_s = 0;
  /// The stretches without localization of at least kMinLostStretchM, in drive order.
  std::vector<LostStretch> lost;
};

/// Shorter stretches without localization are not listed (a camera frame missed while standing).
inline constexpr double kMinLostStretchM = 1.0;

struct DemoResult {
  std::vector<RunResult> runs;
  double sim_s = 0, mapping_s = 0, localization_s = 0, total_s = 0;
  std::int64_t lidar_scans = 0;  ///< scans the simulation wrote (0: none)
  std::string report_path, html_path, json_path, log_path;
  std::string Table() const;  ///< the paper's layout, as text
  std::string ToJson() const;
};

using cli::Progress;

/// Runs the demo; `progress` (not null) shows how far it is.
bool RunDemo(const DemoOptions& options, Progress* progress, DemoResult* result, std::string* error);

}  // namespace mozard::demo
