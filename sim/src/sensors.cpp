// Sensor simulation of one session and writing it in the session format: RTK reference, wheel
// odometry, consumer GNSS, LiDAR curb detections and fisheye keypoints with descriptors.
#include <algorithm>
#include <atomic>
#include <bitset>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <memory>
#include <numeric>
#include <thread>

#include <fmt/format.h>

#include "drive.h"
#include "geometry.h"
#include "internal.h"
#include "lidar_scene.h"
#include "mozard/core/session.h"
#include "mozard/geodesy.h"
#include "mozard/sim/simulator.h"
#include "random.h"

namespace mozard::sim {
namespace {

using internal::Random;

constexpr double kDeg = M_PI / 180.0;

/// Occluders of one session, indexed for ray casting.
class Occluders {
 public:
  Occluders(const World& world, const std::vector<ParkedCar>& cars, int session)
      : world_(world), cars_(cars) {
    for (const Building& b : world.buildings) {
      if (!b.ExistsIn(session)) continue;  // demolished
      Eigen::Vector2d lo = b.footprint[0], hi = b.footprint[0];
      for (const auto& c : b.footprint) {
        lo = lo.cwiseMin(c);
        hi = hi.cwiseMax(c);
      }
      buildings_.Insert(b.id, lo, hi);
    }
    for (const SiteStructure& st : world.structures) {  // hoardings and site cabins
      if (!st.ExistsIn(session)) continue;
      Eigen::Vector2d lo = st.footprint[0], hi = st.footprint[0];
      for (const auto& c : st.footprint) {
        lo = lo.cwiseMin(c);
        hi = hi.cwiseMax(c);
      }
      structures_.Insert(st.id, lo, hi);
    }
    for (int i = 0; i < static_cast<int>(world.trees.size()); ++i) {
      const Tree& t = world.trees[i];
      const Eigen::Vector2d r(t.canopy_radius, t.canopy_radius);
      trees_.Insert(i, t.position - r, t.position + r);
    }
    car_boxes_.reserve(cars.size());
    for (int i = 0; i < static_cast<int>(cars.size()); ++i) {
      const ParkedCar& c = cars[i];
      car_boxes_.push_back(internal::BoxCorners(c.center, c.yaw, c.length, c.width));
      const Eigen::Vector2d r(3, 3);
      cars_grid_.Insert(i, c.center - r, c.center + r);
    }
  }

  /// True when the straight line from a to b is blocked by a parked car.
  bool BlockedByCar(const Eigen::Vector3d& a, const Eigen::Vector3d& b) const {
    Query(cars_grid_, a, b);
    for (int i : scratch_) {
      double t0 = 0, t1 = 0;
      if (internal::ClipSegment(a.head<2>(), b.head<2>(), car_boxes_[i], &t0, &t1) &&
          t1 - t0 > 1e-9 &&
          internal::HeightOverlap(a.z(), b.z(), t0, t1, cars_[i].ground_z,
                                  cars_[i].ground_z + cars_[i].height))
        return true;
    }
    return false;
  }

  /// True when the line from a to b is blocked by a building, a tree or a parked car.
  bool Blocked(const Eigen::Vector3d& a, const Eigen::Vector3d& b) const {
    Query(buildings_, a, b);
    for (int i : scratch_) {
      const Building& bd = world_.buildings[i];
      double t0 = 0, t1 = 0;
      if (internal::ClipSegment(a.head<2>(), b.head<2>(), bd.footprint, &t0, &t1) && t1 - t0 > 1e-9 &&
          internal::HeightOverlap(a.z(), b.z(), t0, t1, bd.ground_z - 5, bd.ground_z + bd.height))
        return true;
    }
    Query(structures_, a, b);
    for (int i : scratch_) {
      const SiteStructure& st = world_.structures[i];
      double t0 = 0, t1 = 0;
      if (internal::ClipSegment(a.head<2>(), b.head<2>(), st.footprint, &t0, &t1) && t1 - t0 > 1e-9 &&
          internal::HeightOverlap(a.z(), b.z(), t0, t1, st.ground_z - 0.5, st.ground_z + st.height))
        return true;
    }
    Query(trees_, a, b);
    for (int i : scratch_) {
      const Tree& t = world_.trees[i];
      double t0 = 0, t1 = 0;
      if (internal::ClipSegmentCircle(a.head<2>(), b.head<2>(), t.position, t.canopy_radius, &t0, &t1) &&
          internal::HeightOverlap(a.z(), b.z(), t0, t1, t.ground_z + t.canopy_bottom, t.ground_z + t.canopy_top))
        return true;
      if (internal::ClipSegmentCircle(a.head<2>(), b.head<2>(), t.position, t.trunk_radius, &t0, &t1) &&
          internal::HeightOverlap(a.z(), b.z(), t0, t1, t.ground_z - 1, t.ground_z + t.canopy_bottom))
        return true;
    }
    return BlockedByCar(a, b);
  }

  const std::vector<ParkedCar>& cars() const { return cars_; }
  const std::vector<std::array<Eigen::Vector2d, 4>>& car_boxes() const { return car_boxes_; }
  void CarsNear(const Eigen::Vector2d& p, double r, std::vector<int>* out) const {
    cars_grid_.QueryUnique(p - Eigen::Vector2d(r, r), p + Eigen::Vector2d(r, r), out);
  }

 private:
  void Query(const internal::Grid& grid, const Eigen::Vector3d& a, const Eigen::Vector3d& b) const {
    grid.QueryUnique(a.head<2>().cwiseMin(b.head<2>()), a.head<2>().cwiseMax(b.head<2>()), &scratch_);
  }

  const World& world_;
  const std::vector<ParkedCar>& cars_;
  std::vector<std::array<Eigen::Vector2d, 4>> car_boxes_;
  internal::Grid buildings_{20}, structures_{20}, trees_{20}, cars_grid_{20};
  mutable std::vector<int> scratch_;
};

/// Equidistant fisheye projection (OpenCV cv::fisheye). False behind the usable field of view.
bool Project(const CameraModel& cam, const Eigen::Vector3d& p_C, double max_theta, Eigen::Vector2d* uv) {
  const double r = std::hypot(p_C.x(), p_C.y());
  const double theta = std::atan2(r, p_C.z());
  if (theta > max_theta) return false;
  const double t2 = theta * theta;
  const auto& k = cam.distortion;
  const double theta_d = theta * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))));
  const double scale = r > 1e-12 ? theta_d / r : 0.0;
  *uv = {cam.fx * scale * p_C.x() + cam.cx, cam.fy * scale * p_C.y() + cam.cy};
  return uv->x() >= 0 && uv->y() >= 0 && uv->x() <= cam.width - 1 && uv->y() <= cam.height - 1;
}

void FlipBits(std::uint8_t* d, int count, Random* rng) {
  for (int i = 0; i < count; ++i) {
    const int bit = rng->Index(256);
    d[bit / 8] ^= static_cast<std::uint8_t>(1u << (bit % 8));
  }
}

/// Flips `count` distinct bits chosen by `h`.
void FlipDistinct(std::uint8_t* d, int count, std::uint64_t h) {
  Random rng(h);
  std::bitset<256> done;
  while (count > 0) {
    const int bit = rng.Index(256);
    if (done[bit]) continue;
    done[bit] = true;
    d[bit / 8] ^= static_cast<std::uint8_t>(1u << (bit % 8));
    --count;
  }
}

/// Appearance of the landmarks in one session: visibility and the session's descriptor.
struct Appearance {
  std::vector<bool> visible;
  std::vector<std::array<std::uint8_t, 32>> descriptor;
};

// Condition-dependent descriptor change (bits flipped from the landmark's canonical descriptor).
constexpr int kWeatherFlips[3] = {8, 8, 14};  // sunny, cloudy, rain
constexpr int kSeasonFlips = 8;

Appearance SessionAppearance(const City& city, const SessionPlan& plan) {
  const World& w = city.world;
  const std::uint64_t seed = city.options.seed;
  Appearance a;
  a.visible.resize(w.landmarks.size());
  a.descriptor.resize(w.landmarks.size());
  const std::uint64_t state = static_cast<std::uint64_t>(plan.weather * 4 + plan.season);
  for (std::size_t i = 0; i < w.landmarks.size(); ++i) {
    const Landmark& lm = w.landmarks[i];
    double p = 0.95;
    if (lm.kind == LandmarkKind::kIllumination) p = lm.preferred_weather == plan.weather ? 0.85 : 0.35;
    if (lm.kind == LandmarkKind::kSeasonal) {
      const bool preferred = plan.season == lm.preferred_season || plan.season == (lm.preferred_season + 1) % 4;
      p = preferred ? 0.85 : 0.15;
    }
    const double u_state = internal::HashUniform(internal::Hash(seed, internal::kVisibilityStream * 1000 + i, state));
    const double u_session = internal::HashUniform(internal::Hash(seed, internal::kVisibilityStream * 1000 + 7 + i * 31, plan.number));
    a.visible[i] = u_state < p && u_session < 0.95;
    a.descriptor[i] = lm.descriptor;
    FlipDistinct(a.descriptor[i].data(), kWeatherFlips[plan.weather],
                 internal::Hash(seed, internal::kDescriptorStream * 1000 + i, 10 + plan.weather));
    FlipDistinct(a.descriptor[i].data(), kSeasonFlips,
                 internal::Hash(seed, internal::kDescriptorStream * 1000 + i, 20 + plan.season));
  }
  return a;
}

class SessionSimulator {
 public:
  SessionSimulator(const City& city, const SessionPlan& plan, int threads)
      : city_(city), world_(city.world), plan_(plan), noise_(city.options.noise), threads_(threads),
        occluders_(world_, plan.parked_cars, plan.number), appearance_(SessionAppearance(city, plan)),
        camera_rng_(city.options.seed, internal::kCameraStream, plan.number),
        lidar_rng_(city.options.seed, internal::kLidarStream, plan.number),
        odo_rng_(city.options.seed, internal::kOdometryStream, plan.number),
        gnss_rng_(city.options.seed, internal::kGnssStream, plan.number),
        rtk_rng_(city.options.seed, internal::kRtkStream, plan.number) {
    for (int i = 0; i < static_cast<int>(world_.landmarks.size()); ++i)
      landmarks_.Insert(i, world_.landmarks[i].position.head<2>());
    for (const Curb& c : world_.curbs) {
      if (!c.ExistsIn(plan.number)) continue;
      const std::size_t n = c.points.size();
      const std::size_t segs = c.closed ? n : n - 1;
      for (std::size_t k = 0; k < segs; ++k) {
        const Eigen::Vector3d& a = c.points[k];
        const Eigen::Vector3d& b = c.points[(k + 1) % n];
        segments_.push_back({a, b, c.height});
        curb_grid_.Insert(static_cast<int>(segments_.size()) - 1, a.head<2>().cwiseMin(b.head<2>()),
                          a.head<2>().cwiseMax(b.head<2>()));
      }
    }
    if (noise_.lidar)
      scene_ = std::make_unique<internal::LidarScene>(world_, plan.parked_cars, plan.number, *noise_.lidar);
    yaw_bias_ = plan.odometry_yaw_bias;
    gnss_bias_ = Eigen::Vector2d(gnss_rng_.Normal(noise_.gnss_bias_sigma), gnss_rng_.Normal(noise_.gnss_bias_sigma));
  }

  bool Run(const std::string& directory, SessionSummary* summary, std::string* error) {
    session::SessionInfo info;
    info.name = plan_.name;
    info.date = plan_.date;
    info.conditions = {kWeathers[plan_.weather], kSeasons[plan_.season]};
    info.rig = city_.rig;
    info.geo_reference = world_.geo_reference;
    session::SessionWriter writer;
    if (!writer.Create(directory, info, error)) return false;
    summary->name = plan_.name;
    summary->directory = directory;
    summary->date = plan_.date;
    summary->conditions = info.conditions;

    std::vector<session::StampedPose> reference;
    std::vector<WheelOdometry> odometry;
    std::vector<GnssFix> gnss;
    const int gnss_every = std::max(1, static_cast<int>(std::lround(100.0 / noise_.gnss_rate_hz)));
    Stamp previous_end;
    std::vector<session::StampedPose> scans;  // the poses of the LiDAR scans, cast afterwards
    for (std::size_t si = 0; si < plan_.segments.size(); ++si) {
      const std::vector<internal::TruthSample> truth =
          internal::SegmentTruth(world_, plan_, plan_.segments[si]);
      if (si > 0) AdvanceGnssBias((truth.front().stamp - previous_end).ToSeconds());
      previous_end = truth.back().stamp;
      if (si == 0) summary->first = truth.front().stamp;
      summary->last = truth.back().stamp;
      for (std::size_t k = 0; k < truth.size(); ++k) {
        const internal::TruthSample& t = truth[k];
        if (k > 0) summary->distance_m += (t.T_MB.translation() - truth[k - 1].T_MB.translation()).norm();
        reference.push_back({t.stamp, NoisyReference(t.T_MB)});
        odometry.push_back(Odometry(truth, k));
        if (k % gnss_every == 0) {
          if (k > 0) AdvanceGnssBias(gnss_every * kTickNs * 1e-9);
          gnss.push_back(Gnss(t));
        }
        if (k % kLidarEveryTicks == 0 && city_.options.curbs) {
          CurbObservation obs = Curbs(t);
          summary->curb_points += static_cast<std::int64_t>(obs.points_B.size());
          ++summary->lidar_frames;
          if (!writer.WriteCurbs(obs, error)) return false;
        }
        if (scene_ && k % (kLidarEveryTicks * noise_.lidar->EveryLidarTicks()) == 0)
          scans.push_back({t.stamp, t.T_MB});
        if (k % kCameraEveryTicks == kCameraTickOffset) {
          for (const CameraModel& cam : city_.rig.cameras) {
            CameraFrame frame = Keypoints(t, cam, &summary->landmark_observations);
            summary->keypoints += static_cast<std::int64_t>(frame.keypoints.size());
            ++summary->camera_frames;
            if (!writer.WriteKeypoints(frame, error)) return false;
          }
        }
      }
    }
    if (!scans.empty() && !WriteScans(scans, &writer, summary, error)) return false;
    summary->reference_poses = static_cast<std::int64_t>(reference.size());
    summary->odometry = static_cast<std::int64_t>(odometry.size());
    summary->gnss = static_cast<std::int64_t>(gnss.size());
    return writer.WriteGroundTruth(reference, error) && writer.WriteOdometry(odometry, error) &&
           writer.WriteGnss(gnss, error);
  }

 private:
  struct Segment {
    Eigen::Vector3d a, b;
    double height;
  };

  /// Ray casts the scans at `poses` (threads_ frames at a time; each frame has its own random
  /// stream, so the output does not depend on the thread count) and writes lidar/<stamp>.bin.
  bool WriteScans(const std::vector<session::StampedPose>& poses, session::SessionWriter* writer,
                  SessionSummary* summary, std::string* error) const {
    std::error_code ec;
    std::filesystem::create_directories(std::filesystem::path(writer->directory()) / "lidar", ec);
    const int threads = std::clamp(threads_, 1, static_cast<int>(poses.size()));
    std::vector<std::string> errors(static_cast<std::size_t>(threads));
    std::vector<std::int64_t> points(static_cast<std::size_t>(threads), 0), written(points);
    std::vector<double> cpu(static_cast<std::size_t>(threads), 0.0), cast(static_cast<std::size_t>(threads), 0.0);
    auto thread_seconds = []() {
      timespec t{};
      clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
      return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
    };
    std::atomic<std::size_t> next{0};
    std::atomic<bool> failed{false};
    auto worker = [&](std::size_t w) {
      const double t0 = thread_seconds();
      for (std::size_t i = next++; i < poses.size() && !failed; i = next++) {
        const Stamp stamp = poses[i].stamp;
        Random rng(city_.options.seed, internal::kScanStream,
                   internal::Hash(static_cast<std::uint64_t>(plan_.number), static_cast<std::uint64_t>(stamp.ns)));
        LidarScan scan;
        scan.stamp = stamp;
        const double c0 = thread_seconds();
        scan.points_L = scene_->Scan(poses[i].pose * city_.rig.T_BL, &rng);
        cast[w] += thread_seconds() - c0;
        points[w] += static_cast<std::int64_t>(scan.points_L.size());
        if (scan.points_L.empty()) continue;  // nothing in range (readers refuse empty scans)
        written[w] += 1;
        if (!writer->WriteLidar(scan, &errors[w])) failed = true;
      }
      cpu[w] = thread_seconds() - t0;
    };
    std::vector<std::thread> pool;
    for (int w = 1; w < threads; ++w) pool.emplace_back(worker, static_cast<std::size_t>(w));
    worker(0);
    for (std::thread& t : pool) t.join();
    for (std::size_t w = 0; w < errors.size(); ++w) {
      if (!errors[w].empty()) {
        if (error) *error = errors[w];
        return false;
      }
      summary->lidar_points += points[w];
      summary->scan_cpu_seconds += cpu[w];
      summary->cast_cpu_seconds += cast[w];
      summary->lidar_scans += written[w];
    }
    return true;
  }

  Pose NoisyReference(const Pose& T_MB) {
    const Eigen::Vector3d dp(rtk_rng_.Normal(noise_.rtk_position_sigma), rtk_rng_.Normal(noise_.rtk_position_sigma),
                             rtk_rng_.Normal(noise_.rtk_height_sigma));
    const Eigen::Vector3d phi(rtk_rng_.Normal(noise_.rtk_roll_pitch_sigma_deg * kDeg),
                              rtk_rng_.Normal(noise_.rtk_roll_pitch_sigma_deg * kDeg),
                              rtk_rng_.Normal(noise_.rtk_yaw_sigma_deg * kDeg));
    return Pose((T_MB.rotation() * ExpSO3(phi)).normalized(), T_MB.translation() + dp);
  }

  WheelOdometry Odometry(const std::vector<internal::TruthSample>& truth, std::size_t k) {
    const std::size_t a = k > 0 ? k - 1 : k, b = std::min(truth.size() - 1, k + 1);
    const double dt = static_cast<double>(b - a) * kTickNs * 1e-9;
    const Pose& Ta = truth[a].T_MB;
    const Pose& Tb = truth[b].T_MB;
    const Pose& Tk = truth[k].T_MB;
    const Eigen::Vector3d v_B = Tk.rotation().conjugate() * (Tb.translation() - Ta.translation()) / dt;
    const Eigen::Vector3d w_B = LogSO3(Ta.rotation().conjugate() * Tb.rotation()) / dt;
    yaw_bias_ += odo_rng_.Normal(noise_.odometry_yaw_bias_walk * std::sqrt(kTickNs * 1e-9));
    WheelOdometry o;
    o.stamp = truth[k].stamp;
    const bool standing = truth[k].speed < 0.01 && v_B.norm() < 0.01;
    const double speed_noise = odo_rng_.Normal(noise_.odometry_speed_sigma);
    o.linear_velocity_B = {standing ? 0.0 : v_B.x() * (1 + plan_.odometry_scale_error) + speed_noise, 0, 0};
    o.angular_velocity_B = {w_B.x() + odo_rng_.Normal(noise_.odometry_gyro_sigma),
                            w_B.y() + odo_rng_.Normal(noise_.odometry_gyro_sigma),
                            w_B.z() + yaw_bias_ + odo_rng_.Normal(noise_.odometry_gyro_sigma)};
    return o;
  }

  void AdvanceGnssBias(double dt) {
    const double f = std::exp(-dt / noise_.gnss_bias_tau_s);
    const double s = noise_.gnss_bias_sigma * std::sqrt(std::max(0.0, 1 - f * f));
    gnss_bias_ = f * gnss_bias_ + Eigen::Vector2d(gnss_rng_.Normal(s), gnss_rng_.Normal(s));
  }

  GnssFix Gnss(const internal::TruthSample& t) {
    Eigen::Vector3d enu = t.T_MB.translation();
    enu.x() += gnss_bias_.x() + gnss_rng_.Normal(noise_.gnss_white_sigma);
    enu.y() += gnss_bias_.y() + gnss_rng_.Normal(noise_.gnss_white_sigma);
    enu.z() += gnss_rng_.Normal(noise_.gnss_vertical_sigma);
    if (gnss_rng_.Chance(noise_.gnss_outlier_probability)) {
      const double r = gnss_rng_.Uniform(8, 30), a = gnss_rng_.Uniform(0, 2 * M_PI);
      enu.x() += r * std::cos(a);
      enu.y() += r * std::sin(a);
    }
    GnssFix fix;
    fix.stamp = t.stamp;
    EnuToGeodetic(world_.geo_reference, enu, &fix.latitude_deg, &fix.longitude_deg, &fix.altitude_m);
    fix.horizontal_sigma_m = noise_.gnss_reported_sigma_h;
    fix.vertical_sigma_m = noise_.gnss_reported_sigma_v;
    return fix;
  }

  /// Hits of the azimuth rays of a LiDAR at `sensor` (yaw `yaw`) with the segment a-b; calls
  /// `hit(point on the segment's foot, fraction along)` for each ray within range.
  template <typename Hit>
  void RayHits(const Eigen::Vector3d& sensor, double yaw, const Eigen::Vector2d& a,
               const Eigen::Vector2d& b, Hit hit) const {
    const Eigen::Vector2d s = sensor.head<2>();
    const double res = noise_.lidar_azimuth_resolution_deg * kDeg;
    const double aa = WrapAngle(std::atan2(a.y() - s.y(), a.x() - s.x()) - yaw);
    const double span = WrapAngle(std::atan2(b.y() - s.y(), b.x() - s.x()) - yaw - aa);
    const double lo = std::min(aa, aa + span), hi = std::max(aa, aa + span);
    const Eigen::Vector2d e = b - a;
    for (double k = std::ceil(lo / res); k * res < hi; k += 1) {
      const double az = k * res + yaw;
      const Eigen::Vector2d d(std::cos(az), std::sin(az));
      const double den = d.x() * e.y() - d.y() * e.x();
      if (std::abs(den) < 1e-12) continue;
      const Eigen::Vector2d w = a - s;
      const double r = (w.x() * e.y() - w.y() * e.x()) / den;
      const double u = (w.x() * d.y() - w.y() * d.x()) / den;
      if (u < 0 || u >= 1 || r < 1.0 || r > noise_.lidar_range_m) continue;
      hit(u);
    }
  }

  CurbObservation Curbs(const internal::TruthSample& t) {
    CurbObservation obs;
    obs.stamp = t.stamp;
    const Pose T_BM = t.T_MB.inverse();
    const Pose T_ML = t.T_MB * city_.rig.T_BL;
    const Eigen::Vector3d sensor = T_ML.translation();
    const double yaw = T_ML.yaw();
    const double range = noise_.lidar_range_m;
    const Roundabout& rb = world_.roundabout;
    auto emit = [&](const Eigen::Vector3d& p_M) {
      const Eigen::Vector3d noisy = p_M + Eigen::Vector3d(lidar_rng_.Normal(noise_.curb_sigma_m),
                                                          lidar_rng_.Normal(noise_.curb_sigma_m),
                                                          lidar_rng_.Normal(noise_.curb_sigma_m));
      obs.points_B.push_back((T_BM * noisy).cast<float>());
    };
    std::vector<int> near;
    curb_grid_.QueryUnique(sensor.head<2>() - Eigen::Vector2d(range, range),
                           sensor.head<2>() + Eigen::Vector2d(range, range), &near);
    // A candidate at fraction u of a segment: detected, visible, then emitted.
    auto candidate = [&](const Segment& seg, double u) {
      if (!lidar_rng_.Chance(noise_.curb_detection_probability)) return;
      Eigen::Vector3d p = seg.a + u * (seg.b - seg.a);
      p.z() += lidar_rng_.Uniform(0, seg.height);
      if (occluders_.BlockedByCar(sensor, p)) return;
      // The roundabout island (planted, ~1 m high) hides the far side of its own curb.
      double t0 = 0, t1 = 0;
      if (internal::ClipSegmentCircle(sensor.head<2>(), p.head<2>(), rb.center, rb.island_radius - 0.3, &t0, &t1))
        return;
      emit(p);
    };
    std::vector<int> visible_segments;  // within range, for clutter near curbs
    for (int i : near) {
      const Segment& seg = segments_[i];
      if (noise_.curb_points_per_m > 0) {
        // Evenly along the curb, phase drawn per frame and segment (no fixed sample positions).
        const double length = (seg.b - seg.a).head<2>().norm();
        if (length < 1e-9) continue;
        const double step = 1.0 / (noise_.curb_points_per_m * length);
        bool any = false;
        for (double u = lidar_rng_.Uniform(0, step); u < 1; u += step) {
          const Eigen::Vector2d q = seg.a.head<2>() + u * (seg.b - seg.a).head<2>();
          const double r = (q - sensor.head<2>()).norm();
          if (r < 1.0 || r > range) continue;
          any = true;
          candidate(seg, u);
        }
        if (any) visible_segments.push_back(i);
      } else {
        bool any = false;
        RayHits(sensor, yaw, seg.a.head<2>(), seg.b.head<2>(), [&](double u) {
          any = true;
          candidate(seg, u);
        });
        if (any) visible_segments.push_back(i);
      }
    }
    // False detections beside curbs (gutters, hedges, bins).
    if (noise_.curb_clutter_near_curb > 0 && !visible_segments.empty()) {
      const int n = lidar_rng_.Poisson(noise_.curb_clutter_near_curb);
      for (int k = 0; k < n; ++k) {
        const int pick = lidar_rng_.Index(static_cast<int>(visible_segments.size()));
        const Segment& seg = segments_[visible_segments[static_cast<std::size_t>(pick)]];
        const Eigen::Vector2d d = (seg.b - seg.a).head<2>();
        if (d.norm() < 1e-9) continue;
        const Eigen::Vector2d normal = Eigen::Vector2d(-d.y(), d.x()).normalized();
        const double side = lidar_rng_.Chance(0.5) ? 1.0 : -1.0;
        const Eigen::Vector2d q = seg.a.head<2>() + lidar_rng_.Uniform(0, 1) * d +
                                  side * lidar_rng_.Uniform(0.3, 1.5) * normal;
        if ((q - sensor.head<2>()).norm() > range) continue;
        emit({q.x(), q.y(), world_.terrain.Height(q.x(), q.y()) + lidar_rng_.Uniform(0, 0.3)});
      }
    }
    // False positives: parked cars whose sills look like curbs, and random clutter.
    occluders_.CarsNear(sensor.head<2>(), range + 3, &near);
    for (int i : near) {
      const ParkedCar& car = occluders_.cars()[i];
      if (!car.curb_like_edge) continue;
      const auto& box = occluders_.car_boxes()[i];
      // The long side facing the sensor: edges 0-1 and 2-3 are the long sides.
      const bool first = ((box[0] + box[1]) / 2 - sensor.head<2>()).norm() <
                         ((box[2] + box[3]) / 2 - sensor.head<2>()).norm();
      const Eigen::Vector2d a = first ? box[0] : box[2], b = first ? box[1] : box[3];
      auto sill = [&](double u) {
        if (!lidar_rng_.Chance(0.5)) return;
        const Eigen::Vector2d q = a + u * (b - a);
        emit({q.x(), q.y(), car.ground_z + lidar_rng_.Uniform(0.2, 0.45)});
      };
      if (noise_.curb_points_per_m > 0) {
        // The same detector: a sill is sampled as densely as a curb.
        const double length = (b - a).norm();
        if (length < 1e-9) continue;
        const double step = 1.0 / (noise_.curb_points_per_m * length);
        for (double u = lidar_rng_.Uniform(0, step); u < 1; u += step) {
          const double r = (a + u * (b - a) - sensor.head<2>()).norm();
          if (r >= 1.0 && r <= range) sill(u);
        }
      } else {
        RayHits(sensor, yaw, a, b, sill);
      }
    }
    const int clutter = lidar_rng_.Poisson(noise_.curb_false_positives);
    for (int k = 0; k < clutter; ++k) {
      const double az = lidar_rng_.Uniform(0, 2 * M_PI), r = lidar_rng_.Uniform(2, range);
      const Eigen::Vector2d q = sensor.head<2>() + r * Eigen::Vector2d(std::cos(az), std::sin(az));
      emit({q.x(), q.y(), world_.terrain.Height(q.x(), q.y()) + lidar_rng_.Uniform(0, 0.3)});
    }
    return obs;
  }

  CameraFrame Keypoints(const internal::TruthSample& t, const CameraModel& cam,
                        std::int64_t* true_observations) {
    CameraFrame frame;
    frame.stamp = t.stamp;
    frame.camera = cam.name;
    frame.descriptor_bytes = 32;
    const Pose T_MC = t.T_MB * cam.T_BC;
    const Pose T_CM = T_MC.inverse();
    const Eigen::Vector3d center = T_MC.translation();
    const double range = noise_.landmark_max_range_m;
    const double max_theta = 95.0 * kDeg;
    const double cos_incidence = std::cos(noise_.max_incidence_deg * kDeg);
    const double p_detect = noise_.landmark_detection_probability *
                            (plan_.weather == 2 ? noise_.rain_detection_factor : 1.0);
    struct Entry {
      Keypoint kp;
      std::array<std::uint8_t, 32> d;
    };
    std::vector<Entry> entries;
    std::vector<int> near;
    landmarks_.QueryUnique(center.head<2>() - Eigen::Vector2d(range, range),
                           center.head<2>() + Eigen::Vector2d(range, range), &near);
    for (int i : near) {
      if (!appearance_.visible[i]) continue;
      const Landmark& lm = world_.landmarks[i];
      const Eigen::Vector3d v = center - lm.position;
      const double dist = v.norm();
      if (dist > range || dist < 0.5) continue;
      if (lm.normal.dot(v) < cos_incidence * dist) continue;
      Eigen::Vector2d uv;
      if (!Project(cam, T_CM * lm.position, max_theta, &uv)) continue;
      if (!camera_rng_.Chance(p_detect)) continue;
      // A demolished building's landmarks went with it (tested after the draw above, like an
      // occlusion, so the camera stream of sessions without a demolition stays as it was).
      if (lm.building >= 0 && !world_.buildings[lm.building].ExistsIn(plan_.number)) continue;
      if (occluders_.Blocked(center, lm.position)) continue;
      uv += Eigen::Vector2d(camera_rng_.Normal(noise_.pixel_sigma), camera_rng_.Normal(noise_.pixel_sigma));
      if (uv.x() < 0 || uv.y() < 0 || uv.x() > cam.width - 1 || uv.y() > cam.height - 1) continue;
      Entry e;
      e.kp.x = static_cast<float>(uv.x());
      e.kp.y = static_cast<float>(uv.y());
      e.kp.octave = std::clamp(static_cast<int>(std::lround(std::log(20.0 / dist) / std::log(1.2))), 0, 7);
      e.kp.size = static_cast<float>(31.0 * std::pow(1.2, e.kp.octave));
      e.kp.angle = static_cast<float>(std::fmod(lm.angle_deg + camera_rng_.Normal(3.0) + 360.0, 360.0));
      e.kp.response = static_cast<float>(camera_rng_.Uniform(0.2, 1.0) * 1e-3 * std::min(1.0, 10.0 / dist));
      e.d = appearance_.descriptor[i];
      FlipBits(e.d.data(), camera_rng_.Poisson(noise_.observation_bit_flips), &camera_rng_);
      entries.push_back(e);
      ++*true_observations;
    }
    const ZoneType zone = world_.ZoneAt(t.trunk_s);
    const double lambda = zone == ZoneType::kCity || zone == ZoneType::kCityOneSide ? noise_.false_detections_city
                          : zone == ZoneType::kPark                                ? noise_.false_detections_park
                                                                                   : noise_.false_detections_open;
    const int n_false = camera_rng_.Poisson(lambda);
    for (int k = 0; k < n_false; ++k) {
      Entry e;
      e.kp.x = static_cast<float>(camera_rng_.Uniform(0, cam.width - 1));
      e.kp.y = static_cast<float>(camera_rng_.Uniform(0, cam.height - 1));
      e.kp.octave = camera_rng_.Index(8);
      e.kp.size = static_cast<float>(31.0 * std::pow(1.2, e.kp.octave));
      e.kp.angle = static_cast<float>(camera_rng_.Uniform(0, 360));
      e.kp.response = static_cast<float>(camera_rng_.Uniform(0.05, 1.0) * 1e-3);
      for (auto& byte : e.d) byte = static_cast<std::uint8_t>(camera_rng_.Bits() & 0xff);
      entries.push_back(e);
    }
    // A detector lists keypoints by response, not by landmark identity.
    std::sort(entries.begin(), entries.end(),
              [](const Entry& a, const Entry& b) { return a.kp.response > b.kp.response; });
    frame.keypoints.reserve(entries.size());
    frame.descriptors.reserve(entries.size() * 32);
    for (const Entry& e : entries) {
      frame.keypoints.push_back(e.kp);
      frame.descriptors.insert(frame.descriptors.end(), e.d.begin(), e.d.end());
    }
    return frame;
  }

  const City& city_;
  const World& world_;
  const SessionPlan& plan_;
  const NoiseOptions& noise_;
  int threads_ = 1;
  Occluders occluders_;
  Appearance appearance_;
  Random camera_rng_, lidar_rng_, odo_rng_, gnss_rng_, rtk_rng_;
  internal::Grid landmarks_{20}, curb_grid_{10};
  std::vector<Segment> segments_;
  std::unique_ptr<internal::LidarScene> scene_;  // when NoiseOptions::lidar is set
  double yaw_bias_ = 0;
  Eigen::Vector2d gnss_bias_ = Eigen::Vector2d::Zero();
};

}  // namespace

bool WriteSession(const City& city, int session, const std::string& directory,
                  SessionSummary* summary, std::string* error, int threads) {
  const SessionPlan* plan = city.FindSession(session);
  if (!plan) {
    if (error) *error = fmt::format("session {}: no such session (the city has {})", session, city.sessions.size());
    return false;
  }
  SessionSummary local;
  SessionSummary& out = summary ? *summary : local;
  out = SessionSummary();
  return SessionSimulator(city, *plan, threads).Run(directory, &out, error);
}

}  // namespace mozard::sim
