#pragma once
/// \file The sanity check of curb map-tracking (paper §III-B, "Sanity Check"): registration is only
/// attempted when both clouds exceed a minimum number of points, and its result is only accepted
/// when Magnusson's mean likelihood score of the aligned input points reaches P_min. We add a
/// bound on the size of the correction (a prior is never that wrong while tracking; a larger jump
/// means the registration fell into a wrong basin).

#include <string>

#include "mozard/curbstones/ndt.h"
#include "mozard/pose.h"

namespace mozard {
namespace config {
class Section;
}

namespace curbstones {

struct SanityCheckOptions {
  int min_input_points = 150;  ///< detected curb points of the frame (body frame)
  int min_map_points = 150;    ///< map cloud points (spline samples + raw) of the reference
  /// P_min: minimum mean likelihood score (NdtSummary::score, PCL's transformation probability;
  /// at 1 m cells one cell gives at most 2.2 per point). Chosen on the synthetic suite:
  /// correct alignments score >= 2.3, the failure cases <= 0.6.
  double min_score = 1.2;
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

/// Reads min_input_points, min_map_points, min_score, max_correction, max_correction_yaw_deg,
/// innovation_gate, gate_floor_sigma_m, gate_floor_sigma_yaw_deg.
void ReadOptions(config::Section& section, SanityCheckOptions* options);

class SanityCheck {
 public:
  explicit SanityCheck(const SanityCheckOptions& options = {});
  const SanityCheckOptions& options() const { return options_; }

  /// Before registration: both clouds are large enough. Otherwise false with the reason.
  bool CheckCounts(int input_points, int map_points, std::string* reason) const;
  /// After registration: the score reaches P_min and the correction is plausible.
  bool CheckAlignment(double score, const PlanarCorrection& correction, std::string* reason) const;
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
