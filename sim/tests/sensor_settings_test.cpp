// The simulator's sensor knobs (issue 13, part 2): the curb detection density along the curb,
// clutter near curbs, and the sensor file that sets them (read back, and refused when broken).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "mozard/core/session.h"
#include "mozard/sim/simulator.h"

namespace mozard::sim {
namespace {

std::string TempDir(const std::string& name) {
  const std::string dir = (std::filesystem::temp_directory_path() /
                           ("mozard_sim_" + name + "_" + std::to_string(::getpid()))).string();
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

/// Curb points per frame (mean) of session 1 of a small city with these settings.
double MeanCurbPointsPerFrame(const NoiseOptions& noise, const std::string& dir) {
  CityOptions o;
  o.seed = 4;
  o.km = 0.3;
  o.sessions = 1;
  o.noise = noise;
  const City city = GenerateCity(o);
  SessionSummary summary;
  std::string error;
  EXPECT_TRUE(WriteSession(city, 1, dir, &summary, &error)) << error;
  session::SessionReader reader;
  EXPECT_TRUE(reader.Open(dir, &error)) << error;
  const auto frames = static_cast<double>(reader.curb_stamps().size());
  return frames > 0 ? static_cast<double>(summary.curb_points) / frames : 0.0;
}

TEST(SensorSettings, CurbDensityAlongTheCurbScalesThePointsPerFrame) {
  const std::string dir = TempDir("density");
  NoiseOptions sparse, dense;
  sparse.curb_points_per_m = 0.5;
  sparse.curb_false_positives = 0;
  sparse.curb_like_car_probability = 0;
  dense = sparse;
  dense.curb_points_per_m = 4.0;
  const double a = MeanCurbPointsPerFrame(sparse, dir + "/a");
  const double b = MeanCurbPointsPerFrame(dense, dir + "/b");
  std::filesystem::remove_all(dir);
  // 8x the density, 8x the points (the same curbs are visible in both).
  EXPECT_GT(a, 5.0);
  EXPECT_NEAR(b / a, 8.0, 1.0) << a << " vs " << b;
}

TEST(SensorSettings, ClutterNearCurbsAddsPointsBesideThem) {
  const std::string dir = TempDir("clutter");
  NoiseOptions clean;
  clean.curb_false_positives = 0;
  NoiseOptions cluttered = clean;
  cluttered.curb_clutter_near_curb = 30;
  const double a = MeanCurbPointsPerFrame(clean, dir + "/a");
  const double b = MeanCurbPointsPerFrame(cluttered, dir + "/b");
  std::filesystem::remove_all(dir);
  EXPECT_NEAR(b - a, 30.0, 6.0) << a << " vs " << b;
}

TEST(SensorSettings, DefaultSettingsAreUnchangedByTheNewKnobs) {
  // The azimuth-ray model stays the default: same stream of random numbers, same output.
  const std::string dir = TempDir("default");
  NoiseOptions defaults;
  EXPECT_EQ(defaults.curb_points_per_m, 0.0);
  EXPECT_EQ(defaults.curb_clutter_near_curb, 0.0);
  const double a = MeanCurbPointsPerFrame(defaults, dir + "/a");
  const double b = MeanCurbPointsPerFrame(defaults, dir + "/b");
  std::filesystem::remove_all(dir);
  EXPECT_EQ(a, b);
}

TEST(SensorSettings, SensorFileRoundTripsAndBrokenFilesAreRefused) {
  const std::string dir = TempDir("file");
  NoiseOptions o;
  o.curb_points_per_m = 2.5;
  o.gnss_white_sigma = 1.25;
  o.lidar_range_m = 30;
  {
    std::ofstream(dir + "/all.yaml") << NoiseOptionsYaml(o);
  }
  NoiseOptions back;
  std::string error;
  ASSERT_TRUE(LoadNoiseOptions(dir + "/all.yaml", &back, &error)) << error;
  EXPECT_EQ(back.curb_points_per_m, 2.5);
  EXPECT_EQ(back.gnss_white_sigma, 1.25);
  EXPECT_EQ(back.lidar_range_m, 30);
  EXPECT_EQ(back.curb_sigma_m, o.curb_sigma_m);

  auto refused = [&](const std::string& text, const std::string& expect) {
    std::ofstream(dir + "/bad.yaml") << text;
    NoiseOptions untouched;
    untouched.curb_sigma_m = 0.042;
    std::string why;
    EXPECT_FALSE(LoadNoiseOptions(dir + "/bad.yaml", &untouched, &why)) << text;
    EXPECT_NE(why.find(expect), std::string::npos) << why;
    EXPECT_NE(why.find("bad.yaml"), std::string::npos) << why;
    EXPECT_EQ(untouched.curb_sigma_m, 0.042) << "a refused file changes nothing";
  };
  refused("curb_sigma_m: 0.05\ncurb_density: 3\n", "curb_density");              // unknown key
  refused("curb_points_per_m: -1\n", "curb_points_per_m");                         // out of range
  refused("curb_detection_probability: lots\n", "curb_detection_probability");     // not a number
  refused("curb_sigma_m: [0.05\n", "bad.yaml");                                    // YAML syntax
  NoiseOptions none;
  EXPECT_FALSE(LoadNoiseOptions(dir + "/missing.yaml", &none, &error));
  EXPECT_NE(error.find("missing.yaml"), std::string::npos) << error;
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace mozard::sim
