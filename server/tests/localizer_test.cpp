// The Localizer end to end on a synthetic drive: an in-memory map, GNSS for initialization, a
// curb-like test plugin that returns lateral pose constraints from the ground truth, and biased
// wheel odometry. Checks states, transitions, accuracy, config errors and the plugin contract.
#include "mozard/server/localizer.h"

#include <cmath>
#include <limits>
#include <random>

#include <gtest/gtest.h>

#include "memory_map.h"
#include "mozard/core/config.h"
#include "mozard/geodesy.h"
#include "mozard/plugin_registry.h"

namespace mozard::server {
namespace {

using plugin::MeasurementType;

constexpr double kSpeed = 10.0;  // m/s along x of M

Pose Truth(Stamp t) { return Pose::FromXYZYaw(kSpeed * t.ToSeconds(), 2.0, 0.0, 0.0); }

/// A curb-like plugin: a pose constraint at every curb frame, lateral + heading information only
/// (like a straight curb), from the ground truth. Rejects frames in [blind_from, blind_to).
class TruthCurbs : public plugin::ModalityPlugin {
 public:
  static double blind_from, blind_to;
  std::string name() const override { return "truth_curbs"; }
  std::vector<MeasurementType> consumes() const override { return {MeasurementType::kCurbs}; }
  std::vector<plugin::LayerRequest> map_layers() const override {
    return {{layers::kCurbSplines, 30.0}};
  }
  bool Configure(config::Section& s, std::string* error) override {
    s.Get("lateral_sigma_m", &lateral_sigma_);
    if (!(lateral_sigma_ > 0)) {
      if (error) *error = "lateral_sigma_m: must be > 0";
      return false;
    }
    return s.ok();
  }
  bool SetRig(const SensorRig&, std::string*) override { return true; }
  plugin::FrameResult Process(const plugin::Measurement& m, const plugin::Prior& prior,
                              const plugin::MapAccess&) override {
    plugin::FrameResult r;
    const double t = m.stamp.ToSeconds();
    if (!prior.valid) {
      r.reason = "no prior";
      return r;
    }
    if (t >= blind_from && t < blind_to) {
      r.reason = "no curbs in view";
      return r;
    }
    plugin::PoseConstraint c;
    c.stamp = m.stamp;
    c.T_MB = Truth(m.stamp);
    c.T_MB = Pose(c.T_MB.rotation(), c.T_MB.translation() + Eigen::Vector3d(0.3, 0, 0));  // x: unseen
    c.information = Matrix6d::Zero();
    c.information(1, 1) = 1.0 / (lateral_sigma_ * lateral_sigma_);
    c.information(5, 5) = 1.0 / (0.01 * 0.01);
    c.information(2, 2) = c.information(3, 3) = c.information(4, 4) = 1e4;
    r.constraints.poses.push_back(c);
    r.accepted = true;
    r.reason = "aligned";
    r.stats["inliers"] = 42;
    return r;
  }

 private:
  double lateral_sigma_ = 0.05;
};
double TruthCurbs::blind_from = 1e9;
double TruthCurbs::blind_to = 1e9;

}  // namespace
}  // namespace mozard::server

MOZARD_PLUGIN(mozard::server::TruthCurbs, truth_curbs)
static const mozard::plugin::BuiltinRegistration register_truth_curbs(&mozard_plugin_descriptor_truth_curbs);

namespace mozard::server {
namespace {

struct Drive {
  testing::MemoryMap map;
  std::vector<SensorData> data;  // in stamp order
};

/// 20 s along y = 2 at 10 m/s: odometry 100 Hz (yaw-rate bias `bias` rad/s), curbs 10 Hz,
/// GNSS 1 Hz with 1 m noise.
Drive MakeDrive(double bias, double seconds = 20.0) {
  Drive d;
  d.map.geo_reference = GeoReference{48.4, 9.9, 500.0};
  for (int i = -50; i < 400; ++i) {
    MapVertex v;
    v.id = VertexId(i + 50);
    v.stamp = Stamp::FromSeconds(i * 0.1);
    v.T_MB = Pose::FromXYZYaw(i * 1.0, 2.0, 0.0, 0.0);
    d.map.vertices.push_back(v);
  }
  std::mt19937 rng(1);
  std::normal_distribution<double> n(0.0, 1.0);
  const int steps = static_cast<int>(seconds * 100);
  for (int k = 0; k <= steps; ++k) {
    const Stamp t(static_cast<std::int64_t>(k) * 10000000);
    WheelOdometry o;
    o.stamp = t;
    o.linear_velocity_B = Eigen::Vector3d(kSpeed, 0, 0);
    o.angular_velocity_B = Eigen::Vector3d(0, 0, bias);
    d.data.push_back(SensorData::From(o));
    if (k % 10 == 5) {
      CurbObservation c;
      c.stamp = t;
      d.data.push_back(SensorData::From(c));
    }
    if (k % 100 == 0) {
      GnssFix f;
      f.stamp = t;
      const Eigen::Vector3d p = Truth(t).translation() + Eigen::Vector3d(n(rng), n(rng), 0);
      EnuToGeodetic(*d.map.geo_reference, p, &f.latitude_deg, &f.longitude_deg, &f.altitude_m);
      f.horizontal_sigma_m = 1.0;
      d.data.push_back(SensorData::From(f));
    }
  }
  return d;
}

LocalizerConfig Config(const std::string& yaml) {
  LocalizerConfig c;
  std::string error;
  EXPECT_TRUE(ParseLocalizerConfig(yaml, "test.yaml", {}, &c, &error)) << error;
  return c;
}

std::vector<FrameReport> RunDrive(Localizer& localizer, const Drive& d) {
  std::vector<FrameReport> out;
  for (const auto& m : d.data) {
    for (auto& r : localizer.Add(m)) out.push_back(std::move(r));
  }
  for (auto& r : localizer.Flush()) out.push_back(std::move(r));
  return out;
}

TEST(Localizer, InitializesFromGnssAndTracksWithCurbs) {
  const Drive d = MakeDrive(0.002);
  std::string error;
  auto localizer = Localizer::Create(Config("plugins:\n  truth_curbs: {lateral_sigma_m: 0.05}\n"),
                                     d.map, &error);
  ASSERT_TRUE(localizer) << error;
  const auto reports = RunDrive(*localizer, d);
  ASSERT_FALSE(reports.empty());
  EXPECT_EQ(reports.front().type, MeasurementType::kGnss);
  EXPECT_EQ(reports.front().state, EstimatorState::kTracking);
  EXPECT_NE(reports.front().event.find("initializing -> tracking"), std::string::npos);
  int localized = 0;
  double worst_lateral = 0, worst_yaw = 0;
  for (const auto& r : reports) {
    ASSERT_TRUE(r.has_pose);
    if (r.type != MeasurementType::kCurbs) continue;
    localized += r.localized;
    EXPECT_EQ(r.plugins.size(), 1u);
    const Pose T = Truth(r.stamp);
    if (r.stamp.ToSeconds() > 2.0) {
      worst_lateral = std::max(worst_lateral, std::abs(r.T_MB.pose.translation().y() - T.translation().y()));
      worst_yaw = std::max(worst_yaw, std::abs(WrapAngle(r.T_MB.pose.yaw())));
      EXPECT_EQ(r.state, EstimatorState::kTracking);
    }
  }
  EXPECT_EQ(localized, 200);
  EXPECT_LT(worst_lateral, 0.05);
  EXPECT_LT(worst_yaw, 0.01);
  const auto s = localizer->summary();
  EXPECT_EQ(s.localized_frames, 200);
  EXPECT_EQ(s.accepted_by_plugin.at("truth_curbs"), 200);
  // Lateral sigma small, longitudinal not (the curb says nothing along the road).
  const auto& last = reports.back().T_MB.covariance;
  EXPECT_LT(std::sqrt(last(1, 1)), 0.05);
  EXPECT_GT(std::sqrt(last(0, 0)), std::sqrt(last(1, 1)));
}

TEST(Localizer, DeadReckonsWithoutMapConstraintsAndRecovers) {
  const Drive d = MakeDrive(0.002);
  TruthCurbs::blind_from = 5.0;
  TruthCurbs::blind_to = 9.0;
  std::string error;
  auto localizer = Localizer::Create(Config("plugins: {truth_curbs: {}}\n"), d.map, &error);
  ASSERT_TRUE(localizer) << error;
  const auto reports = RunDrive(*localizer, d);
  TruthCurbs::blind_from = TruthCurbs::blind_to = 1e9;
  std::vector<std::string> events;
  double sigma_at_5 = 0, sigma_at_9 = 0;
  for (const auto& r : reports) {
    if (!r.event.empty()) events.push_back(r.event);
    if (r.type != MeasurementType::kCurbs) continue;
    const double t = r.stamp.ToSeconds();
    if (std::abs(t - 5.05) < 1e-6) sigma_at_5 = std::sqrt(r.T_MB.covariance(1, 1));
    if (std::abs(t - 8.95) < 1e-6) sigma_at_9 = std::sqrt(r.T_MB.covariance(1, 1));
    if (t > 6.1 && t < 9.0) {
      EXPECT_EQ(r.state, EstimatorState::kDeadReckoning) << t;
    }
    if (t > 9.0) {
      EXPECT_EQ(r.state, EstimatorState::kTracking) << t;
    }
  }
  EXPECT_GT(sigma_at_9, 2.0 * sigma_at_5);  // covariance grows while dead reckoning
  ASSERT_EQ(events.size(), 3u);
  EXPECT_NE(events[1].find("tracking -> dead_reckoning: no map constraint accepted for"), std::string::npos);
  EXPECT_NE(events[2].find("dead_reckoning -> tracking: map constraint accepted (truth_curbs)"),
            std::string::npos);
}

TEST(Localizer, GetsLostAndReinitializesFromGnssWhileMoving) {
  const Drive d = MakeDrive(0.05);  // a bad yaw-rate bias: drifts quickly without curbs
  TruthCurbs::blind_from = 3.0;
  TruthCurbs::blind_to = 100.0;
  std::string error;
  auto localizer = Localizer::Create(
      Config("localizer:\n  estimator: {lost_sigma_m: 1.5}\n  odometry: {rotation_sigma_per_sqrt_m: "
             "0.01}\nplugins: {truth_curbs: {}}\n"),
      d.map, &error);
  ASSERT_TRUE(localizer) << error;
  const auto reports = RunDrive(*localizer, d);
  TruthCurbs::blind_from = TruthCurbs::blind_to = 1e9;
  bool lost = false, reinitialized = false;
  for (const auto& r : reports) {
    if (r.event.find("-> lost: horizontal sigma") != std::string::npos) lost = true;
    if (lost && r.event.find("lost -> tracking: re-initialized") != std::string::npos) {
      reinitialized = true;
      EXPECT_EQ(r.type, MeasurementType::kGnss);
      EXPECT_LT((r.T_MB.pose.translation() - Truth(r.stamp).translation()).head(2).norm(), 4.0);
    }
  }
  EXPECT_TRUE(lost);
  EXPECT_TRUE(reinitialized);
  EXPECT_GE(localizer->summary().reinitializations, 1);
}

TEST(Localizer, RestartsAfterAGapInTheData) {
  Drive d = MakeDrive(0.0);
  // The recorder is off between 8 s and 12 s: nothing arrives; the vehicle kept moving.
  std::vector<SensorData> kept;
  for (const auto& m : d.data) {
    const double t = m.stamp.ToSeconds();
    if (t <= 8.0 || t >= 12.0) kept.push_back(m);
  }
  d.data = kept;
  std::string error;
  auto localizer = Localizer::Create(Config("plugins: {truth_curbs: {}}\n"), d.map, &error);
  ASSERT_TRUE(localizer) << error;
  const auto reports = RunDrive(*localizer, d);
  bool restarted = false, reinitialized = false;
  for (const auto& r : reports) {
    if (r.event.find("no measurement for 4.0 s: restarting") != std::string::npos) restarted = true;
    if (restarted && r.event.find("initializing -> tracking: initialized") != std::string::npos) {
      reinitialized = true;
      EXPECT_GE(r.stamp.ToSeconds(), 12.0);
    }
    if (r.type == MeasurementType::kCurbs && r.stamp.ToSeconds() > 13.0) {
      EXPECT_EQ(r.state, EstimatorState::kTracking);
      EXPECT_LT(std::abs(r.T_MB.pose.translation().y() - Truth(r.stamp).translation().y()), 0.2);
    }
  }
  // The restart happens on the first measurement after the gap (odometry, which makes no
  // report); its event travels with the next report, the re-initialization from GNSS at 12 s.
  EXPECT_TRUE(restarted);
  EXPECT_TRUE(reinitialized);
  EXPECT_EQ(localizer->state(), EstimatorState::kTracking);
}

TEST(Localizer, GnssWatchdogDeclaresADivergedEstimateLost) {
  Drive d = MakeDrive(0.0);
  // From 10 s on, every GNSS fix is 40 m north of the estimate: as if curbs had locked on to a
  // parallel street. Four fixes in a row must make the estimator lost and re-initialize.
  for (auto& m : d.data) {
    if (m.type != MeasurementType::kGnss || m.stamp.ToSeconds() < 10.0) continue;
    Eigen::Vector3d p = GeodeticToEnu(*d.map.geo_reference, m.gnss.latitude_deg, m.gnss.longitude_deg,
                                      m.gnss.altitude_m);
    p.y() += 40.0;
    EnuToGeodetic(*d.map.geo_reference, p, &m.gnss.latitude_deg, &m.gnss.longitude_deg, &m.gnss.altitude_m);
  }
  std::string error;
  auto localizer = Localizer::Create(Config("plugins: {truth_curbs: {}}\n"), d.map, &error);
  ASSERT_TRUE(localizer) << error;
  const auto reports = RunDrive(*localizer, d);
  bool lost = false;
  for (const auto& r : reports) {
    if (!lost && r.event.find("-> lost: 4 GNSS fixes in a row disagree with the estimate") != std::string::npos) {
      lost = true;
      EXPECT_NEAR(r.stamp.ToSeconds(), 13.0, 1e-6);
    }
  }
  EXPECT_TRUE(lost);
  // The shifted fixes lie off the map (no vertex within 30 m): no re-initialization from them.
  EXPECT_EQ(localizer->summary().reinitializations, 0);
}

TEST(Localizer, StaysInitializingWithoutGeoReferenceAndSaysWhy) {
  Drive d = MakeDrive(0.0, 3.0);
  d.map.geo_reference.reset();
  std::string error;
  auto localizer = Localizer::Create(Config("plugins: {truth_curbs: {}}\n"), d.map, &error);
  ASSERT_TRUE(localizer) << error;
  const auto reports = RunDrive(*localizer, d);
  ASSERT_FALSE(reports.empty());
  EXPECT_NE(reports.front().event.find("no geo-reference"), std::string::npos);
  for (const auto& r : reports) {
    EXPECT_FALSE(r.has_pose);
    EXPECT_EQ(r.state, EstimatorState::kInitializing);
    EXPECT_FALSE(r.localized);
  }
}

PoseWithCovariance GivenPose(Stamp t, double lateral_error_m) {
  PoseWithCovariance p;
  p.pose = Truth(t) * Pose::FromXYZYaw(0.0, lateral_error_m, 0.0, 0.0);
  Vector6d s;
  s << 0.5, 0.5, 0.2, 0.01, 0.01, 0.02;
  p.covariance = s.cwiseAbs2().asDiagonal();
  p.covariance(0, 1) = p.covariance(1, 0) = 0.1 * 0.25;  // correlated, still SPD
  return p;
}

TEST(Localizer, InitializesFromAGivenPoseWithoutGnssOrGeoReference) {
  Drive d = MakeDrive(0.002, 6.0);
  d.map.geo_reference.reset();  // GNSS cannot be used at all
  std::string error;
  auto localizer = Localizer::Create(Config("plugins: {truth_curbs: {}}\n"), d.map, &error);
  ASSERT_TRUE(localizer) << error;
  const Stamp t0 = Stamp::FromSeconds(1.0);
  std::vector<FrameReport> reports;
  bool initialized = false;
  for (const auto& m : d.data) {
    if (!initialized && m.stamp >= t0) {
      for (auto& r : localizer->Flush()) reports.push_back(std::move(r));
      ASSERT_TRUE(localizer->Initialize(t0, GivenPose(t0, 0.3), &error)) << error;
      initialized = true;
      EXPECT_EQ(localizer->state(), EstimatorState::kTracking);
      PoseWithCovariance now;
      ASSERT_TRUE(localizer->CurrentPose(&now));
      EXPECT_TRUE(now.pose.isApprox(GivenPose(t0, 0.3).pose, 1e-9));
      EXPECT_TRUE(now.covariance.isApprox(GivenPose(t0, 0.3).covariance, 1e-9));
    }
    for (auto& r : localizer->Add(m)) reports.push_back(std::move(r));
  }
  for (auto& r : localizer->Flush()) reports.push_back(std::move(r));
  bool event_seen = false;
  int tracked = 0;
  for (const auto& r : reports) {
    if (r.stamp < t0) {
      EXPECT_FALSE(r.has_pose);
      continue;
    }
    if (r.event.find("initializing -> tracking: initialized from a given pose") !=
        std::string::npos) {
      event_seen = true;
    }
    ASSERT_TRUE(r.has_pose);
    if (r.type != MeasurementType::kCurbs || r.stamp.ToSeconds() < 3.0) continue;
    ++tracked;
    EXPECT_EQ(r.state, EstimatorState::kTracking);
    EXPECT_LT(std::abs(r.T_MB.pose.translation().y() - Truth(r.stamp).translation().y()), 0.05);
  }
  EXPECT_TRUE(event_seen);
  EXPECT_GT(tracked, 25);
  EXPECT_EQ(localizer->summary().reinitializations, 0);
}

TEST(Localizer, ReinitializesFromAGivenPoseWhileTracking) {
  const Drive d = MakeDrive(0.0, 4.0);
  std::string error;
  auto localizer = Localizer::Create(Config("plugins: {truth_curbs: {}}\n"), d.map, &error);
  ASSERT_TRUE(localizer) << error;
  const Stamp t1 = Stamp::FromSeconds(2.0);
  std::vector<FrameReport> reports;
  for (const auto& m : d.data) {
    if (m.stamp == t1 && m.type == MeasurementType::kWheelOdometry) {
      for (auto& r : localizer->Flush()) reports.push_back(std::move(r));
      ASSERT_EQ(localizer->state(), EstimatorState::kTracking);
      ASSERT_TRUE(localizer->Initialize(t1, GivenPose(t1, 0.0), &error)) << error;
    }
    for (auto& r : localizer->Add(m)) reports.push_back(std::move(r));
  }
  for (auto& r : localizer->Flush()) reports.push_back(std::move(r));
  bool event_seen = false;
  for (const auto& r : reports) {
    if (r.event.find("tracking -> tracking: re-initialized from a given pose") != std::string::npos) {
      event_seen = true;
      EXPECT_GT(r.stamp, t1);
    }
  }
  EXPECT_TRUE(event_seen);
  EXPECT_EQ(localizer->summary().reinitializations, 1);
  EXPECT_EQ(localizer->state(), EstimatorState::kTracking);
}

TEST(Localizer, InitializeRefusesBadPosesAndSaysWhy) {
  const Drive d = MakeDrive(0.0, 1.0);
  std::string error;
  auto localizer = Localizer::Create(Config("plugins: {truth_curbs: {}}\n"), d.map, &error);
  ASSERT_TRUE(localizer) << error;
  const Stamp t(0);
  auto expect_refused = [&](PoseWithCovariance p, const std::string& what) {
    std::string why;
    EXPECT_FALSE(localizer->Initialize(t, p, &why)) << what;
    EXPECT_NE(why.find(what), std::string::npos) << why;
    EXPECT_EQ(localizer->state(), EstimatorState::kInitializing);
    PoseWithCovariance ignored;
    EXPECT_FALSE(localizer->CurrentPose(&ignored));
  };
  PoseWithCovariance p = GivenPose(t, 0.0);
  p.pose = Pose(p.pose.rotation(), Eigen::Vector3d(std::nan(""), 0, 0));
  expect_refused(p, "pose: the position is not finite");
  p = GivenPose(t, 0.0);
  p.pose = Pose(Eigen::Quaterniond(0, 0, 0, 0), p.pose.translation());  // cannot be normalized
  expect_refused(p, "pose: the orientation is not a unit quaternion (norm 0)");
  p = GivenPose(t, 0.0);
  p.covariance(3, 3) = std::numeric_limits<double>::infinity();
  expect_refused(p, "covariance: not finite");
  p = GivenPose(t, 0.0);
  p.covariance(0, 2) = 0.01;
  expect_refused(p, "covariance: not symmetric");
  p = GivenPose(t, 0.0);
  p.covariance(5, 5) = 0.0;  // yaw unknown: semidefinite
  expect_refused(p, "covariance: not positive definite");
  p = GivenPose(t, 0.0);
  p.covariance(0, 1) = p.covariance(1, 0) = 1.0;  // |correlation| > 1: indefinite
  expect_refused(p, "covariance: not positive definite (smallest eigenvalue -");
  EXPECT_TRUE(localizer->Initialize(t, GivenPose(t, 0.0), &error)) << error;
}

TEST(Localizer, ReportsLateMeasurements) {
  Drive d = MakeDrive(0.0, 3.0);
  std::string error;
  auto localizer = Localizer::Create(Config("localizer: {collator: {max_delay_s: 0.05}}\n"
                                            "plugins: {truth_curbs: {}}\n"),
                                     d.map, &error);
  ASSERT_TRUE(localizer) << error;
  CurbObservation late;
  late.stamp = Stamp::FromSeconds(0.5);
  RunDrive(*localizer, d);
  localizer->Add(SensorData::From(late));
  EXPECT_EQ(localizer->summary().collator.late, 1);
}

TEST(LocalizerConfig, UnknownKeysNameFileAndLine) {
  LocalizerConfig c;
  std::string error;
  EXPECT_FALSE(ParseLocalizerConfig("localizer:\n  graph:\n    window_sise: 3\n", "a.yaml", {}, &c, &error));
  EXPECT_NE(error.find("a.yaml:3"), std::string::npos) << error;
  EXPECT_NE(error.find("window_sise"), std::string::npos) << error;
  EXPECT_FALSE(ParseLocalizerConfig("localizer:\n  graph:\n    window_size: 1\n", "a.yaml", {}, &c, &error));
  EXPECT_NE(error.find("a.yaml:3"), std::string::npos) << error;
  EXPECT_NE(error.find("window_size': must be >= 2"), std::string::npos) << error;
  EXPECT_FALSE(ParseLocalizerConfig("localiser: {}\n", "a.yaml", {}, &c, &error));
  EXPECT_NE(error.find("localiser"), std::string::npos) << error;
}

TEST(LocalizerConfig, UnknownPluginsAndPluginKeysAreRefusedWithTheLine) {
  testing::MemoryMap map;
  std::string error;
  LocalizerConfig c = Config("plugins:\n  truth_curbs: {}\n  no_such_modality: {}\n");
  EXPECT_FALSE(Localizer::Create(c, map, &error));
  EXPECT_NE(error.find("test.yaml:3"), std::string::npos) << error;
  EXPECT_NE(error.find("unknown plugin 'no_such_modality'"), std::string::npos) << error;
  EXPECT_NE(error.find("truth_curbs"), std::string::npos) << error;  // the known ones are listed

  c = Config("plugins:\n  truth_curbs:\n    lateral_sigma: 0.1\n");
  EXPECT_FALSE(Localizer::Create(c, map, &error));
  EXPECT_NE(error.find("test.yaml:3"), std::string::npos) << error;
  EXPECT_NE(error.find("lateral_sigma"), std::string::npos) << error;

  c = Config("plugins:\n  truth_curbs:\n    lateral_sigma_m: -1\n");
  EXPECT_FALSE(Localizer::Create(c, map, &error));
  EXPECT_NE(error.find("lateral_sigma_m: must be > 0"), std::string::npos) << error;
}

TEST(LocalizerConfig, CommandLinePluginsSelectAndOrder) {
  LocalizerConfig c;
  std::string error;
  ASSERT_TRUE(ParseLocalizerConfig("plugins:\n  a: {}\n  b: {x: 1}\n", "p.yaml", {"b", "gnss_position"}, &c,
                                   &error))
      << error;
  ASSERT_EQ(c.plugins.size(), 2u);
  EXPECT_EQ(c.plugins[0].name, "b");
  EXPECT_EQ(c.plugins[1].name, "gnss_position");
  EXPECT_EQ(c.plugins[1].where, "--plugins gnss_position");
  EXPECT_FALSE(ParseLocalizerConfig("{}", "p.yaml", {"a", "a"}, &c, &error));
  EXPECT_NE(error.find("listed twice"), std::string::npos);
}

TEST(LocalizerConfig, TheShippedConfigParses) {
  LocalizerConfig c;
  std::string error;
  ASSERT_TRUE(LoadLocalizerConfig(std::string(MOZARD_SOURCE_DIR) + "/config/localizer.yaml", {}, &c,
                                  &error))
      << error;
  EXPECT_EQ(c.graph.window_size, 20);
}

}  // namespace
}  // namespace mozard::server
