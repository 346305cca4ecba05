// The daemon's query strings: httplib's parser (what the HTTP layer runs on the request line's
// query) and the parameter decoders the handlers call on its values (server/daemon/src/wire.h:
// ParseStampText for stamp_ns, DecodeGrayImage's width and height).
// Eigen first: httplib.h includes <resolv.h>, whose _res macro breaks Eigen's headers after it.
#include "fuzz_target.h"
#include "wire.h"

#include <httplib.h>

MOZARD_FUZZ_TARGET(daemon_query) {
  using namespace mozard;
  httplib::Params params;
  httplib::detail::parse_query_text(fuzz::Text(data, size), params);
  for (const auto& [key, value] : params) {
    Stamp stamp;
    std::string error;
    // The handlers name the parameter they read ("stamp_ns"); a key may hold any byte, NUL too.
    if (daemon::ParseStampText(value, "stamp_ns", &stamp, &error)) {
      MOZARD_FUZZ_CHECK(stamp.ns >= 0);
      // The decimal digits of the value, without leading zeros.
      const size_t first = value.find_first_not_of('0');
      MOZARD_FUZZ_CHECK(std::to_string(stamp.ns) == (first == std::string::npos ? "0" : value.substr(first)));
    } else {
      MOZARD_FUZZ_CHECK(fuzz::StartsWith(error, "stamp_ns: "));
    }
  }
  return 0;
}
