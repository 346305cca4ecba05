// A small city written in the session format and read back: every sensor agrees with the truth.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "mozard/core/session.h"
#include "mozard/sim/simulator.h"

namespace mozard::sim {
namespace {

class SmallCity : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string((std::filesystem::temp_directory_path() /
                            ("mozard_sim_test_" + std::to_string(::getpid()))).string());
    std::filesystem::remove_all(*dir_);
    CityOptions o;
    o.seed = 3;
    o.km = 0.5;
    o.sessions = 2;
    city_ = new City(GenerateCity(o));
    std::string error;
    summary_ = new SimSummary();
    // Each test runs in its own process under ctest: write only what the tests read.
    std::filesystem::create_directories(*dir_);
    summary_->sessions.resize(1);
    ok_ = WriteWorldJson(*city_, *dir_ + "/world.json", &error) &&
          WriteSession(*city_, 1, *dir_ + "/s1", &summary_->sessions[0], &error);
    EXPECT_TRUE(ok_) << error;
  }
  static void TearDownTestSuite() {
    std::filesystem::remove_all(*dir_);
    delete dir_;
    delete city_;
    delete summary_;
  }
  static std::string* dir_;
  static City* city_;
  static SimSummary* summary_;
  static bool ok_;
};
std::string* SmallCity::dir_ = nullptr;
City* SmallCity::city_ = nullptr;
SimSummary* SmallCity::summary_ = nullptr;
bool SmallCity::ok_ = false;

TEST_F(SmallCity, SessionsReadBackWithEveryStream) {
  ASSERT_TRUE(ok_);
  session::SessionReader reader;
  std::string error;
  ASSERT_TRUE(reader.Open(*dir_ + "/s1", &error)) << error;
  EXPECT_EQ(reader.info().name, "s1");
  EXPECT_EQ(reader.info().rig.cameras.size(), 4u);
  ASSERT_TRUE(reader.info().geo_reference.has_value());
  EXPECT_FALSE(reader.odometry().empty());
  EXPECT_FALSE(reader.gnss().empty());
  EXPECT_TRUE(reader.has_ground_truth());
  EXPECT_FALSE(reader.curb_stamps().empty());
  EXPECT_EQ(reader.keypoint_stamps().size(), 4u);
}

TEST_F(SmallCity, ReferenceIsWithinCentimetresOfTheExactTruth) {
  ASSERT_TRUE(ok_);
  session::SessionReader reader;
  std::string error;
  ASSERT_TRUE(reader.Open(*dir_ + "/s1", &error)) << error;
  const auto exact = ExactTrajectory(*city_, 1);
  ASSERT_EQ(exact.size(), reader.ground_truth().size());
  double sum2 = 0;
  for (std::size_t i = 0; i < exact.size(); ++i) {
    EXPECT_LT(std::llabs(exact[i].stamp.ns - reader.ground_truth()[i].stamp.ns), 1000);
    const Eigen::Vector3d d = exact[i].pose.translation() - reader.ground_truth()[i].pose.translation();
    sum2 += d.head<2>().squaredNorm();
  }
  const double rms = std::sqrt(sum2 / exact.size());
  EXPECT_GT(rms, 0.01);  // there is noise
  EXPECT_LT(rms, 0.05);  // of a few cm
}

TEST_F(SmallCity, CurbPointsLieOnWorldCurbs) {
  ASSERT_TRUE(ok_);
  session::SessionReader reader;
  std::string error;
  ASSERT_TRUE(reader.Open(*dir_ + "/s1", &error)) << error;
  const auto exact = ExactTrajectory(*city_, 1);
  std::map<std::int64_t, Pose> truth;
  for (const auto& p : exact) truth[p.stamp.ns] = p.pose;
  std::vector<Eigen::Vector2d> curb_points;
  for (const Curb& c : city_->world.curbs)
    if (c.ExistsIn(1))
      for (const auto& p : c.points) curb_points.push_back(p.head<2>());
  int on = 0, total = 0;
  for (std::size_t f = 0; f < reader.curb_stamps().size(); f += 50) {
    CurbObservation obs;
    ASSERT_TRUE(reader.ReadCurbs(reader.curb_stamps()[f], &obs, &error)) << error;
    const Pose& T = truth.at(obs.stamp.ns);
    for (const auto& pb : obs.points_B) {
      const Eigen::Vector2d pm = (T * pb.cast<double>()).head<2>();
      EXPECT_LT((T.translation().head<2>() - pm).norm(), 22.0);
      double best = 1e9;
      for (const auto& q : curb_points) best = std::min(best, (q - pm).norm());
      on += best < 0.5;  // 0.5 m sampling of the polyline + 3 cm noise
      ++total;
    }
  }
  ASSERT_GT(total, 1000);
  EXPECT_GT(static_cast<double>(on) / total, 0.85);  // the rest: clutter and parked-car sills
}

TEST_F(SmallCity, KeypointsAreProjectionsOfLandmarksWithSimilarDescriptors) {
  ASSERT_TRUE(ok_);
  session::SessionReader reader;
  std::string error;
  ASSERT_TRUE(reader.Open(*dir_ + "/s1", &error)) << error;
  const auto& stamps = reader.keypoint_stamps().at("front");
  std::size_t keypoints = 0;
  for (std::size_t f = 0; f < stamps.size(); f += 40) {
    CameraFrame frame;
    ASSERT_TRUE(reader.ReadKeypoints("front", stamps[f], &frame, &error)) << error;
    EXPECT_EQ(frame.descriptor_bytes, 32);
    EXPECT_EQ(frame.descriptors.size(), frame.keypoints.size() * 32);
    for (const Keypoint& k : frame.keypoints) {
      EXPECT_GE(k.x, 0);
      EXPECT_LE(k.x, 639);
      EXPECT_GE(k.y, 0);
      EXPECT_LE(k.y, 399);
    }
    keypoints += frame.keypoints.size();
  }
  EXPECT_GT(keypoints, 100u);
  EXPECT_GT(summary_->sessions[0].landmark_observations, 1000);
}

/// Equidistant fisheye projection written independently of the simulator (OpenCV's model).
Eigen::Vector2d ProjectFisheye(const CameraModel& c, const Eigen::Vector3d& p) {
  const double r = std::hypot(p.x(), p.y());
  const double th = std::atan2(r, p.z());
  const auto& k = c.distortion;
  const double thd = th * (1 + k[0] * std::pow(th, 2) + k[1] * std::pow(th, 4) + k[2] * std::pow(th, 6) +
                           k[3] * std::pow(th, 8));
  return {c.fx * thd / r * p.x() + c.cx, c.fy * thd / r * p.y() + c.cy};
}

int Hamming(const std::uint8_t* a, const std::uint8_t* b) {
  int d = 0;
  for (int i = 0; i < 32; ++i) d += __builtin_popcount(static_cast<unsigned>(a[i] ^ b[i]));
  return d;
}

TEST_F(SmallCity, KeypointsMatchLandmarksThroughTheRigInSessionYaml) {
  ASSERT_TRUE(ok_);
  session::SessionReader reader;
  std::string error;
  ASSERT_TRUE(reader.Open(*dir_ + "/s1", &error)) << error;
  const auto exact = ExactTrajectory(*city_, 1);
  std::map<std::int64_t, Pose> truth;
  for (const auto& p : exact) truth[p.stamp.ns] = p.pose;
  std::vector<double> pixel_errors;
  int matched = 0, total = 0;
  for (const CameraModel& cam : reader.info().rig.cameras) {
    const auto& stamps = reader.keypoint_stamps().at(cam.name);
    for (std::size_t f = 0; f < stamps.size(); f += 97) {
      CameraFrame frame;
      ASSERT_TRUE(reader.ReadKeypoints(cam.name, stamps[f], &frame, &error)) << error;
      const Pose T_CM = (truth.at(frame.stamp.ns) * cam.T_BC).inverse();
      for (std::size_t k = 0; k < frame.keypoints.size(); ++k) {
        ++total;
        // The landmark with the nearest descriptor (in front of the camera, within 45 m).
        int best = 256;
        const Landmark* best_lm = nullptr;
        for (const Landmark& lm : city_->world.landmarks) {
          const Eigen::Vector3d p = T_CM * lm.position;
          if (p.z() < -30 || p.norm() > 45) continue;
          const int d = Hamming(lm.descriptor.data(), &frame.descriptors[k * 32]);
          if (d < best) {
            best = d;
            best_lm = &lm;
          }
        }
        if (best > 60 || !best_lm) continue;  // a false detection (random descriptor)
        ++matched;
        const Eigen::Vector2d uv = ProjectFisheye(cam, T_CM * best_lm->position);
        pixel_errors.push_back((uv - Eigen::Vector2d(frame.keypoints[k].x, frame.keypoints[k].y)).norm());
      }
    }
  }
  ASSERT_GT(matched, 200);
  EXPECT_GT(total, matched);  // there are false detections
  std::sort(pixel_errors.begin(), pixel_errors.end());
  // 0.7 px per axis: the radial error's median is 0.7 * sqrt(2 ln 2) = 0.82 px.
  EXPECT_NEAR(pixel_errors[pixel_errors.size() / 2], 0.82, 0.15);
  EXPECT_LT(pixel_errors[pixel_errors.size() * 99 / 100], 3.5);
}

/// Planar dead reckoning over the first `distance` metres; returns the position error.
double DeadReckoningError(const std::vector<WheelOdometry>& odo, const std::vector<session::StampedPose>& exact,
                          double scale, double yaw_bias, double distance) {
  double x = exact[0].pose.translation().x(), y = exact[0].pose.translation().y();
  double yaw = exact[0].pose.yaw(), travelled = 0;
  std::size_t i = 1;
  for (; i < odo.size() && travelled < distance; ++i) {
    const double dt = (odo[i].stamp - odo[i - 1].stamp).ToSeconds();
    const double v = odo[i - 1].linear_velocity_B.x() / scale;
    yaw += (odo[i - 1].angular_velocity_B.z() - yaw_bias) * dt;
    x += v * std::cos(yaw) * dt;
    y += v * std::sin(yaw) * dt;
    travelled += std::abs(v) * dt;
  }
  return std::hypot(x - exact[i - 1].pose.translation().x(), y - exact[i - 1].pose.translation().y());
}

TEST_F(SmallCity, OdometryIsTheTruthPlusTheDocumentedErrors) {
  ASSERT_TRUE(ok_);
  session::SessionReader reader;
  std::string error;
  ASSERT_TRUE(reader.Open(*dir_ + "/s1", &error)) << error;
  const auto exact = ExactTrajectory(*city_, 1);
  ASSERT_EQ(reader.odometry().size(), exact.size());
  const SessionPlan& plan = city_->sessions[0];
  // Removing the session's scale error and initial yaw-rate bias leaves white noise and the slow
  // bias walk: centimetres over 100 m. With them, the drift is what the noise levels predict.
  const double corrected = DeadReckoningError(reader.odometry(), exact, 1 + plan.odometry_scale_error,
                                              plan.odometry_yaw_bias, 100);
  const double raw = DeadReckoningError(reader.odometry(), exact, 1, 0, 100);
  EXPECT_LT(corrected, 0.5);
  EXPECT_GT(raw, corrected);
}

TEST_F(SmallCity, WorldJsonHasTheGroundTruth) {
  ASSERT_TRUE(ok_);
  std::ifstream in(*dir_ + "/world.json");
  ASSERT_TRUE(in);
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_EQ(j["format"], "mozard-sim-world");
  EXPECT_EQ(j["curbs"].size(), city_->world.curbs.size());
  EXPECT_EQ(j["landmarks"].size(), city_->world.landmarks.size());
  EXPECT_EQ(j["landmarks"][0]["descriptor"].get<std::string>().size(), 64u);
  EXPECT_EQ(j["sessions"].size(), 2u);
}

TEST_F(SmallCity, WorldJsonReproducesTheCityInProcess) {
  ASSERT_TRUE(ok_);
  CityOptions o;
  std::string error;
  ASSERT_TRUE(ReadCityOptions(*dir_ + "/world.json", &o, &error)) << error;
  EXPECT_EQ(o.seed, city_->options.seed);
  EXPECT_EQ(o.sessions, city_->options.sessions);
  EXPECT_EQ(o.noise.pixel_sigma, city_->options.noise.pixel_sigma);
  const City again = GenerateCity(o);
  ASSERT_EQ(again.world.landmarks.size(), city_->world.landmarks.size());
  const auto a = ExactTrajectory(again, 1), b = ExactTrajectory(*city_, 1);
  ASSERT_EQ(a.size(), b.size());
  EXPECT_TRUE(a.back().pose.isApprox(b.back().pose));
  EXPECT_FALSE(ReadCityOptions(*dir_ + "/s1/session.yaml", &o, &error));
  EXPECT_NE(error.find("session.yaml"), std::string::npos);
}

TEST(Occlusion, ParkedCarsHideCurbs) {
  CityOptions o;
  o.seed = 5;
  o.km = 0.3;
  o.sessions = 1;
  const City with_cars = GenerateCity(o);
  ASSERT_GT(with_cars.sessions[0].parked_cars.size(), 10u);
  City without_cars = with_cars;
  without_cars.sessions[0].parked_cars.clear();
  const std::string dir = (std::filesystem::temp_directory_path() /
                           ("mozard_sim_cars_" + std::to_string(::getpid()))).string();
  std::filesystem::remove_all(dir);
  SessionSummary a, b;
  std::string error;
  ASSERT_TRUE(WriteSession(with_cars, 1, dir + "/a", &a, &error)) << error;
  ASSERT_TRUE(WriteSession(without_cars, 1, dir + "/b", &b, &error)) << error;
  std::filesystem::remove_all(dir);
  // Fewer curb points behind parked cars, even though curb-like car sills add false positives.
  EXPECT_LT(a.curb_points, 0.95 * b.curb_points);
  // Cars also hide low facade landmarks.
  EXPECT_LT(a.landmark_observations, b.landmark_observations);
}

TEST(Directions, ReversedAndTurnaroundSessionsDriveTheOtherWay) {
  CityOptions o;
  o.seed = 3;
  o.km = 1.0;
  o.sessions = 3;
  o.reversed_sessions = 1;
  o.turnaround_sessions = 1;
  std::string error;
  ASSERT_TRUE(o.IsValid(&error)) << error;
  const City city = GenerateCity(o);
  ASSERT_EQ(city.sessions.size(), 3u);
  EXPECT_EQ(city.sessions[0].route, Route::kStandard);
  EXPECT_EQ(city.sessions[1].route, Route::kTurnaround);
  EXPECT_EQ(city.sessions[2].route, Route::kReversed);
  // The world is the one of the standard sessions alone.
  CityOptions standard = o;
  standard.sessions = 1;
  standard.reversed_sessions = standard.turnaround_sessions = 0;
  const City one = GenerateCity(standard);
  EXPECT_EQ(one.world.changes.size(), city.world.changes.size());
  EXPECT_EQ(one.world.curbs.size(), city.world.curbs.size());
  const auto s1 = ExactTrajectory(one, 1);
  const auto s1_again = ExactTrajectory(city, 1);
  ASSERT_EQ(s1.size(), s1_again.size());
  EXPECT_TRUE(s1.back().pose.isApprox(s1_again.back().pose));

  // Where the reversed session passes a point of session 1's route A, it heads the other way
  // and is one lane (2 x 1.75 m) to the side.
  const auto reversed = ExactTrajectory(city, 3);
  ASSERT_FALSE(reversed.empty());
  int compared = 0;
  for (std::size_t i = 0; i < s1.size(); i += 500) {
    const Eigen::Vector3d p = s1[i].pose.translation();
    double best = 1e9;
    const session::StampedPose* q = nullptr;
    for (const auto& r : reversed) {
      const double d = (r.pose.translation() - p).head<2>().norm();
      if (d < best) best = d, q = &r;
    }
    if (best > 6.0 || s1[i].pose.translation().head<2>().norm() < 1e-9) continue;
    const double dyaw = std::abs(WrapAngle(q->pose.yaw() - s1[i].pose.yaw()));
    if (dyaw < M_PI / 2) continue;  // the middle stretch both drove the same way
    EXPECT_GT(dyaw, M_PI - 0.3) << i;
    EXPECT_NEAR(best, 3.5, 0.8) << i;
    ++compared;
  }
  EXPECT_GT(compared, 5);

  // The turnaround: route A goes out and comes back, turning by 180 deg, ending near its start
  // side of the roundabout in the other lane.
  const SessionPlan& turn = city.sessions[1];
  ASSERT_TRUE(turn.segments[0].turn_around);
  std::vector<session::StampedPose> a;
  for (const auto& t : ExactTrajectory(city, 2)) {
    if (t.stamp < turn.segments[1].start) a.push_back(t);
  }
  ASSERT_GT(a.size(), 100u);
  EXPECT_GT(std::abs(WrapAngle(a.back().pose.yaw() - a.front().pose.yaw())), M_PI - 0.5);
  double farthest = 0;
  for (const auto& t : a) {
    farthest = std::max(farthest, (t.pose.translation() - a.front().pose.translation()).norm());
  }
  EXPECT_GT(farthest, (a.back().pose.translation() - a.front().pose.translation()).norm() + 100);

  o.reversed_sessions = 2;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("session 1"), std::string::npos) << error;
}

TEST_F(SmallCity, RefusesToOverwriteASession) {
  ASSERT_TRUE(ok_);
  std::string error;
  SessionSummary s;
  EXPECT_FALSE(WriteSession(*city_, 1, *dir_ + "/s1", &s, &error));
  EXPECT_FALSE(error.empty());
  EXPECT_FALSE(WriteSession(*city_, 9, *dir_ + "/s9", &s, &error));
  SimSummary summary;
  EXPECT_FALSE(WriteCity(*city_, *dir_, &summary, &error));
  EXPECT_NE(error.find("choose another --out"), std::string::npos);
}

}  // namespace
}  // namespace mozard::sim
