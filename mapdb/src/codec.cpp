// Element payloads: compact little-endian blobs (docs/mapdb.md, "Element payloads").
#include "codec.h"

#include <cmath>
#include <cstring>
#include <limits>

#include "mozard/mapdb/codec.h"

namespace mozard::mapdb::internal {
namespace {

class ByteWriter {
 public:
  template <typename T>
  void Put(T v) {
    const std::size_t n = bytes_.size();
    bytes_.resize(n + sizeof(T));
    std::memcpy(bytes_.data() + n, &v, sizeof(T));
  }
  void PutBytes(const std::uint8_t* p, std::size_t n) { bytes_.insert(bytes_.end(), p, p + n); }
  void PutVarint(std::uint64_t v) {
    while (v >= 0x80) {
      bytes_.push_back(static_cast<std::uint8_t>(v | 0x80));
      v >>= 7;
    }
    bytes_.push_back(static_cast<std::uint8_t>(v));
  }
  void PutSigned(std::int64_t v) {  // zigzag: small magnitudes of either sign take few bytes
    PutVarint((static_cast<std::uint64_t>(v) << 1) ^ static_cast<std::uint64_t>(v >> 63));
  }
  std::vector<std::uint8_t> Take() { return std::move(bytes_); }

 private:
  std::vector<std::uint8_t> bytes_;
};

class ByteReader {
 public:
  ByteReader(const std::uint8_t* p, std::size_t n) : p_(p), n_(n) {}
  template <typename T>
  bool Get(T* v) {
    if (n_ - pos_ < sizeof(T) || pos_ > n_) return false;
    std::memcpy(v, p_ + pos_, sizeof(T));
    pos_ += sizeof(T);
    return true;
  }
  bool GetBytes(std::size_t n, std::vector<std::uint8_t>* out) {
    if (n > n_ - pos_) return false;
    out->assign(p_ + pos_, p_ + pos_ + n);
    pos_ += n;
    return true;
  }
  /// LEB128 unsigned varint (at most 10 bytes).
  bool GetVarint(std::uint64_t* v) {
    *v = 0;
    for (int shift = 0; shift < 64; shift += 7) {
      std::uint8_t b = 0;
      if (!Get(&b)) return false;
      *v |= static_cast<std::uint64_t>(b & 0x7f) << shift;
      if (!(b & 0x80)) return true;
    }
    return false;
  }
  bool GetSigned(std::int64_t* v) {
    std::uint64_t u = 0;
    if (!GetVarint(&u)) return false;
    *v = static_cast<std::int64_t>(u >> 1) ^ -static_cast<std::int64_t>(u & 1);  // zigzag
    return true;
  }
  std::size_t remaining() const { return n_ - pos_; }
  bool done() const { return pos_ == n_; }

 private:
  const std::uint8_t* p_;
  std::size_t n_;
  std::size_t pos_ = 0;
};

constexpr std::uint8_t kFormat = kFormatFloat;  // landmarks and generic elements

}  // namespace

float FloatDown(double v) {
  float f = static_cast<float>(v);
  if (static_cast<double>(f) > v) f = std::nextafter(f, -std::numeric_limits<float>::infinity());
  return f;
}

float FloatUp(double v) {
  float f = static_cast<float>(v);
  if (static_cast<double>(f) < v) f = std::nextafter(f, std::numeric_limits<float>::infinity());
  return f;
}

// ---- curb splines and raw curb points -----------------------------------------------------------
namespace {

constexpr std::uint16_t kUniformKnots = 1;  // format 1 flag: clamped uniform knots, ends only
// Format 2 flags.
constexpr std::uint8_t kImplicitKnots = 1;  // clamped uniform knots, only the domain is stored
constexpr std::uint8_t kUnitDomain = 2;     // ... and the domain is [0, 1]: no knot stored

/// Coordinates beyond this are refused (the 1 mm grid index stays exact in a double).
constexpr double kMaxCoordinate = 1e9;

/// The clamped uniform knot vector of n control points and degree p over [a, b].
std::vector<double> UniformKnots(std::size_t n, int p, double a, double b) {
  std::vector<double> k(n + static_cast<std::size_t>(p) + 1);
  const std::size_t deg = static_cast<std::size_t>(p);
  for (std::size_t i = 0; i < k.size(); ++i) {
    if (i <= deg) {
      k[i] = a;
    } else if (i >= n) {
      k[i] = b;
    } else {
      k[i] = a + (b - a) * static_cast<double>(i - deg) / static_cast<double>(n - deg);
    }
  }
  return k;
}

/// What every decoded spline must be (a hostile or damaged payload must not hand its users a
/// spline they index out of bounds or evaluate to NaN): degree >= 1, at least degree + 1 control
/// points, n + degree + 1 finite non-decreasing knots, finite control points.
bool ValidKnots(const std::vector<double>& knots) {
  for (std::size_t i = 0; i < knots.size(); ++i) {
    if (!std::isfinite(knots[i]) || (i > 0 && knots[i] < knots[i - 1])) return false;
  }
  return true;
}

bool ValidSpline(const CurbSpline& s) {
  if (s.degree < 1 || s.control_points.size() < static_cast<std::size_t>(s.degree) + 1 ||
      s.knots.size() != s.control_points.size() + static_cast<std::size_t>(s.degree) + 1 ||
      !ValidKnots(s.knots)) {
    return false;
  }
  for (const auto& p : s.control_points) {
    if (!p.allFinite()) return false;
  }
  return true;
}

/// Whether the knots are the clamped uniform vector over [front, back] (compared as floats, the
/// precision knots are stored with).
bool UniformClamped(const CurbSpline& s) {
  if (s.knots.empty() || s.knots.size() != s.control_points.size() + s.degree + 1) return false;
  const auto u = UniformKnots(s.control_points.size(), s.degree, s.knots.front(), s.knots.back());
  for (std::size_t i = 0; i < u.size(); ++i) {
    if (static_cast<float>(u[i]) != static_cast<float>(s.knots[i])) return false;
  }
  return true;
}

std::int64_t Quantize(double v) { return std::llround(v / kCoordinateQuantumM); }
double Dequantize(std::int64_t q) { return static_cast<double>(q) * kCoordinateQuantumM; }

template <typename Vec>
bool EncodableCoordinates(const std::vector<Vec>& points) {
  for (const auto& p : points) {
    for (int i = 0; i < 3; ++i) {
      const double v = static_cast<double>(p[i]);
      if (!std::isfinite(v) || std::abs(v) > kMaxCoordinate) return false;
    }
  }
  return true;
}

/// Points as 1 mm grid indices: the first absolute, then deltas from the previous point, each a
/// zigzag varint (a 3 m step takes 2 bytes per axis).
template <typename Vec>
void PutQuantized(const std::vector<Vec>& points, ByteWriter* w) {
  std::int64_t prev[3] = {0, 0, 0};
  for (const auto& p : points) {
    for (int i = 0; i < 3; ++i) {
      const std::int64_t q = Quantize(static_cast<double>(p[i]));
      w->PutSigned(q - prev[i]);
      prev[i] = q;
    }
  }
}

template <typename Vec>
bool GetQuantized(ByteReader* r, std::vector<Vec>* points) {
  std::int64_t prev[3] = {0, 0, 0};
  for (auto& p : *points) {
    for (int i = 0; i < 3; ++i) {
      std::int64_t d = 0;
      if (!r->GetSigned(&d) || __builtin_add_overflow(prev[i], d, &prev[i])) return false;
      p[i] = static_cast<typename Vec::Scalar>(Dequantize(prev[i]));
    }
  }
  return true;
}

bool DecodeSplineV1(ByteReader& r, CurbSpline* s) {
  std::uint8_t degree = 0;
  std::uint16_t flags = 0;
  std::uint32_t n_control = 0, n_knots = 0;
  if (!r.Get(&degree) || !r.Get(&flags) || !r.Get(&n_control) || !r.Get(&n_knots)) return false;
  const bool uniform = flags & kUniformKnots;
  if (uniform && (degree < 1 || n_knots != n_control + degree + 1u)) return false;
  const std::size_t knot_floats = uniform ? 2 : n_knots;
  if (r.remaining() != 24 + 12ull * n_control + 4ull * knot_floats) return false;
  double anchor[3] = {0, 0, 0};
  for (double& a : anchor) r.Get(&a);
  s->degree = degree;
  s->control_points.resize(n_control);
  for (auto& p : s->control_points) {
    for (int i = 0; i < 3; ++i) {
      float f = 0.f;
      r.Get(&f);
      p[i] = anchor[i] + f;
    }
  }
  std::vector<double> stored(knot_floats);
  for (double& k : stored) {
    float f = 0.f;
    r.Get(&f);
    k = f;
  }
  if (uniform) {
    s->knots = UniformKnots(n_control, degree, stored[0], stored[1]);
    for (double& k : s->knots) k = static_cast<float>(k);  // as a float knot vector would be
  } else {
    s->knots = std::move(stored);
  }
  return ValidSpline(*s);
}

}  // namespace

bool Encodable(const CurbSpline& s) {
  return s.degree >= 1 && s.degree <= 255 &&
         s.control_points.size() >= static_cast<std::size_t>(s.degree) + 1 &&
         s.knots.size() == s.control_points.size() + static_cast<std::size_t>(s.degree) + 1 &&
         ValidKnots(s.knots) && EncodableCoordinates(s.control_points);
}

bool Encodable(const CurbPoints& p) { return EncodableCoordinates(p.points); }

// Spline, format 2: u8 format, u8 degree, u8 flags, varint n_control, then the control points
// (PutQuantized), then the knots: none (implicit over [0, 1]), f32 x2 (implicit over [a, b]) or
// f32 per knot (n_control + degree + 1).
std::vector<std::uint8_t> EncodeSpline(const CurbSpline& s) {
  const bool uniform = UniformClamped(s);
  const bool unit = uniform && static_cast<float>(s.knots.front()) == 0.f &&
                    static_cast<float>(s.knots.back()) == 1.f;
  ByteWriter w;
  w.Put<std::uint8_t>(kFormatQuantized);
  w.Put<std::uint8_t>(static_cast<std::uint8_t>(s.degree));
  w.Put<std::uint8_t>(static_cast<std::uint8_t>((uniform ? kImplicitKnots : 0) |
                                                (unit ? kUnitDomain : 0)));
  w.PutVarint(s.control_points.size());
  PutQuantized(s.control_points, &w);
  if (uniform && !unit) {
    w.Put<float>(static_cast<float>(s.knots.front()));
    w.Put<float>(static_cast<float>(s.knots.back()));
  } else if (!uniform) {
    for (double k : s.knots) w.Put<float>(static_cast<float>(k));
  }
  return w.Take();
}

bool DecodeSpline(const std::uint8_t* data, std::size_t size, CurbSpline* s) {
  ByteReader r(data, size);
  std::uint8_t format = 0;
  if (!r.Get(&format)) return false;
  if (format == kFormatFloat) return DecodeSplineV1(r, s);
  if (format != kFormatQuantized) return false;
  std::uint8_t degree = 0, flags = 0;
  std::uint64_t n = 0;
  if (!r.Get(&degree) || !r.Get(&flags) || degree < 1 || (flags & ~3u) ||
      ((flags & kUnitDomain) && !(flags & kImplicitKnots)) || !r.GetVarint(&n) ||
      n < degree + 1u || n > r.remaining()) {  // each control point takes >= 3 bytes
    return false;
  }
  s->degree = degree;
  s->control_points.resize(n);
  if (!GetQuantized(&r, &s->control_points)) return false;
  const std::size_t n_knots = n + degree + 1;
  if (flags & kImplicitKnots) {
    float a = 0.f, b = 1.f;
    if (!(flags & kUnitDomain) && (!r.Get(&a) || !r.Get(&b))) return false;
    s->knots = UniformKnots(n, degree, a, b);
    for (double& k : s->knots) k = static_cast<float>(k);  // as a float knot vector would be
  } else {
    if (r.remaining() != 4 * n_knots) return false;
    s->knots.resize(n_knots);
    for (double& k : s->knots) {
      float f = 0.f;
      r.Get(&f);
      k = f;
    }
  }
  return r.done() && ValidSpline(*s);
}

// Points, format 2: u8 format, varint n, the points (PutQuantized).
std::vector<std::uint8_t> EncodePoints(const CurbPoints& p) {
  ByteWriter w;
  w.Put<std::uint8_t>(kFormatQuantized);
  w.PutVarint(p.points.size());
  PutQuantized(p.points, &w);
  return w.Take();
}

bool DecodePoints(const std::uint8_t* data, std::size_t size, CurbPoints* p) {
  ByteReader r(data, size);
  std::uint8_t format = 0;
  if (!r.Get(&format)) return false;
  if (format == kFormatQuantized) {
    std::uint64_t n = 0;
    if (!r.GetVarint(&n) || n > r.remaining()) return false;
    p->points.resize(n);
    return GetQuantized(&r, &p->points) && r.done();
  }
  // Format 1: u8 format, u8 x3 pad, u32 n, f32 x3 per point (in M, as given).
  std::uint8_t pad = 0;
  std::uint32_t n = 0;
  if (format != kFormatFloat || !r.Get(&pad) || !r.Get(&pad) || !r.Get(&pad) || !r.Get(&n) ||
      r.remaining() != 12ull * n) {
    return false;
  }
  p->points.resize(n);
  for (auto& q : p->points) {
    for (int i = 0; i < 3; ++i) r.Get(&q[i]);
    if (!q.allFinite()) return false;
  }
  return true;
}

// Format 1 spline: u8 format, u8 degree, u16 flags, u32 n_control, u32 n_knots, f64 x3 anchor (the
// first control point), f32 x3 per control point (offset from the anchor), f32 per knot (or the
// first and last when uniform).
std::vector<std::uint8_t> EncodeSplineV1(const CurbSpline& s) {
  const bool uniform = UniformClamped(s);
  ByteWriter w;
  w.Put<std::uint8_t>(kFormatFloat);
  w.Put<std::uint8_t>(static_cast<std::uint8_t>(s.degree));
  w.Put<std::uint16_t>(uniform ? kUniformKnots : 0);
  w.Put<std::uint32_t>(static_cast<std::uint32_t>(s.control_points.size()));
  w.Put<std::uint32_t>(static_cast<std::uint32_t>(s.knots.size()));
  const Eigen::Vector3d anchor =
      s.control_points.empty() ? Eigen::Vector3d::Zero() : s.control_points.front();
  for (int i = 0; i < 3; ++i) w.Put<double>(anchor[i]);
  for (const auto& p : s.control_points) {
    for (int i = 0; i < 3; ++i) w.Put<float>(static_cast<float>(p[i] - anchor[i]));
  }
  if (uniform) {
    w.Put<float>(static_cast<float>(s.knots.front()));
    w.Put<float>(static_cast<float>(s.knots.back()));
  } else {
    for (double k : s.knots) w.Put<float>(static_cast<float>(k));
  }
  return w.Take();
}

std::vector<std::uint8_t> EncodePointsV1(const CurbPoints& p) {
  ByteWriter w;
  w.Put<std::uint8_t>(kFormatFloat);
  for (int i = 0; i < 3; ++i) w.Put<std::uint8_t>(0);
  w.Put<std::uint32_t>(static_cast<std::uint32_t>(p.points.size()));
  for (const auto& q : p.points) {
    for (int i = 0; i < 3; ++i) w.Put<float>(q[i]);
  }
  return w.Take();
}

// Landmark: u8 format, u8 descriptor kind (0 in maps before 2026-12-21: the byte was padding),
// u8 x2 pad, f64 x3 position, u16 descriptor_bytes, u16 n_descriptors, n * descriptor_bytes
// bytes. The observation count is a column (it changes on re-observation).
std::vector<std::uint8_t> EncodeLandmark(const VisualLandmark& l) {
  ByteWriter w;
  w.Put<std::uint8_t>(kFormat);
  w.Put<std::uint8_t>(static_cast<std::uint8_t>(l.descriptor_kind));
  for (int i = 0; i < 2; ++i) w.Put<std::uint8_t>(0);
  for (int i = 0; i < 3; ++i) w.Put<double>(l.position[i]);
  const std::size_t db = static_cast<std::size_t>(l.descriptor_bytes);
  w.Put<std::uint16_t>(static_cast<std::uint16_t>(db));
  w.Put<std::uint16_t>(static_cast<std::uint16_t>(db ? l.descriptors.size() / db : 0));
  w.PutBytes(l.descriptors.data(), l.descriptors.size());
  return w.Take();
}

bool DecodeLandmark(const std::uint8_t* data, std::size_t size, VisualLandmark* l) {
  ByteReader r(data, size);
  std::uint8_t format = 0, kind = 0, pad = 0;
  std::uint16_t db = 0, n = 0;
  if (!r.Get(&format) || format != kFormat || !r.Get(&kind) || !r.Get(&pad) || !r.Get(&pad)) {
    return false;
  }
  // A kind this build does not know (a newer writer) stays as it is: it matches no known kind.
  l->descriptor_kind = static_cast<DescriptorKind>(kind);
  for (int i = 0; i < 3; ++i) {
    if (!r.Get(&l->position[i])) return false;
  }
  // At least one descriptor of at least one byte (n * descriptor_bytes bytes, n >= 1).
  if (!r.Get(&db) || !r.Get(&n) || db == 0 || n == 0 || !l->position.allFinite() ||
      r.remaining() != static_cast<std::size_t>(db) * n) {
    return false;
  }
  l->descriptor_bytes = db;
  return r.GetBytes(static_cast<std::size_t>(db) * n, &l->descriptors);
}

// Generic: u8 format, u8 x3 pad, f64 x6 exact box (min xyz, max xyz), the plugin's bytes.
std::vector<std::uint8_t> EncodeGeneric(const GenericElement& g) {
  ByteWriter w;
  w.Put<std::uint8_t>(kFormat);
  for (int i = 0; i < 3; ++i) w.Put<std::uint8_t>(0);
  for (int i = 0; i < 3; ++i) w.Put<double>(g.box_min[i]);
  for (int i = 0; i < 3; ++i) w.Put<double>(g.box_max[i]);
  w.PutBytes(g.data.data(), g.data.size());
  return w.Take();
}

bool DecodeGeneric(const std::uint8_t* data, std::size_t size, GenericElement* g) {
  ByteReader r(data, size);
  std::uint8_t format = 0, pad = 0;
  if (!r.Get(&format) || format != kFormat || !r.Get(&pad) || !r.Get(&pad) || !r.Get(&pad)) {
    return false;
  }
  for (int i = 0; i < 3; ++i) {
    if (!r.Get(&g->box_min[i])) return false;
  }
  for (int i = 0; i < 3; ++i) {
    if (!r.Get(&g->box_max[i])) return false;
  }
  if (!g->box_min.allFinite() || !g->box_max.allFinite() ||
      (g->box_min.array() > g->box_max.array()).any()) {
    return false;
  }
  return r.GetBytes(r.remaining(), &g->data);
}

}  // namespace mozard::mapdb::internal

namespace mozard::mapdb {

std::int64_t EncodedSize(const CurbSpline& spline) {
  return static_cast<std::int64_t>(internal::EncodeSpline(spline).size());
}
std::int64_t EncodedSize(const CurbPoints& points) {
  return static_cast<std::int64_t>(internal::EncodePoints(points).size());
}
std::int64_t EncodedSize(const VisualLandmark& landmark) {
  return static_cast<std::int64_t>(internal::EncodeLandmark(landmark).size());
}
std::int64_t EncodedSize(const GenericElement& element) {
  return static_cast<std::int64_t>(internal::EncodeGeneric(element).size());
}

CurbSpline StoredForm(const CurbSpline& spline) {
  if (!internal::Encodable(spline)) return spline;
  CurbSpline out = spline;
  const auto bytes = internal::EncodeSpline(spline);
  if (!internal::DecodeSpline(bytes.data(), bytes.size(), &out)) return spline;
  return out;
}

CurbPoints StoredForm(const CurbPoints& points) {
  if (!internal::Encodable(points)) return points;
  CurbPoints out = points;
  const auto bytes = internal::EncodePoints(points);
  if (!internal::DecodePoints(bytes.data(), bytes.size(), &out)) return points;
  return out;
}

}  // namespace mozard::mapdb
