#include "mozard/visual/map_tracker.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <sstream>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>

#include "mozard/core/config.h"
#include "mozard/visual/features.h"

namespace mozard::visual {

bool TrackerOptions::IsValid(std::string* error) const {
  if (!(max_landmark_range_m > 0)) return (*error = "max_landmark_range_m: must be > 0", false);
  if (!(window_sigmas > 0)) return (*error = "window_sigmas: must be > 0", false);
  if (!(min_window_px > 0)) return (*error = "min_window_px: must be > 0", false);
  if (!(max_window_px >= min_window_px))
    return (*error = "max_window_px: must be >= min_window_px", false);
  if (max_hamming < 1) return (*error = "max_hamming: must be >= 1", false);
  if (!(ratio > 0 && ratio <= 1)) return (*error = "ratio: must be in (0, 1]", false);
  if (!(ransac_threshold_px > 0)) return (*error = "ransac_threshold_px: must be > 0", false);
  if (ransac_max_iterations < 1) return (*error = "ransac_max_iterations: must be >= 1", false);
  if (!(ransac_confidence > 0 && ransac_confidence < 1))
    return (*error = "ransac_confidence: must be in (0, 1)", false);
  if (!(pixel_sigma > 0)) return (*error = "pixel_sigma: must be > 0", false);
  if (!(huber_px > 0)) return (*error = "huber_px: must be > 0", false);
  if (refine_iterations < 1) return (*error = "refine_iterations: must be >= 1", false);
  if (min_inliers < 4) return (*error = "min_inliers: must be >= 4 (a pose needs them)", false);
  return true;
}

void ReadOptions(config::Section& s, TrackerOptions* o) {
  s.Get("max_landmark_range_m", &o->max_landmark_range_m);
  s.Get("window_sigmas", &o->window_sigmas);
  s.Get("min_window_px", &o->min_window_px);
  s.Get("max_window_px", &o->max_window_px);
  s.Get("max_hamming", &o->max_hamming);
  s.Get("ratio", &o->ratio);
  s.Get("ransac_threshold_px", &o->ransac_threshold_px);
  s.Get("ransac_max_iterations", &o->ransac_max_iterations);
  s.Get("ransac_confidence", &o->ransac_confidence);
  s.Get("pixel_sigma", &o->pixel_sigma);
  s.Get("huber_px", &o->huber_px);
  s.Get("refine_iterations", &o->refine_iterations);
  s.Get("min_inliers", &o->min_inliers);
  s.Validate([&](std::string* e) { return o->IsValid(e); });
}

std::string TrackingSummary::BriefReport() const {
  std::ostringstream s;
  s << (success ? "localized" : "failed") << ": " << landmarks << " landmarks, " << candidates
    << " candidates, " << matched << " matched, " << inliers << " inliers";
  if (success) s << ", rms " << final_rms_px << " px";
  if (!reason.empty()) s << " (" << reason << ")";
  return s.str();
}

namespace {

// Keypoints of one frame bucketed in a regular grid (compressed rows) for window queries.
class KeypointGrid {
 public:
  static constexpr float kCell = 32.0f;

  KeypointGrid(const CameraFrame& frame, int width, int height)
      : cols_(std::max(1, static_cast<int>(std::ceil(width / kCell)))),
        rows_(std::max(1, static_cast<int>(std::ceil(height / kCell)))),
        start_(static_cast<size_t>(cols_) * rows_ + 1, 0) {
    const int n = static_cast<int>(frame.keypoints.size());
    std::vector<int> cell(n);
    for (int i = 0; i < n; ++i) {
      cell[i] = CellOf(frame.keypoints[i].x, frame.keypoints[i].y);
      ++start_[cell[i] + 1];
    }
    std::partial_sum(start_.begin(), start_.end(), start_.begin());
    index_.resize(n);
    std::vector<int> fill(start_.begin(), start_.end() - 1);
    for (int i = 0; i < n; ++i) index_[fill[cell[i]]++] = i;
  }

  template <typename F>
  void ForEachNear(double u, double v, double radius, F&& f) const {
    const int c0 = std::max(0, static_cast<int>((u - radius) / kCell));
    const int c1 = std::min(cols_ - 1, static_cast<int>((u + radius) / kCell));
    const int r0 = std::max(0, static_cast<int>((v - radius) / kCell));
    const int r1 = std::min(rows_ - 1, static_cast<int>((v + radius) / kCell));
    for (int r = r0; r <= r1; ++r)
      for (int c = c0; c <= c1; ++c) {
        const int cell = r * cols_ + c;
        for (int k = start_[cell]; k < start_[cell + 1]; ++k) f(index_[k]);
      }
  }

 private:
  int CellOf(float x, float y) const {
    const int c = std::clamp(static_cast<int>(x / kCell), 0, cols_ - 1);
    const int r = std::clamp(static_cast<int>(y / kCell), 0, rows_ - 1);
    return r * cols_ + c;
  }
  int cols_, rows_;
  std::vector<int> start_;
  std::vector<int> index_;
};

// A correspondence ready for pose estimation.
struct Correspondence {
  int camera;
  Eigen::Vector3d p_M;
  Eigen::Vector2d uv;
  Eigen::Vector2d normalized;  // undistorted x/z, y/z (valid when has_normalized)
  bool has_normalized;
};

// Squared reprojection error of a correspondence under the body pose; +inf when not projectable.
double SquaredError(const std::vector<Camera>& cameras, const std::vector<Pose>& T_CB,
                    const Pose& T_BM, const Correspondence& c) {
  const Eigen::Vector3d p_C = T_CB[c.camera] * (T_BM * c.p_M);
  Eigen::Vector2d uv;
  if (!cameras[c.camera].Project(p_C, &uv)) return std::numeric_limits<double>::infinity();
  return (uv - c.uv).squaredNorm();
}

int CountInliers(const std::vector<Camera>& cameras, const std::vector<Pose>& T_CB, const Pose& T_MB,
                 const std::vector<Correspondence>& all, const std::vector<int>& subset,
                 double threshold2) {
  const Pose T_BM = T_MB.inverse();
  int n = 0;
  for (int i : subset) n += SquaredError(cameras, T_CB, T_BM, all[i]) < threshold2;
  return n;
}

// Iteratively reweighted Gauss-Newton (Huber) of T_MB over the given correspondences of all
// cameras, with the right body-frame perturbation of pose.h. Returns false when degenerate.
bool RefinePose(const std::vector<Camera>& cameras, const std::vector<Pose>& T_CB,
                const std::vector<Correspondence>& all, const std::vector<int>& use, double huber_px,
                int iterations, Pose* T_MB) {
  for (int it = 0; it < iterations; ++it) {
    Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
    Eigen::Matrix<double, 6, 1> g = Eigen::Matrix<double, 6, 1>::Zero();
    const Pose T_BM = T_MB->inverse();
    int used = 0;
    for (int i : use) {
      const Correspondence& c = all[i];
      const Eigen::Vector3d p_B = T_BM * c.p_M;
      const Pose& T = T_CB[c.camera];
      const Eigen::Vector3d p_C = T * p_B;
      Eigen::Vector2d uv;
      Eigen::Matrix<double, 2, 3> Jc;
      if (!cameras[c.camera].Project(p_C, &uv, &Jc)) continue;
      const Eigen::Vector2d r = uv - c.uv;
      // p_B(delta) = Exp(phi)^T (p_B - rho)  =>  dp_B/d[rho phi] = [-I, Skew(p_B)].
      Eigen::Matrix<double, 3, 6> Jb;
      Jb.leftCols<3>() = -Eigen::Matrix3d::Identity();
      Jb.rightCols<3>() = Skew(p_B);
      const Eigen::Matrix<double, 2, 6> J = Jc * T.rotationMatrix() * Jb;
      const double e = r.norm();
      const double w = e <= huber_px ? 1.0 : huber_px / e;
      H.noalias() += w * J.transpose() * J;
      g.noalias() += w * J.transpose() * r;
      ++used;
    }
    if (used < 4) return false;
    const Eigen::Matrix<double, 6, 1> delta = H.ldlt().solve(-g);
    if (!delta.allFinite()) return false;
    *T_MB = T_MB->Boxplus(delta);
    if (delta.head<3>().norm() < 1e-6 && delta.tail<3>().norm() < 1e-7) break;
  }
  return true;
}

}  // namespace

MapTracker::MapTracker(const TrackerOptions& options, std::vector<Camera> cameras)
    : options_(options), cameras_(std::move(cameras)) {}

int MapTracker::CameraIndex(const std::string& name) const {
  for (size_t i = 0; i < cameras_.size(); ++i)
    if (cameras_[i].name() == name) return static_cast<int>(i);
  return -1;
}

TrackingSummary MapTracker::Track(const std::vector<const CameraFrame*>& frames,
                                  const std::vector<int>& camera_of_frame,
                                  const PoseWithCovariance& prior,
                                  const std::vector<VisualLandmark>& landmarks) const {
  const TrackerOptions& o = options_;
  TrackingSummary summary;
  summary.T_MB = prior.pose;
  summary.landmarks = static_cast<int>(landmarks.size());
  if (landmarks.empty()) {
    summary.reason = "no map landmarks near the prior";
    return summary;
  }

  // 1. Project every landmark into every camera with the prior; match in the search window.
  std::vector<Pose> T_CB(cameras_.size());
  for (size_t c = 0; c < cameras_.size(); ++c) T_CB[c] = cameras_[c].T_BC().inverse();
  const Pose T_BM = prior.pose.inverse();
  const Eigen::Matrix<double, 6, 6>& Sigma = prior.covariance;
  const double range2 = o.max_landmark_range_m * o.max_landmark_range_m;

  struct Candidate {
    int landmark, keypoint, distance;
  };
  std::vector<Correspondence> correspondences;
  for (size_t f = 0; f < frames.size(); ++f) {
    const CameraFrame& frame = *frames[f];
    const int cam = camera_of_frame[f];
    const Camera& camera = cameras_[cam];
    if (frame.keypoints.empty()) continue;
    const int bytes = frame.descriptor_bytes;
    const KeypointGrid grid(frame, camera.model().width, camera.model().height);
    const Eigen::Matrix3d R_CB = T_CB[cam].rotationMatrix();
    // Best landmark per keypoint (a keypoint observes at most one landmark).
    std::vector<Candidate> best_for_keypoint(frame.keypoints.size(), {-1, -1, 1 << 20});
    for (size_t l = 0; l < landmarks.size(); ++l) {
      const VisualLandmark& lm = landmarks[l];
      if (lm.descriptor_bytes != bytes || lm.descriptors.empty()) continue;
      const Eigen::Vector3d p_B = T_BM * lm.position;
      const Eigen::Vector3d p_C = R_CB * p_B + T_CB[cam].translation();
      if (p_C.z() <= 0.1 || p_C.squaredNorm() > range2) continue;
      Eigen::Vector2d uv;
      Eigen::Matrix<double, 2, 3> Jc;
      if (!camera.Project(p_C, &uv, &Jc) || !camera.InImage(uv)) continue;
      ++summary.candidates;
      Eigen::Matrix<double, 3, 6> Jb;
      Jb.leftCols<3>() = -Eigen::Matrix3d::Identity();
      Jb.rightCols<3>() = Skew(p_B);
      const Eigen::Matrix<double, 2, 6> J = Jc * R_CB * Jb;
      const Eigen::Matrix2d S = J * Sigma * J.transpose();
      // Largest eigenvalue of the 2x2 projected covariance.
      const double tr = S.trace(), det = S.determinant();
      const double lambda = 0.5 * tr + std::sqrt(std::max(0.0, 0.25 * tr * tr - det));
      const double radius =
          std::clamp(o.window_sigmas * std::sqrt(std::max(0.0, lambda)), o.min_window_px, o.max_window_px);
      const double radius2 = radius * radius;
      int best = 1 << 20, second = 1 << 20, best_k = -1;
      const int n_desc = static_cast<int>(lm.descriptors.size()) / bytes;
      grid.ForEachNear(uv.x(), uv.y(), radius, [&](int k) {
        const Keypoint& kp = frame.keypoints[k];
        const double du = kp.x - uv.x(), dv = kp.y - uv.y();
        if (du * du + dv * dv > radius2) return;
        const std::uint8_t* d = frame.descriptors.data() + static_cast<size_t>(k) * bytes;
        int dist = 1 << 20;
        for (int j = 0; j < n_desc; ++j)
          dist = std::min(dist, HammingDistance(d, lm.descriptors.data() + j * bytes, bytes));
        if (dist < best) {
          second = best;
          best = dist;
          best_k = k;
        } else if (dist < second) {
          second = dist;
        }
      });
      if (best_k < 0 || best > o.max_hamming) continue;
      if (second < (1 << 20) && best >= o.ratio * second) continue;
      Candidate& slot = best_for_keypoint[best_k];
      if (best < slot.distance) slot = {static_cast<int>(l), best_k, best};
    }
    for (const Candidate& c : best_for_keypoint) {
      if (c.landmark < 0) continue;
      summary.matches.push_back({cam, c.keypoint, c.landmark, c.distance});
      Correspondence corr;
      corr.camera = cam;
      corr.p_M = landmarks[c.landmark].position;
      corr.uv = Eigen::Vector2d(frame.keypoints[c.keypoint].x, frame.keypoints[c.keypoint].y);
      Eigen::Vector3d bearing;
      corr.has_normalized = camera.Unproject(corr.uv, &bearing) && bearing.z() > 0.2;
      if (corr.has_normalized) corr.normalized = bearing.head<2>() / bearing.z();
      correspondences.push_back(corr);
    }
  }
  summary.matched = static_cast<int>(correspondences.size());
  if (summary.matched < o.min_inliers) {
    summary.reason = summary.candidates == 0 ? "no landmark projects into the images"
                                             : "too few descriptor matches";
    return summary;
  }

  // 2. Multi-camera RANSAC: P3P hypotheses from one camera at a time, scored on all cameras
  //    (on a fixed random subset for speed); the prior is the first hypothesis.
  std::mt19937 rng(12345);
  const int n = static_cast<int>(correspondences.size());
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), rng);
  const std::vector<int> subset(order.begin(), order.begin() + std::min(n, 200));
  const double threshold2 = o.ransac_threshold_px * o.ransac_threshold_px;

  std::vector<std::vector<int>> by_camera(cameras_.size());
  for (int i = 0; i < n; ++i)
    if (correspondences[i].has_normalized) by_camera[correspondences[i].camera].push_back(i);
  std::vector<int> sample_cameras;  // weighted by their correspondence count
  for (size_t c = 0; c < by_camera.size(); ++c)
    if (by_camera[c].size() >= 4)
      sample_cameras.insert(sample_cameras.end(), by_camera[c].size(), static_cast<int>(c));

  Pose best_pose = prior.pose;
  int best_score = CountInliers(cameras_, T_CB, prior.pose, correspondences, subset, threshold2);
  int needed = o.ransac_max_iterations;
  int iteration = 0;
  const cv::Matx33d K_identity = cv::Matx33d::eye();
  for (; iteration < std::min(needed, o.ransac_max_iterations) && !sample_cameras.empty(); ++iteration) {
    const int cam = sample_cameras[rng() % sample_cameras.size()];
    const std::vector<int>& pool = by_camera[cam];
    int pick[3];
    for (int k = 0; k < 3; ++k) {
      bool fresh;
      do {
        pick[k] = pool[rng() % pool.size()];
        fresh = true;
        for (int j = 0; j < k; ++j) fresh &= pick[j] != pick[k];
      } while (!fresh);
    }
    std::vector<cv::Point3d> object;
    std::vector<cv::Point2d> image;
    const Eigen::Vector3d origin = correspondences[pick[0]].p_M;  // conditioning
    for (int k : pick) {
      const Eigen::Vector3d p = correspondences[k].p_M - origin;
      object.emplace_back(p.x(), p.y(), p.z());
      image.emplace_back(correspondences[k].normalized.x(), correspondences[k].normalized.y());
    }
    std::vector<cv::Mat> rvecs, tvecs;
    int solutions = 0;
    try {
      solutions = cv::solveP3P(object, image, K_identity, cv::noArray(), rvecs, tvecs, cv::SOLVEPNP_P3P);
    } catch (const cv::Exception&) {
      continue;
    }
    for (int s = 0; s < solutions; ++s) {
      cv::Matx33d R;
      cv::Rodrigues(rvecs[s], R);
      Eigen::Matrix3d R_CO;
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) R_CO(r, c) = R(r, c);
      const Eigen::Vector3d t_CO(tvecs[s].at<double>(0), tvecs[s].at<double>(1), tvecs[s].at<double>(2));
      if (!R_CO.allFinite() || !t_CO.allFinite()) continue;
      // T_CM = T_CO * T_OM with T_OM a pure translation by -origin.
      const Pose T_CM(Eigen::Quaterniond(R_CO).normalized(), t_CO - R_CO * origin);
      const Pose T_MB = T_CM.inverse() * T_CB[cam];
      const int score = CountInliers(cameras_, T_CB, T_MB, correspondences, subset, threshold2);
      if (score > best_score) {
        best_score = score;
        best_pose = T_MB;
        const double w = static_cast<double>(score) / subset.size();
        const double p_good = std::max(1e-9, std::min(1.0 - 1e-9, w * w * w));
        needed = static_cast<int>(std::ceil(std::log(1.0 - o.ransac_confidence) / std::log(1.0 - p_good)));
      }
    }
  }
  summary.ransac_iterations = iteration;

  // 3. Joint refinement over all cameras on the inliers, twice (re-selecting the inliers).
  Pose pose = best_pose;
  std::vector<int> inliers;
  auto select_inliers = [&](const Pose& T_MB, double t2) {
    const Pose T_BM_local = T_MB.inverse();
    inliers.clear();
    for (int i = 0; i < n; ++i)
      if (SquaredError(cameras_, T_CB, T_BM_local, correspondences[i]) < t2) inliers.push_back(i);
  };
  select_inliers(pose, 4.0 * threshold2);
  for (int round = 0; round < 2; ++round) {
    if (static_cast<int>(inliers.size()) < 4) break;
    if (!RefinePose(cameras_, T_CB, correspondences, inliers, o.huber_px, o.refine_iterations, &pose)) {
      summary.reason = "pose optimization is degenerate";
      return summary;
    }
    select_inliers(pose, round == 0 ? 2.0 * threshold2 : threshold2);
  }
  double sum2 = 0;
  const Pose T_BM_final = pose.inverse();
  for (int i : inliers) sum2 += SquaredError(cameras_, T_CB, T_BM_final, correspondences[i]);
  summary.inliers = static_cast<int>(inliers.size());
  summary.final_rms_px = inliers.empty() ? 0.0 : std::sqrt(sum2 / inliers.size());
  for (int i : inliers) summary.inlier_matches.push_back(summary.matches[i]);
  if (summary.inliers < o.min_inliers) {
    summary.reason = "too few inliers after pose optimization";
    return summary;
  }
  summary.T_MB = pose;
  summary.success = true;
  return summary;
}

}  // namespace mozard::visual
