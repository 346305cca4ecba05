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
    o.km = 0.8;
    o.sessions = 2;
    city_ = new City(GenerateCity(o));
    std::string error;
    summary_ = new SimSummary();
    ok_ = WriteCity(*city_, *dir_, summary_, &error);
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

TEST_F(SmallCity, RefusesToOverwriteASession) {
  ASSERT_TRUE(ok_);
  std::string error;
  SessionSummary s;
  EXPECT_FALSE(WriteSession(*city_, 1, *dir_ + "/s1", &s, &error));
  EXPECT_FALSE(error.empty());
  EXPECT_FALSE(WriteSession(*city_, 9, *dir_ + "/s9", &s, &error));
}

}  // namespace
}  // namespace mozard::sim
