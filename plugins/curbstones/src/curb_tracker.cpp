#include "mozard/curbstones/curb_tracker.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <numeric>


#include "mozard/core/config.h"
#include "mozard/core/linalg.h"
#include "pcl_ndt.h"

namespace mozard::curbstones {

struct CurbTracker::CacheEntry {
  VertexId key;
  ReferenceCloud cloud;
  NdtMap coarse_map;  ///< cells with the coarse sigma floor (first alignment)
  NdtMap map;         ///< cells for refinement, scores and information
  std::unique_ptr<PclNdt> pcl;  ///< only with NdtImplementation::kPcl
  HeightField heights;          ///< curb-top heights for the height alignment
  double curb_m = 0.0;          ///< ObservedCurbLength of the map cloud
};

namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

/// Planar part (x, y, yaw) of a 6-DoF correction.
PlanarCorrection ToPlanar(const Pose& A) {
  return {A.translation().x(), A.translation().y(), A.yaw()};
}

std::string DirectionName(const Eigen::Vector3d& v) {
  static const char* kNames[3] = {"body x", "body y", "yaw"};
  std::string name;
  for (int i = 0; i < 3; ++i) {
    if (std::abs(v[i]) < 0.3) continue;
    if (!name.empty()) name += " + ";
    name += kNames[i];
  }
  return name;
}

/// Keeps the (1 - ratio) best-scoring points.
std::vector<Eigen::Vector3f> BestPoints(const std::vector<Eigen::Vector3f>& points,
                                        const std::vector<double>& scores, double ratio) {
  const std::size_t keep =
      points.size() - static_cast<std::size_t>(std::floor(ratio * points.size()));
  std::vector<std::size_t> order(points.size());
  std::iota(order.begin(), order.end(), 0);
  std::nth_element(order.begin(), order.begin() + (keep > 0 ? keep - 1 : 0), order.end(),
                   [&](std::size_t a, std::size_t b) { return scores[a] > scores[b]; });
  order.resize(keep);
  std::sort(order.begin(), order.end());
  std::vector<Eigen::Vector3f> out;
  out.reserve(keep);
  for (std::size_t i : order) out.push_back(points[i]);
  return out;
}

}  // namespace

bool CurbTrackerOptions::IsValid(std::string* error) const {
  auto fail = [&](const char* message) { return (*error = message, false); };
  if (!(outlier_ratio >= 0.0 && outlier_ratio < 0.9)) return fail("outlier_ratio: must be in [0, 0.9)");
  if (!(coarse_min_sigma_m > 0.0)) return fail("coarse_min_sigma: must be > 0 m");
  if (!(coarse_epsilon > 0.0)) return fail("coarse_epsilon: must be > 0");
  if (!(information_scale > 0.0)) return fail("information_scale: must be > 0");
  if (!(degeneracy_ratio >= 0.0 && degeneracy_ratio < 1.0)) {
    return fail("degeneracy_ratio: must be in [0, 1)");
  }
  if (!(degeneracy_length_m > 0.0)) return fail("degeneracy_length: must be > 0 m");
  if (cache_size < 1) return fail("cache_size: must be >= 1");
  std::string sub;
  if (!ndt.IsValid(&sub)) return (*error = "ndt." + sub, false);
  if (!retrieval.IsValid(&sub)) return (*error = "retrieval." + sub, false);
  if (!sanity.IsValid(&sub)) return (*error = "sanity." + sub, false);
  if (!height.IsValid(&sub)) return (*error = "height." + sub, false);
  if (!ambiguity.IsValid(&sub)) return (*error = "ambiguity." + sub, false);
  return true;
}

void ReadOptions(config::Section& section, CurbTrackerOptions* options) {
  section.Get("outlier_ratio", &options->outlier_ratio);
  section.Get("coarse_min_sigma", &options->coarse_min_sigma_m);
  section.Get("coarse_epsilon", &options->coarse_epsilon);
  section.Get("information_scale", &options->information_scale);
  section.Get("degeneracy_ratio", &options->degeneracy_ratio);
  section.Get("degeneracy_length", &options->degeneracy_length_m);
  section.Get("cache_size", &options->cache_size);
  config::Section ndt = section.Child("ndt");
  std::string implementation =
      options->implementation == NdtImplementation::kPcl ? "pcl" : "ours";
  ndt.Get("implementation", &implementation);
  ndt.Validate([&](std::string* e) {
    if (implementation == "ours") {
      options->implementation = NdtImplementation::kOurs;
    } else if (implementation == "pcl") {
      options->implementation = NdtImplementation::kPcl;
    } else {
      *e = "implementation: must be 'ours' or 'pcl', is '" + implementation + "'";
      return false;
    }
    return true;
  });
  ReadOptions(ndt, &options->ndt);
  config::Section retrieval = section.Child("retrieval");
  ReadOptions(retrieval, &options->retrieval);
  config::Section sanity = section.Child("sanity");
  ReadOptions(sanity, &options->sanity);
  config::Section height = section.Child("height");
  ReadOptions(height, &options->height);
  config::Section ambiguity = section.Child("ambiguity");
  ReadOptions(ambiguity, &options->ambiguity);
  section.Validate([&](std::string* e) {
    // Sub-blocks validated above; here only this block's own keys.
    CurbTrackerOptions own = *options;
    own.ndt = NdtOptions();
    own.retrieval = ReferenceRetrievalOptions();
    own.sanity = SanityCheckOptions();
    own.height = HeightAlignmentOptions();
    own.ambiguity = AmbiguityOptions();
    return own.IsValid(e);
  });
}

ConstraintInformation PlanarInformationToConstraint(const Eigen::Matrix3d& planar_information,
                                                    const PlanarCorrection& c,
                                                    double degeneracy_ratio,
                                                    double degeneracy_length_m) {
  ConstraintInformation out;
  // (x, y, yaw) of A -> body-frame perturbation delta at T_est = T̂ A:
  // A Exp(delta) = (Rz(yaw + d_yaw), t + Rz(yaw) d_xy), so theta = theta0 + J delta.
  Eigen::Matrix3d J = Eigen::Matrix3d::Identity();
  J.topLeftCorner<2, 2>() << std::cos(c.yaw), -std::sin(c.yaw), std::sin(c.yaw), std::cos(c.yaw);
  Eigen::Matrix3d info = J.transpose() * planar_information * J;
  info = 0.5 * (info + info.transpose());

  // Degeneracy on a unit-consistent matrix: yaw expressed as displacement at a lever arm L.
  const Eigen::Vector3d d(1.0, 1.0, 1.0 / degeneracy_length_m);  // delta = D * delta_n
  const Eigen::Matrix3d normalized = d.asDiagonal() * info * d.asDiagonal();
  auto es = linalg::EigenSymmetric(Eigen::Matrix3d(normalized));
  Eigen::Vector3d lambda = es.values;  // ascending
  const double max_lambda = std::max(lambda[2], 0.0);
  out.weakest_eigen_ratio = max_lambda > 0.0 ? std::max(lambda[0], 0.0) / max_lambda : 0.0;
  out.weakest_direction = DirectionName(es.vectors.col(0));
  Eigen::Vector3d null_weight = Eigen::Vector3d::Zero();
  for (int i = 0; i < 3; ++i) {
    if (!(lambda[i] > degeneracy_ratio * max_lambda) || max_lambda <= 0.0) {
      lambda[i] = 0.0;
      ++out.degenerate_directions;
      null_weight += es.vectors.col(i).cwiseAbs2();
    }
  }
  for (int i = 0; i < 3; ++i) out.unobserved[i] = null_weight[i] > 0.5;
  const Eigen::Matrix3d clipped_n =
      es.vectors * lambda.asDiagonal() * es.vectors.transpose();
  const Eigen::Vector3d d_inv = d.cwiseInverse();
  const Eigen::Matrix3d clipped = d_inv.asDiagonal() * clipped_n * d_inv.asDiagonal();
  // Embed (rho_x, rho_y, phi_z) into [rho; phi]; z, roll and pitch stay unobserved (zero).
  const int index[3] = {0, 1, 5};
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) out.information(index[r], index[k]) = clipped(r, k);
  }
  return out;
}

CurbTracker::CurbTracker(const CurbTrackerOptions& options)
    : options_(options), retrieval_(options.retrieval), sanity_(options.sanity),
      ndt_(options.ndt), coarse_ndt_([&] {
        NdtOptions coarse = options.ndt;
        coarse.transformation_epsilon = options.coarse_epsilon;
        return coarse;
      }()) {}

CurbTracker::~CurbTracker() = default;

void CurbTracker::ClearCache() { cache_.clear(); }

const CurbTracker::CacheEntry* CurbTracker::Lookup(const Reference& reference,
                                                   const plugin::MapAccess& map, bool* hit,
                                                   std::string* error) {
  for (auto it = cache_.begin(); it != cache_.end(); ++it) {
    if ((*it)->key == reference.vertex.id) {
      cache_.splice(cache_.begin(), cache_, it);
      *hit = true;
      ++cache_hits_;
      return cache_.front().get();
    }
  }
  *hit = false;
  ++cache_misses_;
  auto entry = std::make_unique<CacheEntry>();
  entry->key = reference.vertex.id;
  entry->cloud = retrieval_.Cloud(reference, map);
  if (!entry->cloud.points_M.empty()) {
    if (!entry->map.Build(entry->cloud.points_M, options_.ndt, error)) return nullptr;
    NdtOptions coarse = options_.ndt;
    coarse.min_sigma_m = std::max(options_.ndt.min_sigma_m, options_.coarse_min_sigma_m);
    if (!entry->coarse_map.Build(entry->cloud.points_M, coarse, error)) return nullptr;
    if (options_.implementation == NdtImplementation::kPcl) {
      entry->pcl = std::make_unique<PclNdt>(options_.ndt, entry->cloud.points_M);
    }
    entry->heights = HeightField(entry->cloud.points_M, options_.height.cell_m);
    entry->curb_m = ObservedCurbLength(entry->cloud.points_M, options_.sanity.length_cell_m,
                                       options_.sanity.length_max_gap_m);
  }
  cache_.push_front(std::move(entry));
  while (static_cast<int>(cache_.size()) > options_.cache_size) cache_.pop_back();
  return cache_.front().get();
}

plugin::FrameResult CurbTracker::Track(const CurbObservation& curbs, const Pose& T_MB_prior,
                                       const plugin::MapAccess& map,
                                       const Covariance6d* prior_covariance) {
  plugin::FrameResult result;
  auto& stats = result.stats;
  const std::vector<Eigen::Vector3f>& input = curbs.points_B;
  stats["input_points"] = static_cast<double>(input.size());

  // 1-2. Reference retrieval and its (cached) map cloud.
  const Reference reference = retrieval_.Find(T_MB_prior, map);
  stats["vertices_in_radius"] = reference.vertices_in_radius;
  stats["curb_vertices_in_radius"] = reference.curb_vertices_in_radius;
  if (!reference.found) {
    result.reason = "reference retrieval: " + reference.reason;
    stats["map_points"] = 0;
    return result;
  }
  stats["reference_vertex"] = static_cast<double>(reference.vertex.id.value);
  stats["reference_distance_m"] = reference.distance_m;
  bool hit = false;
  std::string error;
  const CacheEntry* entry = Lookup(reference, map, &hit, &error);
  stats["cache_hit"] = hit ? 1.0 : 0.0;
  if (!entry) {
    result.reason = "map cloud: " + error;
    return result;
  }
  stats["map_points"] = static_cast<double>(entry->cloud.points_M.size());
  stats["map_splines"] = entry->cloud.splines;
  if (options_.retrieval.drop_hidden) stats["map_hidden_points"] = entry->cloud.hidden_points;

  // 3. Sanity check, part 1: enough curb on both sides, in metres (not points: density belongs
  //    to the sensor).
  const double input_curb_m = ObservedCurbLength(input, options_.sanity.length_cell_m,
                                                     options_.sanity.length_max_gap_m);
  stats["input_curb_m"] = input_curb_m;
  stats["map_curb_m"] = entry->curb_m;
  if (!sanity_.CheckExtent(input_curb_m, entry->curb_m, &result.reason)) return result;

  // The prior's covariance for the rival starts and the innovation gate: a loose one (GNSS only,
  // or grown by dead reckoning) is searched wider (ambiguity.h), and a correction may then be as
  // large as the search.
  const AmbiguityOptions& amb = options_.ambiguity;
  const bool loose = prior_covariance && amb.enabled && IsLoosePrior(amb, *prior_covariance);
  Matrix6d search_covariance = Matrix6d::Zero();
  if (prior_covariance) search_covariance = SearchCovariance(amb, *prior_covariance);
  const Matrix6d* gate_covariance = prior_covariance ? &search_covariance : nullptr;
  double max_correction_m = 0.0;  // the sanity option's
  if (loose) {
    double widest = 0.0;
    for (double o : amb.lateral_offsets_m) widest = std::max(widest, o);
    max_correction_m = options_.sanity.max_correction_m + widest;
  }
  stats["loose_prior"] = loose ? 1.0 : 0.0;

  // 4. Registration of all input points, starting at the prior.
  auto align = [&](const Ndt& ndt, const NdtMap& ndt_map, const std::vector<Eigen::Vector3f>& points,
                   const PlanarCorrection& start, int* iterations) {
    if (options_.implementation == NdtImplementation::kPcl) {
      const PclNdt::Result r = entry->pcl->Align(points, T_MB_prior * start.ToPose());
      *iterations += r.iterations;
      stats["pcl_probability"] = r.probability;
      return ToPlanar(T_MB_prior.inverse() * r.T_MS);
    }
    // Only the correction is used: scores and information are evaluated once, below.
    const NdtSummary s = ndt.Align(ndt_map, points, T_MB_prior, start, /*evaluate_at_end=*/false);
    *iterations += s.iterations;
    return s.correction;
  };
  int iterations = 0;
  // 4-5. From a start: a coarse alignment of all points, fixed-ratio outlier removal, and the
  // refinement of the kept points, evaluated there with our NDT model for both backends.
  struct Solved {
    std::vector<Eigen::Vector3f> kept;
    NdtSummary eval;
    std::vector<double> scores;  ///< of every input point at the alignment
    double score_all = 0.0;      ///< their mean: what rival hypotheses are compared by
  };
  auto solve = [&](const PlanarCorrection& start) {
    Solved out;
    const PlanarCorrection first = align(coarse_ndt_, entry->coarse_map, input, start, &iterations);
    const std::vector<double> scores = ndt_.PointScores(entry->map, input, T_MB_prior, first);
    out.kept = BestPoints(input, scores, options_.outlier_ratio);
    const PlanarCorrection refined = align(ndt_, entry->map, out.kept, first, &iterations);
    out.eval = ndt_.Evaluate(entry->map, out.kept, T_MB_prior, refined);
    out.scores = ndt_.PointScores(entry->map, input, T_MB_prior, out.eval.correction);
    for (double v : out.scores) out.score_all += v;
    out.score_all /= static_cast<double>(std::max<std::size_t>(1, input.size()));
    return out;
  };

  // What an alignment shows (stats, the partial-map overlap, its information) and whether it
  // passes the sanity check (part 2); `reason` says why not.
  struct Described {
    SanityCheck::Overlap overlap;
    ConstraintInformation ci;
    bool passes = false;
    std::string reason;
  };
  auto describe = [&](const Solved& solved) {
    Described d;
    const PlanarCorrection& c = solved.eval.correction;
    const double score_kept = solved.eval.score;  // the mean per-point score of the kept points
    const std::vector<double>& final_scores = solved.scores;
    const double inlier_threshold = -ndt_.d1() * std::exp(-0.5 * ndt_.d2());  // 1 sigma
    int inliers = 0;
    for (double s : final_scores) inliers += s >= inlier_threshold ? 1 : 0;
    const double score_all = solved.score_all;
    // The input points over map curbs and their score, without the worst outlier_ratio of them
    // (the partial-map rule of SanityCheckOptions::min_overlap).
    SanityCheck::Overlap& overlap = d.overlap;
    overlap.input = static_cast<int>(input.size());
    {
      std::vector<double> covered_scores;
      std::vector<Eigen::Vector3f> covered_points;
      covered_scores.reserve(input.size());
      covered_points.reserve(input.size());
      const Pose T_MB_aligned = T_MB_prior * c.ToPose();
      for (std::size_t i = 0; i < input.size(); ++i) {
        const Eigen::Vector3d p_M = T_MB_aligned * input[i].cast<double>();
        double z = 0.0;
        if (entry->heights.Lookup(p_M.x(), p_M.y(), &z)) {
          covered_scores.push_back(final_scores[i]);
          covered_points.push_back(input[i]);
        }
      }
      overlap.covered = static_cast<int>(covered_scores.size());
      overlap.covered_m = ObservedCurbLength(covered_points, options_.sanity.length_cell_m,
                                             options_.sanity.length_max_gap_m);
      std::sort(covered_scores.begin(), covered_scores.end(), std::greater<double>());
      const auto used = covered_scores.size() - static_cast<std::size_t>(std::floor(
                                                    options_.outlier_ratio * covered_scores.size()));
      if (used > 0) {
        overlap.score = std::accumulate(covered_scores.begin(),
                                        covered_scores.begin() + static_cast<std::ptrdiff_t>(used),
                                        0.0) / static_cast<double>(used);
      }
    }
    stats["overlap"] = static_cast<double>(overlap.covered) / std::max(1, overlap.input);
    stats["score_overlap"] = overlap.score;
    stats["overlap_curb_m"] = overlap.covered_m;
    stats["kept_points"] = static_cast<double>(solved.kept.size());
    stats["score"] = score_kept;
    stats["score_all_points"] = score_all;
    stats["iterations"] = iterations;
    stats["inlier_ratio"] = static_cast<double>(inliers) / std::max<std::size_t>(1, input.size());
    stats["cells_matched"] = solved.eval.cells_matched;
    stats["correction_x_m"] = c.x;
    stats["correction_y_m"] = c.y;
    stats["correction_yaw_deg"] = c.yaw * kRadToDeg;

    // 7 (computed before the verdict so rejected frames report their geometry too).
    const double per_cell = solved.eval.points_with_cells > 0
                                ? static_cast<double>(solved.eval.cells_matched) /
                                      solved.eval.points_with_cells
                                : 0.0;
    d.ci = PlanarInformationToConstraint(
        solved.eval.information * (options_.information_scale * per_cell), c,
        options_.degeneracy_ratio, options_.degeneracy_length_m);
    const ConstraintInformation& ci = d.ci;
    stats["weakest_eigen"] = ci.weakest_eigen_ratio;
    stats["degenerate_directions"] = ci.degenerate_directions;
    // Conditional standard deviations per axis; -1 where the axis is not observed.
    auto sigma = [&](int axis, int i) {
      return !ci.unobserved[axis] && ci.information(i, i) > 0.0
                 ? 1.0 / std::sqrt(ci.information(i, i))
                 : -1.0;
    };
    stats["sigma_x_m"] = sigma(0, 0);
    stats["sigma_y_m"] = sigma(1, 1);
    stats["sigma_yaw_deg"] = sigma(2, 5) > 0 ? sigma(2, 5) * kRadToDeg : -1.0;

    // 6. Sanity check, part 2.
    d.passes = sanity_.CheckAlignment(score_kept, c, &d.reason, &overlap, max_correction_m);
    if (d.passes && ci.degenerate_directions >= 3) {
      d.passes = false;
      d.reason = "no observable direction (information below degeneracy_ratio everywhere)";
    }
    return d;
  };

  Solved solved = solve(PlanarCorrection());
  Described described = describe(solved);
  // A failed alignment is rejected, whatever rivals might find: adopting one far from the prior
  // with nothing near it matching would trade a missed frame for a possible wrong lock (a half-
  // matched street beyond the search's reach).
  if (!described.passes) {
    result.reason = described.reason;
    return result;
  }
  // 6b. Ambiguity: rival alignments from mirrored and laterally shifted starts (ambiguity.h).
  const AmbiguityResult ambiguity = CheckAmbiguity(
      amb, solved.eval.correction, solved.score_all,
      described.ci.unobserved, gate_covariance, options_.sanity.gate_floor_sigma_m,
      options_.sanity.gate_floor_sigma_yaw_rad,
      [&](const PlanarCorrection& start, PlanarCorrection* rival, double* rival_score) {
        const Solved r = solve(start);
        *rival = r.eval.correction;
        *rival_score = r.score_all;
      });
  stats["ambiguity_starts"] = ambiguity.starts_tried;
  stats["ambiguity_rival_ratio"] = ambiguity.best_rival_ratio;
  stats["iterations"] = iterations;
  if (ambiguity.ambiguous) {
    result.reason = ambiguity.reason;
    return result;
  }
  std::string adopted;
  if (ambiguity.better_rival) {
    // The winning hypothesis: continue from it (its own outlier removal and refinement).
    solved = solve(ambiguity.rival);
    described = describe(solved);
    stats["ambiguity_adopted"] = 1.0;
    if (!described.passes) {
      result.reason = ambiguity.reason + "; but it fails: " + described.reason;
      return result;
    }
    // Far from the prior, only P_min over all input points will do (no outlier removal, no
    // partial-map rule): both would take a street half-matched a street away.
    if (solved.score_all < options_.sanity.min_score) {
      char text[120];
      std::snprintf(text, sizeof(text), "; but it scores %.2f over all points, below P_min %.2f",
                    solved.score_all, options_.sanity.min_score);
      result.reason = ambiguity.reason + text;
      return result;
    }
    adopted = ambiguity.reason + "; ";
  }
  const PlanarCorrection c = solved.eval.correction;
  const double score_kept = solved.eval.score;
  const std::vector<Eigen::Vector3f>& kept = solved.kept;
  const SanityCheck::Overlap& overlap = described.overlap;
  const ConstraintInformation& ci = described.ci;
  const bool partial_map = score_kept < options_.sanity.min_score;
  Matrix6d information = ci.information;
  if (ambiguity.yaw_unresolved && information(5, 5) > 0.0) {
    // Only along the directions it fixes: yaw marginalized out of the planar information.
    const Eigen::Matrix<double, 6, 1> column = information.col(5);
    information -= column * column.transpose() / information(5, 5);
    information.row(5).setZero();
    information.col(5).setZero();
    stats["sigma_yaw_deg"] = -1.0;
    stats["yaw_unresolved"] = 1.0;
  }
  if (gate_covariance) {
    double m2 = 0.0;
    const bool consistent =
        sanity_.CheckConsistency(c, *gate_covariance, information, &m2, &result.reason);
    stats["mahalanobis2"] = m2;
    if (!consistent) {
      stats["prior_disagreement"] = 1.0;  // the host says what the prior holds (plugins.md)
      result.reason = adopted + result.reason;
      return result;
    }
  }

  plugin::PoseConstraint constraint;
  constraint.stamp = curbs.stamp;
  constraint.T_MB = T_MB_prior * c.ToPose();
  constraint.information = information;

  // 8. Height alignment: z, roll and pitch (block-diagonal to the planar information).
  const HeightAlignment ha = AlignHeights(entry->heights, kept, constraint.T_MB, options_.height);
  stats["height_pairs"] = ha.pairs;
  stats["height_cells"] = ha.cells;
  if (ha.observed) {
    constraint.T_MB = constraint.T_MB.Boxplus(ha.Perturbation());
    const int index[3] = {2, 3, 4};
    for (int r = 0; r < 3; ++r) {
      for (int k = 0; k < 3; ++k) constraint.information(index[r], index[k]) = ha.information(r, k);
    }
    stats["height_dz_m"] = ha.delta[0];
    stats["height_rms_m"] = ha.rms_m;
    auto hsigma = [&](int i) {
      return ha.information(i, i) > 0.0 ? 1.0 / std::sqrt(ha.information(i, i)) : -1.0;
    };
    stats["sigma_z_m"] = hsigma(0);
    stats["sigma_roll_deg"] = hsigma(1) > 0 ? hsigma(1) * kRadToDeg : -1.0;
    stats["sigma_pitch_deg"] = hsigma(2) > 0 ? hsigma(2) * kRadToDeg : -1.0;
  }
  result.constraints.poses.push_back(constraint);
  result.accepted = true;
  char buffer[200];
  if (partial_map) {
    std::snprintf(buffer, sizeof(buffer),
                  "partial map: score %.2f over the %.0f %% of the points over map curbs "
                  "(%.2f over all); weakest %s (eigen ratio %.3f)",
                  overlap.score, 100.0 * stats["overlap"], score_kept,
                  ci.weakest_direction.c_str(), ci.weakest_eigen_ratio);
  } else if (ci.degenerate_directions > 0) {
    std::snprintf(buffer, sizeof(buffer), "score %.2f >= P_min; degenerate along %s (eigen ratio %.3f)",
                  score_kept, ci.weakest_direction.c_str(), ci.weakest_eigen_ratio);
  } else {
    std::snprintf(buffer, sizeof(buffer),
                  "score %.2f >= P_min; fully constrained, weakest %s (eigen ratio %.3f)",
                  score_kept, ci.weakest_direction.c_str(), ci.weakest_eigen_ratio);
  }
  result.reason = adopted + buffer;
  return result;
}

}  // namespace mozard::curbstones
