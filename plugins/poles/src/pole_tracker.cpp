// Pole map-tracking: gated association, a planar rigid correction from pairs of poles, the
// sanity check and the constraint's information from the geometry (pole_tracker.h).
#include "mozard/poles/pole_tracker.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include <Eigen/Geometry>
#include <Eigen/LU>

#include "mozard/core/config.h"
#include "mozard/core/linalg.h"

namespace mozard::poles {
namespace {

bool Fail(std::string* error, const std::string& text) {
  if (error) *error = text;
  return false;
}

// A detection paired with a map pole inside the gate.
struct Pair {
  int detection = 0, pole = 0;
  Eigen::Vector2d predicted;  // the detection in M at the prior
  Eigen::Vector2d map;        // the map pole
  double d2 = 0;              // squared Mahalanobis distance
};

// A planar rigid correction in M: p -> R(theta) p + t.
struct Correction {
  double theta = 0;
  Eigen::Vector2d t = Eigen::Vector2d::Zero();
  Eigen::Vector2d Apply(const Eigen::Vector2d& p) const { return Eigen::Rotation2Dd(theta) * p + t; }
};

struct Score {
  int inliers = 0;
  double sse = 0;
};

// Inliers of a correction: per detection its best pair within inlier_m, each map pole once.
Score Evaluate(const Correction& c, const std::vector<Pair>& pairs, int detections, int poles, double inlier_m,
               std::vector<int>* chosen, std::vector<char>* used) {
  chosen->assign(detections, -1);
  std::vector<double> best(detections, inlier_m * inlier_m);
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    const double e2 = (c.Apply(pairs[k].predicted) - pairs[k].map).squaredNorm();
    if (e2 < best[pairs[k].detection]) best[pairs[k].detection] = e2, (*chosen)[pairs[k].detection] = static_cast<int>(k);
  }
  used->assign(poles, 0);
  Score s;
  for (int i = 0; i < detections; ++i) {
    const int k = (*chosen)[i];
    if (k < 0) continue;
    if ((*used)[pairs[k].pole]) {
      (*chosen)[i] = -1;
      continue;
    }
    (*used)[pairs[k].pole] = 1;
    ++s.inliers;
    s.sse += best[i];
  }
  return s;
}

// Least squares rigid fit of the chosen pairs (predicted -> map).
Correction Fit(const std::vector<Pair>& pairs, const std::vector<int>& chosen) {
  Eigen::Vector2d a = Eigen::Vector2d::Zero(), b = Eigen::Vector2d::Zero();
  int n = 0;
  for (int k : chosen)
    if (k >= 0) a += pairs[k].predicted, b += pairs[k].map, ++n;
  Correction c;
  if (n == 0) return c;
  a /= n, b /= n;
  double dot = 0, cross = 0;
  for (int k : chosen) {
    if (k < 0) continue;
    const Eigen::Vector2d p = pairs[k].predicted - a, q = pairs[k].map - b;
    dot += p.dot(q), cross += p.x() * q.y() - p.y() * q.x();
  }
  c.theta = n >= 2 ? std::atan2(cross, dot) : 0.0;
  c.t = b - Eigen::Rotation2Dd(c.theta) * a;
  return c;
}

std::string Fmt(double v, int precision = 2) {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(precision);
  s << v;
  return s.str();
}

}  // namespace

bool PoleTrackerOptions::IsValid(std::string* error) const {
  if (!(map_radius_m > 0 && map_radius_m <= 500)) return Fail(error, "map_radius_m: must be in (0, 500]");
  if (!(min_confidence >= 0 && min_confidence <= 1)) return Fail(error, "min_confidence: must be in [0, 1]");
  if (!(detection_sigma_m > 0)) return Fail(error, "detection_sigma_m: must be > 0");
  if (!(gate_chi2 > 0)) return Fail(error, "gate_chi2: must be > 0");
  if (!(prior_min_sigma_m >= 0)) return Fail(error, "prior_min_sigma_m: must be >= 0");
  if (!(prior_min_yaw_sigma_rad >= 0)) return Fail(error, "prior_min_yaw_sigma_deg: must be >= 0");
  if (!(prior_max_sigma_m > prior_min_sigma_m)) return Fail(error, "prior_max_sigma_m: must be > prior_min_sigma_m");
  if (!(inlier_m > 0)) return Fail(error, "inlier_m: must be > 0");
  if (!(max_pairs >= 2 && max_pairs <= 1000)) return Fail(error, "max_pairs: must be in [2, 1000]");
  if (!(min_inliers >= 2)) return Fail(error, "min_inliers: must be >= 2 (a planar pose needs two poles)");
  if (!(max_rms_m > 0)) return Fail(error, "max_rms_m: must be > 0");
  if (!(innovation_chi2 > 0)) return Fail(error, "innovation_chi2: must be > 0");
  if (!(rival_distance_m > 0)) return Fail(error, "rival_distance_m: must be > 0");
  if (!(rival_yaw_rad > 0)) return Fail(error, "rival_yaw_deg: must be > 0");
  if (!(rival_ratio > 0 && rival_ratio <= 1)) return Fail(error, "rival_ratio: must be in (0, 1]");
  if (!(max_sigma_m > 0)) return Fail(error, "max_sigma_m: must be > 0");
  if (!(degeneracy_length_m > 0)) return Fail(error, "degeneracy_length_m: must be > 0");
  if (!(information_scale > 0)) return Fail(error, "information_scale: must be > 0");
  return true;
}

void ReadOptions(config::Section& section, PoleTrackerOptions* o) {
  section.Get("map_radius_m", &o->map_radius_m);
  section.Get("min_confidence", &o->min_confidence);
  section.Get("detection_sigma_m", &o->detection_sigma_m);
  section.Get("gate_chi2", &o->gate_chi2);
  section.Get("prior_min_sigma_m", &o->prior_min_sigma_m);
  section.GetDegrees("prior_min_yaw_sigma_deg", &o->prior_min_yaw_sigma_rad);
  section.Get("prior_max_sigma_m", &o->prior_max_sigma_m);
  section.Get("inlier_m", &o->inlier_m);
  section.Get("max_pairs", &o->max_pairs);
  section.Get("min_inliers", &o->min_inliers);
  section.Get("max_rms_m", &o->max_rms_m);
  section.Get("innovation_chi2", &o->innovation_chi2);
  section.Get("rival_distance_m", &o->rival_distance_m);
  section.GetDegrees("rival_yaw_deg", &o->rival_yaw_rad);
  section.Get("rival_ratio", &o->rival_ratio);
  section.Get("max_sigma_m", &o->max_sigma_m);
  section.Get("degeneracy_length_m", &o->degeneracy_length_m);
  section.Get("information_scale", &o->information_scale);
  section.Validate([o](std::string* e) { return o->IsValid(e); });
}

plugin::FrameResult PoleTracker::Track(Stamp stamp, const std::vector<PoleDetection>& all_detections,
                                       const PoseWithCovariance& prior,
                                       const std::vector<PoleLandmark>& map) const {
  const PoleTrackerOptions& o = options_;
  plugin::FrameResult r;
  std::vector<const PoleDetection*> detections;
  for (const auto& d : all_detections)
    if (d.confidence >= o.min_confidence) detections.push_back(&d);
  const int n_det = static_cast<int>(detections.size());
  const int n_map = static_cast<int>(map.size());
  r.stats["detections"] = n_det;
  r.stats["map_poles"] = n_map;

  // 1. The prior's planar covariance (x, y, yaw in B), floored.
  Eigen::Matrix3d P;
  const int idx[3] = {0, 1, 5};
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) P(a, b) = prior.covariance(idx[a], idx[b]);
  const double floors[3] = {o.prior_min_sigma_m * o.prior_min_sigma_m, o.prior_min_sigma_m * o.prior_min_sigma_m,
                            o.prior_min_yaw_sigma_rad * o.prior_min_yaw_sigma_rad};
  for (int a = 0; a < 3; ++a) P(a, a) = std::max(P(a, a), floors[a]);
  if (!P.allFinite() || std::sqrt(std::max(P(0, 0), P(1, 1))) > o.prior_max_sigma_m) {
    r.reason = "prior too loose to track poles (sigma " + Fmt(std::sqrt(std::max(P(0, 0), P(1, 1)))) + " m > " +
               Fmt(o.prior_max_sigma_m) + " m)";
    return r;
  }
  if (n_det < o.min_inliers) {
    r.reason = std::to_string(n_det) + " poles detected, fewer than " + std::to_string(o.min_inliers);
    return r;
  }
  if (n_map < o.min_inliers) {
    r.reason = std::to_string(n_map) + " map poles near the prior, fewer than " + std::to_string(o.min_inliers);
    return r;
  }

  // 2. Gated pairs.
  const double yaw = prior.pose.yaw();
  const Eigen::Matrix2d Rz = Eigen::Rotation2Dd(yaw).toRotationMatrix();
  const Eigen::Vector2d t = prior.pose.translation().head<2>();
  std::vector<Pair> pairs;
  const double sd2 = o.detection_sigma_m * o.detection_sigma_m;
  for (int i = 0; i < n_det; ++i) {
    const Eigen::Vector2d p = detections[i]->position_B.head<2>();
    Eigen::Matrix<double, 2, 3> J;
    J.leftCols<2>() = Rz;
    J.col(2) = Rz * Eigen::Vector2d(-p.y(), p.x());
    const Eigen::Matrix2d S = J * P * J.transpose() + 2.0 * sd2 * Eigen::Matrix2d::Identity();
    const Eigen::Matrix2d Si = S.inverse();
    const Eigen::Vector2d predicted = t + Rz * p;
    const double reach2 = o.gate_chi2 * linalg::EigenvaluesSymmetric(S).maxCoeff();
    for (int j = 0; j < n_map; ++j) {
      const Eigen::Vector2d e = map[j].position_M.head<2>() - predicted;
      if (e.squaredNorm() > reach2) continue;
      const double d2 = e.dot(Si * e);
      if (d2 <= o.gate_chi2) pairs.push_back({i, j, predicted, map[j].position_M.head<2>(), d2});
    }
  }
  if (static_cast<int>(pairs.size()) > o.max_pairs) {
    std::nth_element(pairs.begin(), pairs.begin() + o.max_pairs, pairs.end(),
                     [](const Pair& a, const Pair& b) { return a.d2 < b.d2; });
    pairs.resize(o.max_pairs);
  }
  r.stats["pairs"] = static_cast<double>(pairs.size());
  if (static_cast<int>(pairs.size()) < o.min_inliers) {
    r.reason = std::to_string(pairs.size()) + " detection-map pairs inside the prior's gate, fewer than " +
               std::to_string(o.min_inliers);
    return r;
  }

  // 3. Hypotheses from every two pairs (and each pair alone, translation only).
  std::vector<int> chosen;
  std::vector<char> used;
  Correction best_c, rival_c;
  Score best, rival;
  std::vector<std::pair<Correction, Score>> hypotheses;
  const Eigen::Matrix3d P_inv = P.inverse();
  // The correction in B (x, y, yaw) and its chi-square against the prior.
  auto innovation_of = [&](const Correction& c, Eigen::Vector3d* delta_out) {
    Eigen::Vector3d delta;
    delta.head<2>() = Rz.transpose() * (c.Apply(t) - t);
    delta(2) = c.theta;
    if (delta_out) *delta_out = delta;
    return delta.dot(P_inv * delta);
  };
  int outside_gate = 0;  // the most inliers of a hypothesis the prior's gate excluded
  auto consider = [&](const Correction& c) {
    const Score s = Evaluate(c, pairs, n_det, n_map, o.inlier_m, &chosen, &used);
    if (s.inliers == 0) return;
    if (innovation_of(c, nullptr) > o.innovation_chi2) {
      outside_gate = std::max(outside_gate, s.inliers);
      return;
    }
    hypotheses.push_back({c, s});
    if (s.inliers > best.inliers || (s.inliers == best.inliers && s.sse < best.sse)) best = s, best_c = c;
  };
  for (std::size_t a = 0; a < pairs.size(); ++a) {
    consider(Correction{0.0, pairs[a].map - pairs[a].predicted});
    for (std::size_t b = a + 1; b < pairs.size(); ++b) {
      if (pairs[a].detection == pairs[b].detection || pairs[a].pole == pairs[b].pole) continue;
      const Eigen::Vector2d u = pairs[b].predicted - pairs[a].predicted, v = pairs[b].map - pairs[a].map;
      if (u.norm() < 1.0 || std::abs(u.norm() - v.norm()) > 2 * o.inlier_m) continue;
      Correction c;
      c.theta = WrapAngle(std::atan2(v.y(), v.x()) - std::atan2(u.y(), u.x()));
      const Eigen::Vector2d mp = 0.5 * (pairs[a].predicted + pairs[b].predicted);
      const Eigen::Vector2d mm = 0.5 * (pairs[a].map + pairs[b].map);
      c.t = mm - Eigen::Rotation2Dd(c.theta) * mp;
      consider(c);
    }
  }
  // Refit on the inliers (twice: the inliers may change once).
  for (int pass = 0; pass < 2 && best.inliers > 0; ++pass) {
    Evaluate(best_c, pairs, n_det, n_map, o.inlier_m, &chosen, &used);
    const Correction refit = Fit(pairs, chosen);
    const Score s = Evaluate(refit, pairs, n_det, n_map, o.inlier_m, &chosen, &used);
    if (s.inliers >= best.inliers) best = s, best_c = refit;
  }
  // The best rival: far from the winner (at the vehicle) and with the most inliers.
  for (const auto& [c, s] : hypotheses) {
    const double dist = (c.Apply(t) - best_c.Apply(t)).norm();
    const double dyaw = std::abs(WrapAngle(c.theta - best_c.theta));
    if ((dist > o.rival_distance_m || dyaw > o.rival_yaw_rad) && s.inliers > rival.inliers) rival = s, rival_c = c;
  }
  Evaluate(best_c, pairs, n_det, n_map, o.inlier_m, &chosen, &used);
  const double rms = best.inliers > 0 ? std::sqrt(best.sse / best.inliers) : 0.0;
  r.stats["inliers"] = best.inliers;
  r.stats["rms_m"] = rms;
  r.stats["rival_inliers"] = rival.inliers;
  r.stats["score"] = best.inliers;

  // The corrected pose and the correction in B.
  const Eigen::Vector2d t_new = best_c.Apply(t);
  Eigen::Vector3d delta;  // (x, y, yaw) in B
  const double innovation = innovation_of(best_c, &delta);
  r.stats["correction_m"] = delta.head<2>().norm();
  r.stats["correction_yaw_deg"] = delta(2) * 180.0 / M_PI;
  r.stats["innovation_chi2"] = innovation;

  // 4. Sanity check.
  if (best.inliers < o.min_inliers && outside_gate >= o.min_inliers) {
    r.reason = std::to_string(outside_gate) + " poles agree on a correction outside the prior's gate (chi2 > " +
               Fmt(o.innovation_chi2, 1) + "), " + std::to_string(best.inliers) + " inside it";
    r.stats["prior_disagreement"] = 1;
    return r;
  }
  if (best.inliers < o.min_inliers) {
    r.reason = std::to_string(best.inliers) + " poles agree on a pose, fewer than " + std::to_string(o.min_inliers) +
               " (" + std::to_string(n_det) + " detected, " + std::to_string(pairs.size()) + " pairs)";
    return r;
  }
  if (rms > o.max_rms_m) {
    r.reason = "poles do not fit: RMS " + Fmt(rms) + " m > " + Fmt(o.max_rms_m) + " m";
    return r;
  }
  if (innovation > o.innovation_chi2) {
    r.reason = "correction " + Fmt(delta.head<2>().norm()) + " m / " + Fmt(delta(2) * 180 / M_PI, 1) +
               " deg disagrees with the prior (chi2 " + Fmt(innovation, 1) + " > " + Fmt(o.innovation_chi2, 1) + ")";
    r.stats["prior_disagreement"] = 1;
    return r;
  }
  if (rival.inliers >= o.rival_ratio * best.inliers) {
    r.reason = "ambiguous: a rival correction " + Fmt((rival_c.Apply(t) - t_new).norm()) + " m away explains " +
               std::to_string(rival.inliers) + " of " + std::to_string(best.inliers) + " poles";
    return r;
  }

  // 5. Information from the geometry, in (x, y, yaw) of B at the corrected pose.
  Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
  for (int i = 0; i < n_det; ++i) {
    if (chosen[i] < 0) continue;
    const Eigen::Vector2d p = detections[i]->position_B.head<2>();
    const Eigen::Matrix2d R2 = Eigen::Rotation2Dd(yaw + best_c.theta).toRotationMatrix();
    Eigen::Matrix<double, 2, 3> J;
    J.leftCols<2>() = R2;
    J.col(2) = R2 * Eigen::Vector2d(-p.y(), p.x());
    H += J.transpose() * J / sd2;
  }
  const Eigen::Vector3d scale(1.0, 1.0, 1.0 / o.degeneracy_length_m);  // to (x, y, L yaw)
  const Eigen::Matrix3d Hs = scale.asDiagonal() * H * scale.asDiagonal();
  auto eig = linalg::EigenSymmetric(Eigen::Matrix3d(Hs));
  Eigen::Vector3d lambda = eig.values;
  std::string degenerate;
  const char* names[3] = {"x (along)", "y (lateral)", "yaw"};
  for (int k = 0; k < 3; ++k) {
    if (lambda(k) > 0 && 1.0 / std::sqrt(lambda(k)) <= o.max_sigma_m) continue;
    lambda(k) = 0;
    int dominant;
    eig.vectors.col(k).cwiseAbs().maxCoeff(&dominant);
    degenerate += std::string(degenerate.empty() ? "" : ", ") + names[dominant];
  }
  const Eigen::Matrix3d Hk = eig.vectors * lambda.asDiagonal() * eig.vectors.transpose();
  const Eigen::Matrix3d Hc = o.information_scale * (scale.cwiseInverse().asDiagonal() * Hk *
                                                    scale.cwiseInverse().asDiagonal());
  // Sigmas in the observed directions (pseudo-inverse).
  Eigen::Vector3d inv_lambda = Eigen::Vector3d::Zero();
  for (int k = 0; k < 3; ++k)
    if (lambda(k) > 0) inv_lambda(k) = 1.0 / lambda(k);
  const Eigen::Matrix3d Cs = eig.vectors * inv_lambda.asDiagonal() * eig.vectors.transpose();
  r.stats["sigma_x_m"] = std::sqrt(std::max(Cs(0, 0), 0.0));
  r.stats["sigma_y_m"] = std::sqrt(std::max(Cs(1, 1), 0.0));
  r.stats["sigma_yaw_deg"] = std::sqrt(std::max(Cs(2, 2), 0.0)) / o.degeneracy_length_m * 180.0 / M_PI;

  plugin::PoseConstraint c;
  c.stamp = stamp;
  const Eigen::Quaterniond q = Eigen::Quaterniond(Eigen::AngleAxisd(best_c.theta, Eigen::Vector3d::UnitZ())) *
                               prior.pose.rotation();
  c.T_MB = Pose(q.normalized(), Eigen::Vector3d(t_new.x(), t_new.y(), prior.pose.translation().z()));
  c.information.setZero();
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) c.information(idx[a], idx[b]) = Hc(a, b);
  r.constraints.poses.push_back(c);
  r.accepted = true;
  r.reason = std::to_string(best.inliers) + " poles, RMS " + Fmt(rms) + " m, correction " +
             Fmt(delta.head<2>().norm()) + " m" + (degenerate.empty() ? "" : "; unobserved: " + degenerate);
  return r;
}

}  // namespace mozard::poles
