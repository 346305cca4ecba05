#include "mozard/visual/camera.h"

#include <random>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>

namespace mozard::visual {
namespace {

CameraModel KittiLikePinhole() {
  CameraModel m;
  m.name = "cam0";
  m.type = CameraModel::Type::kPinholeRadTan;
  m.width = 1392;
  m.height = 512;
  m.fx = 984.2439;
  m.fy = 980.8141;
  m.cx = 690.0;
  m.cy = 233.1966;
  m.distortion = {-3.728755e-01, 2.037299e-01, 2.219027e-03, 1.383707e-03, -7.233722e-02};
  return m;
}

CameraModel Fisheye() {
  CameraModel m;
  m.name = "front";
  m.type = CameraModel::Type::kEquidistant;
  m.width = 1280;
  m.height = 960;
  m.fx = 330.0;
  m.fy = 331.0;
  m.cx = 641.0;
  m.cy = 479.5;
  m.distortion = {0.045, -0.012, 0.004, -0.0009};
  return m;
}

std::vector<Eigen::Vector3d> RandomPointsInView(double max_tan, int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> t(-max_tan, max_tan), z(0.5, 40.0);
  std::vector<Eigen::Vector3d> points;
  while (static_cast<int>(points.size()) < n) {
    const double depth = z(rng);
    points.emplace_back(t(rng) * depth, t(rng) * depth, depth);
  }
  return points;
}

cv::Mat K(const CameraModel& m) {
  return (cv::Mat_<double>(3, 3) << m.fx, 0, m.cx, 0, m.fy, m.cy, 0, 0, 1);
}

TEST(Camera, PinholeRadTanProjectionMatchesOpenCv) {
  const CameraModel model = KittiLikePinhole();
  const Camera camera(model);
  const auto points = RandomPointsInView(0.6, 500, 1);
  std::vector<cv::Point3d> cv_points;
  for (const auto& p : points) cv_points.emplace_back(p.x(), p.y(), p.z());
  std::vector<cv::Point2d> cv_pixels;
  cv::projectPoints(cv_points, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K(model), model.distortion,
                    cv_pixels);
  for (size_t i = 0; i < points.size(); ++i) {
    Eigen::Vector2d uv;
    ASSERT_TRUE(camera.Project(points[i], &uv)) << points[i].transpose();
    EXPECT_NEAR(uv.x(), cv_pixels[i].x, 1e-8);
    EXPECT_NEAR(uv.y(), cv_pixels[i].y, 1e-8);
  }
}

TEST(Camera, EquidistantProjectionMatchesOpenCvFisheye) {
  const CameraModel model = Fisheye();
  const Camera camera(model);
  const auto points = RandomPointsInView(2.5, 500, 2);  // up to ~74 degrees off axis
  std::vector<cv::Point3d> cv_points;
  for (const auto& p : points) cv_points.emplace_back(p.x(), p.y(), p.z());
  std::vector<cv::Point2d> cv_pixels;
  cv::fisheye::projectPoints(cv_points, cv_pixels, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K(model),
                             model.distortion);
  for (size_t i = 0; i < points.size(); ++i) {
    Eigen::Vector2d uv;
    ASSERT_TRUE(camera.Project(points[i], &uv));
    EXPECT_NEAR(uv.x(), cv_pixels[i].x, 1e-8);
    EXPECT_NEAR(uv.y(), cv_pixels[i].y, 1e-8);
  }
}

TEST(Camera, UnprojectMatchesOpenCvUndistortion) {
  const CameraModel model = KittiLikePinhole();
  const Camera camera(model);
  std::vector<cv::Point2d> pixels;
  for (int v = 10; v < model.height; v += 50)
    for (int u = 10; u < model.width; u += 60) pixels.emplace_back(u, v);
  std::vector<cv::Point2d> normalized;
  cv::undistortPoints(pixels, normalized, K(model), model.distortion, cv::noArray(),
                          cv::noArray(),
                          cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 200, 1e-14));
  for (size_t i = 0; i < pixels.size(); ++i) {
    Eigen::Vector3d b;
    ASSERT_TRUE(camera.Unproject({pixels[i].x, pixels[i].y}, &b));
    EXPECT_NEAR(b.x() / b.z(), normalized[i].x, 1e-6) << pixels[i];
    EXPECT_NEAR(b.y() / b.z(), normalized[i].y, 1e-6) << pixels[i];
  }

  const CameraModel fm = Fisheye();
  const Camera fisheye(fm);
  std::vector<cv::Point2d> fpixels, fnormalized;
  for (int v = 20; v < fm.height; v += 80)
    for (int u = 20; u < fm.width; u += 80)  // inside ~70 degrees off axis
      if (std::hypot(u - fm.cx, v - fm.cy) < 400) fpixels.emplace_back(u, v);
  cv::fisheye::undistortPoints(fpixels, fnormalized, K(fm), fm.distortion);
  for (size_t i = 0; i < fpixels.size(); ++i) {
    Eigen::Vector3d b;
    ASSERT_TRUE(fisheye.Unproject({fpixels[i].x, fpixels[i].y}, &b));
    if (b.z() < 0.2) continue;  // OpenCV's own iteration is loose at the rim
    EXPECT_NEAR(b.x() / b.z(), fnormalized[i].x, 1e-5 * (1 + std::abs(fnormalized[i].x)));
    EXPECT_NEAR(b.y() / b.z(), fnormalized[i].y, 1e-5 * (1 + std::abs(fnormalized[i].y)));
  }
}

TEST(Camera, UnprojectInvertsProject) {
  for (const CameraModel& model : {KittiLikePinhole(), Fisheye()}) {
    const Camera camera(model);
    const double max_tan = model.type == CameraModel::Type::kEquidistant ? 3.0 : 0.6;
    for (const auto& p : RandomPointsInView(max_tan, 300, 3)) {
      Eigen::Vector2d uv;
      ASSERT_TRUE(camera.Project(p, &uv));
      Eigen::Vector3d b;
      ASSERT_TRUE(camera.Unproject(uv, &b)) << model.name << " " << uv.transpose();
      EXPECT_NEAR((b - p.normalized()).norm(), 0.0, 1e-9) << model.name;
      EXPECT_NEAR(b.norm(), 1.0, 1e-12);
    }
  }
}

TEST(Camera, ProjectionJacobianMatchesNumericalDifferences) {
  for (const CameraModel& model : {KittiLikePinhole(), Fisheye()}) {
    const Camera camera(model);
    for (const auto& p : RandomPointsInView(0.5, 100, 4)) {
      Eigen::Vector2d uv;
      Eigen::Matrix<double, 2, 3> J;
      ASSERT_TRUE(camera.Project(p, &uv, &J));
      for (int k = 0; k < 3; ++k) {
        const double h = 1e-6 * std::max(1.0, std::abs(p[k]));
        Eigen::Vector3d plus = p, minus = p;
        plus[k] += h;
        minus[k] -= h;
        Eigen::Vector2d a, b;
        ASSERT_TRUE(camera.Project(plus, &a));
        ASSERT_TRUE(camera.Project(minus, &b));
        const Eigen::Vector2d numeric = (a - b) / (2 * h);
        EXPECT_NEAR((J.col(k) - numeric).norm(), 0.0, 1e-4 * (1 + numeric.norm())) << model.name;
      }
    }
  }
}

TEST(Camera, RefusesPointsBehindOrBeyondTheValidRange) {
  const Camera pinhole(KittiLikePinhole());
  Eigen::Vector2d uv;
  EXPECT_FALSE(pinhole.Project({0, 0, -1}, &uv));
  EXPECT_FALSE(pinhole.Project({1, 0, 0}, &uv));
  // Far outside the field of view the radtan polynomial folds back; projection must refuse.
  EXPECT_FALSE(pinhole.Project({5, 0, 1}, &uv));
  const Camera fisheye(Fisheye());
  EXPECT_TRUE(fisheye.Project({3, 0, 1}, &uv));
  EXPECT_FALSE(fisheye.Project({1, 0, -0.5}, &uv));
  EXPECT_TRUE(pinhole.InImage({0, 0}));
  EXPECT_FALSE(pinhole.InImage({1392, 10}));
  EXPECT_FALSE(pinhole.InImage({5, 5}, 10.0));
}

}  // namespace
}  // namespace mozard::visual
