#include "mozard/visual/map_tracker.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <sstream>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>

#include "mozard/core/config.h"
#include "mozard/core/linalg.h"
#include "mozard/visual/features.h"
#include "stage_clock.h"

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
  if (max_refine_points < 10) return (*error = "max_refine_points: must be >= 10", false);
  if (seed_landmarks < 10) return (*error = "seed_landmarks: must be >= 10", false);
  if (!(refined_window_px > 0)) return (*error = "refined_window_px: must be > 0", false);
  if (min_inliers < 4) return (*error = "min_inliers: must be >= 4 (a pose needs them)", false);
  if (!(max_prior_chi2 >= 0)) return (*error = "max_prior_chi2: must be >= 0 (0: no check)", false);
  if (!(information_scale >= 1)) return (*error = "information_scale: must be >= 1", false);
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
  s.Get("max_refine_points", &o->max_refine_points);
  s.Get("seed_landmarks", &o->seed_landmarks);
  s.Get("refined_window_px", &o->refined_window_px);
  s.Get("min_inliers", &o->min_inliers);
  s.Get("max_prior_chi2", &o->max_prior_chi2);
  s.Get("information_scale", &o->information_scale);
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

// Keypoints of one frame bucketed in a regular grid (compressed rows) for window queries; the
// coordinates are stored in cell order next to the indices, so a window scan reads memory in order.
class KeypointGrid {
 public:
  static constexpr float kCell = 16.0f;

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
    xs_.resize(n);
    ys_.resize(n);
    std::vector<int> fill(start_.begin(), start_.end() - 1);
    for (int i = 0; i < n; ++i) {
      const int slot = fill[cell[i]]++;
      index_[slot] = i;
      xs_[slot] = frame.keypoints[i].x;
      ys_[slot] = frame.keypoints[i].y;
    }
  }

  /// Calls f(keypoint index) for every keypoint within `radius` of (u, v).
  template <typename F>
  void ForEachWithin(float u, float v, float radius, F&& f) const {
    const float r2 = radius * radius;
    const int c0 = std::max(0, static_cast<int>((u - radius) / kCell));
    const int c1 = std::min(cols_ - 1, static_cast<int>((u + radius) / kCell));
    const int r0 = std::max(0, static_cast<int>((v - radius) / kCell));
    const int r1 = std::min(rows_ - 1, static_cast<int>((v + radius) / kCell));
    for (int r = r0; r <= r1; ++r) {
      // Cells of one row are contiguous in the compressed layout.
      const int begin = start_[r * cols_ + c0], end = start_[r * cols_ + c1 + 1];
      for (int k = begin; k < end; ++k) {
        const float du = xs_[k] - u, dv = ys_[k] - v;
        if (du * du + dv * dv <= r2) f(index_[k]);
      }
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
  std::vector<float> xs_, ys_;
};

// A correspondence ready for pose estimation.
struct Correspondence {
  int camera;
  Eigen::Vector3d p_M;
  Eigen::Vector2d uv;
  Eigen::Vector2d normalized = Eigen::Vector2d::Zero();  // undistorted x/z, y/z
  bool has_normalized = false;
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

// The Huber-weighted normal equations H = sum w J^T J, g = sum w J^T r of the reprojection errors
// of `use` at T_MB, in the right body-frame perturbation [rho phi] of pose.h. Returns how many
// correspondences were projectable.
int NormalEquations(const std::vector<Camera>& cameras, const std::vector<Pose>& T_CB,
                    const std::vector<Correspondence>& all, const std::vector<int>& use,
                    double huber_px, const Pose& T_MB, Matrix6d* H, Vector6d* g) {
  H->setZero();
  g->setZero();
  const Pose T_BM = T_MB.inverse();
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
    H->noalias() += w * J.transpose() * J;
    g->noalias() += w * J.transpose() * r;
    ++used;
  }
  return used;
}

// Iteratively reweighted Gauss-Newton (Huber) of T_MB over the given correspondences of all
// cameras, with the right body-frame perturbation of pose.h. Returns false when degenerate.
bool RefinePose(const std::vector<Camera>& cameras, const std::vector<Pose>& T_CB,
                const std::vector<Correspondence>& all, const std::vector<int>& use, double huber_px,
                int iterations, Pose* T_MB) {
  for (int it = 0; it < iterations; ++it) {
    Matrix6d H;
    Vector6d g;
    if (NormalEquations(cameras, T_CB, all, use, huber_px, *T_MB, &H, &g) < 4) return false;
    const Vector6d delta = H.ldlt().solve(-g);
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

namespace {

// The matches of one pass and their geometry.
struct Matching {
  std::vector<LandmarkMatch> matches;
  std::vector<Correspondence> correspondences;  // same order as matches
  int candidates = 0;
};

// Projects the landmarks (every `stride`-th) into every frame with T_MB and matches them to the
// keypoints in a window: from `covariance` (3 sigma of the projected pose uncertainty, clamped),
// or of `fixed_radius` pixels when covariance is null.
void MatchLandmarks(const TrackerOptions& o, const std::vector<Camera>& cameras,
                    const std::vector<Pose>& T_CB, const std::vector<const CameraFrame*>& frames,
                    const std::vector<int>& camera_of_frame, const std::vector<KeypointGrid>& grids,
                    const Pose& T_MB, const Matrix6d* covariance, double fixed_radius,
                    const std::vector<VisualLandmark>& landmarks, size_t stride, Matching* out) {
  struct Candidate {
    int landmark, keypoint, distance;
  };
  const Pose T_BM = T_MB.inverse();
  const double range2 = o.max_landmark_range_m * o.max_landmark_range_m;
  std::vector<Candidate> best_for_keypoint;
  std::vector<Eigen::Vector3d> p_B_of(landmarks.size());  // landmarks in B, once for all cameras
  for (size_t l = 0; l < landmarks.size(); l += stride) p_B_of[l] = T_BM * landmarks[l].position;
  for (size_t f = 0; f < frames.size(); ++f) {
    const CameraFrame& frame = *frames[f];
    const int cam = camera_of_frame[f];
    const Camera& camera = cameras[cam];
    if (frame.keypoints.empty()) continue;
    const int bytes = frame.descriptor_bytes;
    const KeypointGrid& grid = grids[f];
    const Eigen::Matrix3d R_CB = T_CB[cam].rotationMatrix();
    const Eigen::Vector3d t_CB = T_CB[cam].translation();
    // Best landmark per keypoint (a keypoint observes at most one landmark).
    best_for_keypoint.assign(frame.keypoints.size(), {-1, -1, 1 << 20});
    for (size_t l = 0; l < landmarks.size(); l += stride) {
      const VisualLandmark& lm = landmarks[l];
      if (lm.descriptor_bytes != bytes || lm.descriptors.empty() ||
          !DescriptorKindsComparable(lm.descriptor_kind, frame.descriptor_kind))
        continue;
      const Eigen::Vector3d& p_B = p_B_of[l];
      const Eigen::Vector3d p_C = R_CB * p_B + t_CB;
      if (p_C.z() <= 0.1 || p_C.squaredNorm() > range2) continue;
      Eigen::Vector2d uv;
      double radius = fixed_radius;
      if (covariance) {
        Eigen::Matrix<double, 2, 3> Jc;
        if (!camera.Project(p_C, &uv, &Jc) || !camera.InImage(uv)) continue;
        Eigen::Matrix<double, 3, 6> Jb;
        Jb.leftCols<3>() = -Eigen::Matrix3d::Identity();
        Jb.rightCols<3>() = Skew(p_B);
        const Eigen::Matrix<double, 2, 6> J = Jc * R_CB * Jb;
        const Eigen::Matrix2d S = J * (*covariance) * J.transpose();
        // Largest eigenvalue of the 2x2 projected covariance.
        const double tr = S.trace(), det = S.determinant();
        const double lambda = 0.5 * tr + std::sqrt(std::max(0.0, 0.25 * tr * tr - det));
        radius = std::clamp(o.window_sigmas * std::sqrt(std::max(0.0, lambda)), o.min_window_px,
                            o.max_window_px);
      } else if (!camera.Project(p_C, &uv) || !camera.InImage(uv)) {
        continue;
      }
      ++out->candidates;
      int best = 1 << 20, second = 1 << 20, best_k = -1;
      const int n_desc = static_cast<int>(lm.descriptors.size()) / bytes;
      grid.ForEachWithin(static_cast<float>(uv.x()), static_cast<float>(uv.y()),
                         static_cast<float>(radius), [&](int k) {
        const std::uint8_t* d = frame.descriptors.data() + static_cast<size_t>(k) * bytes;
        const int dist = MinHammingDistance(d, lm.descriptors.data(), n_desc, bytes);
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
      out->matches.push_back({cam, c.keypoint, c.landmark, c.distance});
      Correspondence corr;
      corr.camera = cam;
      corr.p_M = landmarks[c.landmark].position;
      corr.uv = Eigen::Vector2d(frame.keypoints[c.keypoint].x, frame.keypoints[c.keypoint].y);
      corr.has_normalized = false;  // computed by EstimatePose when it samples
      out->correspondences.push_back(corr);
    }
  }
}

// Multi-camera RANSAC (P3P hypotheses from one camera at a time, scored on all cameras on a
// fixed random subset; `initial` is the first hypothesis), then joint Huber Gauss-Newton over
// all cameras on the inliers, twice, re-selecting the inliers. False when degenerate.
bool EstimatePose(const TrackerOptions& o, const std::vector<Camera>& cameras,
                  const std::vector<Pose>& T_CB, std::vector<Correspondence>& corr,
                  const Pose& initial, Pose* pose, std::vector<int>* inliers, int* iterations) {
  std::mt19937 rng(12345);
  const int n = static_cast<int>(corr.size());
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), rng);
  const std::vector<int> subset(order.begin(), order.begin() + std::min(n, 200));
  const double threshold2 = o.ransac_threshold_px * o.ransac_threshold_px;

  auto iterations_needed = [&](int score) {
    if (score >= static_cast<int>(subset.size())) return 0;  // all consistent: nothing to gain
    const double w = static_cast<double>(score) / std::max<size_t>(1, subset.size());
    const double p_good = std::clamp(w * w * w, 1e-9, 1.0 - 1e-9);
    // Clamped before the cast: with no inlier yet the quotient is ~7e9, beyond int (the cast was
    // undefined and came out negative: no iteration ran when the start explained nothing).
    const double n = std::ceil(std::log(1.0 - o.ransac_confidence) / std::log(1.0 - p_good));
    return static_cast<int>(std::min(n, 1e9));
  };
  Pose best_pose = initial;
  int best_score = CountInliers(cameras, T_CB, initial, corr, subset, threshold2);
  int needed = iterations_needed(best_score);

  // Undistorted coordinates for the P3P samples, only when there will be samples.
  std::vector<std::vector<int>> by_camera(cameras.size());
  if (needed > 0) {
    for (int i = 0; i < n; ++i) {
      Eigen::Vector3d bearing;
      corr[i].has_normalized = cameras[corr[i].camera].Unproject(corr[i].uv, &bearing) && bearing.z() > 0.2;
      if (corr[i].has_normalized) {
        corr[i].normalized = bearing.head<2>() / bearing.z();
        by_camera[corr[i].camera].push_back(i);
      }
    }
  }
  std::vector<int> sample_cameras;  // weighted by their correspondence count
  for (size_t c = 0; c < by_camera.size(); ++c)
    if (by_camera[c].size() >= 4)
      sample_cameras.insert(sample_cameras.end(), by_camera[c].size(), static_cast<int>(c));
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
    const Eigen::Vector3d origin = corr[pick[0]].p_M;  // conditioning
    for (int k : pick) {
      const Eigen::Vector3d p = corr[k].p_M - origin;
      object.emplace_back(p.x(), p.y(), p.z());
      image.emplace_back(corr[k].normalized.x(), corr[k].normalized.y());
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
      const int score = CountInliers(cameras, T_CB, T_MB, corr, subset, threshold2);
      if (score > best_score) {
        best_score = score;
        best_pose = T_MB;
        needed = iterations_needed(score);
      }
    }
  }
  *iterations = iteration;

  Pose current = best_pose;
  auto select_inliers = [&](const Pose& T_MB, double t2) {
    const Pose T_BM = T_MB.inverse();
    inliers->clear();
    for (int i = 0; i < n; ++i)
      if (SquaredError(cameras, T_CB, T_BM, corr[i]) < t2) inliers->push_back(i);
  };
  select_inliers(current, 4.0 * threshold2);
  for (int round = 0; round < 2; ++round) {
    if (static_cast<int>(inliers->size()) < 4) break;
    // The optimization runs on an evenly spread subset when there are many inliers.
    std::vector<int> use;
    const size_t step = std::max<size_t>(1, inliers->size() / static_cast<size_t>(o.max_refine_points));
    for (size_t i = 0; i < inliers->size(); i += step) use.push_back((*inliers)[i]);
    if (!RefinePose(cameras, T_CB, corr, use, o.huber_px, o.refine_iterations, &current)) return false;
    select_inliers(current, round == 0 ? 2.0 * threshold2 : threshold2);
  }
  *pose = current;
  return true;
}

}  // namespace

bool MapTracker::EstimateFromMatches(const std::vector<const CameraFrame*>& frames,
                                     const std::vector<VisualLandmark>& landmarks,
                                     const std::vector<LandmarkMatch>& matches, const Pose& initial,
                                     int ransac_iterations, Pose* T_MB,
                                     std::vector<int>* inliers) const {
  inliers->clear();
  if (matches.size() < 4) return false;
  std::vector<Pose> T_CB(cameras_.size());
  for (size_t c = 0; c < cameras_.size(); ++c) T_CB[c] = cameras_[c].T_BC().inverse();
  // `frames` is indexed by camera here: frames[m.camera] holds m's keypoint.
  std::vector<Correspondence> corr;
  corr.reserve(matches.size());
  for (const LandmarkMatch& m : matches) {
    Correspondence c;
    c.camera = m.camera;
    c.p_M = landmarks[m.landmark].position;
    const Keypoint& kp = frames[m.camera]->keypoints[m.keypoint];
    c.uv = Eigen::Vector2d(kp.x, kp.y);
    corr.push_back(c);
  }
  TrackerOptions o = options_;
  o.ransac_max_iterations = ransac_iterations;
  int iterations = 0;
  return EstimatePose(o, cameras_, T_CB, corr, initial, T_MB, inliers, &iterations);
}

double PriorChi2(const Pose& tracked, const Matrix6d& information, const PoseWithCovariance& prior,
                 double information_scale) {
  const Vector6d delta = tracked.Boxminus(prior.pose);
  Matrix6d S = prior.covariance;
  const Matrix6d scaled = information / information_scale;
  if (linalg::IsPositiveDefinite(scaled)) S += linalg::Inverse(scaled);
  return linalg::IsPositiveDefinite(S) ? delta.dot(linalg::Inverse(S) * delta) : 0.0;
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
  {
    // Descriptors of another extractor never match: say so instead of "too few matches".
    DescriptorKind frame_kind = DescriptorKind::kUnknown;
    for (const CameraFrame* f : frames)
      if (!f->keypoints.empty()) frame_kind = f->descriptor_kind;
    DescriptorKind other = DescriptorKind::kUnknown;
    bool any_comparable = false;
    for (const VisualLandmark& lm : landmarks) {
      if (DescriptorKindsComparable(lm.descriptor_kind, frame_kind)) {
        any_comparable = true;
        break;
      }
      other = lm.descriptor_kind;
    }
    if (!any_comparable) {
      summary.reason = std::string("the map's landmarks near the prior hold '") + DescriptorKindName(other) +
                       "' descriptors, the frames '" + DescriptorKindName(frame_kind) +
                       "' ones (features.detector): localize with the detector that built the map";
      return summary;
    }
  }
  const internal::StageClock match_clock;
  std::vector<Pose> T_CB(cameras_.size());
  for (size_t c = 0; c < cameras_.size(); ++c) T_CB[c] = cameras_[c].T_BC().inverse();
  std::vector<KeypointGrid> grids;
  grids.reserve(frames.size());
  for (size_t f = 0; f < frames.size(); ++f) {
    const CameraModel& m = cameras_[camera_of_frame[f]].model();
    grids.emplace_back(*frames[f], m.width, m.height);
  }

  // 1. Seed: a subset of the landmarks matched in the prior's search windows gives a first pose
  //    (skipped when the map is small). Then all landmarks are matched in small windows around
  //    their projection with that pose. Without a seed pose, all are matched with the prior's
  //    windows.
  Pose start = prior.pose;
  bool seeded = false;
  const size_t stride =
      std::max<size_t>(1, landmarks.size() / static_cast<size_t>(std::max(1, o.seed_landmarks)));
  if (stride > 1) {
    Matching seed;
    MatchLandmarks(o, cameras_, T_CB, frames, camera_of_frame, grids, prior.pose, &prior.covariance, 0.0,
                   landmarks, stride, &seed);
    summary.match_cpu_ms += match_clock.Cpu();
    const internal::StageClock pose_clock;
    std::vector<int> seed_inliers;
    int iterations = 0;
    Pose seed_pose;
    if (static_cast<int>(seed.correspondences.size()) >= o.min_inliers &&
        EstimatePose(o, cameras_, T_CB, seed.correspondences, prior.pose, &seed_pose, &seed_inliers,
                     &iterations) &&
        static_cast<int>(seed_inliers.size()) >= o.min_inliers) {
      start = seed_pose;
      seeded = true;
      summary.seeded = true;
    }
    summary.ransac_iterations += iterations;
    summary.pose_cpu_ms += pose_clock.Cpu();
  } else {
    summary.match_cpu_ms += match_clock.Cpu();
  }
  // 2. Robust pose over all cameras, then the paper's criterion. When the seeded pass fails
  //    (a poor seed pose puts the small windows beside the keypoints), it is retried once with
  //    the prior's windows.
  auto match_and_estimate = [&](bool use_seed) {
    summary.inlier_matches.clear();
    summary.information.setZero();
    summary.inliers = 0;
    summary.final_rms_px = 0.0;
    const internal::StageClock pass_match_clock;
    Matching all;
    MatchLandmarks(o, cameras_, T_CB, frames, camera_of_frame, grids, use_seed ? start : prior.pose,
                   use_seed ? nullptr : &prior.covariance, o.refined_window_px, landmarks, 1, &all);
    summary.match_cpu_ms += pass_match_clock.Cpu();
    const internal::StageClock pass_pose_clock;
    struct AddPoseTime {  // on every return below
      const internal::StageClock& clock;
      double* total;
      ~AddPoseTime() { *total += clock.Cpu(); }
    } add_pose_time{pass_pose_clock, &summary.pose_cpu_ms};
    summary.candidates = all.candidates;
    summary.matched = static_cast<int>(all.matches.size());
    summary.matches = std::move(all.matches);
    if (summary.matched < o.min_inliers) {
      summary.reason = summary.candidates == 0 ? "no landmark projects into the images"
                                               : "too few descriptor matches";
      return false;
    }
    Pose pose;
    std::vector<int> inliers;
    int iterations = 0;
    const bool ok = EstimatePose(o, cameras_, T_CB, all.correspondences, use_seed ? start : prior.pose,
                                 &pose, &inliers, &iterations);
    summary.ransac_iterations += iterations;
    if (!ok) {
      summary.reason = "pose optimization is degenerate";
      return false;
    }
    double sum2 = 0;
    const Pose T_BM = pose.inverse();
    for (int i : inliers) sum2 += SquaredError(cameras_, T_CB, T_BM, all.correspondences[i]);
    summary.inliers = static_cast<int>(inliers.size());
    summary.final_rms_px = inliers.empty() ? 0.0 : std::sqrt(sum2 / inliers.size());
    for (int i : inliers) summary.inlier_matches.push_back(summary.matches[i]);
    if (summary.inliers < o.min_inliers) {
      summary.reason = "too few inliers after pose optimization";
      return false;
    }
    summary.T_MB = pose;
    Vector6d gradient;
    NormalEquations(cameras_, T_CB, all.correspondences, inliers, o.huber_px, pose, &summary.information,
                    &gradient);
    summary.information /= o.pixel_sigma * o.pixel_sigma;
    summary.reason.clear();
    return true;
  };
  summary.success = match_and_estimate(seeded);
  if (!summary.success && seeded) {
    summary.seeded = false;
    summary.success = match_and_estimate(false);
  }
  if (summary.success && o.max_prior_chi2 > 0) {
    // 3. Sanity check: the correction must be plausible under the prior and the pose's own
    //    uncertainty (both in the prior's body frame, pose.h's convention).
    summary.prior_chi2 = PriorChi2(summary.T_MB, summary.information, prior, o.information_scale);
    if (summary.prior_chi2 > o.max_prior_chi2) {
      const Vector6d delta = summary.T_MB.Boxminus(prior.pose);
      std::ostringstream why;
      why.precision(3);
      why << "the tracked pose disagrees with the prior: chi2 " << summary.prior_chi2 << " > "
          << o.max_prior_chi2 << " (" << delta.head<3>().norm() << " m, "
          << delta.tail<3>().norm() * 180.0 / M_PI << " deg from the prior)";
      summary.reason = why.str();
      summary.success = false;
      summary.T_MB = prior.pose;
      summary.information.setZero();
    }
  }
  return summary;
}

}  // namespace mozard::visual
