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

/// The curbs of a symmetric street (along x, centred on y = 0, lanes at y = +-2) aligned from the
/// prior, as a curb registration would: the heading snaps to the street axis nearest to the
/// prior's, the lateral position to the lane that looks right from that heading — y = 2 when
/// driving +x (the truth), the mirrored y = -2 when the prior is reversed. Nothing along x.
/// Rejects priors more than 10 deg off the axis (the tracker's correction limit).
class MirrorCurbs : public plugin::ModalityPlugin {
 public:
  std::string name() const override { return "mirror_curbs"; }
  std::vector<MeasurementType> consumes() const override { return {MeasurementType::kCurbs}; }
  std::vector<plugin::LayerRequest> map_layers() const override {
    return {{layers::kCurbSplines, 30.0}};
  }
  bool Configure(config::Section& s, std::string*) override { return s.ok(); }
  bool SetRig(const SensorRig&, std::string*) override { return true; }
  plugin::FrameResult Process(const plugin::Measurement& m, const plugin::Prior& prior,
                              const plugin::MapAccess&) override {
    plugin::FrameResult r;
    if (!prior.valid) {
      r.reason = "no prior";
      return r;
    }
    const double yaw = prior.T_MB.pose.yaw();
    const bool reversed = std::cos(yaw) < 0;
    const double axis = reversed ? M_PI : 0.0;
    if (std::abs(WrapAngle(yaw - axis)) > 10.0 * M_PI / 180.0) {
      r.reason = "correction beyond the limit";
      return r;
    }
    plugin::PoseConstraint c;
    c.stamp = m.stamp;
    const Eigen::Vector3d p = prior.T_MB.pose.translation();
    c.T_MB = Pose::FromXYZYaw(p.x(), reversed ? -2.0 : 2.0, 0.0, axis);
    c.information = Matrix6d::Zero();
    c.information(1, 1) = 1.0 / (0.05 * 0.05);
    c.information(5, 5) = 1.0 / (0.01 * 0.01);
    c.information(2, 2) = c.information(3, 3) = c.information(4, 4) = 1e4;
    r.constraints.poses.push_back(c);
    r.accepted = true;
    r.reason = "aligned";
    return r;
  }
};

/// A second curb-like modality whose every solution disagrees with the prior: it rejects each
/// frame the way the curb plugin's innovation gate does (stats prior_disagreement, plugins.md).
class DisagreeingCurbs : public plugin::ModalityPlugin {
 public:
  std::string name() const override { return "disagreeing_curbs"; }
  std::vector<MeasurementType> consumes() const override { return {MeasurementType::kCurbs}; }
  std::vector<plugin::LayerRequest> map_layers() const override {
    return {{layers::kCurbSplines, 30.0}};
  }
  bool Configure(config::Section& s, std::string*) override { return s.ok(); }
  bool SetRig(const SensorRig&, std::string*) override { return true; }
  plugin::FrameResult Process(const plugin::Measurement&, const plugin::Prior& prior,
                              const plugin::MapAccess&) override {
    plugin::FrameResult r;
    r.reason = prior.valid ? "correction (0.00 m, 3.50 m, 0.00 deg) disagrees with the prior"
                           : "no prior";
    if (prior.valid) r.stats["prior_disagreement"] = 1.0;
    return r;
  }
};

/// A modality that localizes without a pose (as the visual plugin's global match does): while
/// the host initializes it answers from the position hint alone, with a full-rank pose at the
/// truth; once there is a prior, the same full pose. Counts the hints it was given.
class GlobalPose : public plugin::ModalityPlugin {
 public:
  static int hints;
  static double hint_error_m;
  std::string name() const override { return "global_pose"; }
  std::vector<MeasurementType> consumes() const override { return {MeasurementType::kCurbs}; }
  std::vector<plugin::LayerRequest> map_layers() const override {
    return {{layers::kCurbSplines, 30.0}};
  }
  bool Configure(config::Section& s, std::string*) override { return s.ok(); }
  bool SetRig(const SensorRig&, std::string*) override { return true; }
  plugin::FrameResult Process(const plugin::Measurement& m, const plugin::Prior& prior,
                              const plugin::MapAccess&) override {
    plugin::FrameResult r;
    if (!prior.valid && !prior.has_position_hint) {
      r.reason = "no prior";
      return r;
    }
    if (!prior.valid) {
      ++hints;
      hint_error_m = std::max(hint_error_m,
                              (prior.position_hint_M - Truth(m.stamp).translation()).head<2>().norm());
    }
    plugin::PoseConstraint c;
    c.stamp = m.stamp;
    c.T_MB = Truth(m.stamp);
    c.information = Matrix6d::Identity() * 1e4;
    r.constraints.poses.push_back(c);
    r.accepted = true;
    r.reason = prior.valid ? "tracked" : "global match";
    return r;
  }
};
int GlobalPose::hints = 0;
double GlobalPose::hint_error_m = 0.0;

}  // namespace
}  // namespace mozard::server

MOZARD_PLUGIN(mozard::server::GlobalPose, global_pose)
static const mozard::plugin::BuiltinRegistration register_global_pose(
    &mozard_plugin_descriptor_global_pose);
MOZARD_PLUGIN(mozard::server::DisagreeingCurbs, disagreeing_curbs)
static const mozard::plugin::BuiltinRegistration register_disagreeing_curbs(
    &mozard_plugin_descriptor_disagreeing_curbs);
MOZARD_PLUGIN(mozard::server::TruthCurbs, truth_curbs)
static const mozard::plugin::BuiltinRegistration register_truth_curbs(&mozard_plugin_descriptor_truth_curbs);
MOZARD_PLUGIN(mozard::server::MirrorCurbs, mirror_curbs)
static const mozard::plugin::BuiltinRegistration register_mirror_curbs(&mozard_plugin_descriptor_mirror_curbs);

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

// The paper's initialization (init_heading: map_vertex): at the first fix, from the vertex.
TEST(Localizer, InitializesFromGnssAndTracksWithCurbs) {
  const Drive d = MakeDrive(0.002);
  std::string error;
  auto localizer = Localizer::Create(
      Config("localizer: {estimator: {init_heading: map_vertex}}\n"
             "plugins:\n  truth_curbs: {lateral_sigma_m: 0.05}\n"),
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

PoseWithCovariance GivenPose(Stamp t, double lateral_error_m);

/// The lateral error of a report's pose against the truth (the mirrored lane is 4 m off; the
/// curbs say nothing along the road, so x keeps the GNSS-grade error of the initialization).
double LateralError(const FrameReport& r) {
  return std::abs(r.T_MB.pose.translation().y() - Truth(r.stamp).translation().y());
}

/// The map's vertices carry the heading `yaw` (the map was driven the other way, or they belong
/// to a crossing street): the default initialization does not use it.
void TurnVertices(Drive* d, double yaw) {
  for (MapVertex& v : d->map.vertices) {
    const Eigen::Vector3d p = v.T_MB.translation();
    v.T_MB = Pose::FromXYZYaw(p.x(), p.y(), p.z(), yaw);
  }
}

TEST(Localizer, InitializesFromMotionNotFromTheMapsHeading) {
  for (double vertex_yaw : {M_PI, M_PI / 2}) {
    Drive d = MakeDrive(0.002);
    TurnVertices(&d, vertex_yaw);
    std::string error;
    auto localizer = Localizer::Create(Config("plugins: {mirror_curbs: {}}\n"), d.map, &error);
    ASSERT_TRUE(localizer) << error;
    const auto reports = RunDrive(*localizer, d);
    ASSERT_FALSE(reports.empty());
    EXPECT_EQ(reports.front().state, EstimatorState::kInitializing);
    EXPECT_NE(reports.front().event.find("cannot initialize: heading from motion: 1 of 4 GNSS fixes"),
              std::string::npos)
        << reports.front().event;
    int localized = 0, wrong = 0;
    Stamp initialized;
    for (const auto& r : reports) {
      if (r.event.find("initializing -> tracking: initialized from the heading of the motion") !=
          std::string::npos) {
        initialized = r.stamp;
        EXPECT_LT(std::abs(WrapAngle(r.T_MB.pose.yaw())), 3 * std::sqrt(r.T_MB.covariance(5, 5)));
      }
      if (!r.has_pose) {
        EXPECT_EQ(r.state, EstimatorState::kInitializing);
        continue;
      }
      localized += r.localized;
      wrong += r.localized && LateralError(r) > 0.5 && r.stamp.ToSeconds() > initialized.ToSeconds() + 2;
      EXPECT_LT(std::abs(WrapAngle(r.T_MB.pose.yaw())), 0.1) << r.stamp.ToSeconds();
    }
    // 4 fixes at 1 Hz over 30 m with 1 m sigma decide the heading to < 3 deg.
    EXPECT_NEAR(initialized.ToSeconds(), 3.0, 1e-6);
    EXPECT_EQ(localized, 170);  // every curb frame after 3 s
    EXPECT_EQ(wrong, 0);
    EXPECT_EQ(localizer->state(), EstimatorState::kTracking);
  }
}

TEST(Localizer, TheMapVertexHeadingIsThePapersOption) {
  Drive d = MakeDrive(0.0, 3.0);
  TurnVertices(&d, M_PI);
  std::string error;
  auto localizer = Localizer::Create(
      Config("localizer: {estimator: {init_heading: map_vertex}}\nplugins: {mirror_curbs: {}}\n"),
      d.map, &error);
  ASSERT_TRUE(localizer) << error;
  const auto reports = RunDrive(*localizer, d);
  ASSERT_FALSE(reports.empty());
  EXPECT_NE(reports.front().event.find("orientation of the nearest map vertex"), std::string::npos);
  EXPECT_NEAR(std::abs(WrapAngle(reports.front().T_MB.pose.yaw())), M_PI, 1e-6);  // the issue
  const char* bad = "localizer: {estimator: {init_heading: vertex}}\n";
  LocalizerConfig c;
  EXPECT_FALSE(ParseLocalizerConfig(bad, "test.yaml", {}, &c, &error));
  EXPECT_NE(error.find("init_heading': must be 'motion' or 'map_vertex'"), std::string::npos) << error;
  EXPECT_NE(error.find("test.yaml:1"), std::string::npos) << error;
}

TEST(Localizer, StaysInitializingWhileStandingStill) {
  Drive d = MakeDrive(0.0, 10.0);
  for (auto& m : d.data) {  // parked: no motion, GNSS noise only
    if (m.type == MeasurementType::kWheelOdometry) m.odometry.linear_velocity_B.setZero();
    if (m.type == MeasurementType::kGnss) {
      Eigen::Vector3d p = GeodeticToEnu(*d.map.geo_reference, m.gnss.latitude_deg,
                                        m.gnss.longitude_deg, m.gnss.altitude_m);
      p.x() -= kSpeed * m.stamp.ToSeconds();
      EnuToGeodetic(*d.map.geo_reference, p, &m.gnss.latitude_deg, &m.gnss.longitude_deg,
                    &m.gnss.altitude_m);
    }
  }
  std::string error;
  auto localizer = Localizer::Create(Config("plugins: {mirror_curbs: {}}\n"), d.map, &error);
  ASSERT_TRUE(localizer) << error;
  const auto reports = RunDrive(*localizer, d);
  bool said_why = false;
  for (const auto& r : reports) {
    EXPECT_FALSE(r.has_pose);
    EXPECT_FALSE(r.localized);
    if (r.event.find("keep driving") != std::string::npos) said_why = true;
  }
  EXPECT_TRUE(said_why);
  EXPECT_EQ(localizer->state(), EstimatorState::kInitializing);
}

TEST(Localizer, AWrongGivenHeadingIsCaughtByTheMotionAndRecovered) {
  for (double error_yaw : {M_PI, M_PI / 2}) {
    const Drive d = MakeDrive(0.002);
    std::string error;
    auto localizer = Localizer::Create(Config("plugins: {mirror_curbs: {}}\n"), d.map, &error);
    ASSERT_TRUE(localizer) << error;
    PoseWithCovariance given = GivenPose(Stamp(), 0.0);
    given.pose = given.pose * Pose::FromXYZYaw(0, 0, 0, error_yaw);
    ASSERT_TRUE(localizer->Initialize(Stamp(), given, &error)) << error;
    const auto reports = RunDrive(*localizer, d);
    Stamp caught;
    bool recovered = false;
    int wrong_after = 0, right_after = 0;
    for (const auto& r : reports) {
      if (!recovered && r.event.find("-> lost: the heading from motion") != std::string::npos) {
        caught = r.stamp;
        EXPECT_NE(r.event.find("lost -> tracking: re-initialized from the heading of the motion"),
                  std::string::npos)
            << r.event;
        recovered = true;
      }
      if (!recovered || !r.has_pose) continue;
      if (r.localized) ++(LateralError(r) > 0.5 && r.stamp > caught + Duration::FromSeconds(2.0) ? wrong_after : right_after);
      EXPECT_LT(std::abs(WrapAngle(r.T_MB.pose.yaw())), 0.1) << r.stamp.ToSeconds();
    }
    ASSERT_TRUE(recovered) << error_yaw;
    EXPECT_LE(caught.ToSeconds(), 3.0 + 1e-6);  // the 4th fix decides the heading
    EXPECT_EQ(wrong_after, 0);
    EXPECT_GT(right_after, 150);
    EXPECT_EQ(localizer->summary().reinitializations, 1);
  }
}

// The modalities check each other through the prior; a rejection for disagreeing with it says
// which modalities (and which initialization) the prior holds.
TEST(Localizer, ARejectionForDisagreeingWithThePriorSaysWhatThePriorHolds) {
  const Drive d = MakeDrive(0.0, 8.0);
  std::string error;
  auto localizer = Localizer::Create(
      Config("plugins:\n  truth_curbs: {lateral_sigma_m: 0.05}\n  disagreeing_curbs: {}\n"), d.map,
      &error);
  ASSERT_TRUE(localizer) << error;
  int attributed = 0;
  bool truth_accepted = false;
  for (const auto& r : RunDrive(*localizer, d)) {
    for (const auto& p : r.plugins) {
      if (p.plugin == "truth_curbs" && p.accepted) truth_accepted = true;
      if (p.plugin != "disagreeing_curbs" || p.reason == "no prior") continue;
      EXPECT_FALSE(p.accepted);
      EXPECT_NE(p.reason.find("the GNSS initialization ("), std::string::npos) << p.reason;
      EXPECT_EQ(p.reason.find("disagreeing_curbs ("), std::string::npos) << p.reason;  // not itself
      if (truth_accepted) {
        // truth_curbs ran first in the same frame: its constraint is 0 s old.
        EXPECT_NE(p.reason.find("the prior holds truth_curbs (0.00 s ago)"), std::string::npos)
            << p.reason;
        ++attributed;
      } else {
        EXPECT_NE(p.reason.find("no other modality's constraint"), std::string::npos) << p.reason;
      }
    }
  }
  EXPECT_GT(attributed, 10);
}

// Issue 20's fallback: a modality that localizes from the position hint (the latest GNSS fix)
// initializes the estimator at once, without waiting for the heading from motion.
TEST(Localizer, AModalityThatLocalizesWithoutAPoseInitializesFromTheGnssHint) {
  const Drive d = MakeDrive(0.0, 6.0);
  for (double max_age : {5.0, 0.0}) {
    GlobalPose::hints = 0;
    GlobalPose::hint_error_m = 0.0;
    std::string error;
    auto localizer = Localizer::Create(
        Config("localizer: {estimator: {init_hint_max_age_s: " + std::to_string(max_age) +
               "}}\nplugins:\n  global_pose: {}\n"),
        d.map, &error);
    ASSERT_TRUE(localizer) << error;
    double first_tracking = -1.0;
    std::string event;
    int localized = 0, curb_frames = 0;
    for (const auto& r : RunDrive(*localizer, d)) {
      if (first_tracking < 0 && r.state == EstimatorState::kTracking) {
        first_tracking = r.stamp.ToSeconds();
        event = r.event;
      }
      if (r.type != MeasurementType::kCurbs || r.stamp.ToSeconds() < 1.0) continue;
      ++curb_frames;
      localized += r.localized;
      if (r.localized) {
        EXPECT_LT((r.T_MB.pose.translation() - Truth(r.stamp).translation()).norm(), 0.05);
      }
    }
    if (max_age > 0) {
      // The first curb frame after the first fix (t = 0.05 s).
      EXPECT_NEAR(first_tracking, 0.05, 1e-9) << event;
      EXPECT_NE(event.find("initialized from global_pose without a pose (global match)"),
                std::string::npos) << event;
      EXPECT_EQ(GlobalPose::hints, 1);  // once initialized, the plugin gets a pose
      // The hint is the fix (1 m noise) grown by the distance driven since (<= 1 s at 10 m/s).
      EXPECT_LT(GlobalPose::hint_error_m, 5.0);
      EXPECT_EQ(localized, curb_frames);
    } else {
      // No hints: the heading from motion decides first, seconds later.
      EXPECT_EQ(GlobalPose::hints, 0);
      EXPECT_GT(first_tracking, 2.0) << event;
    }
  }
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
  // Collecting fixes for the heading, initialized (at 3 s), dead reckoning, tracking again.
  ASSERT_EQ(events.size(), 4u);
  EXPECT_NE(events[0].find("cannot initialize: heading from motion"), std::string::npos);
  EXPECT_NE(events[1].find("initializing -> tracking: initialized from the heading of the motion"),
            std::string::npos);
  EXPECT_NE(events[2].find("tracking -> dead_reckoning: no map constraint accepted for"), std::string::npos);
  EXPECT_NE(events[3].find("dead_reckoning -> tracking: map constraint accepted (truth_curbs)"),
            std::string::npos);
}

// With a yaw-rate bias this bad (3 deg/s) the odometry path is too bent for the heading from
// motion (it stays initializing, MotionHeading says so); the paper's vertex heading is used here.
TEST(Localizer, GetsLostAndReinitializesFromGnssWhileMoving) {
  const Drive d = MakeDrive(0.05);  // a bad yaw-rate bias: drifts quickly without curbs
  TruthCurbs::blind_from = 3.0;
  TruthCurbs::blind_to = 100.0;
  std::string error;
  auto localizer = Localizer::Create(
      Config("localizer:\n  estimator: {lost_sigma_m: 1.5, init_heading: map_vertex}\n"
             "  odometry: {rotation_sigma_per_sqrt_m: 0.01}\nplugins: {truth_curbs: {}}\n"),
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
      // A new odometry path: four fixes (12..15 s) for the heading.
      EXPECT_NEAR(r.stamp.ToSeconds(), 15.0, 1e-6);
    }
    if (r.type == MeasurementType::kCurbs && r.stamp.ToSeconds() > 16.0) {
      EXPECT_EQ(r.state, EstimatorState::kTracking);
      EXPECT_LT(std::abs(r.T_MB.pose.translation().y() - Truth(r.stamp).translation().y()), 0.2);
    }
  }
  // The restart happens on the first measurement after the gap (odometry, which makes no
  // report); its event travels with the next report, the first GNSS fix after it (12 s).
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
  const Drive d = MakeDrive(0.0, 6.0);
  std::string error;
  auto localizer = Localizer::Create(Config("plugins: {truth_curbs: {}}\n"), d.map, &error);
  ASSERT_TRUE(localizer) << error;
  const Stamp t1 = Stamp::FromSeconds(4.0);  // tracking since 3 s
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
