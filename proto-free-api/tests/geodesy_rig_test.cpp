#include <gtest/gtest.h>

#include "mozard/geodesy.h"
#include "mozard/measurements.h"
#include "mozard/rig.h"

namespace mozard {
namespace {

TEST(Geodesy, EnuOfTheOriginIsZeroAndRoundTrips) {
  const GeoReference o{49.011, 8.423, 110.0};  // Karlsruhe, where KITTI was recorded
  EXPECT_LT(GeodeticToEnu(o, o.latitude_deg, o.longitude_deg, o.altitude_m).norm(), 1e-6);
  const Eigen::Vector3d p(1234.5, -987.25, 12.0);
  double lat, lon, alt;
  EnuToGeodetic(o, p, &lat, &lon, &alt);
  EXPECT_LT((GeodeticToEnu(o, lat, lon, alt) - p).norm(), 1e-4);
}

TEST(Geodesy, OneArcSecondNorthIsAbout31Metres) {
  const GeoReference o{49.0, 8.4, 0.0};
  const Eigen::Vector3d p = GeodeticToEnu(o, 49.0 + 1.0 / 3600.0, 8.4, 0.0);
  EXPECT_NEAR(p.y(), 30.9, 0.2);
  EXPECT_NEAR(p.x(), 0.0, 1e-3);
}

TEST(Rig, ValidationNamesTheProblem) {
  CameraModel c;
  c.name = "front";
  c.width = 640;
  c.height = 400;
  c.fx = c.fy = 300;
  c.cx = 320;
  c.cy = 200;
  c.type = CameraModel::Type::kEquidistant;
  c.distortion = {0.1, 0.01, 0, 0};
  std::string err;
  EXPECT_TRUE(c.IsValid(&err)) << err;
  c.distortion.push_back(0.0);
  EXPECT_FALSE(c.IsValid(&err));
  EXPECT_NE(err.find("equidistant takes 4"), std::string::npos) << err;
  c.distortion.pop_back();
  SensorRig rig;
  rig.cameras = {c, c};
  EXPECT_FALSE(rig.IsValid(&err));
  EXPECT_NE(err.find("appears twice"), std::string::npos);
  EXPECT_EQ(rig.FindCamera("front"), &rig.cameras[0]);
  EXPECT_EQ(rig.FindCamera("rear"), nullptr);
  CameraModel::Type t;
  EXPECT_TRUE(ParseCameraType("pinhole-radtan", &t));
  EXPECT_EQ(ToString(t), "pinhole-radtan");
  EXPECT_FALSE(ParseCameraType("fisheye", &t));
}

}  // namespace
}  // namespace mozard
