// The daemon's binary bodies, through the functions its HTTP handlers call (server/daemon/src/
// wire.h). The first byte chooses: 0 curbs (N x 12 bytes), 1 a LiDAR scan (N x 16 bytes),
// 2 keypoints (the .kpt layout), 3 a grey image whose width and height are the next two
// little-endian uint16 (query parameters in the daemon).
#include <cmath>

#include "fuzz_target.h"
#include "wire.h"

MOZARD_FUZZ_TARGET(daemon_binary) {
  using namespace mozard;
  using namespace mozard::daemon;
  if (size == 0) return 0;
  std::string body = fuzz::Text(data + 1, size - 1);
  std::string error;
  switch (data[0] % 4) {
    case 0: {
      CurbObservation m;
      if (!DecodeCurbsBinary(body, &m, &error)) return MOZARD_FUZZ_CHECK(!error.empty()), 0;
      MOZARD_FUZZ_CHECK(m.points_B.size() * 12 == body.size());
      for (const auto& p : m.points_B) MOZARD_FUZZ_CHECK(p.allFinite());
      MOZARD_FUZZ_CHECK(EncodeCurbsBinary(m) == body);
      return 0;
    }
    case 1: {
      LidarScan m;
      if (!DecodeLidarBinary(body, &m, &error)) return MOZARD_FUZZ_CHECK(!error.empty()), 0;
      MOZARD_FUZZ_CHECK(m.points_L.size() * 16 == body.size());
      MOZARD_FUZZ_CHECK(EncodeLidarBinary(m) == body);
      return 0;
    }
    case 2: {
      CameraFrame f;
      if (!DecodeKeypoints(body, &f, &error)) return MOZARD_FUZZ_CHECK(!error.empty()), 0;
      MOZARD_FUZZ_CHECK(f.descriptor_bytes > 0);
      MOZARD_FUZZ_CHECK(f.descriptors.size() == f.keypoints.size() * static_cast<size_t>(f.descriptor_bytes));
      MOZARD_FUZZ_CHECK(EncodeKeypoints(f) == body);
      return 0;
    }
    default: {
      if (body.size() < 4) return 0;
      const int width = static_cast<std::uint8_t>(body[0]) | static_cast<std::uint8_t>(body[1]) << 8;
      const int height = static_cast<std::uint8_t>(body[2]) | static_cast<std::uint8_t>(body[3]) << 8;
      body.erase(0, 4);
      CameraFrame f;
      if (!DecodeGrayImage(body, width, height, &f, &error)) return MOZARD_FUZZ_CHECK(!error.empty()), 0;
      MOZARD_FUZZ_CHECK(static_cast<size_t>(width) * static_cast<size_t>(height) == body.size());
      return 0;
    }
  }
}
