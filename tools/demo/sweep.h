#pragma once
/// \file The robustness sweep (`mozard demo --sweep`): MOZARD with the default config on small
/// simulated cities whose sensor settings are varied one knob at a time (curb detection density,
/// range, dropout, position noise, clutter, clutter near curbs, GNSS noise). For each setting:
/// a city with two sessions, the map from session 1 with its reference poses, session 2
/// localized and evaluated. Writes sweep.md (a table and one SVG plot per knob) and sweep.json;
/// the logs go to sweep.log (mozard/core/console_log.h), the console shows the progress (mozard/core/progress.h).

#include <cstdint>
#include <string>
#include <vector>

#include "mozard/core/progress.h"

namespace mozard::demo {

struct SweepOptions {
  std::string out_dir = "sweep-out";  ///< created; refused when it holds files not made by a sweep
  std::string config_path;            ///< localizer config; "" = config/localizer.yaml if present
  std::uint64_t seed = 1;
  double km = 1.0;                    ///< road length of each city [km]
  std::vector<std::string> knobs;     ///< empty = every knob (SweepKnobs())
  /// Sensor settings the knobs vary from ("" = the simulator's documented levels): a
  /// `mozard sim --sensors` file.
  std::string sensors_path;
  int threads = 2;                    ///< settings run in parallel
  bool verbose = false;               ///< info logs on the console too (always in sweep.log)

  bool IsValid(std::string* error) const;
};

/// The knobs and the values each takes (the first is the simulator's default).
struct SweepKnob {
  std::string name;    ///< a NoiseOptions key ("gnss_white_sigma", ...)
  std::string label;   ///< for the plot's axis
  std::vector<double> values;
};
const std::vector<SweepKnob>& SweepKnobs();

struct SweepPoint {
  std::string knob;
  double value = 0;
  bool is_default = false;
  double curb_points_per_frame = 0;  ///< mean of the localized session
  double recall = 0;                 ///< MOZARD, in [0, 1]
  double curb_recall = 0;            ///< frames with an accepted curb alignment
  double lateral_p50_m = 0, lateral_p90_m = 0, planar_p50_m = 0;
  std::int64_t wrong_lateral = 0;  ///< localized poses > 0.5 m off laterally (wrong locks)
  double seconds = 0;
};

struct SweepResult {
  std::vector<SweepPoint> points;
  std::string report_path, log_path;
  double total_s = 0;
  std::string Table() const;
};

using cli::Progress;

/// Runs the sweep; `progress` (not null) shows how far it is.
bool RunSweep(const SweepOptions& options, Progress* progress, SweepResult* result, std::string* error);

}  // namespace mozard::demo
