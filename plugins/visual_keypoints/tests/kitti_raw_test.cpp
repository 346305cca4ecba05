#include "mozard/visual/kitti_raw.h"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "mozard/core/session.h"

namespace mozard::visual {
namespace {

namespace fs = std::filesystem;
const std::string kDrive = std::string(MOZARD_SHARED_DIR) + "/data/kitti-raw-2011-09-26-part1";

fs::path TempDir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("mozard_vk_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

TEST(KittiRaw, ParsesTimestampsAndNamesBrokenLines) {
  const fs::path d = TempDir("ts");
  {
    std::ofstream f(d / "timestamps.txt");
    f << "2011-09-26 14:05:35.500923136\n2011-09-26 14:05:35.6\n";
  }
  std::vector<Stamp> stamps;
  std::string error;
  ASSERT_TRUE(ReadKittiTimestamps((d / "timestamps.txt").string(), &stamps, &error)) << error;
  ASSERT_EQ(stamps.size(), 2u);
  EXPECT_EQ(stamps[0].ns, 1317045935500923136LL);  // date -u -d '2011-09-26 14:05:35' +%s = 1317045935
  EXPECT_EQ(stamps[1].ns - stamps[0].ns, 99076864LL);
  {
    std::ofstream f(d / "timestamps.txt");
    f << "2011-09-26 14:05:35.500923136\nyesterday\n";
  }
  EXPECT_FALSE(ReadKittiTimestamps((d / "timestamps.txt").string(), &stamps, &error));
  EXPECT_NE(error.find("timestamps.txt:2:"), std::string::npos) << error;
  fs::remove_all(d);
}

TEST(KittiRaw, MissingOrBrokenInputsAreNamed) {
  const fs::path d = TempDir("broken");
  KittiImportOptions o;
  o.drive_dir = d.string();
  o.out_dir = (d / "out").string();
  KittiImportSummary summary;
  std::string error;
  EXPECT_FALSE(ImportKittiRaw(o, &summary, &error));
  EXPECT_NE(error.find("calib_cam_to_cam.txt"), std::string::npos) << error;
  fs::create_directories(d / "oxts" / "data");
  {
    std::ofstream f(d / "oxts" / "data" / "0000000001.txt");
    f << "49.0 8.3 112.0 0.1 zero\n";
  }
  OxtsPacket p;
  EXPECT_FALSE(ReadOxtsPacket((d / "oxts" / "data" / "0000000001.txt").string(), &p, &error));
  EXPECT_NE(error.find("0000000001.txt"), std::string::npos) << error;
  o.every = 2;
  o.offset = 2;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_EQ(error.rfind("offset:", 0), 0u);
  fs::remove_all(d);
}

TEST(KittiRaw, ImportsTheRealDrive) {
  if (!fs::exists(kDrive + "/oxts/data")) GTEST_SKIP() << "KITTI data absent: " << kDrive;
  SensorRig rig;
  std::string error;
  ASSERT_TRUE(ReadKittiRig(kDrive + "/calib", &rig, &error)) << error;
  ASSERT_EQ(rig.cameras.size(), 2u);
  // Camera 0 looks forward (its z axis is the body's x), camera 1 is 0.54 m to its right.
  const Eigen::Vector3d z_B = rig.cameras[0].T_BC.rotation() * Eigen::Vector3d::UnitZ();
  EXPECT_GT(z_B.x(), 0.99);
  const Eigen::Vector3d baseline = rig.cameras[0].T_BC.translation() - rig.cameras[1].T_BC.translation();
  EXPECT_NEAR(baseline.norm(), 0.537, 0.01);
  EXPECT_GT(baseline.y(), 0.5);  // left camera has larger y (left)

  const fs::path out = TempDir("import") / "session";
  KittiImportOptions o;
  o.drive_dir = kDrive;
  o.out_dir = out.string();
  o.every = 2;
  o.offset = 1;
  KittiImportSummary summary;
  ASSERT_TRUE(ImportKittiRaw(o, &summary, &error)) << error;
  EXPECT_EQ(summary.frames, 60);
  EXPECT_EQ(summary.missing_images, 1);  // frame 23 of image_00
  EXPECT_EQ(summary.images, 119);
  EXPECT_GT(summary.length_m, 60.0);
  session::SessionReader reader;
  ASSERT_TRUE(reader.Open(out.string(), &error)) << error;
  EXPECT_TRUE(reader.info().geo_reference.has_value());
  EXPECT_EQ(reader.info().rig.cameras.size(), 2u);
  EXPECT_EQ(reader.ground_truth().size(), static_cast<size_t>(summary.oxts_packets));
  EXPECT_EQ(reader.odometry().size(), reader.ground_truth().size());
  EXPECT_EQ(reader.gnss().size(), reader.ground_truth().size());
  EXPECT_EQ(reader.image_stamps().at("image_01").size(), 60u);
  // The vehicle drives forward: the odometry's forward speed agrees with the trajectory.
  const auto& gt = reader.ground_truth();
  const double speed = (gt.back().pose.translation() - gt.front().pose.translation()).norm() /
                       (gt.back().stamp - gt.front().stamp).ToSeconds();
  double mean_vf = 0;
  for (const auto& w : reader.odometry()) mean_vf += w.linear_velocity_B.x() / reader.odometry().size();
  EXPECT_NEAR(mean_vf, speed, 0.1 * speed);
  fs::remove_all(out.parent_path());
}

}  // namespace
}  // namespace mozard::visual
