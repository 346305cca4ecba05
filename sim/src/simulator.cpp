// City generation (world + session plans), the rig, exact trajectories, options and reports.
#include "mozard/sim/simulator.h"

#include <algorithm>
#include <atomic>
#include <cassert>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include <fmt/format.h>

#include "drive.h"
#include "mozard/core/config.h"
#include "internal.h"
#include "random.h"

namespace mozard::sim {
namespace {

/// Days since 1970-01-01 of a civil date (H. Hinnant's algorithm).
std::int64_t DaysFromCivil(int y, unsigned m, unsigned d) {
  y -= m <= 2;
  const int era = (y >= 0 ? y : y - 399) / 400;
  const unsigned yoe = static_cast<unsigned>(y - era * 400);
  const unsigned doy = (153 * (m + (m > 2 ? -3 : 9)) + 2) / 5 + d - 1;
  const unsigned doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
  return static_cast<std::int64_t>(era) * 146097 + static_cast<std::int64_t>(doe) - 719468;
}

void CivilFromDays(std::int64_t z, int* y, unsigned* m, unsigned* d) {
  z += 719468;
  const std::int64_t era = (z >= 0 ? z : z - 146096) / 146097;
  const unsigned doe = static_cast<unsigned>(z - era * 146097);
  const unsigned yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
  const unsigned doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
  const unsigned mp = (5 * doy + 2) / 153;
  *d = doy - (153 * mp + 2) / 5 + 1;
  *m = mp < 10 ? mp + 3 : mp - 9;
  *y = static_cast<int>(yoe) + static_cast<int>(era) * 400 + (*m <= 2);
}

int SeasonOfMonth(unsigned m) {
  if (m >= 3 && m <= 5) return 0;
  if (m >= 6 && m <= 8) return 1;
  if (m >= 9 && m <= 11) return 2;
  return 3;
}

CameraModel MakeCamera(const std::string& name, const Eigen::Vector3d& t_BC, double yaw) {
  CameraModel c;
  c.name = name;
  c.type = CameraModel::Type::kEquidistant;
  c.width = 640;
  c.height = 400;
  c.fx = c.fy = 190.0;
  c.cx = 319.5;
  c.cy = 199.5;
  c.distortion = {-0.01, 0.002, 0.0, 0.0};
  // Optical axis z along the body direction `yaw`, x to the right, y down.
  Eigen::Matrix3d R0;
  R0.col(0) = Eigen::Vector3d(0, -1, 0);
  R0.col(1) = Eigen::Vector3d(0, 0, -1);
  R0.col(2) = Eigen::Vector3d(1, 0, 0);
  const Eigen::Matrix3d R = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix() * R0;
  c.T_BC = Pose(Eigen::Quaterniond(R), t_BC);
  return c;
}

}  // namespace

bool NoiseOptions::IsValid(std::string* error) const {
  auto fail = [error](const std::string& m) {
    if (error) *error = m;
    return false;
  };
  if (!(pixel_sigma >= 0 && pixel_sigma < 20)) return fail("pixel_sigma: must be in [0, 20) px");
  if (!(landmark_detection_probability > 0 && landmark_detection_probability <= 1))
    return fail("landmark_detection_probability: must be in (0, 1]");
  if (!(rain_detection_factor > 0 && rain_detection_factor <= 1))
    return fail("rain_detection_factor: must be in (0, 1]");
  if (!(landmark_max_range_m > 1)) return fail("landmark_max_range_m: must be > 1");
  if (!(max_incidence_deg > 0 && max_incidence_deg < 90)) return fail("max_incidence_deg: must be in (0, 90)");
  if (!(observation_bit_flips >= 0 && observation_bit_flips < 128))
    return fail("observation_bit_flips: must be in [0, 128)");
  if (false_detections_city < 0 || false_detections_park < 0 || false_detections_open < 0)
    return fail("false_detections_*: must be >= 0");
  if (!(lidar_range_m > 1)) return fail("lidar_range_m: must be > 1");
  if (!(lidar_azimuth_resolution_deg > 0.01 && lidar_azimuth_resolution_deg < 10))
    return fail("lidar_azimuth_resolution_deg: must be in (0.01, 10)");
  if (!(curb_detection_probability > 0 && curb_detection_probability <= 1))
    return fail("curb_detection_probability: must be in (0, 1]");
  if (!(curb_sigma_m >= 0 && curb_sigma_m < 1)) return fail("curb_sigma_m: must be in [0, 1)");
  if (curb_false_positives < 0) return fail("curb_false_positives: must be >= 0");
  if (!(curb_points_per_m >= 0 && curb_points_per_m <= 100))
    return fail("curb_points_per_m: must be in [0, 100] (0 = per LiDAR azimuth step)");
  if (!(curb_clutter_near_curb >= 0 && curb_clutter_near_curb <= 10000))
    return fail("curb_clutter_near_curb: must be in [0, 10000]");
  if (!(curb_like_car_probability >= 0 && curb_like_car_probability <= 1))
    return fail("curb_like_car_probability: must be in [0, 1]");
  if (odometry_speed_sigma < 0 || odometry_scale_sigma < 0 || odometry_gyro_sigma < 0 ||
      odometry_yaw_bias_sigma < 0 || odometry_yaw_bias_walk < 0)
    return fail("odometry_*: must be >= 0");
  if (!(gnss_rate_hz > 0 && gnss_rate_hz <= 100)) return fail("gnss_rate_hz: must be in (0, 100]");
  if (gnss_bias_sigma < 0 || gnss_white_sigma < 0 || gnss_vertical_sigma < 0)
    return fail("gnss_*_sigma: must be >= 0");
  if (!(gnss_bias_tau_s > 0)) return fail("gnss_bias_tau_s: must be > 0");
  if (!(gnss_outlier_probability >= 0 && gnss_outlier_probability < 1))
    return fail("gnss_outlier_probability: must be in [0, 1)");
  if (!(gnss_reported_sigma_h > 0 && gnss_reported_sigma_v > 0))
    return fail("gnss_reported_sigma_*: must be > 0");
  if (rtk_position_sigma < 0 || rtk_height_sigma < 0 || rtk_yaw_sigma_deg < 0 ||
      rtk_roll_pitch_sigma_deg < 0)
    return fail("rtk_*: must be >= 0");
  if (lidar) {
    std::string why;
    if (!lidar->IsValid(&why)) return fail("lidar." + why);
  }
  return true;
}

namespace internal {
std::vector<std::pair<const char*, double*>> NoiseFields(NoiseOptions* o) {
  return {
          {"pixel_sigma", &o->pixel_sigma},
           {"landmark_detection_probability", &o->landmark_detection_probability},
           {"rain_detection_factor", &o->rain_detection_factor},
           {"landmark_max_range_m", &o->landmark_max_range_m},
           {"max_incidence_deg", &o->max_incidence_deg},
           {"observation_bit_flips", &o->observation_bit_flips},
           {"false_detections_city", &o->false_detections_city},
           {"false_detections_park", &o->false_detections_park},
           {"false_detections_open", &o->false_detections_open},
           {"lidar_range_m", &o->lidar_range_m},
           {"lidar_azimuth_resolution_deg", &o->lidar_azimuth_resolution_deg},
           {"curb_detection_probability", &o->curb_detection_probability},
           {"curb_points_per_m", &o->curb_points_per_m},
           {"curb_sigma_m", &o->curb_sigma_m},
           {"curb_false_positives", &o->curb_false_positives},
           {"curb_clutter_near_curb", &o->curb_clutter_near_curb},
           {"curb_like_car_probability", &o->curb_like_car_probability},
           {"odometry_speed_sigma", &o->odometry_speed_sigma},
           {"odometry_scale_sigma", &o->odometry_scale_sigma},
           {"odometry_gyro_sigma", &o->odometry_gyro_sigma},
           {"odometry_yaw_bias_sigma", &o->odometry_yaw_bias_sigma},
           {"odometry_yaw_bias_walk", &o->odometry_yaw_bias_walk},
           {"gnss_rate_hz", &o->gnss_rate_hz},
           {"gnss_bias_sigma", &o->gnss_bias_sigma},
           {"gnss_bias_tau_s", &o->gnss_bias_tau_s},
           {"gnss_white_sigma", &o->gnss_white_sigma},
           {"gnss_vertical_sigma", &o->gnss_vertical_sigma},
           {"gnss_outlier_probability", &o->gnss_outlier_probability},
           {"gnss_reported_sigma_h", &o->gnss_reported_sigma_h},
           {"gnss_reported_sigma_v", &o->gnss_reported_sigma_v},
           {"rtk_position_sigma", &o->rtk_position_sigma},
           {"rtk_height_sigma", &o->rtk_height_sigma},
           {"rtk_yaw_sigma_deg", &o->rtk_yaw_sigma_deg},
           {"rtk_roll_pitch_sigma_deg", &o->rtk_roll_pitch_sigma_deg}};
}
}  // namespace internal

void ReadOptions(config::Section& section, NoiseOptions* o) {
  for (auto [key, value] : internal::NoiseFields(o)) section.Get(key, value);
  if (section.Has("lidar")) {
    config::Section block = section.Child("lidar");
    LidarOptions lidar = o->lidar.value_or(LidarOptions());
    ReadOptions(block, &lidar);  // validated there, with the keys' lines
    o->lidar = lidar;
  }
  section.Validate([&](std::string* e) {
    NoiseOptions without_lidar = *o;
    without_lidar.lidar.reset();
    return without_lidar.IsValid(e);
  });
}

std::string NoiseOptionsYaml(const NoiseOptions& options) {
  NoiseOptions copy = options;
  std::string out = "# mozard sim sensor settings (docs/simulation.md, \"Sensor settings\")\n";
  for (auto [key, value] : internal::NoiseFields(&copy)) out += fmt::format("{}: {}\n", key, *value);
  if (options.lidar) out += "lidar:\n" + LidarOptionsYaml(*options.lidar, 2);
  return out;
}

bool LoadNoiseOptions(const std::string& path, NoiseOptions* options, std::string* error) {
  config::Section root;
  if (!config::Section::LoadFile(path, &root, error)) return false;
  NoiseOptions read = *options;
  ReadOptions(root, &read);
  if (!root.Finish(error)) return false;
  *options = read;
  return true;
}

bool CityOptions::IsValid(std::string* error) const {
  if (!(km >= 0.3 && km <= 20)) {
    if (error) *error = fmt::format("km: {} is outside [0.3, 20]", km);
    return false;
  }
  if (sessions < 1 || sessions > 20) {
    if (error) *error = fmt::format("sessions: {} is outside [1, 20]", sessions);
    return false;
  }
  if (reversed_sessions < 0 || turnaround_sessions < 0 ||
      reversed_sessions + turnaround_sessions > sessions - 1) {
    if (error) {
      *error = fmt::format(
          "reversed_sessions: {} reversed + {} turnaround sessions must be >= 0 and leave session "
          "1 (the base map) standard: at most {} of {} sessions",
          reversed_sessions, turnaround_sessions, sessions - 1, sessions);
    }
    return false;
  }
  return noise.IsValid(error);
}

const char* ToString(Route route) {
  switch (route) {
    case Route::kStandard: return "standard";
    case Route::kReversed: return "reversed";
    case Route::kTurnaround: return "turnaround";
  }
  return "unknown";
}

const SessionPlan* City::FindSession(int number) const {
  for (const SessionPlan& s : sessions)
    if (s.number == number) return &s;
  return nullptr;
}

SensorRig MakeRig() {
  SensorRig rig;
  rig.cameras.push_back(MakeCamera("front", {3.6, 0.0, 0.7}, 0.0));
  rig.cameras.push_back(MakeCamera("left", {2.0, 0.95, 1.0}, M_PI / 2));
  rig.cameras.push_back(MakeCamera("rear", {-0.9, 0.0, 0.9}, M_PI));
  rig.cameras.push_back(MakeCamera("right", {2.0, -0.95, 1.0}, -M_PI / 2));
  rig.has_lidar = true;
  rig.T_BL = Pose::FromXYZYaw(1.2, 0.0, 1.9, 0.0);
  return rig;
}

City GenerateCity(const CityOptions& options) {
  std::string error;
  assert(options.IsValid(&error));
  (void)error;
  City city;
  city.options = options;
  // The world (its construction changes) depends on the standard sessions only, so adding
  // reversed or turnaround sessions leaves the city of the others as it was; they see every
  // change.
  city.world = internal::BuildWorld(
      options.seed, options.km,
      options.sessions - options.reversed_sessions - options.turnaround_sessions);
  city.rig = MakeRig();
  const World& world = city.world;
  const double length = world.trunk.length();

  // The first five sessions follow a fixed calendar (months apart, changing conditions); further
  // sessions come every 45 days with seeded weather.
  struct Fixed {
    int y;
    unsigned m, d;
    int weather;
  };
  const Fixed fixed[] = {{2026, 4, 14, 0}, {2026, 6, 23, 1}, {2026, 8, 21, 2}, {2026, 10, 29, 1},
                         {2027, 1, 12, 2}};
  for (int number = 1; number <= options.sessions; ++number) {
    internal::Random rng(options.seed, internal::kSessionStream, number);
    SessionPlan plan;
    plan.number = number;
    plan.name = "s" + std::to_string(number);
    std::int64_t days = 0;
    if (number <= 5) {
      const Fixed& f = fixed[number - 1];
      days = DaysFromCivil(f.y, f.m, f.d);
      plan.weather = f.weather;
    } else {
      days = DaysFromCivil(2027, 1, 12) + 45 * (number - 5);
      plan.weather = rng.Index(3);
    }
    int y = 0;
    unsigned m = 0, d = 0;
    CivilFromDays(days, &y, &m, &d);
    plan.date = fmt::format("{:04d}-{:02d}-{:02d}", y, m, d);
    plan.season = SeasonOfMonth(m);
    plan.cruise_speed = rng.Uniform(9.5, 12.0);
    plan.lateral_wander = rng.Uniform(0.05, 0.25);
    plan.wander_wavelength = rng.Uniform(120, 300);
    plan.wander_phase = rng.Uniform(0, 2 * M_PI);
    plan.odometry_scale_error = rng.Normal(options.noise.odometry_scale_sigma);
    plan.odometry_yaw_bias = rng.Normal(options.noise.odometry_yaw_bias_sigma);
    // Two routes in opposite directions overlapping on the middle 30 % of the trunk.
    // Reversed sessions drive both routes the other way; a turnaround session's first route
    // goes to the roundabout (mid-trunk), around it, and back to 20 % of the trunk.
    const Stamp start(days * 86400LL * 1'000'000'000LL + 9LL * 3600 * 1'000'000'000LL);
    if (number > options.sessions - options.reversed_sessions) {
      plan.route = Route::kReversed;
    } else if (number > options.sessions - options.reversed_sessions - options.turnaround_sessions) {
      plan.route = Route::kTurnaround;
    }
    SegmentPlan a{10.0, 0.65 * length, start};
    if (plan.route == Route::kReversed) a = {0.65 * length, 10.0, start};
    if (plan.route == Route::kTurnaround) a = {10.0, 0.2 * length, start, /*turn_around=*/true};
    const double dur_a = internal::SegmentDuration(world, plan, a);
    const std::int64_t ticks_a = static_cast<std::int64_t>(std::floor(dur_a / (kTickNs * 1e-9))) + 1;
    const std::int64_t gap_ticks = static_cast<std::int64_t>(kSegmentGapSeconds / (kTickNs * 1e-9));
    const Stamp start_b = start + Duration((ticks_a + gap_ticks) * kTickNs);
    SegmentPlan b{length - 10.0, 0.35 * length, start_b};
    if (plan.route == Route::kReversed) b = {0.35 * length, length - 10.0, start_b};
    plan.segments = {a, b};

    // Parked cars along the trunk curbs.
    internal::Random park(options.seed, internal::kParkingStream, number);
    const double occupancy = park.Uniform(0.25, 0.5);
    for (int side : {1, -1}) {
      for (double s = 5; s < length - 5; s += 6.5) {
        const ZoneType zt = world.ZoneAt(s);
        double p = 0;
        if (zt == ZoneType::kCity || zt == ZoneType::kCityOneSide) p = occupancy;
        if (zt == ZoneType::kPark) p = 0.1;
        if (!park.Chance(p)) continue;
        if (std::abs(s - world.roundabout.s) < 30) continue;
        if (!internal::TrunkCurbCovers(world, side, s - 3, s + 3, number)) continue;
        Eigen::Vector2d q, t;
        world.trunk.At(s, &q, &t);
        ParkedCar car;
        car.center = q + side * (internal::kTrunkHalfWidth - 0.25 - car.width / 2) *
                             Eigen::Vector2d(-t.y(), t.x());
        car.yaw = std::atan2(t.y(), t.x()) + (side < 0 ? 0.0 : M_PI);
        car.length = park.Uniform(4.0, 4.9);
        car.height = park.Uniform(1.4, 1.7);
        car.ground_z = world.terrain.Height(car.center.x(), car.center.y());
        car.curb_like_edge = park.Chance(options.noise.curb_like_car_probability);
        plan.parked_cars.push_back(car);
      }
    }
    city.sessions.push_back(plan);
  }
  return city;
}

std::vector<session::StampedPose> ExactTrajectory(const City& city, int session) {
  std::vector<session::StampedPose> out;
  const SessionPlan* plan = city.FindSession(session);
  if (!plan) return out;
  for (const SegmentPlan& seg : plan->segments)
    for (const internal::TruthSample& t : internal::SegmentTruth(city.world, *plan, seg))
      out.push_back({t.stamp, t.T_MB});
  return out;
}

std::string SessionSummary::BriefReport() const {
  std::string cond;
  for (const auto& c : conditions) cond += (cond.empty() ? "" : ",") + c;
  return fmt::format(
      "{} {} [{}]: {:.0f} m, {:.0f} s, {} reference poses, {} odometry, {} gnss, {} curb frames "
      "({} points), {} camera frames ({} keypoints, {} true landmark observations)",
      name, date, cond, distance_m, (last - first).ToSeconds(), reference_poses, odometry, gnss,
      lidar_frames, curb_points, camera_frames, keypoints, landmark_observations) +
         (lidar_scans > 0
              ? fmt::format(", {} LiDAR scans ({} points; thread CPU per scan {:.1f} ms, of which "
                            "{:.1f} ms ray casting)",
                            lidar_scans, lidar_points, 1e3 * scan_cpu_seconds / static_cast<double>(lidar_scans),
                            1e3 * cast_cpu_seconds / static_cast<double>(lidar_scans))
              : std::string());
}

std::string SimSummary::FullReport() const {
  std::ostringstream os;
  os << fmt::format(
      "city in {}: trunk {:.0f} m, {} curbs, {} buildings, {} landmarks, {} trees, {} poles, {} "
      "markings, {} construction changes\n",
      directory, trunk_length_m, curbs, buildings, landmarks, trees, poles, markings,
      construction_changes);
  for (const SessionSummary& s : sessions) os << "  " << s.BriefReport() << "\n";
  os << fmt::format("generated in {:.1f} s\n", seconds);
  return os.str();
}

bool WriteCity(const City& city, const std::string& directory, SimSummary* summary,
               std::string* error, int threads, const SessionCallback& on_session) {
  const auto t0 = std::chrono::steady_clock::now();
  std::error_code ec;
  std::filesystem::create_directories(directory, ec);
  if (ec) {
    if (error) *error = fmt::format("{}: cannot create directory: {}", directory, ec.message());
    return false;
  }
  SimSummary local;
  SimSummary& out = summary ? *summary : local;
  out = SimSummary();
  out.directory = directory;
  const World& w = city.world;
  out.trunk_length_m = w.trunk.length();
  out.curbs = static_cast<std::int64_t>(w.curbs.size());
  out.buildings = static_cast<std::int64_t>(w.buildings.size());
  out.landmarks = static_cast<std::int64_t>(w.landmarks.size());
  out.trees = static_cast<std::int64_t>(w.trees.size());
  out.poles = static_cast<std::int64_t>(w.poles.size());
  out.markings = static_cast<std::int64_t>(w.markings.size());
  out.construction_changes = static_cast<std::int64_t>(w.changes.size());
  for (const SessionPlan& plan : city.sessions) {
    const std::filesystem::path p = std::filesystem::path(directory) / plan.name;
    if (std::filesystem::exists(p, ec) && !std::filesystem::is_empty(p, ec)) {
      if (error)
        *error = fmt::format("{}: exists and is not empty; remove it or choose another --out", p.string());
      return false;
    }
  }
  if (!WriteWorldJson(city, (std::filesystem::path(directory) / "world.json").string(), error))
    return false;
  {
    // The sensor settings the sessions were made with (readable by `mozard sim --sensors`).
    const std::string path = (std::filesystem::path(directory) / "sensors.yaml").string();
    std::ofstream file(path);
    file << NoiseOptionsYaml(city.options.noise);
    if (!file.good()) {
      if (error) *error = fmt::format("{}: cannot write", path);
      return false;
    }
  }
  // Sessions are independent (each has its own random streams): write them in parallel.
  const std::size_t n = city.sessions.size();
  std::vector<SessionSummary> summaries(n);
  std::vector<std::string> errors(n);
  std::vector<char> ok(n, 0);
  std::atomic<std::size_t> next{0};
  // Threads beyond one per session cast each session's LiDAR scans in parallel.
  const int session_threads = std::clamp(threads, 1, static_cast<int>(std::max<std::size_t>(1, n)));
  const int scan_threads = std::max(1, threads / session_threads);
  auto worker = [&]() {
    for (std::size_t i = next++; i < n; i = next++) {
      const SessionPlan& plan = city.sessions[i];
      if (on_session) on_session(plan, nullptr);
      ok[i] = WriteSession(city, plan.number, (std::filesystem::path(directory) / plan.name).string(),
                           &summaries[i], &errors[i], scan_threads);
      if (on_session && ok[i]) on_session(plan, &summaries[i]);
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < session_threads; ++t) pool.emplace_back(worker);
  worker();
  for (std::thread& t : pool) t.join();
  for (std::size_t i = 0; i < n; ++i) {
    if (!ok[i]) {
      if (error) *error = errors[i];
      return false;
    }
    out.sessions.push_back(summaries[i]);
  }
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return true;
}

}  // namespace mozard::sim
