// session.yaml (core/session.h ParseSessionInfo, what ReadSessionInfo runs on the file's text).
#include <cmath>

#include "fuzz_target.h"
#include "mozard/core/session.h"

MOZARD_FUZZ_TARGET(session_yaml) {
  using namespace mozard;
  session::SessionInfo info;
  std::string error;
  if (!session::ParseSessionInfo(fuzz::Text(data, size), "session.yaml", &info, &error)) {
    MOZARD_FUZZ_CHECK(fuzz::StartsWith(error, "session.yaml"));
    return 0;
  }
  MOZARD_FUZZ_CHECK(!info.name.empty());
  std::string why;
  MOZARD_FUZZ_CHECK(info.rig.IsValid(&why));
  if (info.geo_reference) {
    MOZARD_FUZZ_CHECK(std::abs(info.geo_reference->latitude_deg) <= 90);
    MOZARD_FUZZ_CHECK(std::abs(info.geo_reference->longitude_deg) <= 180);
  }
  return 0;
}
