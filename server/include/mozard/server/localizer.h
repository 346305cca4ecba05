#pragma once
/// \file The localization host: sensors -> collator -> plugins -> shared pose graph -> pose out.
/// The daemon (mozardd) and `mozard replay` both run exactly this class.
///
///   server::LocalizerConfig config;
///   if (!server::LoadLocalizerConfig("config/localizer.yaml", {}, &config, &error)) ...
///   auto localizer = server::Localizer::Create(config, map /* plugin::MapAccess */, &error);
///   localizer->SetRig(session.info().rig, &error);
///   for (...) for (const FrameReport& r : localizer->Add(SensorData::From(measurement))) use(r);
///   for (const FrameReport& r : localizer->Flush()) use(r);
///
/// A *frame* is one released non-odometry measurement (a GNSS fix, a curb observation, a scan,
/// the camera frames of one stamp) that a plugin consumes or that the estimator needs (GNSS while
/// initializing or lost). Each frame adds a pose at its stamp to the graph (once initialized),
/// gets the plugins' constraints, is solved, and yields one FrameReport.
///
/// Estimator states (transitions are logged with spdlog, with their reason):
///   initializing  -> tracking       the heading from the motion (motion_heading.h: consecutive
///                                   GNSS fixes fitted to the odometry path), once decided; the
///                                   position from that fit, the height and tilt from the nearest
///                                   map vertex. Until it is decided the estimator stays
///                                   initializing and keeps collecting fixes (the report's event
///                                   says what is missing). `init_heading: map_vertex` instead
///                                   takes the orientation of the nearest map vertex (the paper;
///                                   wrong by 180 deg on a street the map drove the other way)
///   tracking      -> dead_reckoning no map constraint accepted for `dead_reckoning_after_s`
///   dead_reckoning-> tracking       a map constraint accepted again
///   dead_reckoning-> lost           the horizontal position sigma exceeds `lost_sigma_m`
///   lost          -> tracking       re-initialized as from initializing (the motion fit keeps
///                                   its fixes, so this is immediate once it is decided)
///   tracking, dead_reckoning -> lost  the GNSS watchdog (position) or the heading watchdog: the
///                                   decided heading from motion differs from the estimate
///   any state     -> tracking       Initialize(stamp, T_MB): a pose given from outside (an
///                                   operator, another localizer); needs no GNSS, no geo-reference
/// A plugin is a *map-constraint plugin* when it requests map layers (map_layers() not empty);
/// `localized` in a report is true when one of those accepted the frame.

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "mozard/plugin.h"
#include "mozard/plugin_registry.h"
#include "mozard/pose.h"
#include "mozard/rig.h"
#include "mozard/server/collator.h"
#include "mozard/server/motion_heading.h"
#include "mozard/server/odometry.h"
#include "mozard/server/pose_graph.h"

namespace mozard::config {
class Section;
}

namespace mozard::server {

enum class EstimatorState { kInitializing, kTracking, kDeadReckoning, kLost };
const char* ToString(EstimatorState state);

/// Where the initial heading comes from.
enum class InitHeading {
  kMotion,     ///< GNSS fixes against the odometry path (MotionHeading); the default
  kMapVertex,  ///< the nearest map vertex's orientation (the paper; needs the map's direction)
};

struct EstimatorOptions {
  InitHeading init_heading = InitHeading::kMotion;
  /// The motion fit (keys motion_min_fixes, motion_max_yaw_sigma_deg, motion_window_m,
  /// motion_max_fixes, motion_outlier_sigmas; the path's heading drift is the odometry's
  /// rotation_sigma_per_sqrt_m).
  MotionHeadingOptions motion;
  /// [rad] heading watchdog while tracking or dead reckoning: a decided heading from motion that
  /// differs from the estimate by more than max(this, 5 x the joint 1-sigma) means a wrong
  /// heading (a mirrored lock): state lost, re-initialized from the motion. 0 disables.
  double heading_watchdog_rad = 0.5;
  /// [rad] Before the heading from motion is decided, a map vertex's heading may stand in for it
  /// when the motion's heading, with a 1-sigma of at most this, agrees with it within 3 sigma
  /// (the nearest such vertex; the vertex is precise, the motion tells the direction apart:
  /// a street driven the other way, a cross street 90 deg off are excluded), and when the fitted
  /// path's position is good to a lane (fix residual RMS / sqrt(fixes) <= 1 m). 0 disables
  /// (wait for motion_max_yaw_sigma_deg).
  double init_vertex_match_sigma_rad = 0.35;
  double init_vertex_radius_m = 30.0;    ///< [m] search radius for map vertices around a fix
  double init_max_gnss_sigma_m = 20.0;   ///< [m] fixes less precise than this are not used
  double init_yaw_sigma_rad = 0.15;      ///< [rad] orientation from a map vertex (map_vertex)
  double init_roll_pitch_sigma_rad = 0.03;
  double init_height_sigma_m = 0.5;      ///< [m] height from the map vertex
  /// While initializing, map plugins get the latest GNSS fix as a position hint (Prior::
  /// has_position_hint; its sigma grown by the odometry distance since the fix) when it is at
  /// most this old [s]; a plugin that localizes from it without a pose (the visual plugin's
  /// global match) returns a full-rank pose constraint, and the estimator initializes from it
  /// with its covariance scaled by init_from_plugin_scale^2. 0 disables.
  double init_hint_max_age_s = 5.0;
  double init_from_plugin_scale = 2.0;
  double dead_reckoning_after_s = 1.0;   ///< [s] without accepted map constraint -> dead reckoning
  double lost_sigma_m = 3.0;             ///< [m] horizontal 1-sigma bound -> lost
  double reinit_heading_gate_rad = 1.6;  ///< [rad] re-init prefers vertices within this of the
                                         ///< dead-reckoned heading (both driving directions)
  /// [s] a gap this long without any measurement (the recorder was off, the vehicle may have
  /// moved anywhere) restarts the estimator: back to initializing. 0 disables.
  double restart_gap_s = 2.0;
  /// GNSS watchdog while tracking or dead reckoning: a fix farther from the estimate than
  /// max(gnss_divergence_m, gnss_divergence_sigmas x the combined 1-sigma) counts as
  /// disagreeing; `gnss_divergence_fixes` disagreeing fixes in a row mean the estimate has
  /// diverged (a wrong map association): state lost, re-initialized from GNSS. 0 fixes disables.
  double gnss_divergence_m = 15.0;
  double gnss_divergence_sigmas = 5.0;
  int gnss_divergence_fixes = 4;

  bool IsValid(std::string* error) const;
};
void ReadOptions(config::Section& section, EstimatorOptions* options);

/// One plugin listed in the config: its name and YAML block (the plugin reads it in Configure).
struct PluginEntry {
  std::string name;
  /// The plugin's block (it shares the file's parse state, so errors name the file and line);
  /// an empty section when the plugin was named only on the command line.
  std::shared_ptr<config::Section> options;
  std::string where;  ///< "file:line:col" of the entry (for messages)
};

/// Everything the Localizer needs, read from YAML (config/localizer.yaml documents each key).
struct LocalizerConfig {
  std::vector<PluginEntry> plugins;  ///< in processing order
  std::string plugin_dir;            ///< where shared plugins are searched ("" = built-in only)
  CollatorOptions collator;
  OdometryOptions odometry;
  PoseGraphOptions graph;
  EstimatorOptions estimator;
  std::string source = "<defaults>";  ///< the file the config came from
};

/// Reads a localizer config file:
///   localizer: { plugin_dir, collator: {...}, odometry: {...}, graph: {...}, estimator: {...} }
///   plugins:   { <name>: { <the plugin's options> }, ... }   (processing order = file order)
/// `plugin_names` (from --plugins), when not empty, selects and orders the plugins; a name not in
/// the file gets its defaults. Unknown keys of the localizer's own blocks are errors with
/// file:line; the plugins' keys are checked when Localizer::Create configures them.
bool LoadLocalizerConfig(const std::string& path, const std::vector<std::string>& plugin_names,
                         LocalizerConfig* config, std::string* error);
/// The same from YAML text (`source_name` stands for the file name in messages).
bool ParseLocalizerConfig(const std::string& yaml, const std::string& source_name,
                          const std::vector<std::string>& plugin_names, LocalizerConfig* config,
                          std::string* error);

/// What one plugin said about one frame (the FrameResult without its constraints).
struct PluginFrameReport {
  std::string plugin;
  bool map_constraint = false;  ///< the plugin uses the map (see the file comment)
  bool accepted = false;
  std::string reason;
  std::map<std::string, double> stats;
  double milliseconds = 0.0;
  int constraints = 0;         ///< constraints it returned
  int constraints_added = 0;   ///< of those, added to the graph
};

/// The result of one frame.
struct FrameReport {
  Stamp stamp;
  plugin::MeasurementType type = plugin::MeasurementType::kGnss;
  EstimatorState state = EstimatorState::kInitializing;  ///< after this frame
  bool has_pose = false;   ///< false while initializing
  bool localized = false;  ///< a map-constraint plugin accepted this frame
  PoseWithCovariance T_MB;  ///< the newest pose of the graph (covariance in pose.h convention)
  ConstraintCounts constraints;  ///< factors on this frame's pose, by kind
  std::vector<PluginFrameReport> plugins;
  GraphUpdateSummary graph;
  double total_ms = 0.0;   ///< plugins + graph + bookkeeping
  std::string event;       ///< a state transition at this frame, with its reason ("" if none)

  std::string BriefReport() const;
};

/// Cumulative numbers of a Localizer (for logs, the daemon's status and the replay summary).
struct LocalizerSummary {
  std::int64_t frames = 0;
  std::int64_t localized_frames = 0;
  std::int64_t odometry_samples = 0;
  std::int64_t dropped_constraints = 0;  ///< returned by plugins but not addable (no pose, bad cost)
  std::map<std::string, std::int64_t> frames_by_state;
  std::map<std::string, std::int64_t> accepted_by_plugin, rejected_by_plugin;
  std::int64_t reinitializations = 0;
  CollatorStats collator;
  std::string BriefReport() const;
  std::string FullReport() const;
};

class Localizer {
 public:
  /// Creates and configures the plugins (CreatePlugin: built-in, or from config.plugin_dir).
  /// Null with a message naming the plugin and its config line on failure. `map` must outlive
  /// the Localizer.
  static std::unique_ptr<Localizer> Create(const LocalizerConfig& config,
                                           const plugin::MapAccess& map, std::string* error);
  ~Localizer();
  Localizer(const Localizer&) = delete;
  Localizer& operator=(const Localizer&) = delete;

  /// Hands the sensor rig to every plugin.
  bool SetRig(const SensorRig& rig, std::string* error);

  /// Feeds one measurement (any order within the collator's delay); returns the reports of the
  /// frames this released, in stamp order.
  std::vector<FrameReport> Add(SensorData data);
  /// Releases and processes everything held (end of stream).
  std::vector<FrameReport> Flush();
  /// Processes one measurement that is already in stamp order (bypasses the collator). Returns
  /// a report when the measurement was a frame.
  std::optional<FrameReport> Process(const SensorData& data);

  /// Re-reads the plugins' options (SIGHUP): same plugins, new blocks. False (old options kept
  /// where the plugin refuses) with a message.
  bool Reconfigure(const LocalizerConfig& config, std::string* error);
  /// Back to initializing (keeps plugins and counters).
  void Reset();
  /// Starts (or restarts) tracking from a given pose of B in M at `stamp`, with its covariance
  /// (pose.h convention) as the graph's prior: the GNSS initialization is skipped, so a map
  /// without geo-reference works too. The window restarts with this one pose; odometry samples
  /// before `stamp` are dropped; measurements already held by the collator are processed as
  /// usual (those older than `stamp` add no pose). The transition is logged and reported in the
  /// next frame's `event`. False (nothing changed) with a message when the pose is not finite,
  /// its quaternion not unit (a Pose made from a zero quaternion stays zero), or the covariance
  /// not finite, symmetric and positive definite (every direction needs a variance > 0).
  bool Initialize(Stamp stamp, const PoseWithCovariance& T_MB, std::string* error);

  EstimatorState state() const;
  /// The newest pose (has_pose false while initializing).
  bool CurrentPose(PoseWithCovariance* T_MB) const;
  LocalizerSummary summary() const;
  /// Names of the plugins in processing order.
  std::vector<std::string> plugin_names() const;
  /// True when some plugin consumes `type` (GNSS is always used by the estimator).
  bool Consumes(plugin::MeasurementType type) const;

 private:
  struct Impl;
  explicit Localizer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mozard::server
