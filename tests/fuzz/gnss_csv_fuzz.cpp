// gnss.csv (core/session.h ParseGnssCsv).
#include <cmath>

#include "fuzz_target.h"
#include "mozard/core/session.h"

MOZARD_FUZZ_TARGET(gnss_csv) {
  using namespace mozard;
  std::vector<GnssFix> fixes;
  std::string error;
  if (!session::ParseGnssCsv(fuzz::Text(data, size), "gnss.csv", &fixes, &error)) {
    MOZARD_FUZZ_CHECK(fuzz::StartsWith(error, "gnss.csv"));
    return 0;
  }
  for (size_t i = 0; i < fixes.size(); ++i) {
    const GnssFix& f = fixes[i];
    MOZARD_FUZZ_CHECK(std::abs(f.latitude_deg) <= 90 && std::abs(f.longitude_deg) <= 180);
    MOZARD_FUZZ_CHECK(std::isfinite(f.altitude_m));
    MOZARD_FUZZ_CHECK(f.horizontal_sigma_m > 0 && f.vertical_sigma_m > 0);
    MOZARD_FUZZ_CHECK(i == 0 || fixes[i - 1].stamp < f.stamp);
  }
  return 0;
}
