#pragma once
/// \file The sanity check of curb map-tracking (paper §III-B, "Sanity Check"): registration is only
/// attempted when both clouds show enough curb, and its result is only accepted
/// when Magnusson's mean likelihood score of the aligned input points reaches P_min. We add a
/// bound on the size of the correction (a prior is never that wrong while tracking; a larger jump
/// means the registration fell into a wrong basin).

#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/curbstones/ndt.h"
#include "mozard/pose.h"

namespace mozard {
namespace config {
class Section;
}

namespace curbstones {

/// Metres of curb that a cloud shows, whatever its density (the paper's "minimum point count"
/// means "enough curb observed"; counted in points it belongs to one sensor: a 16-beam LiDAR, a
/// 128-beam one and a camera-based detector give 40 to 2000 points for the same street). The
/// points (xy) are thinned to at most one per `cell_m` (Poisson disc); each kept point adds half
/// the distance to its nearest kept neighbour within `max_gap_m`, and half the distance to the
/// second nearest when that lies on the other side (the point is inside a chain). Along a curb
/// sampled at least every `max_gap_m` the sum is its length (a dense cloud: one kept point per
/// cell_m..2 cell_m, a sparse one: every point); an isolated false detection adds nothing, one
/// beside a curb half its distance to it; a blob (a car's outline) adds about its area / cell_m.
/// Points that are not finite are ignored.
double ObservedCurbLength(const std::vector<Eigen::Vector3f>& points, double cell_m = 0.5,
                          double max_gap_m = 4.0);

struct SanityCheckOptions {
  /// Curb observed in the frame (ObservedCurbLength of the body-frame input) [m].
  double min_input_curb_m = 10.0;
  /// Curb in the reference's map cloud (spline samples + raw points) [m]. A map cloud spans
  /// `retrieval.map_radius` (45 m) around a vertex, so a street has 100 m and more.
  double min_map_curb_m = 20.0;
  double length_cell_m = 0.5;     ///< grid cell of ObservedCurbLength [m]
  double length_max_gap_m = 4.0;  ///< largest gap along a curb that ObservedCurbLength bridges [m]
  /// P_min: minimum mean likelihood score (NdtSummary::score, PCL's transformation probability;
  /// at 1 m cells one cell gives at most 2.2 per point). Chosen on the synthetic suite:
  /// correct alignments score >= 2.3, the failure cases <= 0.6.
  double min_score = 1.2;
  /// Partial map (ours): the mapping session does not see every curb a later drive sees (trees,
  /// parked cars, the end of its route). Input points with no map curb under them (none within
  /// 0.5 m at the alignment) pull Magnusson's mean down although the alignment is right: on the
  /// demo city such frames covered 43-60 % of the input and scored 0.9-1.2 over all points but
  /// 1.9-2.3 over the covered ones. A frame below min_score is still accepted when at least
  /// min_overlap of its input points (and min_input_curb_m of curb) lie over map curbs and their score
  /// reaches min_score_partial — stronger evidence than P_min, because a wrong alignment onto a
  /// moved curb covers part of the input too (the synthetic construction site: 48 %, 1.17).
  double min_overlap = 0.4;
  double min_score_partial = 1.6;
  double max_correction_m = 2.0;               ///< |(x, y)| of T_align [m]
  double max_correction_yaw_rad = 0.17453292;  ///< |yaw| of T_align (10 deg)
  /// Innovation gate: the correction, in the directions the alignment observes, must lie within
  /// the 99.9 % chi-square bound of the prior's covariance plus the alignment's own. A curb that
  /// moved (construction) or a parked car's edge taken for a curb aligns well (high score) but
  /// jumps the pose by many sigmas; the gate rejects it. The prior's sigmas are floored first,
  /// because a graph that fused many frames is often overconfident.
  bool innovation_gate = true;
  double gate_floor_sigma_m = 0.15;       ///< floor of the prior's x, y sigma [m]
  double gate_floor_sigma_yaw_rad = 0.0175;  ///< floor of the prior's yaw sigma (1 deg)

  bool IsValid(std::string* error) const;
};

/// Reads min_input_curb_m, min_map_curb_m, length_cell_m, min_score, min_overlap, min_score_partial,
/// max_correction, max_correction_yaw_deg,
/// innovation_gate, gate_floor_sigma_m, gate_floor_sigma_yaw_deg.
void ReadOptions(config::Section& section, SanityCheckOptions* options);

class SanityCheck {
 public:
  explicit SanityCheck(const SanityCheckOptions& options = {});
  const SanityCheckOptions& options() const { return options_; }

  /// Before registration: both clouds show enough curb (ObservedCurbLength, metres). Otherwise
  /// false with the reason.
  bool CheckExtent(double input_curb_m, double map_curb_m, std::string* reason) const;
  /// The input points that lie over map curbs at the alignment, and their score.
  struct Overlap {
    int covered = 0;         ///< input points over map curbs
    int input = 0;           ///< all input points
    double covered_m = 0.0;  ///< ObservedCurbLength of the covered points
    double score = 0.0;
  };
  /// After registration: the score reaches P_min (or, with `overlap`, the partial-map rule of
  /// SanityCheckOptions::min_overlap holds) and the correction is plausible: within
  /// `max_correction_m` (> 0; otherwise the option's) and max_correction_yaw.
  bool CheckAlignment(double score, const PlanarCorrection& correction, std::string* reason,
                      const Overlap* overlap = nullptr, double max_correction_m = 0.0) const;
  /// The innovation gate (see SanityCheckOptions::innovation_gate). `prior_covariance` and
  /// `information` are 6x6 in the body-frame [rho; phi] convention; only (x, y, yaw) are used, and
  /// only the directions `information` observes. Writes the Mahalanobis distance squared.
  bool CheckConsistency(const PlanarCorrection& correction, const Matrix6d& prior_covariance,
                        const Matrix6d& information, double* mahalanobis2, std::string* reason) const;

 private:
  SanityCheckOptions options_;
};

}  // namespace curbstones
}  // namespace mozard
