#pragma once
/// \file The sanity check of curb map-tracking (paper §III-B, "Sanity Check"): registration is only
/// attempted when both clouds exceed a minimum number of points, and its result is only accepted
/// when Magnusson's mean likelihood score of the aligned input points reaches P_min. We add a
/// bound on the size of the correction (a prior is never that wrong while tracking; a larger jump
/// means the registration fell into a wrong basin).

#include <string>

#include "mozard/curbstones/ndt.h"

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

  bool IsValid(std::string* error) const;
};

/// Reads min_input_points, min_map_points, min_score, max_correction, max_correction_yaw_deg.
void ReadOptions(config::Section& section, SanityCheckOptions* options);

class SanityCheck {
 public:
  explicit SanityCheck(const SanityCheckOptions& options = {});
  const SanityCheckOptions& options() const { return options_; }

  /// Before registration: both clouds are large enough. Otherwise false with the reason.
  bool CheckCounts(int input_points, int map_points, std::string* reason) const;
  /// After registration: the score reaches P_min and the correction is plausible.
  bool CheckAlignment(double score, const PlanarCorrection& correction, std::string* reason) const;

 private:
  SanityCheckOptions options_;
};

}  // namespace curbstones
}  // namespace mozard
