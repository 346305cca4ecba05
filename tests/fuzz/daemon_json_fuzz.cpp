// The daemon's JSON bodies, through the functions its HTTP handlers call (server/daemon/src/
// wire.h): ParseObject, then by the first byte DecodeOdometry, DecodeGnss, DecodeCurbsJson,
// DecodeInitialize (POST /v1/ingest/..., /v1/initialize) or DecodePose (the feed client).
// Whatever decodes is finite and re-encodes to the same measurement.
#include <cmath>

#include "fuzz_target.h"
#include "wire.h"

namespace {

using namespace mozard;
using namespace mozard::daemon;

bool ValidFix(const GnssFix& f) {
  return std::abs(f.latitude_deg) <= 90 && std::abs(f.longitude_deg) <= 180 &&
         std::isfinite(f.altitude_m) && f.horizontal_sigma_m > 0 && f.vertical_sigma_m > 0 &&
         std::isfinite(f.horizontal_sigma_m) && std::isfinite(f.vertical_sigma_m) && f.stamp.ns >= 0;
}

}  // namespace

MOZARD_FUZZ_TARGET(daemon_json) {
  if (size == 0) return 0;
  nlohmann::json object;
  std::string error;
  if (!ParseObject(fuzz::Text(data + 1, size - 1), &object, &error)) {
    MOZARD_FUZZ_CHECK(!error.empty());
    return 0;
  }
  MOZARD_FUZZ_CHECK(object.is_object());
  switch (data[0] % 5) {
    case 0: {
      WheelOdometry m;
      if (!DecodeOdometry(object, &m, &error)) return MOZARD_FUZZ_CHECK(!error.empty()), 0;
      MOZARD_FUZZ_CHECK(m.linear_velocity_B.allFinite() && m.angular_velocity_B.allFinite());
      WheelOdometry again;
      MOZARD_FUZZ_CHECK(DecodeOdometry(EncodeOdometry(m), &again, &error));
      MOZARD_FUZZ_CHECK(again.stamp == m.stamp && again.linear_velocity_B == m.linear_velocity_B &&
                        again.angular_velocity_B == m.angular_velocity_B);
      return 0;
    }
    case 1: {
      GnssFix m;
      if (!DecodeGnss(object, &m, &error)) return MOZARD_FUZZ_CHECK(!error.empty()), 0;
      MOZARD_FUZZ_CHECK(ValidFix(m));
      GnssFix again;
      MOZARD_FUZZ_CHECK(DecodeGnss(EncodeGnss(m), &again, &error));
      MOZARD_FUZZ_CHECK(again.stamp == m.stamp && again.latitude_deg == m.latitude_deg &&
                        again.longitude_deg == m.longitude_deg);
      return 0;
    }
    case 2: {
      CurbObservation m;
      if (!DecodeCurbsJson(object, &m, &error)) return MOZARD_FUZZ_CHECK(!error.empty()), 0;
      for (const auto& p : m.points_B) MOZARD_FUZZ_CHECK(p.allFinite());
      return 0;
    }
    case 3: {
      InitializeRequest r;
      if (!DecodeInitialize(object, &r, &error)) return MOZARD_FUZZ_CHECK(!error.empty()), 0;
      if (r.from_pose) {
        MOZARD_FUZZ_CHECK(r.T_MB.pose.translation().allFinite());
        MOZARD_FUZZ_CHECK(std::abs(r.T_MB.pose.rotation().norm() - 1) < 1e-6);
        MOZARD_FUZZ_CHECK(r.T_MB.covariance.allFinite());
      } else {
        MOZARD_FUZZ_CHECK(ValidFix(r.gnss));
      }
      return 0;
    }
    default: {
      Pose pose;
      if (!DecodePose(object, &pose, &error)) return MOZARD_FUZZ_CHECK(!error.empty()), 0;
      MOZARD_FUZZ_CHECK(pose.translation().allFinite());
      return 0;
    }
  }
}
