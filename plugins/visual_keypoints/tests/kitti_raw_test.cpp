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
  // Found by fuzzing (tests/fuzz/corpus/kitti_raw/crash-timestamp-year-overflow): the year 4022
  // overflowed the nanoseconds (undefined behaviour); years outside 1970..2261 and negative
  // times are refused with the line.
  for (const char* line : {"4022-09-26 13:02:26.067700456", "1969-12-31 23:59:59.0",
                           "2011-09-26 -1:05:35.5", "2011-09-26 14:-5:35.5"}) {
    ASSERT_FALSE(ParseKittiTimestamps(std::string("2011-09-26 14:05:35.5\n") + line + "\n",
                                      "timestamps.txt", &stamps, &error))
        << line;
    EXPECT_NE(error.find("timestamps.txt:2: expected 'YYYY-MM-DD"), std::string::npos) << error;
  }
  ASSERT_TRUE(ParseKittiTimestamps("2261-12-31 23:59:59.999999999\n", "t", &stamps, &error)) << error;
  EXPECT_EQ(stamps[0].ns, 9214646399999999999LL);  // date -u -d '2261-12-31 23:59:59' +%s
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

void Write(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream f(path, std::ios::binary);
  f << text;
}

TEST(KittiRaw, VelodyneTextScansAndTheirErrors) {
  const fs::path d = TempDir("velo");
  std::vector<LidarPoint> points;
  std::string error;
  Write(d / "good.txt", "16.927 0.016 0.781 0.37\n-1.5e1 +2 -0.5 1\r\n\n3 4 5 0");
  ASSERT_TRUE(ReadKittiVelodyneText((d / "good.txt").string(), &points, &error)) << error;
  ASSERT_EQ(points.size(), 3u);
  EXPECT_FLOAT_EQ(points[0].x, 16.927f);
  EXPECT_FLOAT_EQ(points[0].intensity, 0.37f);
  EXPECT_FLOAT_EQ(points[1].x, -15.0f);
  EXPECT_FLOAT_EQ(points[1].y, 2.0f);
  EXPECT_FLOAT_EQ(points[2].z, 5.0f);

  const std::vector<std::pair<std::string, std::string>> broken = {
      {"1 2 3 0.5\n1 2 x3 0.5\n", "bad.txt:2: column 3: 'x3' is not a number"},
      {"1 2 3 0.5\n1 2 3\n", "bad.txt:2: 3 columns, expected 4"},
      {"1 2 3 0.5 7\n", "bad.txt:1: more than 4 columns"},
      {"1 2 3 0.5\n1 nan 3 0.5\n", "bad.txt:2: column 2 is not finite"},
      {"1 2 3 0.5\n\n1 2 inf 0.5\n", "bad.txt:3: column 3 is not finite"},
      {"1 2 3 0.5\n1 2 3 1e999\n", "bad.txt:2: column 4: '1e999' is out of the range of a float"},
      {"1 2 3 0.5\n1 2 1e39 0\n", "bad.txt:2: column 3: '1e39' is out of the range of a float"},
      {"", "bad.txt: no points"},
      {"\n  \n", "bad.txt: no points"},
      {"1,2,3,0.5\n", "bad.txt:1: column 1: '1,2,3,0.5' is not a number"},
  };
  for (const auto& [text, expected] : broken) {
    Write(d / "bad.txt", text);
    EXPECT_FALSE(ReadKittiVelodyneText((d / "bad.txt").string(), &points, &error)) << text;
    EXPECT_NE(error.find(expected), std::string::npos) << "input '" << text << "': " << error;
  }
  fs::remove_all(d);
}

TEST(KittiRaw, DeskewMovesEachPointToTheStampAlongTheSweep) {
  // One ring of 360 points at 10 m, azimuth increasing from the back (-pi) to the back (+pi); the
  // vehicle drives forward at 10 m/s; one revolution is 0.1 s, stamped when the laser faces forward.
  std::vector<LidarPoint> ring;
  for (int i = 0; i < 360; ++i) {
    const double a = -M_PI + (i + 0.5) * 2 * M_PI / 360;
    ring.push_back({static_cast<float>(10 * std::cos(a)), static_cast<float>(10 * std::sin(a)), -1.7f, 0.5f});
  }
  const Pose T_BL(Eigen::Quaterniond::Identity(), Eigen::Vector3d(0.8, 0, 0.8));
  std::vector<LidarPoint> p = ring;
  EXPECT_EQ(DeskewKittiScan(&p, T_BL, {10, 0, 0}, {0, 0, 0}, 0.1), 1);
  // The point on the left (azimuth +pi/2, index 269) was measured 0.025 s after the stamp, when the
  // vehicle was 0.25 m further on: at the stamp it lies 0.25 m further ahead. The right one earlier.
  EXPECT_NEAR(p[269].x - ring[269].x, 0.25 * (269.5 - 180) / 90, 1e-4);
  EXPECT_NEAR(p[89].x - ring[89].x, -0.25 * (180 - 89.5) / 90, 1e-4);
  EXPECT_NEAR(p[269].y, ring[269].y, 1e-5);
  EXPECT_NEAR(p[180].x, ring[180].x, 0.02);  // straight ahead: nearly the stamp itself
  // Reversed point order: the sweep runs the other way, so the shifts flip.
  std::vector<LidarPoint> reversed(ring.rbegin(), ring.rend());
  EXPECT_EQ(DeskewKittiScan(&reversed, T_BL, {10, 0, 0}, {0, 0, 0}, 0.1), -1);
  EXPECT_NEAR(reversed[359 - 269].x - ring[269].x, -0.25 * (269.5 - 180) / 90, 1e-4);
  // Turning left at 1 rad/s, standing (L = B): a point ahead stays, the others turn with their time.
  p = ring;
  DeskewKittiScan(&p, Pose(), {0, 0, 0}, {0, 0, 1}, 0.1);
  EXPECT_NEAR(p[180].y, ring[180].y, 0.02);
  // Index 300 (azimuth 120.5 deg) was measured 120.5 / 360 * 0.1 s after the stamp.
  EXPECT_NEAR(std::atan2(p[300].y, p[300].x) - std::atan2(ring[300].y, ring[300].x), 120.5 / 360 * 0.1, 1e-4);
  // No motion: unchanged; too few points or no period: nothing done.
  p = ring;
  DeskewKittiScan(&p, T_BL, {0, 0, 0}, {0, 0, 0}, 0.1);
  EXPECT_NEAR(p[100].x, ring[100].x, 1e-5);
  std::vector<LidarPoint> one{ring[0]};
  EXPECT_EQ(DeskewKittiScan(&one, T_BL, {10, 0, 0}, {0, 0, 0}, 0.1), 0);
  EXPECT_EQ(DeskewKittiScan(&p, T_BL, {10, 0, 0}, {0, 0, 0}, 0), 0);
}

// A tiny drive in the KITTI raw layout: 4 frames, 2 OXTS packets, scans of frames 1 (ASCII) and 2
// (.bin); identity camera/IMU calibration except the Velodyne 0.8 m ahead and 0.8 m above the IMU.
fs::path FakeDrive(const fs::path& root) {
  const fs::path drive = root / "drive";
  const std::string cam_calib =
      "calib_time: 09-Jan-2012 13:57:47\n"
      "S_00: 1.392000e+03 5.120000e+02\nK_00: 900 0 696 0 900 256 0 0 1\nD_00: 0 0 0 0 0\n"
      "R_00: 1 0 0 0 1 0 0 0 1\nT_00: 0 0 0\n"
      "S_01: 1.392000e+03 5.120000e+02\nK_01: 900 0 696 0 900 256 0 0 1\nD_01: 0 0 0 0 0\n"
      "R_01: 1 0 0 0 1 0 0 0 1\nT_01: -0.54 0 0\n";
  Write(drive / "calib" / "calib_cam_to_cam.txt", cam_calib);
  // Camera 0: z forward, x right, y down (from the Velodyne's x forward, y left, z up).
  Write(drive / "calib" / "calib_velo_to_cam.txt", "R: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\n");
  // p_velo = p_imu + T: the Velodyne at (0.8, 0, 0.8) in the IMU frame.
  Write(drive / "calib" / "calib_imu_to_velo.txt", "R: 1 0 0 0 1 0 0 0 1\nT: -0.8 0 -0.8\n");
  Write(drive / "image_00" / "timestamps.txt",
        "2011-09-26 14:05:35.000000000\n2011-09-26 14:05:35.100000000\n2011-09-26 14:05:35.200000000\n"
        "2011-09-26 14:05:35.300000000\n");
  std::string packet;
  for (int i = 0; i < 30; ++i) packet += (i == 0 ? "49.0 " : i == 1 ? "8.4 " : i == 23 ? "0.3 " : "0 ");
  Write(drive / "oxts" / "data" / "0000000000.txt", packet + "\n");
  Write(drive / "oxts" / "data" / "0000000030.txt", packet + "\n");
  Write(drive / "velodyne_points" / "data" / "0000000001.txt", "10 0 -1.7 0.5\n0 5 -1.6 0.25\n");
  std::vector<LidarPoint> bin{{1, 2, 3, 0.5f}, {4, 5, 6, 0.75f}, {7, 8, 9, 1}};
  std::string error;
  EXPECT_TRUE(session::WriteKittiBin((drive / "velodyne_points" / "data" / "0000000002.bin").string(), bin,
                                     &error))
      << error;
  return drive;
}

bool OnlyTheDrive(const fs::path& root) {
  for (const auto& e : fs::directory_iterator(root))
    if (e.path().filename() != "drive") return false;
  return true;
}

TEST(KittiRaw, ImportsScansWithTheFrameStampsAndTheVelodynePose) {
  const fs::path root = TempDir("scans");
  const fs::path drive = FakeDrive(root);
  KittiImportOptions o;
  o.drive_dir = drive.string();
  o.out_dir = (root / "all").string();
  KittiImportSummary summary;
  std::string error;
  ASSERT_TRUE(ImportKittiRaw(o, &summary, &error)) << error;
  EXPECT_EQ(summary.scans, 2);
  EXPECT_EQ(summary.lidar_points, 5);
  session::SessionReader reader;
  ASSERT_TRUE(reader.Open(o.out_dir, &error)) << error;
  ASSERT_TRUE(reader.info().rig.has_lidar);
  EXPECT_LT((reader.info().rig.T_BL.translation() - Eigen::Vector3d(0.8, 0, 0.8)).norm(), 1e-6);
  EXPECT_LT(reader.info().rig.T_BL.rotation().angularDistance(Eigen::Quaterniond::Identity()), 1e-6);
  ASSERT_EQ(reader.lidar_stamps().size(), 2u);
  const std::int64_t t0 = 1317045935000000000LL;
  EXPECT_EQ(reader.lidar_stamps()[0].ns, t0 + 100000000LL);  // frame 1 <- timestamps.txt line 2
  EXPECT_EQ(reader.lidar_stamps()[1].ns, t0 + 200000000LL);
  LidarScan scan;
  ASSERT_TRUE(reader.ReadLidar(reader.lidar_stamps()[0], &scan, &error)) << error;
  ASSERT_EQ(scan.points_L.size(), 2u);
  EXPECT_FLOAT_EQ(scan.points_L[1].y, 5.0f);
  EXPECT_FLOAT_EQ(scan.points_L[1].intensity, 0.25f);
  ASSERT_TRUE(reader.ReadLidar(reader.lidar_stamps()[1], &scan, &error)) << error;
  ASSERT_EQ(scan.points_L.size(), 3u);
  EXPECT_FLOAT_EQ(scan.points_L[2].z, 9.0f);

  // --every 2 --offset 1: frames 1 and 3, so only the scan of frame 1.
  o.out_dir = (root / "odd").string();
  o.every = 2;
  o.offset = 1;
  ASSERT_TRUE(ImportKittiRaw(o, &summary, &error)) << error;
  EXPECT_EQ(summary.scans, 1);
  ASSERT_TRUE(reader.Open(o.out_dir, &error)) << error;
  ASSERT_EQ(reader.lidar_stamps().size(), 1u);
  EXPECT_EQ(reader.lidar_stamps()[0].ns, t0 + 100000000LL);

  // --no-lidar (lidar = false): no lidar/ folder.
  o.out_dir = (root / "none").string();
  o.every = 1;
  o.offset = 0;
  o.lidar = false;
  ASSERT_TRUE(ImportKittiRaw(o, &summary, &error)) << error;
  EXPECT_EQ(summary.scans, 0);
  EXPECT_FALSE(fs::exists(root / "none" / "lidar"));
  fs::remove_all(root);
}

TEST(KittiRaw, ACalibrationRotationThatIsNoRotationIsNamed) {
  const fs::path root = TempDir("broken_rotation");
  const fs::path drive = FakeDrive(root);
  KittiImportOptions o;
  o.drive_dir = drive.string();
  o.out_dir = (root / "session").string();
  KittiImportSummary summary;
  std::string error;
  const std::vector<std::pair<std::string, std::string>> broken = {
      {"R: 1 0 0 0 1 0 0 0 2\nT: 0 0 0\n", "calib_velo_to_cam.txt: 'R'/'T': not a rotation matrix"},
      {"R: 1 0 0 0 1 0 0 0 -1\nT: 0 0 0\n", "calib_velo_to_cam.txt: 'R'/'T': not a rotation matrix"},  // a mirror
      {"R: 0 0 0 0 0 0 0 0 0\nT: 0 0 0\n", "calib_velo_to_cam.txt: 'R'/'T': not a rotation matrix"},
  };
  for (const auto& [text, expected] : broken) {
    Write(drive / "calib" / "calib_velo_to_cam.txt", text);
    EXPECT_FALSE(ImportKittiRaw(o, &summary, &error));
    EXPECT_NE(error.find(expected), std::string::npos) << error;
  }
  // Seven digits, as the real files have, are a rotation.
  Write(drive / "calib" / "calib_velo_to_cam.txt", "R: 0 -1 0 0 0 -1 1 0 1.3e-7\nT: 0 0 0\n");
  EXPECT_TRUE(ImportKittiRaw(o, &summary, &error)) << error;
}

TEST(KittiRaw, ABrokenScanFailsTheImportAndLeavesNothing) {
  const fs::path root = TempDir("broken_scan");
  const fs::path drive = FakeDrive(root);
  const fs::path velo = drive / "velodyne_points" / "data";
  KittiImportOptions o;
  o.drive_dir = drive.string();
  o.out_dir = (root / "session").string();
  KittiImportSummary summary;
  std::string error;
  const std::vector<std::pair<std::string, std::string>> broken = {
      {"10 0 -1.7 0.5\n10 0 -1.7\n", "0000000001.txt:2: 3 columns"},
      {"10 0 -1.7 0.5\n10 0 NaN 0.5\n", "0000000001.txt:2: column 3 is not finite"},
      {"10 0 -1.7 0.5\n10 zero -1.7 0.5\n", "0000000001.txt:2: column 2: 'zero' is not a number"},
      {"", "0000000001.txt: no points"},
  };
  for (const auto& [text, expected] : broken) {
    Write(velo / "0000000001.txt", text);
    EXPECT_FALSE(ImportKittiRaw(o, &summary, &error));
    EXPECT_NE(error.find(expected), std::string::npos) << error;
    EXPECT_TRUE(OnlyTheDrive(root)) << "the failed import left files beside the drive";
  }
  // An empty out directory stays empty (and in place) after a failed import.
  fs::create_directories(root / "session");
  EXPECT_FALSE(ImportKittiRaw(o, &summary, &error));
  EXPECT_TRUE(fs::is_directory(root / "session") && fs::is_empty(root / "session"));
  fs::remove(root / "session");
  Write(velo / "0000000001.txt", "10 0 -1.7 0.5\n");

  // A truncated .bin (not a multiple of 16 bytes).
  Write(velo / "0000000002.bin", std::string(20, '\0'));
  EXPECT_FALSE(ImportKittiRaw(o, &summary, &error));
  EXPECT_NE(error.find("0000000002.bin"), std::string::npos) << error;
  EXPECT_TRUE(OnlyTheDrive(root));
  // An empty .bin.
  Write(velo / "0000000002.bin", "");
  EXPECT_FALSE(ImportKittiRaw(o, &summary, &error));
  EXPECT_NE(error.find("0000000002.bin: no points"), std::string::npos) << error;
  fs::remove(velo / "0000000002.bin");
  // Both a .txt and a .bin for one frame.
  Write(velo / "0000000001.bin", std::string(16, '\0'));
  EXPECT_FALSE(ImportKittiRaw(o, &summary, &error));
  EXPECT_NE(error.find("both a .txt and a .bin"), std::string::npos) << error;
  fs::remove(velo / "0000000001.bin");
  // A scan of a frame without a time stamp, and a file name that is not a frame number.
  Write(velo / "0000000009.txt", "1 2 3 0\n");
  EXPECT_FALSE(ImportKittiRaw(o, &summary, &error));
  EXPECT_NE(error.find("0000000009.txt: frame 0000000009 has no line in"), std::string::npos) << error;
  fs::remove(velo / "0000000009.txt");
  Write(velo / "scan-a.txt", "1 2 3 0\n");
  EXPECT_FALSE(ImportKittiRaw(o, &summary, &error));
  EXPECT_NE(error.find("scan-a.txt: file name is not a frame number"), std::string::npos) << error;
  fs::remove(velo / "scan-a.txt");
  EXPECT_TRUE(OnlyTheDrive(root));
  // A non-empty out directory is refused before anything is read.
  Write(root / "session" / "keep.txt", "mine");
  EXPECT_FALSE(ImportKittiRaw(o, &summary, &error));
  EXPECT_NE(error.find("not an empty directory"), std::string::npos) << error;
  EXPECT_TRUE(fs::exists(root / "session" / "keep.txt"));
  fs::remove_all(root / "session");
  ASSERT_TRUE(ImportKittiRaw(o, &summary, &error)) << error;
  EXPECT_EQ(summary.scans, 1);
  fs::remove_all(root);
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
  // The 9 scans of odd frames (9 13 23 27 31 37 59 73 77), each at its frame's image_00 stamp.
  EXPECT_EQ(summary.scans, 9);
  ASSERT_EQ(reader.lidar_stamps().size(), 9u);
  std::vector<Stamp> frame_stamps;
  ASSERT_TRUE(ReadKittiTimestamps(kDrive + "/image_00/timestamps.txt", &frame_stamps, &error)) << error;
  EXPECT_EQ(reader.lidar_stamps()[0].ns, frame_stamps[9].ns);
  EXPECT_EQ(reader.lidar_stamps()[8].ns, frame_stamps[77].ns);
  EXPECT_GT(summary.lidar_points, 9 * 100000LL);
  // The Velodyne sits ~0.8 m ahead of and ~0.8 m above the IMU (calib_imu_to_velo.txt).
  ASSERT_TRUE(reader.info().rig.has_lidar);
  EXPECT_NEAR(reader.info().rig.T_BL.translation().x(), 0.81, 0.01);
  EXPECT_NEAR(reader.info().rig.T_BL.translation().z(), 0.80, 0.02);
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
