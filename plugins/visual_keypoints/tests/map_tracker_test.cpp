#include "mozard/visual/map_tracker.h"

#include <ceres/ceres.h>
#include <gtest/gtest.h>

#include "pose_error.h"
#include "reprojection_error.h"
#include "synthetic_rig.h"

namespace mozard::visual {
namespace {

using testing::Cameras;

PoseWithCovariance Prior(const Pose& truth, double sigma_m, double sigma_rad) {
  Vector6d delta;
  delta << 0.6 * sigma_m, -0.8 * sigma_m, 0.2 * sigma_m, 0.3 * sigma_rad, -0.2 * sigma_rad, 0.9 * sigma_rad;
  PoseWithCovariance prior;
  prior.pose = truth.Boxplus(delta);
  prior.covariance.setZero();
  prior.covariance.diagonal() << Eigen::Vector3d::Constant(sigma_m * sigma_m),
      Eigen::Vector3d::Constant(sigma_rad * sigma_rad);
  return prior;
}

// A pose as the graph's two parameter blocks p_MB (3) and q_MB (4, x y z w).
struct PoseParameters {
  double p[3], q[4];
  double* blocks[2] = {p, q};
  explicit PoseParameters(const Pose& T)
      : p{T.translation().x(), T.translation().y(), T.translation().z()},
        q{T.rotation().x(), T.rotation().y(), T.rotation().z(), T.rotation().w()} {}
};

// ceres::GradientChecker on the two blocks, without manifolds (the raw quaternion's Jacobian).
bool JacobiansMatchNumerical(const ceres::CostFunction* cost, PoseParameters* params, std::string* log) {
  std::vector<const ceres::Manifold*> manifolds = {nullptr, nullptr};
  ceres::NumericDiffOptions numeric;
  ceres::GradientChecker checker(cost, &manifolds, numeric);
  ceres::GradientChecker::ProbeResults results;
  const bool ok = checker.Probe(params->blocks, 1e-6, &results);
  *log = results.error_log;
  return ok;
}

/// The tracker tests' scene: the surround rig near the origin, landmarks of seed 7.
testing::RenderedScene TrackerScene(int keypoints_per_camera = 1000, double noise = 0.7) {
  return testing::RenderedScene(Pose::FromXYZRPY(3.0, 0.5, 0.1, 0.01, -0.02, 0.15), 7,
                                keypoints_per_camera, noise, 100);
}

TEST(MapTracker, LocalizesASurroundRigFromAnOffsetPrior) {
  const auto scene = TrackerScene();
  const MapTracker tracker(TrackerOptions(), Cameras(scene.rig));
  const auto prior = Prior(scene.truth, 0.5, 2.0 * M_PI / 180.0);
  const TrackingSummary s = tracker.Track(scene.frame_ptrs, scene.camera_of_frame, prior, scene.landmarks);
  ASSERT_TRUE(s.success) << s.BriefReport();
  EXPECT_GT(s.candidates, 500);
  EXPECT_GE(s.matched, s.inliers);
  EXPECT_GT(s.inliers, 300) << s.BriefReport();
  EXPECT_LT((s.T_MB.translation() - scene.truth.translation()).norm(), 0.05) << s.BriefReport();
  EXPECT_LT(LogSO3(s.T_MB.rotation().conjugate() * scene.truth.rotation()).norm(), 0.2 * M_PI / 180);
  EXPECT_LT(s.final_rms_px, 2.0);
  EXPECT_EQ(s.inlier_matches.size(), static_cast<size_t>(s.inliers));
  // Matches cover more than one camera (a multi-camera solution).
  std::set<int> cams;
  for (const auto& m : s.inlier_matches) cams.insert(m.camera);
  EXPECT_EQ(cams.size(), 4u);
}

TEST(MapTracker, PriorChi2IsTheMahalanobisDistanceUnderBothCovariances) {
  PoseWithCovariance prior;
  prior.pose = Pose::FromXYZYaw(10, 5, 0, 0.5);
  prior.covariance = Matrix6d::Identity() * 0.01;  // 0.1 m, 0.1 rad
  // 0.3 m along the prior's body x: (0.3 / 0.1)^2 = 9 without the pose's own uncertainty.
  const Pose tracked = prior.pose.Boxplus((Vector6d() << 0.3, 0, 0, 0, 0, 0).finished());
  EXPECT_NEAR(PriorChi2(tracked, Matrix6d::Zero(), prior, 10.0), 9.0, 1e-9);
  // Information 300 per unit: covariance (300 / 3)^-1 = 0.01 more, so 0.09 / 0.02 = 4.5.
  EXPECT_NEAR(PriorChi2(tracked, Matrix6d::Identity() * 300, prior, 3.0), 4.5, 1e-9);
  // The same step in the map frame's x is not along the body's x (yaw 0.5): same distance here
  // (isotropic), but a covariance narrow across the body tells them apart.
  prior.covariance.diagonal() << 0.01, 1e-4, 0.01, 0.01, 0.01, 0.01;
  const Pose sideways = prior.pose.Boxplus((Vector6d() << 0, 0.03, 0, 0, 0, 0).finished());
  EXPECT_NEAR(PriorChi2(sideways, Matrix6d::Zero(), prior, 10.0), 9.0, 1e-6);
  EXPECT_NEAR(PriorChi2(tracked, Matrix6d::Zero(), prior, 10.0), 9.0, 1e-6);
}

// The sanity check refuses a tracked pose too far from the prior (here: any step, with a bound of
// ~0), says why, and leaves the prior and no information; off (0), the same frame is accepted.
TEST(MapTracker, RefusesAPoseFarFromThePriorAndSaysWhy) {
  const auto scene = TrackerScene();
  const auto prior = Prior(scene.truth, 0.5, 2.0 * M_PI / 180.0);
  TrackerOptions strict;
  strict.max_prior_chi2 = 1e-6;
  const TrackingSummary refused =
      MapTracker(strict, Cameras(scene.rig)).Track(scene.frame_ptrs, scene.camera_of_frame, prior, scene.landmarks);
  EXPECT_FALSE(refused.success);
  EXPECT_EQ(refused.reason.rfind("the tracked pose disagrees with the prior: chi2 ", 0), 0u) << refused.reason;
  EXPECT_NE(refused.reason.find(" m, "), std::string::npos) << refused.reason;
  EXPECT_GT(refused.prior_chi2, 1e-6);
  EXPECT_GT(refused.inliers, 300);  // the pose itself was found
  EXPECT_TRUE(refused.T_MB.isApprox(prior.pose));
  EXPECT_TRUE(refused.information.isZero());
  TrackerOptions off;
  off.max_prior_chi2 = 0;
  const TrackingSummary accepted =
      MapTracker(off, Cameras(scene.rig)).Track(scene.frame_ptrs, scene.camera_of_frame, prior, scene.landmarks);
  EXPECT_TRUE(accepted.success) << accepted.reason;
  EXPECT_EQ(accepted.prior_chi2, 0.0);
  // The default bound accepts it: the prior's covariance covers its offset.
  const TrackingSummary by_default = MapTracker(TrackerOptions(), Cameras(scene.rig))
                                         .Track(scene.frame_ptrs, scene.camera_of_frame, prior, scene.landmarks);
  EXPECT_TRUE(by_default.success) << by_default.reason;
  EXPECT_GT(by_default.prior_chi2, 0.0);
  EXPECT_LT(by_default.prior_chi2, TrackerOptions().max_prior_chi2);
  TrackerOptions bad;
  bad.max_prior_chi2 = -1;
  std::string error;
  EXPECT_FALSE(bad.IsValid(&error));
  EXPECT_EQ(error.rfind("max_prior_chi2", 0), 0u) << error;
  bad = TrackerOptions();
  bad.information_scale = 0.5;
  EXPECT_FALSE(bad.IsValid(&error));
  EXPECT_EQ(error.rfind("information_scale", 0), 0u) << error;
}

// Landmarks described by another extractor are never matched, and the reason says so.
TEST(MapTracker, LandmarksOfAnotherDescriptorKindAreNotMatchedAndTheReasonSaysSo) {
  auto scene = TrackerScene();
  const auto prior = Prior(scene.truth, 0.5, 2.0 * M_PI / 180.0);
  const MapTracker tracker(TrackerOptions(), Cameras(scene.rig));
  std::vector<CameraFrame> frames;
  for (const CameraFrame* f : scene.frame_ptrs) frames.push_back(*f);
  std::vector<const CameraFrame*> ptrs;
  for (auto& f : frames) {
    f.descriptor_kind = DescriptorKind::kFastBrief;
    ptrs.push_back(&f);
  }
  auto landmarks = scene.landmarks;
  for (auto& l : landmarks) l.descriptor_kind = DescriptorKind::kOrb;
  TrackingSummary s = tracker.Track(ptrs, scene.camera_of_frame, prior, landmarks);
  EXPECT_FALSE(s.success);
  EXPECT_EQ(s.reason,
            "the map's landmarks near the prior hold 'orb' descriptors, the frames 'fast_brief' ones "
            "(features.detector): localize with the detector that built the map");
  // The same kind, or landmarks of a map that did not record it: tracked as before.
  for (auto& l : landmarks) l.descriptor_kind = DescriptorKind::kFastBrief;
  s = tracker.Track(ptrs, scene.camera_of_frame, prior, landmarks);
  EXPECT_TRUE(s.success) << s.reason;
  for (auto& l : landmarks) l.descriptor_kind = DescriptorKind::kUnknown;
  s = tracker.Track(ptrs, scene.camera_of_frame, prior, landmarks);
  EXPECT_TRUE(s.success) << s.reason;
  // Half the map of another kind: only the comparable half is matched.
  for (std::size_t i = 0; i < landmarks.size(); ++i)
    landmarks[i].descriptor_kind = i % 2 ? DescriptorKind::kOrb : DescriptorKind::kFastBrief;
  const TrackingSummary half = tracker.Track(ptrs, scene.camera_of_frame, prior, landmarks);
  EXPECT_TRUE(half.success) << half.reason;
  for (const auto& m : half.inlier_matches) EXPECT_EQ(m.landmark % 2, 0) << "an 'orb' landmark was matched";
}

TEST(MapTracker, RansacRejectsWrongLandmarkPositions) {
  const auto scene = TrackerScene();
  // Move 30 % of the map landmarks by metres: their matches must become outliers, the pose stay.
  auto corrupted = scene.landmarks;
  for (size_t i = 0; i < corrupted.size(); i += 3) corrupted[i].position += Eigen::Vector3d(0.0, 0.0, 1.5);
  const auto prior = Prior(scene.truth, 0.3, 1.0 * M_PI / 180.0);
  // Without the seed stage every landmark is matched in the prior's wide windows, so the moved
  // ones are matched too and RANSAC has to reject them; with it (default) they must not survive.
  TrackerOptions unseeded;
  unseeded.seed_landmarks = 1000000;
  for (const TrackerOptions& options : {unseeded, TrackerOptions()}) {
    const MapTracker tracker(options, Cameras(scene.rig));
    const TrackingSummary s = tracker.Track(scene.frame_ptrs, scene.camera_of_frame, prior, corrupted);
    ASSERT_TRUE(s.success) << s.BriefReport();
    EXPECT_LT((s.T_MB.translation() - scene.truth.translation()).norm(), 0.05);
    int corrupted_inliers = 0;
    for (const auto& m : s.inlier_matches) corrupted_inliers += m.landmark % 3 == 0;
    EXPECT_LT(corrupted_inliers, s.inliers / 50) << s.BriefReport();
    if (options.seed_landmarks == unseeded.seed_landmarks) {
      EXPECT_LT(s.inliers, 0.8 * s.matched);
    }
  }
}

TEST(MapTracker, ReportsWhyItFails) {
  const auto scene = TrackerScene();
  const MapTracker tracker(TrackerOptions(), Cameras(scene.rig));
  const auto prior = Prior(scene.truth, 0.3, 0.01);
  TrackingSummary s = tracker.Track(scene.frame_ptrs, scene.camera_of_frame, prior, {});
  EXPECT_FALSE(s.success);
  EXPECT_EQ(s.reason, "no map landmarks near the prior");
  // Landmarks whose descriptors match nothing: candidates but no matches.
  auto foreign = testing::StreetLandmarks(4000, 99);
  s = tracker.Track(scene.frame_ptrs, scene.camera_of_frame, prior, foreign);
  EXPECT_FALSE(s.success);
  EXPECT_GT(s.candidates, 0);
  EXPECT_LT(s.matched, 10);
  EXPECT_EQ(s.reason, "too few descriptor matches");
  EXPECT_NE(s.BriefReport().find("failed"), std::string::npos);
  // Only 3 landmarks in the map (seen by up to 3 cameras each): fewer than the paper's 10.
  std::vector<VisualLandmark> few;
  for (const auto& lm : scene.landmarks) {
    const Eigen::Vector3d p_C = scene.rig.cameras[0].T_BC.inverse() * (scene.truth.inverse() * lm.position);
    if (p_C.z() > 3 && few.size() < 3) few.push_back(lm);
  }
  s = tracker.Track(scene.frame_ptrs, scene.camera_of_frame, prior, few);
  EXPECT_FALSE(s.success);
  EXPECT_LE(s.matched, 9);
  EXPECT_EQ(s.reason, "too few descriptor matches");
}

TEST(ReprojectionError, JacobiansMatchNumericalDifferences) {
  const SensorRig rig = testing::SurroundRig();
  const Camera camera(rig.cameras[1]);
  const Pose T_MB = Pose::FromXYZRPY(1, 2, 0.3, 0.02, 0.01, 0.5);
  const Eigen::Vector3d p_C(0.5, -0.3, 6.0);
  const Eigen::Vector3d p_M = T_MB * (camera.T_BC() * p_C);
  Eigen::Vector2d uv;
  ASSERT_TRUE(camera.Project(p_C, &uv));
  std::unique_ptr<ceres::CostFunction> cost(internal::ReprojectionError::Create(
      camera.intrinsics(), camera.T_BC(), p_M, uv + Eigen::Vector2d(1.5, -0.5), 1.0));
  PoseParameters params(T_MB);
  std::string log;
  EXPECT_TRUE(JacobiansMatchNumerical(cost.get(), &params, &log)) << log;
  double residual[2];
  ASSERT_TRUE(cost->Evaluate(params.blocks, residual, nullptr));
  EXPECT_NEAR(residual[0], -1.5, 1e-9);
  EXPECT_NEAR(residual[1], 0.5, 1e-9);
  // Behind the camera the cost still evaluates (large and finite), so a graph solve goes on.
  std::unique_ptr<ceres::CostFunction> behind(internal::ReprojectionError::Create(
      camera.intrinsics(), camera.T_BC(), T_MB * (camera.T_BC() * Eigen::Vector3d(0.5, 0.2, -3.0)), uv, 1.0));
  ASSERT_TRUE(behind->Evaluate(params.blocks, residual, nullptr));
  EXPECT_TRUE(std::isfinite(residual[0]) && std::isfinite(residual[1]));
  EXPECT_GT(std::hypot(residual[0], residual[1]), 50.0);
}

TEST(PoseError, JacobiansMatchNumericalDifferencesAndTheSquareRootIsExact) {
  const Pose T_est = Pose::FromXYZRPY(1, 2, 0.3, 0.02, 0.01, 0.5);
  Eigen::Matrix<double, 6, 6> A = Eigen::Matrix<double, 6, 6>::Random();
  Matrix6d H = A * A.transpose() + Matrix6d::Identity();
  H.bottomRightCorner<3, 3>() *= 100.0;
  const Matrix6d S = internal::PoseError::Sqrt(H);
  EXPECT_LT((S.transpose() * S - H).norm(), 1e-9 * H.norm());
  // A rank-deficient information (nothing along x) keeps its zero direction.
  Matrix6d degenerate = H;
  degenerate.row(0).setZero();
  degenerate.col(0).setZero();
  const Matrix6d Sd = internal::PoseError::Sqrt(degenerate);
  EXPECT_LT((Sd * Vector6d::Unit(0)).norm(), 1e-9);

  std::unique_ptr<ceres::CostFunction> cost(internal::PoseError::Create(T_est, H));
  const Pose T = T_est.Boxplus((Vector6d() << 0.1, -0.2, 0.05, 0.01, -0.03, 0.02).finished());
  PoseParameters params(T);
  std::string log;
  EXPECT_TRUE(JacobiansMatchNumerical(cost.get(), &params, &log)) << log;
  // The residual is S * (T boxminus T_est).
  Eigen::Matrix<double, 6, 1> r;
  ASSERT_TRUE(cost->Evaluate(params.blocks, r.data(), nullptr));
  EXPECT_LT((r - S * T.Boxminus(T_est)).norm(), 1e-9);
}

TEST(ReprojectionError, AnalyticJacobiansEqualAutoDiff) {
  // Both camera models (the surround rig's fisheye, and a KITTI-like pinhole with radial-
  // tangential distortion), random poses and points, a quaternion 1e-3 off unit length, and a
  // point behind the camera (the clamped depth).
  CameraModel pinhole;
  pinhole.name = "pinhole";
  pinhole.type = CameraModel::Type::kPinholeRadTan;
  pinhole.width = 1242;
  pinhole.height = 375;
  pinhole.fx = pinhole.fy = 718.9;
  pinhole.cx = 607.2;
  pinhole.cy = 185.2;
  pinhole.distortion = {-0.37, 0.2, 0.001, -0.0005, -0.07};
  pinhole.T_BC = Pose::FromXYZRPY(1.2, -0.3, 1.6, -M_PI / 2, 0.0, -M_PI / 2);
  std::vector<CameraModel> models = testing::SurroundRig().cameras;
  models.push_back(pinhole);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  int compared = 0;
  for (const CameraModel& model : models) {
    const Camera camera(model);
    for (int trial = 0; trial < 20; ++trial) {
      const Pose T_MB = Pose::FromXYZRPY(5 * U(rng), 5 * U(rng), U(rng), 0.1 * U(rng), 0.1 * U(rng),
                                         M_PI * U(rng));
      const double depth = trial == 19 ? -2.0 : 4.0 + 3.0 * (U(rng) + 1.0);
      const Eigen::Vector3d p_C(0.4 * depth * U(rng), 0.2 * depth * U(rng), depth);
      const Eigen::Vector3d p_M = T_MB * (camera.T_BC() * p_C);
      const Eigen::Vector2d uv(model.cx + 50 * U(rng), model.cy + 30 * U(rng));
      std::unique_ptr<ceres::CostFunction> analytic(
          internal::ReprojectionError::Create(camera.intrinsics(), camera.T_BC(), p_M, uv, 0.7));
      std::unique_ptr<ceres::CostFunction> autodiff(internal::ReprojectionError::CreateAutoDiff(
          camera.intrinsics(), camera.T_BC(), p_M, uv, 0.7));
      Eigen::Vector4d q(T_MB.rotation().x(), T_MB.rotation().y(), T_MB.rotation().z(),
                        T_MB.rotation().w());
      if (trial % 5 == 4) q *= 1.001;  // the solver's quaternion between two manifold steps
      double p[3] = {T_MB.translation().x(), T_MB.translation().y(), T_MB.translation().z()};
      const double* params[2] = {p, q.data()};
      double r_a[2], r_d[2], Jp_a[6], Jq_a[8], Jp_d[6], Jq_d[8];
      double* J_a[2] = {Jp_a, Jq_a};
      double* J_d[2] = {Jp_d, Jq_d};
      ASSERT_TRUE(analytic->Evaluate(params, r_a, J_a));
      ASSERT_TRUE(autodiff->Evaluate(params, r_d, J_d));
      double scale = 1.0;
      for (double v : Jq_d) scale = std::max(scale, std::abs(v));
      for (int i = 0; i < 2; ++i) EXPECT_NEAR(r_a[i], r_d[i], 1e-9 * (1 + std::abs(r_d[i])));
      for (int i = 0; i < 6; ++i) EXPECT_NEAR(Jp_a[i], Jp_d[i], 1e-9 * scale) << model.name << " " << i;
      for (int i = 0; i < 8; ++i) EXPECT_NEAR(Jq_a[i], Jq_d[i], 1e-9 * scale) << model.name << " " << i;
      // Residual only (the plain-double path), and one Jacobian only, give the same numbers.
      double r_only[2];
      ASSERT_TRUE(analytic->Evaluate(params, r_only, nullptr));
      EXPECT_NEAR(r_only[0], r_a[0], 1e-12 * (1 + std::abs(r_a[0])));
      EXPECT_NEAR(r_only[1], r_a[1], 1e-12 * (1 + std::abs(r_a[1])));
      double Jq_only[8];
      double* J_q_only[2] = {nullptr, Jq_only};
      ASSERT_TRUE(analytic->Evaluate(params, r_only, J_q_only));
      for (int i = 0; i < 8; ++i) EXPECT_EQ(Jq_only[i], Jq_a[i]);
      ++compared;
    }
  }
  EXPECT_EQ(compared, 100);
}

TEST(ReprojectionError, CeresOnTheConstraintsAgreesWithTheTracker) {
  const auto scene = TrackerScene(600, 0.5);
  const MapTracker tracker(TrackerOptions(), Cameras(scene.rig));
  const auto prior = Prior(scene.truth, 0.3, 1.0 * M_PI / 180.0);
  const TrackingSummary s = tracker.Track(scene.frame_ptrs, scene.camera_of_frame, prior, scene.landmarks);
  ASSERT_TRUE(s.success);
  double p[3] = {prior.pose.translation().x(), prior.pose.translation().y(), prior.pose.translation().z()};
  Eigen::Quaterniond q0 = prior.pose.rotation();
  double q[4] = {q0.x(), q0.y(), q0.z(), q0.w()};
  ceres::Problem problem;
  for (const auto& m : s.inlier_matches) {
    const Camera& cam = tracker.cameras()[m.camera];
    const Keypoint& kp = scene.frames[m.camera].keypoints[m.keypoint];
    problem.AddResidualBlock(internal::ReprojectionError::Create(cam.intrinsics(), cam.T_BC(),
                                                                 scene.landmarks[m.landmark].position,
                                                                 {kp.x, kp.y}, 1.0),
                             new ceres::HuberLoss(2.0), p, q);
  }
  problem.SetManifold(q, new ceres::EigenQuaternionManifold);
  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  ASSERT_TRUE(summary.IsSolutionUsable());
  // The tracker refines on a spread subset of the inliers: the same optimum within millimetres.
  EXPECT_LT((Eigen::Vector3d(p[0], p[1], p[2]) - s.T_MB.translation()).norm(), 1e-2);
  const Eigen::Quaterniond qs(q[3], q[0], q[1], q[2]);
  EXPECT_LT(LogSO3(qs.conjugate() * s.T_MB.rotation()).norm(), 5e-4);
  EXPECT_LT((Eigen::Vector3d(p[0], p[1], p[2]) - scene.truth.translation()).norm(), 0.02);
}

}  // namespace
}  // namespace mozard::visual
