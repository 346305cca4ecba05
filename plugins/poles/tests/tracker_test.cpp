// PoleTracker: corrects a wrong prior from two or more poles, survives false detections, refuses
// too few poles, a prior that disagrees and periodic (ambiguous) pole rows; its information is
// the Jacobian of the pole positions (checked numerically) and drops what the poles do not fix.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include <Eigen/Eigenvalues>

#include "mozard/poles/pole_tracker.h"
#include "mozard/core/linalg.h"

namespace mozard::poles {
namespace {

std::vector<PoleLandmark> Map(const std::vector<Eigen::Vector2d>& xy) {
  std::vector<PoleLandmark> out;
  for (std::size_t i = 0; i < xy.size(); ++i) {
    PoleLandmark p;
    p.id = ElementId(static_cast<std::int64_t>(i) + 1);
    p.position_M = Eigen::Vector3d(xy[i].x(), xy[i].y(), 0);
    p.radius_m = 0.1, p.height_m = 6, p.observations = 5;
    out.push_back(p);
  }
  return out;
}

// Detections of the map poles within 40 m as seen from the true pose, with noise.
std::vector<PoleDetection> Detect(const std::vector<PoleLandmark>& map, const Pose& truth, double noise,
                                  unsigned seed = 1) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n(0, noise);
  std::vector<PoleDetection> out;
  for (const auto& p : map) {
    Eigen::Vector3d b = truth.inverse() * p.position_M;
    if (b.head<2>().norm() > 40) continue;
    b.x() += n(rng), b.y() += n(rng);
    PoleDetection d;
    d.position_B = b;
    d.confidence = 0.9;
    d.radius_m = 0.1;
    out.push_back(d);
  }
  return out;
}

PoseWithCovariance Prior(const Pose& T, double sigma_m, double sigma_yaw_rad) {
  PoseWithCovariance p;
  p.pose = T;
  p.covariance = Covariance6d::Identity() * 0.01;
  p.covariance(0, 0) = p.covariance(1, 1) = sigma_m * sigma_m;
  p.covariance(5, 5) = sigma_yaw_rad * sigma_yaw_rad;
  return p;
}

const std::vector<Eigen::Vector2d> kStreet = {{5, 6},  {20, -6}, {35, 6},  {-10, -6},
                                              {-25, 6}, {12, 6.5}, {28, -6.4}};

TEST(PoleTracker, CorrectsAWrongPriorAlongTheRoad) {
  const auto map = Map(kStreet);
  const Pose truth = Pose::FromXYZYaw(3, 0.2, 0.1, 0.05);
  const Pose prior = truth * Pose::FromXYZYaw(0.9, -0.3, 0, 0.02);  // 0.9 m along, 0.3 m lateral
  PoleTracker tracker;
  const auto r = tracker.Track(Stamp(1), Detect(map, truth, 0.03), Prior(prior, 0.8, 0.05), map);
  ASSERT_TRUE(r.accepted) << r.reason;
  ASSERT_EQ(r.constraints.poses.size(), 1u);
  const auto& c = r.constraints.poses[0];
  EXPECT_NEAR((c.T_MB.translation() - truth.translation()).head<2>().norm(), 0.0, 0.05);
  EXPECT_NEAR(WrapAngle(c.T_MB.yaw() - truth.yaw()), 0.0, 0.005);
  EXPECT_EQ(r.stats.at("inliers"), 7);
  // Planar information only: x, y, yaw; nothing on z, roll, pitch.
  auto eig = linalg::EigenSymmetric(Matrix6d(c.information));
  EXPECT_NEAR(eig.values(2), 0.0, 1e-9);
  EXPECT_GT(eig.values(3), 1.0);
  EXPECT_EQ(c.information(2, 2), 0.0);
  EXPECT_EQ(c.information(3, 3), 0.0);
}

TEST(PoleTracker, TwoPolesAreEnoughAndFalseDetectionsAreOutliers) {
  const auto map = Map({{8, 6}, {25, -6}});
  const Pose truth = Pose::FromXYZYaw(0, 0, 0, 0);
  auto detections = Detect(map, truth, 0.02);
  PoleDetection clutter;
  clutter.confidence = 0.9;
  clutter.position_B = Eigen::Vector3d(15, 4, 0);
  detections.push_back(clutter);
  clutter.position_B = Eigen::Vector3d(8, 9, 0);  // 3 m beside a pole
  detections.push_back(clutter);
  PoleTracker tracker;
  const auto r = tracker.Track(Stamp(1), detections, Prior(truth * Pose::FromXYZYaw(-0.6, 0.2, 0, 0), 0.6, 0.03), map);
  ASSERT_TRUE(r.accepted) << r.reason;
  EXPECT_EQ(r.stats.at("inliers"), 2);
  EXPECT_NEAR(r.constraints.poses[0].T_MB.translation().head<2>().norm(), 0.0, 0.05);
}

TEST(PoleTracker, OnePoleIsNotEnough) {
  const auto map = Map({{8, 6}});
  const Pose truth = Pose::Identity();
  PoleTracker tracker;
  const auto r = tracker.Track(Stamp(1), Detect(map, truth, 0.02), Prior(truth, 0.5, 0.03), map);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(r.reason.find("fewer than 2"), std::string::npos) << r.reason;
}

TEST(PoleTracker, RefusesAPriorItCannotAgreeWith) {
  const auto map = Map(kStreet);
  const Pose truth = Pose::Identity();
  PoleTracker tracker;
  // The prior claims 10 cm but is 1.5 m off: the poles are outside its gate.
  const auto r = tracker.Track(Stamp(1), Detect(map, truth, 0.02),
                               Prior(Pose::FromXYZYaw(1.5, 0, 0, 0), 0.1, 0.01), map);
  EXPECT_FALSE(r.accepted);
  EXPECT_FALSE(r.reason.empty());
  // A prior looser than prior_max_sigma_m is not tracked at all.
  const auto loose = tracker.Track(Stamp(1), Detect(map, truth, 0.02), Prior(truth, 8, 0.1), map);
  EXPECT_FALSE(loose.accepted);
  EXPECT_NE(loose.reason.find("too loose"), std::string::npos) << loose.reason;
}

TEST(PoleTracker, APeriodicRowUnderALoosePriorIsAmbiguous) {
  std::vector<Eigen::Vector2d> row;
  for (int k = -6; k <= 6; ++k) row.push_back({10.0 * k, 6});
  const auto map = Map(row);
  const Pose truth = Pose::Identity();
  PoleTracker tracker;
  // 4 m sigma along the road: shifts by +-10 m explain nearly as many poles.
  const auto r = tracker.Track(Stamp(1), Detect(map, truth, 0.02), Prior(Pose::FromXYZYaw(2, 0, 0, 0), 4.0, 0.02), map);
  EXPECT_FALSE(r.accepted);
  EXPECT_NE(r.reason.find("ambiguous"), std::string::npos) << r.reason;
  // The same row with a tight prior is fine.
  const auto ok = tracker.Track(Stamp(1), Detect(map, truth, 0.02), Prior(Pose::FromXYZYaw(0.5, 0, 0, 0), 0.5, 0.02), map);
  EXPECT_TRUE(ok.accepted) << ok.reason;
}

TEST(PoleTracker, InformationIsTheJacobianOfThePolePositions) {
  const auto map = Map(kStreet);
  const Pose truth = Pose::FromXYZYaw(1, 2, 0, 0.3);
  const auto detections = Detect(map, truth, 0.0);
  PoleTracker tracker;
  const auto r = tracker.Track(Stamp(1), detections, Prior(truth, 0.3, 0.02), map);
  ASSERT_TRUE(r.accepted) << r.reason;
  const Pose& T = r.constraints.poses[0].T_MB;
  // Numerical J of the poles' xy in M w.r.t. the body perturbation [rho; phi] (pose.h).
  Matrix6d H = Matrix6d::Zero();
  const double h = 1e-6, s2 = tracker.options().detection_sigma_m * tracker.options().detection_sigma_m;
  for (const auto& d : detections) {
    Eigen::Matrix<double, 2, 6> J;
    for (int k = 0; k < 6; ++k) {
      Vector6d e = Vector6d::Zero();
      e(k) = h;
      J.col(k) = ((T.Boxplus(e) * d.position_B) - (T.Boxplus(-e) * d.position_B)).head<2>() / (2 * h);
    }
    H += J.transpose() * J / s2;
  }
  const Matrix6d& I = r.constraints.poses[0].information;
  const int idx[3] = {0, 1, 5};
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) EXPECT_NEAR(I(idx[a], idx[b]), H(idx[a], idx[b]), 1e-3 * H.norm()) << a << b;
}

TEST(PoleTracker, TwoPolesCloseTogetherLeaveTheYawUnobserved) {
  const auto map = Map({{0.3, 2.0}, {0.3, 3.2}});  // the free rotation is about them, near B
  const Pose truth = Pose::Identity();
  PoleTracker tracker;
  const auto r = tracker.Track(Stamp(1), Detect(map, truth, 0.0), Prior(truth, 0.3, 0.02), map);
  ASSERT_TRUE(r.accepted) << r.reason;
  EXPECT_NE(r.reason.find("unobserved: yaw"), std::string::npos) << r.reason;
  const Matrix6d& I = r.constraints.poses[0].information;
  auto eig = linalg::EigenSymmetric(Matrix6d(I));
  EXPECT_NEAR(eig.values(3), 0.0, 1e-6);  // rank 2: one pole's worth, the yaw free
  EXPECT_GT(eig.values(4), 1.0);
}

TEST(PoleTrackerOptions, Validation) {
  PoleTrackerOptions o;
  std::string error;
  EXPECT_TRUE(o.IsValid(&error)) << error;
  o.min_inliers = 1;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("min_inliers"), std::string::npos);
}

}  // namespace
}  // namespace mozard::poles
