// Element payloads: compact little-endian blobs (docs/mapdb.md, "Element payloads").
#include <cmath>
#include <cstring>
#include <limits>

#include "store_impl.h"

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
  std::size_t remaining() const { return n_ - pos_; }
  bool done() const { return pos_ == n_; }

 private:
  const std::uint8_t* p_;
  std::size_t n_;
  std::size_t pos_ = 0;
};

constexpr std::uint8_t kFormat = 1;  // first byte of every payload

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

// Spline: u8 format, u8 degree, u16 pad, u32 n_control, u32 n_knots, f64 x3 anchor (the first
// control point), f32 x3 per control point (offset from the anchor), f32 per knot.
namespace {
constexpr std::uint16_t kUniformKnots =
    1;  // spline flag: clamped uniform knots, first and last only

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
}  // namespace

std::vector<std::uint8_t> EncodeSpline(const CurbSpline& s) {
  // Clamped uniform knots (the usual curb fit) are stored as their first and last value.
  bool uniform = !s.knots.empty() && s.knots.size() == s.control_points.size() + s.degree + 1;
  if (uniform) {
    const auto u = UniformKnots(s.control_points.size(), s.degree, s.knots.front(), s.knots.back());
    for (std::size_t i = 0; i < u.size() && uniform; ++i) {
      uniform = static_cast<float>(u[i]) == static_cast<float>(s.knots[i]);
    }
  }
  ByteWriter w;
  w.Put<std::uint8_t>(kFormat);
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

bool DecodeSpline(const std::uint8_t* data, std::size_t size, CurbSpline* s) {
  ByteReader r(data, size);
  std::uint8_t format = 0, degree = 0;
  std::uint16_t flags = 0;
  std::uint32_t n_control = 0, n_knots = 0;
  if (!r.Get(&format) || format != kFormat || !r.Get(&degree) || !r.Get(&flags) ||
      !r.Get(&n_control) || !r.Get(&n_knots)) {
    return false;
  }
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
  return true;
}

// Points: u8 format, u8 x3 pad, u32 n, f32 x3 per point (in M, as given).
std::vector<std::uint8_t> EncodePoints(const CurbPoints& p) {
  ByteWriter w;
  w.Put<std::uint8_t>(kFormat);
  for (int i = 0; i < 3; ++i) w.Put<std::uint8_t>(0);
  w.Put<std::uint32_t>(static_cast<std::uint32_t>(p.points.size()));
  for (const auto& q : p.points) {
    for (int i = 0; i < 3; ++i) w.Put<float>(q[i]);
  }
  return w.Take();
}

bool DecodePoints(const std::uint8_t* data, std::size_t size, CurbPoints* p) {
  ByteReader r(data, size);
  std::uint8_t format = 0, pad = 0;
  std::uint32_t n = 0;
  if (!r.Get(&format) || format != kFormat || !r.Get(&pad) || !r.Get(&pad) || !r.Get(&pad) ||
      !r.Get(&n) || r.remaining() != 12ull * n) {
    return false;
  }
  p->points.resize(n);
  for (auto& q : p->points) {
    for (int i = 0; i < 3; ++i) r.Get(&q[i]);
  }
  return true;
}

// Landmark: u8 format, u8 x3 pad, f64 x3 position, u16 descriptor_bytes, u16 n_descriptors,
// n * descriptor_bytes bytes. The observation count is a column (it changes on re-observation).
std::vector<std::uint8_t> EncodeLandmark(const VisualLandmark& l) {
  ByteWriter w;
  w.Put<std::uint8_t>(kFormat);
  for (int i = 0; i < 3; ++i) w.Put<std::uint8_t>(0);
  for (int i = 0; i < 3; ++i) w.Put<double>(l.position[i]);
  const std::size_t db = static_cast<std::size_t>(l.descriptor_bytes);
  w.Put<std::uint16_t>(static_cast<std::uint16_t>(db));
  w.Put<std::uint16_t>(static_cast<std::uint16_t>(db ? l.descriptors.size() / db : 0));
  w.PutBytes(l.descriptors.data(), l.descriptors.size());
  return w.Take();
}

bool DecodeLandmark(const std::uint8_t* data, std::size_t size, VisualLandmark* l) {
  ByteReader r(data, size);
  std::uint8_t format = 0, pad = 0;
  std::uint16_t db = 0, n = 0;
  if (!r.Get(&format) || format != kFormat || !r.Get(&pad) || !r.Get(&pad) || !r.Get(&pad)) {
    return false;
  }
  for (int i = 0; i < 3; ++i) {
    if (!r.Get(&l->position[i])) return false;
  }
  if (!r.Get(&db) || !r.Get(&n) || r.remaining() != static_cast<std::size_t>(db) * n) return false;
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
  return r.GetBytes(r.remaining(), &g->data);
}

}  // namespace mozard::mapdb::internal
