#include "mozard/core/session.h"

#include <gtest/gtest.h>

#include "test_dir.h"

namespace mozard::session {
namespace {

using mozard::testing::TempDir;

SessionInfo ExampleInfo() {
  SessionInfo info;
  info.name = "2019-08-21-a";
  info.date = "2019-08-21";
  info.conditions = {"sunny", "summer"};
  info.geo_reference = GeoReference{49.01, 8.42, 115.0};
  CameraModel front;
  front.name = "front";
  front.type = CameraModel::Type::kEquidistant;
  front.width = 640;
  front.height = 400;
  front.fx = 260.5;
  front.fy = 261.0;
  front.cx = 320.25;
  front.cy = 200.75;
  front.distortion = {0.05, -0.01, 0.002, -0.0005};
  front.T_BC = Pose::FromXYZRPY(1.8, 0.0, 1.5, -M_PI / 2, 0.0, -M_PI / 2);
  CameraModel left = front;
  left.name = "left";
  left.type = CameraModel::Type::kPinholeRadTan;
  left.distortion = {0.1, -0.2, 0.001, 0.002, 0.03};
  info.rig.cameras = {front, left};
  info.rig.has_lidar = true;
  info.rig.T_BL = Pose::FromXYZYaw(0.8, 0, 1.7, 0.01);
  return info;
}

TEST(Session, DirectoryRoundTrip) {
  TempDir tmp;
  const std::string dir = tmp / "s1";
  SessionWriter w;
  std::string err;
  const SessionInfo info = ExampleInfo();
  ASSERT_TRUE(w.Create(dir, info, &err)) << err;

  std::vector<StampedPose> gt = {{Stamp(1000000001), Pose::FromXYZYaw(1, 2, 3, 0.5)},
                                 {Stamp(1100000002), Pose::FromXYZRPY(1.5, 2, 3, 0.01, -0.02, 0.6)}};
  ASSERT_TRUE(w.WriteGroundTruth(gt, &err)) << err;
  std::vector<WheelOdometry> odo(3);
  for (int i = 0; i < 3; ++i) {
    odo[i].stamp = Stamp(1000000000 + i * 20000000);
    odo[i].linear_velocity_B = {5.0 + i, 0.01, 0};
    odo[i].angular_velocity_B = {0, 0, 0.1 * i};
  }
  ASSERT_TRUE(w.WriteOdometry(odo, &err)) << err;
  std::vector<GnssFix> gnss = {{Stamp(1000000000), 49.0101234567, 8.4201234567, 116.5, 3.0, 6.0}};
  ASSERT_TRUE(w.WriteGnss(gnss, &err)) << err;
  CurbObservation curbs{Stamp(1050000000), {{5.f, 3.5f, -1.6f}, {6.f, -3.4f, -1.62f}}};
  ASSERT_TRUE(w.WriteCurbs(curbs, &err)) << err;
  LidarScan scan{Stamp(1050000000), {{1, 2, 3, 0.5f}, {-4, 5, -6, 0.25f}}};
  ASSERT_TRUE(w.WriteLidar(scan, &err)) << err;
  CameraFrame frame;
  frame.stamp = Stamp(1060000000);
  frame.camera = "front";
  frame.keypoints = {{10.5f, 20.25f, 31.f, 90.f, 0.01f, 2}, {600.f, 399.f, 7.f, -1.f, 0.5f, 0}};
  frame.descriptor_bytes = 32;
  for (int i = 0; i < 64; ++i) frame.descriptors.push_back(static_cast<std::uint8_t>(i * 7));
  ASSERT_TRUE(w.WriteKeypoints(frame, &err)) << err;
  EXPECT_FALSE(w.ImageDirectory("front", &err).empty());

  SessionReader r;
  ASSERT_TRUE(r.Open(dir, &err)) << err;
  EXPECT_EQ(r.info().name, info.name);
  EXPECT_EQ(r.info().date, info.date);
  EXPECT_EQ(r.info().conditions, info.conditions);
  ASSERT_TRUE(r.info().geo_reference.has_value());
  EXPECT_DOUBLE_EQ(r.info().geo_reference->latitude_deg, 49.01);
  ASSERT_EQ(r.info().rig.cameras.size(), 2u);
  const CameraModel& c = r.info().rig.cameras[1];
  EXPECT_EQ(c.type, CameraModel::Type::kPinholeRadTan);
  EXPECT_EQ(c.distortion.size(), 5u);
  EXPECT_DOUBLE_EQ(c.fx, 260.5);
  EXPECT_TRUE(c.T_BC.isApprox(info.rig.cameras[1].T_BC, 1e-9));
  EXPECT_TRUE(r.info().rig.has_lidar);
  EXPECT_TRUE(r.info().rig.T_BL.isApprox(info.rig.T_BL, 1e-9));

  ASSERT_EQ(r.ground_truth().size(), 2u);
  EXPECT_EQ(r.ground_truth()[0].stamp, gt[0].stamp);  // exact nanoseconds through TUM seconds
  EXPECT_EQ(r.ground_truth()[1].stamp, gt[1].stamp);
  EXPECT_TRUE(r.ground_truth()[1].pose.isApprox(gt[1].pose, 1e-5));
  ASSERT_EQ(r.odometry().size(), 3u);
  EXPECT_EQ(r.odometry()[2].stamp, odo[2].stamp);
  EXPECT_DOUBLE_EQ(r.odometry()[2].linear_velocity_B.x(), 7.0);
  EXPECT_NEAR(r.odometry()[2].angular_velocity_B.z(), 0.2, 1e-12);
  ASSERT_EQ(r.gnss().size(), 1u);
  EXPECT_NEAR(r.gnss()[0].latitude_deg, 49.0101234567, 1e-10);
  EXPECT_DOUBLE_EQ(r.gnss()[0].vertical_sigma_m, 6.0);

  ASSERT_EQ(r.curb_stamps(), std::vector<Stamp>{curbs.stamp});
  CurbObservation c2;
  ASSERT_TRUE(r.ReadCurbs(curbs.stamp, &c2, &err)) << err;
  ASSERT_EQ(c2.points_B.size(), 2u);
  EXPECT_EQ(c2.points_B[1], curbs.points_B[1]);
  LidarScan s2;
  ASSERT_TRUE(r.ReadLidar(scan.stamp, &s2, &err)) << err;
  ASSERT_EQ(s2.points_L.size(), 2u);
  EXPECT_EQ(s2.points_L[1].z, -6.f);
  EXPECT_EQ(s2.points_L[1].intensity, 0.25f);
  ASSERT_EQ(r.keypoint_stamps().at("front"), std::vector<Stamp>{frame.stamp});
  CameraFrame f2;
  ASSERT_TRUE(r.ReadKeypoints("front", frame.stamp, &f2, &err)) << err;
  EXPECT_EQ(f2.camera, "front");
  ASSERT_EQ(f2.keypoints.size(), 2u);
  EXPECT_EQ(f2.keypoints[0].y, 20.25f);
  EXPECT_EQ(f2.keypoints[0].octave, 2);
  EXPECT_EQ(f2.descriptors, frame.descriptors);
  EXPECT_EQ(r.ImagePath("front", Stamp(5)), dir + "/images/front/5.png");
}

TEST(Session, WriterRefusesToOverwriteAndReaderNeedsSessionYaml) {
  TempDir tmp;
  tmp.Write("keep.txt", "precious");
  SessionWriter w;
  std::string err;
  EXPECT_FALSE(w.Create(tmp.str(), ExampleInfo(), &err));
  EXPECT_NE(err.find("not empty"), std::string::npos) << err;
  SessionReader r;
  EXPECT_FALSE(r.Open(tmp.str(), &err));
  EXPECT_NE(err.find("no session.yaml"), std::string::npos) << err;
  EXPECT_FALSE(r.Open(tmp / "missing", &err));
  SessionInfo bad = ExampleInfo();
  bad.name.clear();
  EXPECT_FALSE(w.Create(tmp / "x", bad, &err));
}

TEST(Session, EmptyPointCloudsAndKeypointsRoundTrip) {
  TempDir tmp;
  std::string err;
  ASSERT_TRUE(WritePcd(tmp / "e.pcd", {}, &err)) << err;
  std::vector<Eigen::Vector3f> pts{{1, 2, 3}};
  ASSERT_TRUE(ReadPcd(tmp / "e.pcd", &pts, &err)) << err;
  EXPECT_TRUE(pts.empty());
  CameraFrame f;
  f.descriptor_bytes = 32;
  ASSERT_TRUE(WriteKeypoints(tmp / "e.kpt", f, &err)) << err;
  CameraFrame g;
  ASSERT_TRUE(ReadKeypoints(tmp / "e.kpt", &g, &err)) << err;
  EXPECT_TRUE(g.keypoints.empty());
}

TEST(Session, AsciiPcdFromOtherToolsIsRead) {
  TempDir tmp;
  tmp.Write("a.pcd",
            "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
            "WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n1 2 3 9\n-1.5 0.25 4e-1 7\n");
  std::vector<Eigen::Vector3f> pts;
  std::string err;
  ASSERT_TRUE(ReadPcd(tmp / "a.pcd", &pts, &err)) << err;
  ASSERT_EQ(pts.size(), 2u);
  EXPECT_FLOAT_EQ(pts[1].z(), 0.4f);
}

}  // namespace
}  // namespace mozard::session
