#pragma once
/// \file The proving ground: generate the synthetic city and drive its sessions.
///
/// In-process use (the demo, tests):
///
///   sim::CityOptions options;               // seed, km, sessions; noise levels fixed in docs
///   sim::City city = sim::GenerateCity(options);          // world + session plans, in memory
///   std::vector<session::StampedPose> truth = sim::ExactTrajectory(city, 1);  // exact T_MB
///   sim::SimSummary summary;
///   sim::WriteCity(city, "/tmp/city", &summary, &error);  // world.json + s1/ s2/ ... sessions
///
/// Each session directory is in the session format (core/session.h); its ground_truth.tum is the
/// RTK-quality reference (a few cm of noise). The exact truth is only available from this API.

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "mozard/core/session.h"
#include "mozard/rig.h"
#include "mozard/sim/lidar.h"
#include "mozard/sim/world.h"
#include "mozard/stamp.h"

namespace mozard::config {
class Section;
}

namespace mozard::sim {

inline constexpr const char* kWeathers[] = {"sunny", "cloudy", "rain"};
inline constexpr const char* kSeasons[] = {"spring", "summer", "autumn", "winter"};

/// Sensor noise and error levels. The defaults are THE documented levels of docs/simulation.md;
/// they were fixed before any estimator was tuned. Change them only to study robustness.
struct NoiseOptions {
  // Cameras (keypoints + descriptors).
  double pixel_sigma = 0.7;                 ///< keypoint position noise [px]
  double landmark_detection_probability = 0.85;  ///< per visible landmark and frame
  double rain_detection_factor = 0.85;      ///< multiplies the detection probability in rain
  double landmark_max_range_m = 40;         ///< features further away are not detected
  double max_incidence_deg = 75;            ///< facade seen at a steeper angle: not detected
  double observation_bit_flips = 4;         ///< mean per-observation descriptor bit flips (Poisson)
  double false_detections_city = 15;        ///< mean false keypoints per camera frame (Poisson)
  double false_detections_park = 40;
  double false_detections_open = 8;         ///< fields and bare stretches
  // LiDAR curb detections.
  double lidar_range_m = 20;
  double lidar_azimuth_resolution_deg = 0.4;
  double curb_detection_probability = 0.9;  ///< per azimuth ray (or curb sample) that hits a visible curb
  /// Detection density along the curb [points per metre]: 0 = one candidate per LiDAR azimuth
  /// step (dense near the sensor, sparse far away, as a spinning LiDAR's rings); > 0 = evenly
  /// spaced candidates along every visible curb within range, whatever their distance (a
  /// camera-based detector, another simulator). Each candidate is kept with
  /// curb_detection_probability.
  double curb_points_per_m = 0;
  double curb_sigma_m = 0.03;               ///< isotropic point noise [m]
  double curb_false_positives = 15;         ///< mean random clutter points per frame (Poisson)
  /// Mean false detections per frame close to a curb (0.3-1.5 m beside a visible one, up to
  /// 0.3 m high: gutters, hedges, bins), which are harder to tell from the curb than clutter.
  double curb_clutter_near_curb = 0;
  double curb_like_car_probability = 0.25;  ///< parked car producing a curb-like edge
  // Wheel odometry.
  double odometry_speed_sigma = 0.02;       ///< white noise on forward speed [m/s]
  double odometry_scale_sigma = 0.005;      ///< per-session wheel scale error (1 sigma)
  double odometry_gyro_sigma = 0.002;       ///< white noise on angular rates [rad/s]
  double odometry_yaw_bias_sigma = 0.002;   ///< initial yaw-rate bias (1 sigma) [rad/s]
  double odometry_yaw_bias_walk = 5e-5;     ///< yaw-rate bias random walk [rad/s/sqrt(s)]
  // Consumer GNSS.
  double gnss_rate_hz = 2;
  double gnss_bias_sigma = 1.5;             ///< Gauss-Markov horizontal bias per axis [m]
  double gnss_bias_tau_s = 60;              ///< its correlation time [s]
  double gnss_white_sigma = 0.5;            ///< white horizontal noise per axis [m]
  double gnss_vertical_sigma = 3.0;         ///< white vertical noise [m]
  double gnss_outlier_probability = 0.03;   ///< multipath: fix displaced by 8..30 m
  double gnss_reported_sigma_h = 2.5;       ///< what the receiver claims
  double gnss_reported_sigma_v = 5.0;
  // RTK reference (ground_truth.tum).
  double rtk_position_sigma = 0.02;         ///< per horizontal axis [m]
  double rtk_height_sigma = 0.03;           ///< [m]
  double rtk_yaw_sigma_deg = 0.1;
  double rtk_roll_pitch_sigma_deg = 0.05;
  /// Raw LiDAR scans (`lidar/<stamp>.bin`, ray cast against the world): absent = none (the
  /// default). A sensor file's `lidar:` block, or `mozard sim --lidar`.
  std::optional<LidarOptions> lidar;

  bool IsValid(std::string* error) const;
};

/// Reads a sensor file (`mozard sim --sensors`): any of NoiseOptions' keys, by their field names,
/// and an optional `lidar:` block (LidarOptions keys, see ReadOptions in lidar.h) that turns the
/// scans on; unknown keys are an error that names them. Returns false with "<path>:<line>: ..."
/// messages.
bool LoadNoiseOptions(const std::string& path, NoiseOptions* options, std::string* error);
/// The same from a YAML section (validated; the error names the key).
void ReadOptions(config::Section& section, NoiseOptions* options);
/// All settings as a sensor file (LoadNoiseOptions reads it back to the same values).
std::string NoiseOptionsYaml(const NoiseOptions& options);

/// What `mozard sim` takes.
struct CityOptions {
  std::uint64_t seed = 1;
  double km = 3.0;    ///< trunk (driven road) length [km], 0.3..20
  int sessions = 5;   ///< 1..20
  /// The last `reversed_sessions` sessions drive the routes of the others the other way (each
  /// trunk stretch against the direction session 1 drove it, except the middle both drove);
  /// the `turnaround_sessions` before them drive their first route to the roundabout, once
  /// around it and back on the other lane. Session 1 (the base map) is always a standard one:
  /// reversed_sessions + turnaround_sessions <= sessions - 1.
  int reversed_sessions = 0;
  int turnaround_sessions = 0;
  /// Write the simulated curb detections (curbs/<stamp>.pcd). Off: a session of LiDAR scans only
  /// (`mozard sim --lidar ... --no-curbs`), whose curbs `mozard detect-curbs --session` detects.
  bool curbs = true;
  NoiseOptions noise;

  bool IsValid(std::string* error) const;
};

/// One segment of a session's drive (a route driven in one direction).
struct SegmentPlan {
  double s_from = 0, s_to = 0;  ///< trunk arc length; s_to < s_from drives against the trunk
  Stamp start;                  ///< first stamp of the segment
  /// Drive from s_from to the roundabout, once around its ring and back to s_to (on the same
  /// side of the roundabout as s_from), in the other lane.
  bool turn_around = false;
};

/// How a session drives (CityOptions::reversed_sessions, turnaround_sessions).
enum class Route { kStandard, kReversed, kTurnaround };
const char* ToString(Route route);

/// One session: when, in which conditions, what is parked where.
struct SessionPlan {
  int number = 1;          ///< 1-based; the directory and name are "s<number>"
  std::string name;        ///< "s1"
  std::string date;        ///< ISO 8601
  int weather = 0;         ///< index into kWeathers
  int season = 0;          ///< index into kSeasons
  Route route = Route::kStandard;
  std::vector<SegmentPlan> segments;  ///< two partially overlapping routes, opposite directions
  std::vector<ParkedCar> parked_cars;
  double cruise_speed = 11;     ///< [m/s]
  double lateral_wander = 0.15; ///< amplitude of the driven line's deviation from the lane [m]
  double wander_wavelength = 180;
  double wander_phase = 0;
  double odometry_scale_error = 0;  ///< drawn from NoiseOptions::odometry_scale_sigma
  double odometry_yaw_bias = 0;     ///< initial yaw-rate bias [rad/s]
};

/// The generated city: the world and the plans of its sessions.
struct City {
  CityOptions options;
  World world;
  SensorRig rig;
  std::vector<SessionPlan> sessions;

  const SessionPlan* FindSession(int number) const;
};

/// Deterministic for options.seed. Fast (no sensor data is produced). Asserts options.IsValid().
City GenerateCity(const CityOptions& options);

/// The sensor rig of the simulated vehicle: four equidistant fisheye cameras 640x400 (front, left,
/// rear, right) and a roof LiDAR.
SensorRig MakeRig();

/// Times between reference poses (100 Hz) and the sensor streams.
inline constexpr std::int64_t kTickNs = 10'000'000;  ///< 10 ms: reference and odometry
inline constexpr int kLidarEveryTicks = 10;          ///< LiDAR at 10 Hz, on ticks k % 10 == 0
inline constexpr int kCameraEveryTicks = 10;         ///< cameras at 10 Hz, on ticks k % 10 == 5
inline constexpr int kCameraTickOffset = 5;
inline constexpr double kSegmentGapSeconds = 60;     ///< no data between the two routes

/// The exact (noise-free) trajectory T_MB of a session at 100 Hz, both segments (the time gap
/// between them has no poses). Empty for an unknown session number.
std::vector<session::StampedPose> ExactTrajectory(const City& city, int session);

/// What was written.
struct SessionSummary {
  std::string name;
  std::string directory;
  std::string date;
  std::vector<std::string> conditions;
  Stamp first, last;
  double distance_m = 0;  ///< driven distance (exact truth)
  std::int64_t reference_poses = 0, odometry = 0, gnss = 0, lidar_frames = 0, camera_frames = 0;
  std::int64_t curb_points = 0, keypoints = 0, landmark_observations = 0;
  std::int64_t lidar_scans = 0, lidar_points = 0;  ///< raw scans written (NoiseOptions::lidar)
  double scan_cpu_seconds = 0;  ///< thread CPU time spent on them, writing included (all threads)
  double cast_cpu_seconds = 0;  ///< of which ray casting
  std::string BriefReport() const;
};

struct SimSummary {
  std::string directory;
  double trunk_length_m = 0;
  std::int64_t curbs = 0, buildings = 0, landmarks = 0, trees = 0, poles = 0, markings = 0;
  std::int64_t construction_changes = 0;
  std::vector<SessionSummary> sessions;
  double seconds = 0;
  std::string FullReport() const;
};

/// Writes one session directory (which must be absent or empty). `threads` cast its LiDAR scans
/// (when there are any) in parallel; the output does not depend on it.
bool WriteSession(const City& city, int session, const std::string& directory,
                  SessionSummary* summary, std::string* error, int threads = 1);

/// Writes the world's ground truth (curbs, landmarks with descriptors, buildings, trees, poles,
/// markings, zones, construction changes, per-session parked cars and conditions) as JSON.
bool WriteWorldJson(const City& city, const std::string& path, std::string* error);

/// Told when a session starts (`done` null) and when it is written (`done` its summary), from the
/// thread that writes it (the console progress of `mozard sim`).
using SessionCallback = std::function<void(const SessionPlan& plan, const SessionSummary* done)>;

/// Writes `directory`/world.json and `directory`/s1 ... s<N>, `threads` sessions at a time (the
/// output does not depend on it). Refuses (before writing anything) when a session directory
/// exists and is not empty.
bool WriteCity(const City& city, const std::string& directory, SimSummary* summary,
               std::string* error, int threads = 1, const SessionCallback& on_session = {});

/// The pole-like objects and road markings of a world.json: the ground truth for pole and
/// road-marking plugins and their evaluation. Files written before issue 14 hold fewer of them
/// (no traffic lights, sign posts, bollards, trunks; no edge lines, crossings, arrows) and read as
/// they are. False with "<file>: poles[i]: ..." on a malformed entry.
bool ReadWorldPolesAndMarkings(const std::string& world_json, std::vector<Pole>* poles,
                               std::vector<RoadMarking>* markings, std::string* error);

/// Reads the options a world.json was generated with (seed, km, sessions, noise), so that
/// GenerateCity(options) reproduces the city, its exact trajectories and its World in-process.
bool ReadCityOptions(const std::string& world_json, CityOptions* options, std::string* error);

}  // namespace mozard::sim
