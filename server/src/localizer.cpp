#include "mozard/server/localizer.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <set>

#include <spdlog/spdlog.h>

#include "mozard/core/config.h"
#include "mozard/geodesy.h"
#include "mozard/core/linalg.h"

namespace mozard::server {

using plugin::MeasurementType;

const char* ToString(EstimatorState state) {
  switch (state) {
    case EstimatorState::kInitializing: return "initializing";
    case EstimatorState::kTracking: return "tracking";
    case EstimatorState::kDeadReckoning: return "dead_reckoning";
    case EstimatorState::kLost: return "lost";
  }
  return "unknown";
}

bool EstimatorOptions::IsValid(std::string* error) const {
  auto fail = [error](const std::string& message) {
    if (error) *error = message;
    return false;
  };
  if (!(init_vertex_radius_m > 0)) return fail("init_vertex_radius_m: must be > 0");
  if (!(init_max_gnss_sigma_m > 0)) return fail("init_max_gnss_sigma_m: must be > 0");
  if (!(init_vertex_match_sigma_rad >= 0 && init_vertex_match_sigma_rad <= 0.5)) {
    return fail("init_vertex_match_sigma_deg: must be in [0, 28.6] (3 sigma must exclude 90 deg)");
  }
  if (!(init_yaw_sigma_rad > 0 && init_yaw_sigma_rad < 3.2)) {
    return fail("init_yaw_sigma_rad: must be in (0, pi]");
  }
  if (!(init_roll_pitch_sigma_rad > 0)) return fail("init_roll_pitch_sigma_rad: must be > 0");
  if (!(init_height_sigma_m > 0)) return fail("init_height_sigma_m: must be > 0");
  if (!(init_hint_max_age_s >= 0)) return fail("init_hint_max_age_s: must be >= 0 (0 disables)");
  if (!(init_from_plugin_scale >= 1)) return fail("init_from_plugin_scale: must be >= 1");
  if (!(dead_reckoning_after_s > 0)) return fail("dead_reckoning_after_s: must be > 0");
  if (!(lost_sigma_m > 0)) return fail("lost_sigma_m: must be > 0");
  if (!(restart_gap_s >= 0)) return fail("restart_gap_s: must be >= 0 (0 disables)");
  if (!(gnss_divergence_m > 0)) return fail("gnss_divergence_m: must be > 0");
  if (!(gnss_divergence_sigmas > 0)) return fail("gnss_divergence_sigmas: must be > 0");
  if (gnss_divergence_fixes < 0) return fail("gnss_divergence_fixes: must be >= 0 (0 disables)");
  if (!(reinit_heading_gate_rad > 0)) return fail("reinit_heading_gate_rad: must be > 0");
  if (!(heading_watchdog_rad >= 0 && heading_watchdog_rad <= M_PI)) {
    return fail("heading_watchdog_deg: must be in [0, 180] (0 disables)");
  }
  return motion.IsValid(error);
}

void ReadOptions(config::Section& section, EstimatorOptions* o) {
  std::string heading = o->init_heading == InitHeading::kMotion ? "motion" : "map_vertex";
  section.Get("init_heading", &heading);
  section.Validate([o, heading](std::string* e) {
    if (heading == "motion") {
      o->init_heading = InitHeading::kMotion;
    } else if (heading == "map_vertex") {
      o->init_heading = InitHeading::kMapVertex;
    } else {
      *e = "init_heading: must be 'motion' or 'map_vertex', is '" + heading + "'";
      return false;
    }
    return true;
  });
  section.Get("motion_min_fixes", &o->motion.min_fixes);
  section.GetDegrees("motion_max_yaw_sigma_deg", &o->motion.max_yaw_sigma_rad);
  section.Get("motion_window_m", &o->motion.window_m);
  section.Get("motion_max_fixes", &o->motion.max_fixes);
  section.Get("motion_outlier_sigmas", &o->motion.outlier_sigmas);
  section.Get("motion_min_noise_m", &o->motion.min_noise_m);
  section.GetDegrees("heading_watchdog_deg", &o->heading_watchdog_rad);
  section.Get("init_vertex_radius_m", &o->init_vertex_radius_m);
  section.Get("init_max_gnss_sigma_m", &o->init_max_gnss_sigma_m);
  section.Get("init_yaw_sigma_rad", &o->init_yaw_sigma_rad);
  section.GetDegrees("init_vertex_match_sigma_deg", &o->init_vertex_match_sigma_rad);
  section.Get("init_roll_pitch_sigma_rad", &o->init_roll_pitch_sigma_rad);
  section.Get("init_height_sigma_m", &o->init_height_sigma_m);
  section.Get("init_hint_max_age_s", &o->init_hint_max_age_s);
  section.Get("init_from_plugin_scale", &o->init_from_plugin_scale);
  section.Get("dead_reckoning_after_s", &o->dead_reckoning_after_s);
  section.Get("lost_sigma_m", &o->lost_sigma_m);
  section.Get("restart_gap_s", &o->restart_gap_s);
  section.Get("gnss_divergence_m", &o->gnss_divergence_m);
  section.Get("gnss_divergence_sigmas", &o->gnss_divergence_sigmas);
  section.Get("gnss_divergence_fixes", &o->gnss_divergence_fixes);
  section.Get("reinit_heading_gate_rad", &o->reinit_heading_gate_rad);
  section.Validate([o](std::string* e) { return o->IsValid(e); });
}

// ---- config ---------------------------------------------------------------------------------------

namespace {

bool ParseRoot(config::Section root, const std::string& source,
               const std::vector<std::string>& plugin_names, LocalizerConfig* out,
               std::string* error) {
  LocalizerConfig c;
  c.source = source;
  config::Section localizer = root.Child("localizer");
  localizer.Get("plugin_dir", &c.plugin_dir);
  {
    config::Section s = localizer.Child("collator");
    ReadOptions(s, &c.collator);
  }
  {
    config::Section s = localizer.Child("odometry");
    ReadOptions(s, &c.odometry);
  }
  {
    config::Section s = localizer.Child("graph");
    ReadOptions(s, &c.graph);
  }
  {
    config::Section s = localizer.Child("estimator");
    ReadOptions(s, &c.estimator);
  }
  root.Skip("plugins");  // the plugins check their own blocks in Localizer::Create
  if (!root.Finish(error)) return false;

  config::Section plugins = root.Child("plugins");
  if (!plugins.ok()) return root.Finish(error);
  std::vector<std::string> names = plugin_names.empty() ? plugins.Keys() : plugin_names;
  for (size_t i = 0; i < names.size(); ++i) {
    for (size_t j = 0; j < i; ++j) {
      if (names[i] == names[j]) {
        if (error) *error = source + ": plugin '" + names[i] + "' is listed twice";
        return false;
      }
    }
    PluginEntry e;
    e.name = names[i];
    if (plugins.Has(e.name)) {
      e.options = std::make_shared<config::Section>(plugins.Child(e.name));
      // The block's own position (Where(key) on the parent would walk the YAML tree).
      e.where = e.options->Where();
      if (!plugins.ok()) return root.Finish(error);
    } else {
      e.options = std::make_shared<config::Section>();
      std::string ignored;
      config::Section::LoadString("{}", "<defaults of plugin '" + e.name + "'>", e.options.get(),
                                  &ignored);
      e.where = "--plugins " + e.name;
    }
    c.plugins.push_back(std::move(e));
  }
  *out = std::move(c);
  return true;
}

double Ms(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - since).count();
}

/// 1-sigma of the worst horizontal direction, from a body-frame covariance.
double HorizontalSigma(const PoseWithCovariance& p) {
  const Eigen::Matrix3d R = p.pose.rotationMatrix();
  const Eigen::Matrix3d cov_M = R * p.covariance.topLeftCorner<3, 3>() * R.transpose();
  const Eigen::Matrix2d xy = cov_M.topLeftCorner<2, 2>();
  return std::sqrt(std::max(0.0, linalg::EigenvaluesSymmetric(xy).maxCoeff()));
}

}  // namespace

bool ParseLocalizerConfig(const std::string& yaml, const std::string& source_name,
                          const std::vector<std::string>& plugin_names, LocalizerConfig* config,
                          std::string* error) {
  config::Section root;
  if (!config::Section::LoadString(yaml, source_name, &root, error)) return false;
  return ParseRoot(root, source_name, plugin_names, config, error);
}

bool LoadLocalizerConfig(const std::string& path, const std::vector<std::string>& plugin_names,
                         LocalizerConfig* config, std::string* error) {
  config::Section root;
  if (!config::Section::LoadFile(path, &root, error)) return false;
  return ParseRoot(root, path, plugin_names, config, error);
}

// ---- reports ------------------------------------------------------------------------------------

std::string FrameReport::BriefReport() const {
  char buf[256];
  if (has_pose) {
    const double sx = std::sqrt(std::max(0.0, T_MB.covariance(0, 0)));
    const double sy = std::sqrt(std::max(0.0, T_MB.covariance(1, 1)));
    const double syaw = std::sqrt(std::max(0.0, T_MB.covariance(5, 5)));
    std::snprintf(buf, sizeof(buf),
                  "%.3f %s %s%s x=%.2f y=%.2f yaw=%.3f sigma(lon=%.2f lat=%.2f yaw=%.3f)",
                  stamp.ToSeconds(), plugin::ToString(type), ToString(state),
                  localized ? " localized" : "", T_MB.pose.translation().x(),
                  T_MB.pose.translation().y(), T_MB.pose.yaw(), sx, sy, syaw);
  } else {
    std::snprintf(buf, sizeof(buf), "%.3f %s %s (no pose)", stamp.ToSeconds(),
                  plugin::ToString(type), ToString(state));
  }
  std::string text = buf;
  for (const auto& p : plugins) {
    text += " | " + p.plugin + ": " + (p.accepted ? "accepted" : "rejected");
    if (!p.reason.empty()) text += " (" + p.reason + ")";
  }
  if (!event.empty()) text += " | " + event;
  return text;
}

std::string LocalizerSummary::BriefReport() const {
  char buf[200];
  std::snprintf(buf, sizeof(buf), "%lld frames, %lld localized (%.1f%%), %lld re-initializations",
                static_cast<long long>(frames), static_cast<long long>(localized_frames),
                frames > 0 ? 100.0 * static_cast<double>(localized_frames) / frames : 0.0,
                static_cast<long long>(reinitializations));
  return buf;
}

std::string LocalizerSummary::FullReport() const {
  std::string text = BriefReport() + "\n";
  text += "odometry samples: " + std::to_string(odometry_samples) + "\n";
  text += "constraints dropped: " + std::to_string(dropped_constraints) + "\n";
  for (const auto& [state, n] : frames_by_state) {
    text += "frames " + state + ": " + std::to_string(n) + "\n";
  }
  std::set<std::string> names;
  for (const auto& kv : accepted_by_plugin) names.insert(kv.first);
  for (const auto& kv : rejected_by_plugin) names.insert(kv.first);
  for (const auto& name : names) {
    const auto a = accepted_by_plugin.count(name) ? accepted_by_plugin.at(name) : 0;
    const auto r = rejected_by_plugin.count(name) ? rejected_by_plugin.at(name) : 0;
    text += "plugin " + name + ": " + std::to_string(a) + " accepted, " + std::to_string(r) +
            " rejected\n";
  }
  text += collator.BriefReport();
  return text;
}

// ---- the localizer -----------------------------------------------------------------------------

struct Localizer::Impl {
  struct Slot {
    plugin::PluginHandle plugin{nullptr, nullptr};
    std::string name;
    std::vector<MeasurementType> consumes;
    bool map_constraint = false;
  };

  Impl(const LocalizerConfig& c, const plugin::MapAccess& m)
      : config(c), map(m), collator(c.collator), odometry(c.odometry), graph(c.graph),
        motion_odometry(c.odometry), motion([&] {
          MotionHeadingOptions o = c.estimator.motion;
          o.odometry_yaw_sigma_per_sqrt_m = c.odometry.rotation_sigma_per_sqrt_m;
          return o;
        }()) {}

  LocalizerConfig config;
  const plugin::MapAccess& map;
  std::vector<Slot> slots;
  Collator collator;
  OdometryIntegrator odometry;
  PoseGraph graph;
  EstimatorState state = EstimatorState::kInitializing;
  Stamp last_accepted;
  /// Where the prior came from: the (re-)initialization and, per plugin, its last map
  /// constraint added since then (PriorSource).
  Stamp initialized_at;
  std::string initialized_by;
  std::map<std::string, Stamp> constrained_by;
  /// The latest GNSS fix in M, the position hint of plugins while initializing.
  struct Hint {
    Stamp stamp;
    Eigen::Vector3d p_M;
    double sigma_m = 0.0;
  };
  std::optional<Hint> hint;
  std::optional<Stamp> last_data;  ///< stamp of the previous measurement (restart on a gap)
  int gnss_disagreements = 0;      ///< consecutive fixes far from the estimate
  FrameReport pending;             ///< events of measurements without a report (odometry)
  std::string last_init_failure;
  LocalizerSummary summary;
  // The heading from motion: every usable GNSS fix with the odometry pose at its stamp, in an
  // odometry frame of its own (independent of the graph, which drops samples per frame).
  OdometryIntegrator motion_odometry;
  MotionHeading motion;
  std::optional<Stamp> motion_last;  ///< stamp of the newest fix in `motion`
  Pose motion_T_OB;
  double motion_distance_m = 0.0;

  void Transition(EstimatorState to, Stamp stamp, const std::string& reason, FrameReport* r) {
    if (to == state) return;
    const std::string text =
        std::string(ToString(state)) + " -> " + ToString(to) + ": " + reason;
    spdlog::info("localizer {:.3f}: {}", stamp.ToSeconds(), text);
    r->event += (r->event.empty() ? "" : "; ") + text;
    state = to;
  }

  /// Adds a usable GNSS fix to the motion fit, with the odometry pose at its stamp.
  void AddMotionFix(const GnssFix& fix) {
    GeoReference origin;
    if (fix.horizontal_sigma_m > config.estimator.init_max_gnss_sigma_m ||
        !map.GetGeoReference(&origin)) {
      return;
    }
    if (motion_last && fix.stamp <= *motion_last) return;
    if (motion_last) {
      const RelativeMotion m = motion_odometry.Integrate(*motion_last, fix.stamp);
      if (m.extrapolated) {  // no odometry for a while: the path is broken, start a new one
        motion.Reset();
        motion_T_OB = Pose();
        motion_distance_m = 0.0;
      } else {
        motion_T_OB = motion_T_OB * m.T_ij;
        motion_distance_m += m.distance_m;
      }
    }
    motion_last = fix.stamp;
    motion_odometry.DropBefore(fix.stamp);
    const Eigen::Vector3d enu =
        GeodeticToEnu(origin, fix.latitude_deg, fix.longitude_deg, fix.altitude_m);
    motion.Add(fix.stamp, enu.head<2>(), fix.horizontal_sigma_m, motion_T_OB, motion_distance_m);
  }

  void ResetMotion() {
    motion.Reset();
    motion_odometry.Reset();
    motion_last.reset();
    motion_T_OB = Pose();
    motion_distance_m = 0.0;
  }

  /// The nearest map vertex to `xy` within init_vertex_radius_m (any heading), or null.
  const MapVertex* NearestVertex(const std::vector<MapVertex>& vertices,
                                 const Eigen::Vector2d& xy) const {
    const MapVertex* best = nullptr;
    double best_d = 0;
    for (const MapVertex& v : vertices) {
      const double d = (v.T_MB.translation().head<2>() - xy).norm();
      if (!best || d < best_d) best = &v, best_d = d;
    }
    return best;
  }

  /// The graph's first pose: orientation and height from the map vertex `v`, position `xy`,
  /// sigmas from the fix and EstimatorOptions::init_*.
  void InitializeWithVertexOrientation(const GnssFix& fix, const MapVertex& v,
                                       const Eigen::Vector2d& xy) {
    const EstimatorOptions& o = config.estimator;
    PoseWithCovariance prior;
    prior.pose = Pose(v.T_MB.rotation(), Eigen::Vector3d(xy.x(), xy.y(), v.T_MB.translation().z()));
    Vector6d sigma;
    const double s_h = std::max(fix.horizontal_sigma_m, 0.01);
    sigma << s_h, s_h, o.init_height_sigma_m, o.init_roll_pitch_sigma_rad,
        o.init_roll_pitch_sigma_rad, o.init_yaw_sigma_rad;
    prior.covariance = sigma.cwiseAbs2().asDiagonal();
    graph.Initialize(fix.stamp, prior);
    odometry.DropBefore(fix.stamp);
  }

  /// Before the motion heading is decided: the nearest map vertex whose heading agrees with the
  /// motion's within 3 sigma (sigma <= init_vertex_match_sigma_rad) gives the orientation, the
  /// fitted path the position (EstimatorOptions::init_vertex_match_sigma_rad).
  bool InitializeFromMatchingVertex(const GnssFix& fix, const MotionFit& fit, std::string* reason) {
    const EstimatorOptions& o = config.estimator;
    if (!(o.init_vertex_match_sigma_rad > 0) || fit.yaw_sigma_rad > o.init_vertex_match_sigma_rad) {
      return false;
    }
    // The position comes from the fitted path: only when the fixes' scatter, averaged over the
    // window, places it within a lane (noisy fixes: wait for more of them, as the motion does).
    if (fit.rms_m / std::sqrt(static_cast<double>(std::max(1, fit.used))) > 1.0) return false;
    const Eigen::Vector2d xy = fit.NewestPosition();
    const double yaw = fit.NewestYaw();
    const MapVertex* best = nullptr;
    double best_d = 0;
    const std::vector<MapVertex> vertices =
        map.Vertices(Disc{xy.x(), xy.y(), o.init_vertex_radius_m});  // `best` points into it
    for (const MapVertex& v : vertices) {
      if (std::abs(WrapAngle(v.T_MB.yaw() - yaw)) > 3.0 * fit.yaw_sigma_rad) continue;
      const double d = (v.T_MB.translation().head<2>() - xy).norm();
      if (!best || d < best_d) best = &v, best_d = d;
    }
    if (!best) return false;
    InitializeWithVertexOrientation(fix, *best, xy);
    char text[200];
    std::snprintf(text, sizeof(text),
                  "from the orientation of a map vertex %.1f m away that the heading of the "
                  "motion (%.0f +- %.0f deg) confirms",
                  best_d, yaw * 180.0 / M_PI, fit.yaw_sigma_rad * 180.0 / M_PI);
    *reason = text;
    return true;
  }

  /// From the motion fit: position and heading from it, height and tilt (the terrain's up
  /// direction, whatever way the vertex was driven) from the nearest map vertex.
  bool InitializeFromMotion(const GnssFix& fix, std::string* kind, std::string* reason) {
    const EstimatorOptions& o = config.estimator;
    const MotionFit fit = motion.Fit();
    if (!fit.decided && fit.consistent && fit.newest == fix.stamp &&
        InitializeFromMatchingVertex(fix, fit, reason)) {
      return true;
    }
    if (!fit.decided || fit.newest != fix.stamp) {
      *kind = fit.decided ? "the fix was not usable" : fit.kind;
      *reason = fit.decided ? "the GNSS fix is not usable for the motion fit" : fit.reason;
      return false;
    }
    const Eigen::Vector2d xy = fit.NewestPosition();
    const std::vector<MapVertex> vertices = map.Vertices(Disc{xy.x(), xy.y(), o.init_vertex_radius_m});
    const MapVertex* v = NearestVertex(vertices, xy);
    if (!v) {
      *kind = "no map vertex near the fix";
      *reason = "no map vertex within " + std::to_string(o.init_vertex_radius_m) + " m of the fix";
      return false;
    }
    const Eigen::Vector3d up = v->T_MB.rotation() * Eigen::Vector3d::UnitZ();
    const Eigen::Quaterniond tilt = linalg::RotationBetween(Eigen::Vector3d::UnitZ(), up);
    const Eigen::Quaterniond q =
        (tilt * Eigen::Quaterniond(Eigen::AngleAxisd(fit.NewestYaw(), Eigen::Vector3d::UnitZ())))
            .normalized();
    PoseWithCovariance prior;
    prior.pose = Pose(q, Eigen::Vector3d(xy.x(), xy.y(), v->T_MB.translation().z()));
    Vector6d sigma;
    const double s_h = std::max(fix.horizontal_sigma_m, 0.01);
    sigma << s_h, s_h, o.init_height_sigma_m, o.init_roll_pitch_sigma_rad,
        o.init_roll_pitch_sigma_rad, std::max(fit.yaw_sigma_rad, 1e-3);
    prior.covariance = sigma.cwiseAbs2().asDiagonal();
    graph.Initialize(fix.stamp, prior);
    odometry.DropBefore(fix.stamp);
    *reason = "from the heading of the motion (" + fit.reason + ")";
    return true;
  }

  /// Position from the fix, orientation and height from the nearest map vertex. On a
  /// re-initialization the vertex should agree with the dead-reckoned heading.
  bool Initialize(const GnssFix& fix, std::string* kind, std::string* reason) {
    *kind = "";
    if (config.estimator.init_heading == InitHeading::kMotion) {
      const EstimatorOptions& o = config.estimator;
      if (fix.horizontal_sigma_m > o.init_max_gnss_sigma_m) {
        *kind = "GNSS fix too imprecise";
        *reason = "GNSS fix too imprecise (sigma " + std::to_string(fix.horizontal_sigma_m) +
                  " m > " + std::to_string(o.init_max_gnss_sigma_m) + " m)";
        return false;
      }
      GeoReference origin;
      if (!map.GetGeoReference(&origin)) {
        *kind = *reason = "the map has no geo-reference: GNSS fixes cannot be placed in it";
        return false;
      }
      return InitializeFromMotion(fix, kind, reason);
    }
    const bool ok = InitializeFromVertex(fix, reason);
    if (ok) *reason = "from a GNSS fix and the orientation of the nearest map vertex";
    *kind = *reason;
    return ok;
  }

  bool InitializeFromVertex(const GnssFix& fix, std::string* reason) {
    const EstimatorOptions& o = config.estimator;
    if (fix.horizontal_sigma_m > o.init_max_gnss_sigma_m) {
      *reason = "GNSS fix too imprecise (sigma " + std::to_string(fix.horizontal_sigma_m) + " m > " +
                std::to_string(o.init_max_gnss_sigma_m) + " m)";
      return false;
    }
    GeoReference origin;
    if (!map.GetGeoReference(&origin)) {
      *reason = "the map has no geo-reference: GNSS fixes cannot be placed in it";
      return false;
    }
    const Eigen::Vector3d enu =
        GeodeticToEnu(origin, fix.latitude_deg, fix.longitude_deg, fix.altitude_m);
    const std::vector<MapVertex> vertices =
        map.Vertices(Disc{enu.x(), enu.y(), o.init_vertex_radius_m});
    if (vertices.empty()) {
      *reason = "no map vertex within " + std::to_string(o.init_vertex_radius_m) + " m of the fix";
      return false;
    }
    const bool have_heading = graph.initialized();
    const double heading = have_heading ? graph.Newest().pose.yaw() : 0.0;
    const MapVertex* best = nullptr;
    double best_d = 0;
    for (int pass = 0; pass < 2 && !best; ++pass) {
      for (const MapVertex& v : vertices) {
        if (pass == 0 && have_heading &&
            std::abs(WrapAngle(v.T_MB.yaw() - heading)) > o.reinit_heading_gate_rad) {
          continue;
        }
        if (pass == 0 && !have_heading) continue;
        const double d = (v.T_MB.translation().head<2>() - enu.head<2>()).norm();
        if (!best || d < best_d) best = &v, best_d = d;
      }
    }
    InitializeWithVertexOrientation(fix, *best, enu.head<2>());
    return true;
  }

  /// Back to initializing after a gap in the data: the old pose says nothing about where the
  /// vehicle is now.
  void Restart(Stamp stamp, double gap_s, FrameReport* r) {
    graph.Reset();
    odometry.Reset();
    ResetMotion();
    gnss_disagreements = 0;
    char why[96];
    std::snprintf(why, sizeof(why), "no measurement for %.1f s: restarting", gap_s);
    Transition(EstimatorState::kInitializing, stamp, why, r);
  }

  /// The heading watchdog (EstimatorOptions::heading_watchdog_rad): true with the reason when a
  /// decided heading from motion at `stamp` contradicts the estimate.
  bool HeadingDisagrees(Stamp stamp, std::string* why) {
    const EstimatorOptions& o = config.estimator;
    if (o.heading_watchdog_rad <= 0 || !motion_last || *motion_last != stamp) return false;
    const MotionFit fit = motion.Fit();
    if (!fit.decided) return false;
    const PoseWithCovariance estimate = graph.Newest();
    const double d = std::abs(WrapAngle(fit.NewestYaw() - estimate.pose.yaw()));
    const double joint = std::sqrt(fit.yaw_sigma_rad * fit.yaw_sigma_rad +
                                   std::max(0.0, estimate.covariance(5, 5)));
    if (d <= std::max(o.heading_watchdog_rad, 5.0 * joint)) return false;
    char text[256];
    std::snprintf(text, sizeof(text),
                  "the heading from motion (%s) differs from the estimate by %.1f deg", fit.reason.c_str(),
                  d * 180.0 / M_PI);
    *why = text;
    return true;
  }

  void MarkInitialized(Stamp stamp, const char* by) {
    initialized_at = stamp;
    initialized_by = by;
    constrained_by.clear();
  }

  /// "the prior holds visual_keypoints (0.05 s ago) and the GNSS initialization (8.31 s ago)":
  /// the map modalities other than `except` whose constraints the graph took since the last
  /// (re-)initialization, newest first.
  std::string PriorSource(Stamp now, const std::string& except) const {
    std::vector<std::pair<double, std::string>> ages;
    for (const auto& [name, stamp] : constrained_by) {
      if (name != except) ages.emplace_back((now - stamp).ToSeconds(), name);
    }
    std::sort(ages.begin(), ages.end());
    std::string text = "the prior holds ";
    char buffer[96];
    for (const auto& [age, name] : ages) {
      std::snprintf(buffer, sizeof(buffer), "%s (%.2f s ago), ", name.c_str(), age);
      text += buffer;
    }
    if (ages.empty()) text += "no other modality's constraint, only ";
    std::snprintf(buffer, sizeof(buffer), "the %s initialization (%.2f s ago)",
                  initialized_by.empty() ? "last" : initialized_by.c_str(),
                  (now - initialized_at).ToSeconds());
    return text + buffer + " and odometry";
  }

  /// While initializing: the latest GNSS fix as the plugins' position hint, when fresh enough;
  /// its sigma grows by the odometry distance driven since the fix.
  void SetPositionHint(Stamp stamp, plugin::Prior* prior) {
    const double max_age = config.estimator.init_hint_max_age_s;
    if (!hint || !(max_age > 0) || stamp < hint->stamp ||
        (stamp - hint->stamp).ToSeconds() > max_age) {
      return;
    }
    double driven = 0.0;
    if (motion_last && *motion_last == hint->stamp && stamp > hint->stamp) {
      const RelativeMotion m = motion_odometry.Integrate(hint->stamp, stamp);
      driven = m.distance_m;
    }
    prior->has_position_hint = true;
    prior->position_hint_M = hint->p_M;
    prior->position_hint_sigma_m = hint->sigma_m + driven;
  }

  /// Initializes from an accepted pose constraint of a plugin that localized without a pose
  /// (given the position hint): the constraint's information must be of full rank; its inverse,
  /// scaled by init_from_plugin_scale^2, is the first pose's covariance.
  bool InitializeFromPlugin(Stamp stamp, const Slot& slot, const plugin::Constraints& c,
                            const std::string& why, FrameReport* r) {
    if (c.poses.size() != 1 || !(config.estimator.init_hint_max_age_s > 0)) return false;
    const plugin::PoseConstraint& pc = c.poses.front();
    const Matrix6d info = 0.5 * (pc.information + pc.information.transpose());
    const linalg::SymmetricEigen<6> eig = linalg::EigenSymmetric(info);
    if (!eig.ok || !(eig.values.minCoeff() > 1e-9) ||
        !info.allFinite() || !pc.T_MB.translation().allFinite()) {
      return false;
    }
    PoseWithCovariance first;
    first.pose = pc.T_MB;
    const double k = config.estimator.init_from_plugin_scale;
    first.covariance = eig.vectors * eig.values.cwiseInverse().asDiagonal() * eig.vectors.transpose() * (k * k);
    first.covariance = 0.5 * (first.covariance + first.covariance.transpose());
    graph.Initialize(stamp, first);
    odometry.DropBefore(stamp);
    last_accepted = stamp;
    MarkInitialized(stamp, slot.name.c_str());
    gnss_disagreements = 0;
    last_init_failure.clear();
    Transition(EstimatorState::kTracking, stamp,
               "initialized from " + slot.name + " without a pose (" + why + ")", r);
    return true;
  }

  /// The GNSS watchdog (EstimatorOptions::gnss_divergence_*). True when the estimate diverged.
  bool GnssDisagrees(const GnssFix& fix, const PoseWithCovariance& estimate) {
    const EstimatorOptions& o = config.estimator;
    GeoReference origin;
    if (o.gnss_divergence_fixes == 0 || !map.GetGeoReference(&origin)) return false;
    const Eigen::Vector3d enu =
        GeodeticToEnu(origin, fix.latitude_deg, fix.longitude_deg, fix.altitude_m);
    const double d = (enu.head<2>() - estimate.pose.translation().head<2>()).norm();
    const double sigma = std::hypot(fix.horizontal_sigma_m, HorizontalSigma(estimate));
    if (d > std::max(o.gnss_divergence_m, o.gnss_divergence_sigmas * sigma)) {
      ++gnss_disagreements;
    } else {
      gnss_disagreements = 0;
    }
    return gnss_disagreements >= o.gnss_divergence_fixes;
  }

  std::optional<FrameReport> Process(const SensorData& data) {
    const auto t0 = std::chrono::steady_clock::now();
    const plugin::Measurement view = data.View();
    FrameReport& restart_report = pending;
    const EstimatorOptions& eo = config.estimator;
    if (last_data && eo.restart_gap_s > 0 && graph.initialized() &&
        (data.stamp - *last_data).ToSeconds() > eo.restart_gap_s) {
      Restart(data.stamp, (data.stamp - *last_data).ToSeconds(), &restart_report);
    }
    if (!last_data || data.stamp > *last_data) last_data = data.stamp;
    if (data.type == MeasurementType::kWheelOdometry) {
      odometry.Add(data.odometry);
      motion_odometry.Add(data.odometry);
      if (!motion_last) motion_odometry.DropBefore(data.stamp);
      ++summary.odometry_samples;
    }
    if (data.type == MeasurementType::kGnss) {
      AddMotionFix(data.gnss);
      GeoReference origin;
      if (map.GetGeoReference(&origin) && data.gnss.horizontal_sigma_m > 0) {
        hint = Hint{data.stamp,
                    GeodeticToEnu(origin, data.gnss.latitude_deg, data.gnss.longitude_deg,
                                  data.gnss.altitude_m),
                    data.gnss.horizontal_sigma_m};
      }
    }
    std::vector<Slot*> consumers;
    for (Slot& s : slots) {
      if (std::find(s.consumes.begin(), s.consumes.end(), data.type) != s.consumes.end()) {
        consumers.push_back(&s);
      }
    }
    // The watchdog: GNSS that keeps disagreeing with the estimate means it went wrong.
    if (data.type == MeasurementType::kGnss && graph.initialized() &&
        (state == EstimatorState::kTracking || state == EstimatorState::kDeadReckoning) &&
        GnssDisagrees(data.gnss, graph.Newest())) {
      char why[128];
      std::snprintf(why, sizeof(why), "%d GNSS fixes in a row disagree with the estimate",
                    gnss_disagreements);
      gnss_disagreements = 0;
      Transition(EstimatorState::kLost, data.stamp, why, &restart_report);
    }
    // The heading watchdog: a decided heading from motion against the estimate's.
    if (data.type == MeasurementType::kGnss && graph.initialized() &&
        (state == EstimatorState::kTracking || state == EstimatorState::kDeadReckoning)) {
      std::string why;
      if (HeadingDisagrees(data.stamp, &why)) {
        Transition(EstimatorState::kLost, data.stamp, why, &restart_report);
      }
    }
    const bool wants_gnss = data.type == MeasurementType::kGnss &&
                            (state == EstimatorState::kInitializing || state == EstimatorState::kLost);
    if (data.type == MeasurementType::kWheelOdometry || (consumers.empty() && !wants_gnss)) {
      // Odometry-consuming plugins see it, but there is no pose at its stamp for constraints.
      for (Slot* s : consumers) s->plugin->Process(view, plugin::Prior{}, map);
      return std::nullopt;
    }

    FrameReport r;
    r.stamp = data.stamp;
    r.type = data.type;
    r.event = pending.event;
    pending.event.clear();

    // 1. (Re-)initialize from a GNSS fix.
    if (wants_gnss) {
      std::string kind, reason;
      const bool reinit = state == EstimatorState::kLost;
      if (Initialize(data.gnss, &kind, &reason)) {
        last_accepted = data.stamp;
        MarkInitialized(data.stamp, "GNSS");
        last_init_failure.clear();
        gnss_disagreements = 0;
        if (reinit) ++summary.reinitializations;
        Transition(EstimatorState::kTracking, data.stamp,
                   std::string(reinit ? "re-initialized " : "initialized ") + reason, &r);
      } else if (kind != last_init_failure) {
        // Once per kind of failure (the numbers change with every fix); info, not a warning:
        // waiting for enough fixes is the normal start (the frame report carries it too).
        spdlog::info("localizer {:.3f}: cannot initialize: {}", data.stamp.ToSeconds(), reason);
        last_init_failure = kind;
        r.event += (r.event.empty() ? "" : "; ") + std::string("cannot initialize: ") + reason;
      }
    }

    // 2. A pose at this frame's stamp, predicted by odometry.
    plugin::Prior prior;
    prior.stamp = data.stamp;
    if (graph.initialized() && data.stamp > graph.newest_stamp()) {
      const RelativeMotion motion = odometry.Integrate(graph.newest_stamp(), data.stamp);
      graph.AddNode(data.stamp, motion.T_ij, motion.covariance);
      odometry.DropBefore(data.stamp);
    }
    bool has_node = graph.initialized() && graph.HasNode(data.stamp);
    if (has_node) {
      prior.T_MB = graph.Newest();
      prior.valid = true;
    } else if (!graph.initialized()) {
      SetPositionHint(data.stamp, &prior);
    }

    // 3. The plugins' constraints.
    for (Slot* s : consumers) {
      const auto tp = std::chrono::steady_clock::now();
      plugin::FrameResult result = s->plugin->Process(view, prior, map);
      PluginFrameReport p;
      p.plugin = s->name;
      p.map_constraint = s->map_constraint;
      p.accepted = result.accepted;
      p.reason = result.reason;
      p.stats = result.stats;
      p.milliseconds = result.milliseconds > 0 ? result.milliseconds : Ms(tp);
      const plugin::Constraints& c = result.constraints;
      p.constraints = static_cast<int>(c.poses.size() + c.positions.size() + c.costs.size());
      if (result.accepted && !has_node && prior.has_position_hint && s->map_constraint &&
          InitializeFromPlugin(data.stamp, *s, c, result.reason, &r)) {
        has_node = true;  // the plugins after this one get the pose as their prior
        prior.T_MB = graph.Newest();
        prior.valid = true;
        prior.has_position_hint = false;
        r.localized = true;
        constrained_by[s->name] = data.stamp;
      } else if (result.accepted && has_node) {
        for (const auto& x : c.poses) p.constraints_added += graph.AddPoseConstraint(x);
        for (const auto& x : c.positions) p.constraints_added += graph.AddPositionConstraint(x);
        for (const auto& x : c.costs) p.constraints_added += graph.AddCostConstraint(x);
      }
      summary.dropped_constraints += result.accepted ? p.constraints - p.constraints_added : 0;
      ++(result.accepted ? summary.accepted_by_plugin : summary.rejected_by_plugin)[s->name];
      if (result.accepted && s->map_constraint && p.constraints_added > 0) {
        r.localized = true;
        constrained_by[s->name] = data.stamp;
      }
      // A rejection because the modality's solution disagrees with the prior (the stats
      // convention of docs/plugins.md): say which modalities the prior holds, so a curb lock
      // refused by a visual fix (or the other way round) reads as such.
      auto disagreement = p.stats.find("prior_disagreement");
      if (!result.accepted && disagreement != p.stats.end() && disagreement->second > 0) {
        p.reason += "; " + PriorSource(data.stamp, s->name);
      }
      r.plugins.push_back(std::move(p));
    }

    // 4. Solve and read the pose out.
    if (graph.initialized()) {
      r.graph = graph.Optimize();
      r.T_MB = graph.Newest();
      r.has_pose = true;
      r.constraints = graph.ConstraintsAt(data.stamp);
    }

    // 5. The estimator's state.
    if (r.has_pose && state != EstimatorState::kInitializing) {
      const double sigma = HorizontalSigma(r.T_MB);
      if (r.localized) last_accepted = data.stamp;
      // Lost only after dead reckoning: right after a (re-)initialization the sigma is the
      // GNSS fix's, which may itself exceed the bound.
      if (sigma > config.estimator.lost_sigma_m && state == EstimatorState::kDeadReckoning) {
        char why[128];
        std::snprintf(why, sizeof(why), "horizontal sigma %.2f m > %.2f m", sigma,
                      config.estimator.lost_sigma_m);
        Transition(EstimatorState::kLost, data.stamp, why, &r);
      } else if (r.localized) {
        std::string who;
        for (const auto& p : r.plugins) {
          if (p.accepted && p.map_constraint) who += (who.empty() ? "" : ", ") + p.plugin;
        }
        Transition(EstimatorState::kTracking, data.stamp, "map constraint accepted (" + who + ")", &r);
      } else if ((data.stamp - last_accepted).ToSeconds() > config.estimator.dead_reckoning_after_s &&
                 state == EstimatorState::kTracking) {
        char why[128];
        std::snprintf(why, sizeof(why), "no map constraint accepted for %.2f s",
                      (data.stamp - last_accepted).ToSeconds());
        Transition(EstimatorState::kDeadReckoning, data.stamp, why, &r);
      }
    }
    r.state = state;
    r.total_ms = Ms(t0);
    ++summary.frames;
    summary.localized_frames += r.localized;
    ++summary.frames_by_state[ToString(state)];
    return r;
  }

  std::vector<FrameReport> ProcessAll(std::vector<SensorData> released) {
    std::vector<FrameReport> out;
    for (const SensorData& d : released) {
      if (auto r = Process(d)) out.push_back(std::move(*r));
    }
    return out;
  }
};

Localizer::Localizer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Localizer::~Localizer() = default;

std::unique_ptr<Localizer> Localizer::Create(const LocalizerConfig& config,
                                             const plugin::MapAccess& map, std::string* error) {
  std::string why;
  if (!config.collator.IsValid(&why) || !config.odometry.IsValid(&why) ||
      !config.graph.IsValid(&why) || !config.estimator.IsValid(&why)) {
    if (error) *error = config.source + ": " + why;
    return nullptr;
  }
  auto impl = std::make_unique<Impl>(config, map);
  for (const PluginEntry& e : config.plugins) {
    Impl::Slot slot;
    slot.name = e.name;
    std::string create_error;
    slot.plugin = plugin::CreatePlugin(e.name, config.plugin_dir, &create_error);
    if (!slot.plugin) {
      if (error) *error = e.where + ": " + create_error;
      return nullptr;
    }
    config::Section options;
    if (e.options) {
      options = *e.options;
    } else {
      std::string ignored;
      config::Section::LoadString("{}", "<defaults of plugin '" + e.name + "'>", &options, &ignored);
    }
    std::string configure_error;
    const bool configured = slot.plugin->Configure(options, &configure_error);
    std::string unknown;
    if (!configured || !options.Finish(&unknown)) {
      if (error) {
        *error = e.where + ": plugin '" + e.name + "' refused its options: " +
                 (configure_error.empty() ? unknown : configure_error);
        if (!configure_error.empty() && !unknown.empty() && unknown != configure_error) {
          *error += "\n" + unknown;
        }
      }
      return nullptr;
    }
    slot.consumes = slot.plugin->consumes();
    slot.map_constraint = !slot.plugin->map_layers().empty();
    spdlog::info("localizer: plugin '{}' ready ({} map layers)", e.name,
                 slot.plugin->map_layers().size());
    impl->slots.push_back(std::move(slot));
  }
  return std::unique_ptr<Localizer>(new Localizer(std::move(impl)));
}

bool Localizer::SetRig(const SensorRig& rig, std::string* error) {
  for (auto& s : impl_->slots) {
    std::string e;
    if (!s.plugin->SetRig(rig, &e)) {
      if (error) *error = "plugin '" + s.name + "' refused the sensor rig: " + e;
      return false;
    }
  }
  return true;
}

std::vector<FrameReport> Localizer::Add(SensorData data) {
  impl_->collator.Push(std::move(data));
  return impl_->ProcessAll(impl_->collator.Pop());
}

std::vector<FrameReport> Localizer::Flush() { return impl_->ProcessAll(impl_->collator.Flush()); }

std::optional<FrameReport> Localizer::Process(const SensorData& data) { return impl_->Process(data); }

bool Localizer::Reconfigure(const LocalizerConfig& config, std::string* error) {
  for (auto& s : impl_->slots) {
    for (const PluginEntry& e : config.plugins) {
      if (e.name != s.name || !e.options) continue;
      config::Section options = *e.options;
      std::string why, unknown;
      if (!s.plugin->Configure(options, &why) || !options.Finish(&unknown)) {
        if (error) *error = e.where + ": plugin '" + e.name + "': " + (why.empty() ? unknown : why);
        return false;
      }
    }
  }
  return true;
}

namespace {

bool ValidatePoseWithCovariance(const PoseWithCovariance& T_MB, std::string* error) {
  auto fail = [error](const std::string& message) {
    if (error) *error = message;
    return false;
  };
  const Eigen::Vector3d& t = T_MB.pose.translation();
  const Eigen::Quaterniond& q = T_MB.pose.rotation();
  if (!t.allFinite()) return fail("pose: the position is not finite");
  if (!q.coeffs().allFinite()) return fail("pose: the orientation is not finite");
  if (std::abs(q.norm() - 1.0) > 1e-6) {
    char why[96];
    std::snprintf(why, sizeof(why), "pose: the orientation is not a unit quaternion (norm %.9g)",
                  q.norm());
    return fail(why);
  }
  const Covariance6d& c = T_MB.covariance;
  if (!c.allFinite()) return fail("covariance: not finite");
  const double scale = c.cwiseAbs().maxCoeff();
  if ((c - c.transpose()).cwiseAbs().maxCoeff() > 1e-9 * scale) {
    return fail("covariance: not symmetric");
  }
  const double smallest = linalg::EigenvaluesSymmetric(Covariance6d(0.5 * (c + c.transpose()))).minCoeff();
  if (!(smallest > 0) || !linalg::IsPositiveDefinite(c)) {
    char why[128];
    std::snprintf(why, sizeof(why),
                  "covariance: not positive definite (smallest eigenvalue %.3g); every direction "
                  "needs a variance > 0",
                  smallest);
    return fail(why);
  }
  return true;
}

}  // namespace

bool Localizer::Initialize(Stamp stamp, const PoseWithCovariance& T_MB, std::string* error) {
  std::string why;
  if (!ValidatePoseWithCovariance(T_MB, &why)) {
    if (error) *error = "cannot initialize from the pose: " + why;
    return false;
  }
  Impl& m = *impl_;
  PoseWithCovariance prior = T_MB;
  prior.covariance = 0.5 * (T_MB.covariance + T_MB.covariance.transpose());
  const bool reinit = m.graph.initialized();
  m.graph.Initialize(stamp, prior);
  m.odometry.DropBefore(stamp);
  m.last_accepted = stamp;
  m.MarkInitialized(stamp, "given pose");
  m.last_data = stamp;  // the restart-on-gap clock starts here
  m.gnss_disagreements = 0;
  m.last_init_failure.clear();
  if (reinit) ++m.summary.reinitializations;
  char text[160];
  std::snprintf(text, sizeof(text), "%s -> tracking: %s from a given pose (x=%.2f y=%.2f yaw=%.3f)",
                ToString(m.state), reinit ? "re-initialized" : "initialized",
                T_MB.pose.translation().x(), T_MB.pose.translation().y(), T_MB.pose.yaw());
  spdlog::info("localizer {:.3f}: {}", stamp.ToSeconds(), text);
  m.pending.event += (m.pending.event.empty() ? "" : "; ") + std::string(text);
  m.state = EstimatorState::kTracking;
  return true;
}

void Localizer::Reset() {
  impl_->graph.Reset();
  impl_->odometry.Reset();
  impl_->collator.Reset();
  impl_->state = EstimatorState::kInitializing;
  impl_->last_init_failure.clear();
  impl_->ResetMotion();
}

EstimatorState Localizer::state() const { return impl_->state; }

bool Localizer::CurrentPose(PoseWithCovariance* T_MB) const {
  if (!impl_->graph.initialized()) return false;
  *T_MB = impl_->graph.Newest();
  return true;
}

LocalizerSummary Localizer::summary() const {
  LocalizerSummary s = impl_->summary;
  s.collator = impl_->collator.stats();
  return s;
}

std::vector<std::string> Localizer::plugin_names() const {
  std::vector<std::string> names;
  for (const auto& s : impl_->slots) names.push_back(s.name);
  return names;
}

bool Localizer::Consumes(MeasurementType type) const {
  if (type == MeasurementType::kGnss || type == MeasurementType::kWheelOdometry) return true;
  for (const auto& s : impl_->slots) {
    if (std::find(s.consumes.begin(), s.consumes.end(), type) != s.consumes.end()) return true;
  }
  return false;
}

}  // namespace mozard::server
