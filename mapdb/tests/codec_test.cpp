// The element codec: format 2 (1 mm quantized curb splines and points) round trips within the
// stated error anywhere in M, sizes, implicit and explicit knots, old payloads, corrupt input.
#include "mozard/mapdb/codec.h"

#include <gtest/gtest.h>

#include <limits>
#include <random>

#include "codec.h"

namespace mozard::mapdb {
namespace {

CurbSpline RandomSpline(std::mt19937_64& rng, double x0, double y0, int n, double length) {
  std::uniform_real_distribution<double> jitter(-0.3, 0.3);
  CurbSpline s;
  s.degree = 3;
  for (int i = 0; i < n; ++i) {
    s.control_points.emplace_back(x0 + length * i / (n - 1) + jitter(rng), y0 + jitter(rng),
                                  -0.1 + 0.1 * jitter(rng));
  }
  s.knots.assign(4, 0.0);
  for (int i = 1; i < n - 3; ++i) s.knots.push_back(static_cast<double>(i) / (n - 3));
  s.knots.insert(s.knots.end(), 4, 1.0);
  return s;
}

TEST(Codec, QuantizedSplinesComeBackWithinHalfAMillimetrePerAxisAnywhereInM) {
  std::mt19937_64 rng(7);
  double worst = 0.0;
  for (double far : {0.0, 1234.5678, -98765.4321, 4.2e6, -8.9e8}) {  // up to UTM-like offsets
    for (int k = 0; k < 200; ++k) {
      const CurbSpline s = RandomSpline(rng, far + k, far - 3.0 * k, 4 + k % 9, 5.0 + k % 40);
      const auto bytes = internal::EncodeSpline(s);
      CurbSpline d;
      ASSERT_TRUE(internal::DecodeSpline(bytes.data(), bytes.size(), &d));
      ASSERT_EQ(d.control_points.size(), s.control_points.size());
      ASSERT_EQ(d.knots.size(), s.knots.size());
      EXPECT_EQ(d.degree, 3);
      for (std::size_t i = 0; i < s.control_points.size(); ++i) {
        const Eigen::Vector3d e = d.control_points[i] - s.control_points[i];
        EXPECT_LE(e.cwiseAbs().maxCoeff(), 0.5e-3 + 1e-9) << far;
        worst = std::max(worst, e.norm());
      }
      for (std::size_t i = 0; i < s.knots.size(); ++i) {
        EXPECT_NEAR(d.knots[i], s.knots[i], 1e-7);
      }
      EXPECT_EQ(EncodedSize(s), static_cast<std::int64_t>(bytes.size()));
      // Encoding what was decoded gives the same bytes: the grid is fixed in M.
      EXPECT_EQ(internal::EncodeSpline(d), bytes);
    }
  }
  EXPECT_LT(worst, 1e-3);  // at most sqrt(3) * 0.5 mm
}

TEST(Codec, ASevenPointCurbSplineTakesAThirdOfTheOldFormat) {
  std::mt19937_64 rng(1);
  const CurbSpline s = RandomSpline(rng, 2500.0, 1300.0, 7, 20.0);  // the benchmark's curb
  const std::int64_t now = EncodedSize(s);
  const auto old = static_cast<std::int64_t>(internal::EncodeSplineV1(s).size());
  EXPECT_EQ(old, 128);  // 36 + 12 * 7 + 2 knot floats
  // 4 header bytes, 4 + 4 + 2 for the first point, 2 + 2 + 1 per 3.3 m step (0.3 m jitter),
  // no knots.
  EXPECT_LE(now, 44);
  EXPECT_GE(now, 20);
}

TEST(Codec, KnotsAreImplicitWhenUniformAndExplicitOtherwise) {
  std::mt19937_64 rng(3);
  CurbSpline unit = RandomSpline(rng, 0, 0, 7, 20.0);
  CurbSpline domain = unit;
  for (double& k : domain.knots) k = 5.0 + 20.0 * k;  // uniform over [5, 25]
  CurbSpline odd = unit;
  odd.knots[4] = 0.1;  // not uniform
  const std::int64_t a = EncodedSize(unit), b = EncodedSize(domain), c = EncodedSize(odd);
  EXPECT_EQ(b, a + 8);                                    // the domain as two floats
  EXPECT_EQ(c, a + 4 * static_cast<std::int64_t>(odd.knots.size()));  // every knot
  for (const CurbSpline* s : {&unit, &domain, &odd}) {
    const CurbSpline d = StoredForm(*s);
    ASSERT_EQ(d.knots.size(), s->knots.size());
    for (std::size_t i = 0; i < d.knots.size(); ++i) {
      EXPECT_EQ(d.knots[i], static_cast<double>(static_cast<float>(s->knots[i])));
    }
  }
  CurbSpline linear;  // degree 1, 2 points
  linear.degree = 1;
  linear.control_points = {{0, 0, 0}, {3, 4, 0}};
  linear.knots = {0, 0, 1, 1};
  const CurbSpline d = StoredForm(linear);
  EXPECT_EQ(d.degree, 1);
  EXPECT_EQ(d.knots, linear.knots);
  EXPECT_EQ(d.control_points, linear.control_points);
}

TEST(Codec, RawCurbPointsAreQuantizedToo) {
  CurbPoints p;
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<float> u(-2.f, 2.f);
  for (int i = 0; i < 100; ++i) p.points.emplace_back(3000.f + u(rng), -4000.f + u(rng), u(rng));
  const auto bytes = internal::EncodePoints(p);
  EXPECT_EQ(EncodedSize(p), static_cast<std::int64_t>(bytes.size()));
  EXPECT_LE(bytes.size(), 100u * 12 / 2 + 8);  // 2 bytes per axis for steps up to 8 m
  CurbPoints d;
  ASSERT_TRUE(internal::DecodePoints(bytes.data(), bytes.size(), &d));
  ASSERT_EQ(d.points.size(), p.points.size());
  for (std::size_t i = 0; i < p.points.size(); ++i) {
    // Half a millimetre of grid plus half a float step at 4 km (0.24 mm).
    EXPECT_LE((d.points[i] - p.points[i]).cwiseAbs().maxCoeff(), 0.75e-3f);
  }
}

TEST(Codec, OldFormatPayloadsStillDecode) {
  std::mt19937_64 rng(9);
  const CurbSpline s = RandomSpline(rng, 100.123456, -50.654321, 6, 15.0);
  const auto old = internal::EncodeSplineV1(s);
  CurbSpline d;
  ASSERT_TRUE(internal::DecodeSpline(old.data(), old.size(), &d));
  for (std::size_t i = 0; i < s.control_points.size(); ++i) {
    EXPECT_LT((d.control_points[i] - s.control_points[i]).norm(), 1e-5);
  }
  CurbPoints p;
  p.points = {{1.2345f, 2.3456f, 3.4567f}};
  const auto oldp = internal::EncodePointsV1(p);
  CurbPoints dp;
  ASSERT_TRUE(internal::DecodePoints(oldp.data(), oldp.size(), &dp));
  EXPECT_EQ(dp.points, p.points);
}

// The landmark's descriptor kind lives in what was the first padding byte: payloads written
// before it (a zero there) read as kUnknown, new ones keep their kind.
TEST(Codec, LandmarksKeepTheirDescriptorKindAndOldPayloadsReadAsUnknown) {
  VisualLandmark l;
  l.position = {1.5, -2.25, 3.0};
  l.descriptor_bytes = 32;
  l.descriptors.assign(64, 0xA5);
  for (DescriptorKind kind : {DescriptorKind::kOrb, DescriptorKind::kBrisk, DescriptorKind::kFastBrief,
                              DescriptorKind::kUnknown}) {
    l.descriptor_kind = kind;
    const auto bytes = internal::EncodeLandmark(l);
    VisualLandmark d;
    ASSERT_TRUE(internal::DecodeLandmark(bytes.data(), bytes.size(), &d));
    EXPECT_EQ(d.descriptor_kind, kind);
    EXPECT_EQ(d.descriptors, l.descriptors);
    EXPECT_EQ(d.position, l.position);
  }
  l.descriptor_kind = DescriptorKind::kFastBrief;
  auto old = internal::EncodeLandmark(l);
  ASSERT_EQ(old[1], 3);
  old[1] = 0;  // as written before 2026-12-21
  VisualLandmark d;
  ASSERT_TRUE(internal::DecodeLandmark(old.data(), old.size(), &d));
  EXPECT_EQ(d.descriptor_kind, DescriptorKind::kUnknown);
  EXPECT_FALSE(DescriptorKindsComparable(DescriptorKind::kOrb, DescriptorKind::kFastBrief));
  EXPECT_TRUE(DescriptorKindsComparable(DescriptorKind::kUnknown, DescriptorKind::kFastBrief));
  EXPECT_TRUE(DescriptorKindsComparable(DescriptorKind::kOrb, DescriptorKind::kOrb));
}

TEST(Codec, CorruptPayloadsAreRejectedNotRead) {
  std::mt19937_64 rng(11);
  const CurbSpline s = RandomSpline(rng, 10, 10, 7, 20.0);
  const auto bytes = internal::EncodeSpline(s);
  CurbSpline d;
  for (std::size_t n = 0; n < bytes.size(); ++n) {
    EXPECT_FALSE(internal::DecodeSpline(bytes.data(), n, &d)) << n;  // every truncation
  }
  auto longer = bytes;
  longer.push_back(0);
  EXPECT_FALSE(internal::DecodeSpline(longer.data(), longer.size(), &d));
  auto bad_format = bytes;
  bad_format[0] = 7;
  EXPECT_FALSE(internal::DecodeSpline(bad_format.data(), bad_format.size(), &d));
  auto huge = bytes;
  huge[3] = 0xff;  // control point count's varint runs on
  EXPECT_FALSE(internal::DecodeSpline(huge.data(), huge.size(), &d));
  CurbPoints p;
  p.points = {{1, 2, 3}, {4, 5, 6}};
  const auto pb = internal::EncodePoints(p);
  CurbPoints dp;
  for (std::size_t n = 0; n < pb.size(); ++n) {
    EXPECT_FALSE(internal::DecodePoints(pb.data(), n, &dp)) << n;
  }
  const std::vector<std::uint8_t> overflow = {2, 1, 0xfe, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff,
                                              0xff, 0xff, 0x01, 0xfe, 0xff, 0xff, 0xff, 0xff,
                                              0xff, 0xff, 0xff, 0xff, 0x01, 0, 0, 0, 0};
  EXPECT_FALSE(internal::DecodePoints(overflow.data(), overflow.size(), &dp));
}

// Found by fuzzing (tests/fuzz/corpus/map_payload/crash-spline-v1-nan): an old-format spline
// with a NaN offset decoded into a spline with a NaN control point. Decoders now refuse what no
// encoder writes: non-finite values, a degree of 0, too few control points, a knot count that
// does not fit, knots that decrease; landmarks without descriptors; generic boxes inside out.
TEST(Codec, DecodedElementsAreValidOrRefused) {
  std::mt19937_64 rng(12);
  const CurbSpline good = RandomSpline(rng, 10, 10, 7, 20.0);
  auto decodes = [](CurbSpline s) {
    const auto bytes = internal::EncodeSplineV1(s);
    CurbSpline d;
    return internal::DecodeSpline(bytes.data(), bytes.size(), &d);
  };
  EXPECT_TRUE(decodes(good));
  CurbSpline s = good;
  s.control_points[2].x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(decodes(s));
  s = good;
  s.knots[5] = std::numeric_limits<double>::infinity();
  EXPECT_FALSE(decodes(s));
  s = good;
  std::swap(s.knots[4], s.knots[6]);  // decreasing
  EXPECT_FALSE(decodes(s));
  s = good;
  s.knots.pop_back();  // n + degree knots
  EXPECT_FALSE(decodes(s));
  s = good;
  s.degree = 0;
  s.knots.resize(s.control_points.size() + 1, 1.0);
  EXPECT_FALSE(decodes(s));
  // The fuzzer's input itself (after its selector byte).
  const std::vector<std::uint8_t> found = {
      0x01, 0x03, 0x01, 0x00, 0x04, 0x00, 0x00, 0x00, 0x08, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
      0x80, 0x00, 0x00, 0x59, 0x40, 0x00, 0x00, 0x00, 0x00, 0x00, 0x69, 0x40, 0x00, 0x00, 0x00,
      0x00, 0x00, 0x00, 0xf0, 0x3f, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
      0x00, 0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xf7,
      0x00, 0x40, 0xcd, 0xcc, 0xcc, 0x3d, 0x00, 0x00, 0x00, 0x00, 0x00, 0x40, 0x40, 0xcd, 0xcc,
      0x4c, 0x3e, 0x00, 0x00, 0x00, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00, 0x80, 0x3f};
  CurbSpline d;
  EXPECT_FALSE(internal::DecodeSpline(found.data(), found.size(), &d));

  CurbPoints p;
  p.points = {{1, 2, 3}, {std::numeric_limits<float>::quiet_NaN(), 5, 6}};
  const auto pb = internal::EncodePointsV1(p);
  CurbPoints dp;
  EXPECT_FALSE(internal::DecodePoints(pb.data(), pb.size(), &dp));

  VisualLandmark l;
  l.descriptor_bytes = 32;
  l.descriptors.assign(32, 1);
  const auto lb = internal::EncodeLandmark(l);
  VisualLandmark dl;
  EXPECT_TRUE(internal::DecodeLandmark(lb.data(), lb.size(), &dl));
  l.descriptors.clear();  // no descriptor
  const auto empty = internal::EncodeLandmark(l);
  EXPECT_FALSE(internal::DecodeLandmark(empty.data(), empty.size(), &dl));
  l.descriptors.assign(32, 1);
  l.position.y() = std::numeric_limits<double>::infinity();
  const auto inf = internal::EncodeLandmark(l);
  EXPECT_FALSE(internal::DecodeLandmark(inf.data(), inf.size(), &dl));

  GenericElement g;
  g.box_min = {0, 0, 0};
  g.box_max = {1, 1, 1};
  const auto gb = internal::EncodeGeneric(g);
  GenericElement dg;
  EXPECT_TRUE(internal::DecodeGeneric(gb.data(), gb.size(), &dg));
  g.box_min.x() = 2;  // inside out
  const auto inside_out = internal::EncodeGeneric(g);
  EXPECT_FALSE(internal::DecodeGeneric(inside_out.data(), inside_out.size(), &dg));
}

TEST(Codec, GeometryTheStoreCannotEncodeIsRefused) {
  CurbSpline s;
  s.degree = 3;
  s.control_points.assign(4, Eigen::Vector3d(1, 2, 3));
  s.knots = {0, 0, 0, 0, 1, 1, 1, 1};
  EXPECT_TRUE(internal::Encodable(s));
  s.control_points[1].x() = std::nan("");
  EXPECT_FALSE(internal::Encodable(s));
  s.control_points[1].x() = 2e9;
  EXPECT_FALSE(internal::Encodable(s));
  EXPECT_EQ(StoredForm(s).control_points[1].x(), 2e9);  // given back unchanged
  s.control_points[1].x() = 1;
  s.knots.pop_back();
  EXPECT_FALSE(internal::Encodable(s));
  CurbPoints p;
  p.points = {{1, 2, std::numeric_limits<float>::infinity()}};
  EXPECT_FALSE(internal::Encodable(p));
}

}  // namespace
}  // namespace mozard::mapdb
