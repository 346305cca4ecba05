#include "mozard/visual/global_match.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "mozard/core/config.h"
#include "mozard/visual/features.h"

namespace mozard::visual {

bool GlobalMatchOptions::IsValid(std::string* error) const {
  auto fail = [&](const char* m) { return (*error = m, false); };
  if (!(min_radius_m > 0)) return fail("min_radius_m: must be > 0");
  if (!(max_radius_m >= min_radius_m)) return fail("max_radius_m: must be >= min_radius_m");
  if (max_hamming < 1 || max_hamming > 256) return fail("max_hamming: must be in [1, 256]");
  if (!(ratio > 0 && ratio <= 1)) return fail("ratio: must be in (0, 1]");
  if (ransac_iterations < 10) return fail("ransac_iterations: must be >= 10");
  if (!(ransac_threshold_px > 0)) return fail("ransac_threshold_px: must be > 0");
  if (min_inliers < 6) return fail("min_inliers: must be >= 6");
  if (!(max_rival_ratio > 0 && max_rival_ratio <= 1)) return fail("max_rival_ratio: must be in (0, 1]");
  if (!(min_interval_s >= 0)) return fail("min_interval_s: must be >= 0");
  return true;
}

void ReadOptions(config::Section& s, GlobalMatchOptions* o) {
  s.Get("enabled", &o->enabled);
  s.Get("min_radius_m", &o->min_radius_m);
  s.Get("max_radius_m", &o->max_radius_m);
  s.Get("max_hamming", &o->max_hamming);
  s.Get("ratio", &o->ratio);
  s.Get("ransac_iterations", &o->ransac_iterations);
  s.Get("ransac_threshold_px", &o->ransac_threshold_px);
  s.Get("min_inliers", &o->min_inliers);
  s.Get("max_rival_ratio", &o->max_rival_ratio);
  s.Get("min_interval_s", &o->min_interval_s);
  s.Validate([&](std::string* e) { return o->IsValid(e); });
}

namespace {

/// sum J^T J / sigma^2 of the inlier observations at T_MB, with J the pixel's derivative w.r.t.
/// the body pose in the pose.h convention (as MapTracker's search windows project the prior).
Matrix6d Information(const std::vector<Camera>& cameras, const std::vector<VisualLandmark>& landmarks,
                     const std::vector<LandmarkMatch>& inliers, const Pose& T_MB, double sigma_px) {
  Matrix6d info = Matrix6d::Zero();
  const Pose T_BM = T_MB.inverse();
  for (const LandmarkMatch& m : inliers) {
    const Camera& camera = cameras[m.camera];
    const Pose T_CB = camera.T_BC().inverse();
    const Eigen::Vector3d p_B = T_BM * landmarks[m.landmark].position;
    const Eigen::Vector3d p_C = T_CB * p_B;
    Eigen::Vector2d uv;
    Eigen::Matrix<double, 2, 3> Jc;
    if (!camera.Project(p_C, &uv, &Jc)) continue;
    Eigen::Matrix<double, 3, 6> Jb;
    Jb.leftCols<3>() = -Eigen::Matrix3d::Identity();
    Jb.rightCols<3>() = Skew(p_B);
    const Eigen::Matrix<double, 2, 6> J = Jc * T_CB.rotationMatrix() * Jb;
    info += J.transpose() * J / (sigma_px * sigma_px);
  }
  return 0.5 * (info + info.transpose());
}

}  // namespace

GlobalMatchResult MatchWithoutPose(const GlobalMatchOptions& o, const MapTracker& tracker,
                                   const std::vector<const CameraFrame*>& frames,
                                   const std::vector<int>& camera_of_frame,
                                   const std::vector<VisualLandmark>& landmarks) {
  GlobalMatchResult result;
  result.landmarks = static_cast<int>(landmarks.size());
  if (landmarks.empty()) {
    result.reason = "no map landmarks around the position hint";
    return result;
  }
  const std::vector<Camera>& cameras = tracker.cameras();
  // 1. Each keypoint's best landmark by descriptor alone (ratio test over all of them).
  std::vector<const CameraFrame*> by_camera(cameras.size(), nullptr);
  std::vector<LandmarkMatch> matches;
  for (size_t f = 0; f < frames.size(); ++f) {
    const CameraFrame& frame = *frames[f];
    by_camera[camera_of_frame[f]] = &frame;
    const int bytes = frame.descriptor_bytes;
    for (size_t k = 0; k < frame.keypoints.size(); ++k) {
      const std::uint8_t* d = frame.descriptors.data() + k * static_cast<size_t>(bytes);
      int best = 1 << 20, second = 1 << 20, best_l = -1;
      for (size_t l = 0; l < landmarks.size(); ++l) {
        const VisualLandmark& lm = landmarks[l];
        if (lm.descriptor_bytes != bytes || lm.descriptors.empty() ||
            !DescriptorKindsComparable(lm.descriptor_kind, frame.descriptor_kind))
          continue;
        const int dist = MinHammingDistance(
            d, lm.descriptors.data(), static_cast<int>(lm.descriptors.size()) / bytes, bytes);
        if (dist < best) {
          second = best;
          best = dist;
          best_l = static_cast<int>(l);
        } else if (dist < second) {
          second = dist;
        }
      }
      if (best_l < 0 || best > o.max_hamming || (second < (1 << 20) && best >= o.ratio * second)) continue;
      matches.push_back({camera_of_frame[f], static_cast<int>(k), best_l, best});
    }
  }
  result.matches = static_cast<int>(matches.size());
  // 2. Multi-camera RANSAC (P3P in one camera, scored on all), without a prior.
  Pose best_pose;
  std::vector<int> inliers;
  if (!tracker.EstimateFromMatches(by_camera, landmarks, matches, Pose(), o.ransac_iterations,
                                   &best_pose, &inliers) ||
      static_cast<int>(inliers.size()) < 6) {
    result.reason = "the descriptor matches give no pose (" + std::to_string(result.matches) +
                    " matches)";
    return result;
  }
  result.ransac_inliers = static_cast<int>(inliers.size());
  // A rival: the best pose of the matches the first one does not explain.
  {
    std::vector<char> used(matches.size(), 0);
    for (int i : inliers) used[i] = 1;
    std::vector<LandmarkMatch> rest;
    for (size_t i = 0; i < matches.size(); ++i)
      if (!used[i]) rest.push_back(matches[i]);
    Pose rival_pose;
    std::vector<int> rival_inliers;
    if (rest.size() >= 6 && tracker.EstimateFromMatches(by_camera, landmarks, rest, Pose(),
                                                        o.ransac_iterations, &rival_pose,
                                                        &rival_inliers)) {
      const Pose d = best_pose.inverse() * rival_pose;
      const double angle = 2.0 * std::acos(std::min(1.0, std::abs(d.rotation().w())));
      if (d.translation().norm() > 2.0 || angle > 10.0 * M_PI / 180.0) {
        result.rival_inliers = static_cast<int>(rival_inliers.size());
      }
    }
  }
  char text[200];
  if (result.rival_inliers > o.max_rival_ratio * result.ransac_inliers) {
    std::snprintf(text, sizeof(text),
                  "ambiguous: a second pose explains %d of the matches the best one (%d) does not",
                  result.rival_inliers, result.ransac_inliers);
    result.reason = text;
    return result;
  }
  // 2. The windowed multi-camera tracking from that pose decides.
  PoseWithCovariance seed;
  seed.pose = best_pose;
  Vector6d sigma;
  sigma << 0.5, 0.5, 0.5, 0.035, 0.035, 0.035;
  seed.covariance = sigma.cwiseAbs2().asDiagonal();
  result.tracking = tracker.Track(frames, camera_of_frame, seed, landmarks);
  const TrackingSummary& t = result.tracking;
  if (!t.success || t.inliers < o.min_inliers) {
    std::snprintf(text, sizeof(text), "the global pose (%d RANSAC inliers) tracks %d inliers < %d%s%s",
                  result.ransac_inliers, t.inliers, o.min_inliers, t.reason.empty() ? "" : ": ",
                  t.reason.c_str());
    result.reason = text;
    return result;
  }
  result.T_MB = t.T_MB;
  result.information = Information(cameras, landmarks, t.inlier_matches, t.T_MB,
                                   tracker.options().pixel_sigma);
  result.success = true;
  std::snprintf(text, sizeof(text),
                "global match: %d landmarks, %d descriptor matches, %d RANSAC inliers (rival %d), "
                "%d inliers tracked",
                result.landmarks, result.matches, result.ransac_inliers, result.rival_inliers,
                t.inliers);
  result.reason = text;
  return result;
}

}  // namespace mozard::visual
