// odometry.csv (core/session.h ParseOdometryCsv).
#include "fuzz_target.h"
#include "mozard/core/session.h"

MOZARD_FUZZ_TARGET(odometry_csv) {
  using namespace mozard;
  std::vector<WheelOdometry> odometry;
  std::string error;
  if (!session::ParseOdometryCsv(fuzz::Text(data, size), "odometry.csv", &odometry, &error)) {
    MOZARD_FUZZ_CHECK(fuzz::StartsWith(error, "odometry.csv"));
    return 0;
  }
  for (size_t i = 0; i < odometry.size(); ++i) {
    MOZARD_FUZZ_CHECK(odometry[i].linear_velocity_B.allFinite());
    MOZARD_FUZZ_CHECK(odometry[i].angular_velocity_B.allFinite());
    MOZARD_FUZZ_CHECK(i == 0 || odometry[i - 1].stamp < odometry[i].stamp);
  }
  return 0;
}
