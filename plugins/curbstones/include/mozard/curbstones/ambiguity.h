#pragma once
/// \file The ambiguity test of a curb alignment (ours; design.md §9): a symmetric street aligns
/// as well mirrored as it does right, a single curb as well onto a parallel one a lane away. After
/// the alignment, the registration is run again from rival starts — the prior shifted laterally
/// by each of `lateral_offsets_m` (both sides), and (with `reversed`) the prior turned by 180 deg,
/// alone and with those shifts (the mirror of a pose in one lane is the reversed pose in the
/// other) — and each rival's score is compared with the solution's. The alignment is ambiguous
/// when a rival that converged to a different solution (farther than `same_solution_m` /
/// `same_solution_yaw_rad`, in the directions the solution observes: a shift along a straight
/// curb is no rival) scores at least `score_ratio` of the solution's score; it is then not
/// accepted ("lost" is the honest answer). A rival start the prior excludes (beyond the 99.9 %
/// chi-square bound of the prior's covariance, sigmas floored as the innovation gate's) is not
/// tried: its solution could not pass the innovation gate anyway, and a well-tracked prior (a few
/// cm, a degree) then costs no extra alignment. So the test guards the frames after an
/// initialization (GNSS-grade position) and with an uncertain heading; a confidently wrong
/// heading is not the curbs' to catch (the localizer's heading watchdog does, from the motion).
/// A turned rival at the same position (the centre of a symmetric street) fixes the position,
/// not the heading: `yaw_unresolved`, and the tracker drops the constraint's yaw information.
///
/// A *loose* prior (horizontal sigma above `loose_prior_sigma_m`: nothing but GNSS has placed
/// it yet, or dead reckoning has let it grow) is searched wider: its covariance is scaled by
/// `loose_prior_scale`^2 for the rival starts and the innovation gate, because a GNSS fix in a
/// street is often much worse than the sigma it reports (multipath: a bias of 4 m per axis under a
/// reported 2.5 m locked the estimate 11 m off in the robustness sweep). The test is then a
/// hypothesis search (the rival starts are the hypotheses, the solution from the prior one of
/// them): the best-scoring one wins when every other distinct one scores below `score_ratio` of
/// it; a rival that wins is *adopted* (`better_rival`), and the tracker continues from it.

#include <functional>
#include <string>
#include <vector>

#include "mozard/curbstones/ndt.h"
#include "mozard/pose.h"

namespace mozard {
namespace config {
class Section;
}

namespace curbstones {

struct AmbiguityOptions {
  bool enabled = true;
  /// [m] lateral shifts of the rival starts (each on both sides): a lane, and a street 7-8 m away.
  std::vector<double> lateral_offsets_m = {3.5, 7.0, 10.5, 14.0};
  bool reversed = true;             ///< also the prior turned by 180 deg (with each shift)
  double score_ratio = 0.8;         ///< a rival scoring this fraction of the solution is a rival
  double same_solution_m = 0.5;     ///< [m] rivals closer than this are the solution itself
  double same_solution_yaw_rad = 0.0872664626;  ///< (5 deg) likewise in yaw
  double prior_gate_chi2 = 16.27;   ///< rival starts beyond this Mahalanobis^2 are not tried
  double loose_prior_sigma_m = 1.0;  ///< [m] a prior with a larger horizontal sigma is loose
  double loose_prior_scale = 2.5;    ///< a loose prior's sigmas are scaled by this (> = 1)

  bool IsValid(std::string* error) const;
};

/// Reads enabled, lateral_offsets, reversed, score_ratio, same_solution, same_solution_yaw_deg,
/// prior_gate_chi2, loose_prior_sigma, loose_prior_scale.
void ReadOptions(config::Section& section, AmbiguityOptions* options);

/// What the test found.
struct AmbiguityResult {
  bool ambiguous = false;
  int starts_tried = 0;
  int starts_skipped = 0;           ///< excluded by the prior
  double best_rival_ratio = 0.0;    ///< best rival's score / the solution's (0: no rival)
  PlanarCorrection rival;           ///< that rival's correction
  std::string rival_start;          ///< "lateral +3.5 m", "reversed", "reversed, lateral -7.0 m"
  /// A turned rival at the same position scored as well (the centre of a symmetric street): the
  /// position is fixed, the heading is not — the alignment may be used without its yaw.
  bool yaw_unresolved = false;
  /// A rival scored best, and every other distinct solution (the prior's among them) below
  /// score_ratio of it: `rival` is the alignment to use (best_rival_ratio is then the runner-up's
  /// score over the rival's).
  bool better_rival = false;
  double rival_score = 0.0;
  std::string reason;               ///< why ambiguous, or which rival was adopted ("" otherwise)
};

/// True when `covariance`'s horizontal (x, y) block has a sigma above loose_prior_sigma_m.
bool IsLoosePrior(const AmbiguityOptions& options, const Matrix6d& covariance);

/// The covariance the rival starts and the innovation gate use: `covariance`, scaled by
/// loose_prior_scale^2 when it is loose.
Matrix6d SearchCovariance(const AmbiguityOptions& options, const Matrix6d& covariance);

/// Aligns from a start correction; returns the converged correction and its score (the same
/// score as the solution's).
using RivalAligner = std::function<void(const PlanarCorrection& start, PlanarCorrection* solution,
                                        double* score)>;

/// The test. `solution` and `score` are the alignment's (score 0: it failed; only a better rival
/// can then come out); `unobserved` its planar axes (x, y, yaw) without information
/// (ConstraintInformation::unobserved). `prior_covariance` (pose.h convention, already through
/// SearchCovariance; null: the prior counts as well tracked, its covariance the floors, so no
/// start of the default offsets is tried) with the floors of the innovation gate.
AmbiguityResult CheckAmbiguity(const AmbiguityOptions& options, const PlanarCorrection& solution,
                               double score, const bool unobserved[3],
                               const Matrix6d* prior_covariance, double floor_sigma_m,
                               double floor_sigma_yaw_rad, const RivalAligner& align);

}  // namespace curbstones
}  // namespace mozard
