// PCD, ascii and binary (core/session.h ParsePcd).
#include "fuzz_target.h"
#include "mozard/core/session.h"

MOZARD_FUZZ_TARGET(pcd) {
  using namespace mozard;
  std::vector<Eigen::Vector3f> points;
  std::string error;
  if (!session::ParsePcd(fuzz::Text(data, size), "fuzz.pcd", &points, &error)) {
    MOZARD_FUZZ_CHECK(fuzz::StartsWith(error, "fuzz.pcd"));
    return 0;
  }
  for (const auto& p : points) MOZARD_FUZZ_CHECK(p.allFinite());
  // Every point takes at least one byte of the file (binary: 12 or more, ascii: a line).
  MOZARD_FUZZ_CHECK(points.size() <= size);
  return 0;
}
