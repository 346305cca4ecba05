// KITTI Velodyne .bin (core/session.h ParseKittiBin).
#include <cmath>

#include "fuzz_target.h"
#include "mozard/core/session.h"

MOZARD_FUZZ_TARGET(kitti_bin) {
  using namespace mozard;
  std::vector<LidarPoint> points;
  std::string error;
  if (!session::ParseKittiBin(fuzz::Text(data, size), "fuzz.bin", &points, &error)) {
    MOZARD_FUZZ_CHECK(fuzz::StartsWith(error, "fuzz.bin: "));
    return 0;
  }
  MOZARD_FUZZ_CHECK(!points.empty() && points.size() * 16 == size);
  for (const auto& p : points) {
    MOZARD_FUZZ_CHECK(std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z) &&
                      std::isfinite(p.intensity));
  }
  return 0;
}
