// .kpt keypoint files (core/session.h ParseKeypoints).
#include <cmath>

#include "fuzz_target.h"
#include "mozard/core/session.h"

MOZARD_FUZZ_TARGET(kpt) {
  using namespace mozard;
  CameraFrame frame;
  std::string error;
  if (!session::ParseKeypoints(fuzz::Text(data, size), "fuzz.kpt", &frame, &error)) {
    MOZARD_FUZZ_CHECK(fuzz::StartsWith(error, "fuzz.kpt: byte "));
    return 0;
  }
  MOZARD_FUZZ_CHECK(frame.descriptor_bytes >= 1 && frame.descriptor_bytes <= 1024);
  MOZARD_FUZZ_CHECK(frame.descriptors.size() ==
                    frame.keypoints.size() * static_cast<size_t>(frame.descriptor_bytes));
  MOZARD_FUZZ_CHECK(16 + frame.keypoints.size() * 24 + frame.descriptors.size() == size);
  for (const auto& k : frame.keypoints) {
    MOZARD_FUZZ_CHECK(std::isfinite(k.x) && std::isfinite(k.y) && std::isfinite(k.size) &&
                      std::isfinite(k.angle) && std::isfinite(k.response));
  }
  return 0;
}
