// The map store's element payload decoders (mapdb/src/codec.h, docs/mapdb.md "Element
// payloads"). The first byte chooses the decoder: 0 curb spline, 1 raw curb points, 2 landmark,
// 3 generic element. A payload that decodes and can be encoded again decodes to the same element.
#include <cmath>

#include "codec.h"
#include "fuzz_target.h"

namespace {

using namespace mozard;
using namespace mozard::mapdb::internal;

void Spline(const std::uint8_t* data, std::size_t size) {
  CurbSpline s;
  if (!DecodeSpline(data, size, &s)) return;
  MOZARD_FUZZ_CHECK(s.degree >= 1);
  MOZARD_FUZZ_CHECK(s.knots.size() == s.control_points.size() + static_cast<size_t>(s.degree) + 1);
  for (const auto& p : s.control_points) MOZARD_FUZZ_CHECK(p.allFinite());
  if (!Encodable(s)) return;
  const std::vector<std::uint8_t> bytes = EncodeSpline(s);
  CurbSpline again;
  MOZARD_FUZZ_CHECK(DecodeSpline(bytes.data(), bytes.size(), &again));
  MOZARD_FUZZ_CHECK(again.degree == s.degree && again.knots == s.knots);
  MOZARD_FUZZ_CHECK(again.control_points.size() == s.control_points.size());
  // Within half a millimetre (docs/mapdb.md), plus the rounding of the double at the coordinate
  // (a coordinate on a half millimetre comes back 0.5 mm off, give or take its last bits).
  for (size_t i = 0; i < s.control_points.size(); ++i) {
    for (int a = 0; a < 3; ++a) {
      const double v = s.control_points[i][a];
      MOZARD_FUZZ_CHECK(std::abs(again.control_points[i][a] - v) <= 5e-4 + 4e-15 * std::abs(v));
    }
  }
}

void Points(const std::uint8_t* data, std::size_t size) {
  CurbPoints c;
  if (!DecodePoints(data, size, &c)) return;
  for (const auto& p : c.points) MOZARD_FUZZ_CHECK(p.allFinite());
  if (!Encodable(c)) return;
  const std::vector<std::uint8_t> bytes = EncodePoints(c);
  CurbPoints again;
  MOZARD_FUZZ_CHECK(DecodePoints(bytes.data(), bytes.size(), &again));
  MOZARD_FUZZ_CHECK(again.points.size() == c.points.size());
}

void Landmark(const std::uint8_t* data, std::size_t size) {
  VisualLandmark l;
  if (!DecodeLandmark(data, size, &l)) return;
  MOZARD_FUZZ_CHECK(l.descriptor_bytes > 0);
  MOZARD_FUZZ_CHECK(l.descriptors.size() % static_cast<size_t>(l.descriptor_bytes) == 0);
  const std::vector<std::uint8_t> bytes = EncodeLandmark(l);
  VisualLandmark again;
  MOZARD_FUZZ_CHECK(DecodeLandmark(bytes.data(), bytes.size(), &again));
  MOZARD_FUZZ_CHECK(again.descriptors == l.descriptors);
  MOZARD_FUZZ_CHECK(again.position == l.position || !l.position.allFinite());
}

void Generic(const std::uint8_t* data, std::size_t size) {
  GenericElement g;
  if (!DecodeGeneric(data, size, &g)) return;
  const std::vector<std::uint8_t> bytes = EncodeGeneric(g);
  GenericElement again;
  MOZARD_FUZZ_CHECK(DecodeGeneric(bytes.data(), bytes.size(), &again));
  MOZARD_FUZZ_CHECK(again.data == g.data);
}

}  // namespace

MOZARD_FUZZ_TARGET(map_payload) {
  if (size == 0) return 0;
  switch (data[0] % 4) {
    case 0: Spline(data + 1, size - 1); break;
    case 1: Points(data + 1, size - 1); break;
    case 2: Landmark(data + 1, size - 1); break;
    default: Generic(data + 1, size - 1); break;
  }
  return 0;
}
