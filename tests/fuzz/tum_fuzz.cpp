// TUM trajectories (core/session.h ParseTum).
#include <cmath>

#include "fuzz_target.h"
#include "mozard/core/session.h"

MOZARD_FUZZ_TARGET(tum) {
  using namespace mozard;
  std::vector<session::StampedPose> poses;
  std::string error;
  if (!session::ParseTum(fuzz::Text(data, size), "fuzz.tum", &poses, &error)) {
    MOZARD_FUZZ_CHECK(fuzz::StartsWith(error, "fuzz.tum:"));
    return 0;
  }
  for (size_t i = 0; i < poses.size(); ++i) {
    MOZARD_FUZZ_CHECK(poses[i].pose.translation().allFinite());
    MOZARD_FUZZ_CHECK(std::abs(poses[i].pose.rotation().norm() - 1.0) < 1e-2);
    MOZARD_FUZZ_CHECK(i == 0 || poses[i - 1].stamp < poses[i].stamp);
  }
  return 0;
}
