#include "wire.h"

#include <cmath>
#include <cstring>
#include <limits>
#include <set>
#include "mozard/core/linalg.h"


namespace mozard::daemon {
namespace {

using nlohmann::json;

bool Fail(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

/// Reads the fields of one JSON object, remembering which were read; Finish() rejects the rest.
class Fields {
 public:
  Fields(const json& object, std::string prefix) : object_(object), prefix_(std::move(prefix)) {}

  bool Has(const char* key) const { return object_.contains(key); }

  bool Stamp(const char* key, mozard::Stamp* stamp, std::string* error) {
    const json* v = Find(key);
    if (!v) return Fail(error, Name(key) + ": required field missing");
    if (v->is_number_unsigned()) {
      const auto u = v->get<std::uint64_t>();
      if (u > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max())) {
        return Fail(error, Name(key) + ": out of range");
      }
      stamp->ns = static_cast<std::int64_t>(u);
      return true;
    }
    if (v->is_number_integer()) {
      const auto i = v->get<std::int64_t>();
      if (i < 0) return Fail(error, Name(key) + ": must be >= 0 (nanoseconds)");
      stamp->ns = i;
      return true;
    }
    return Fail(error, Name(key) + ": must be an integer (nanoseconds), got " + v->type_name());
  }

  /// A finite number; `required` false keeps *value when absent.
  bool Number(const char* key, bool required, double* value, std::string* error) {
    const json* v = Find(key);
    if (!v) return required ? Fail(error, Name(key) + ": required field missing") : true;
    return NumberValue(*v, Name(key), value, error);
  }

  bool Vector3(const char* key, bool required, Eigen::Vector3d* value, std::string* error) {
    const json* v = Find(key);
    if (!v) return required ? Fail(error, Name(key) + ": required field missing") : true;
    return ArrayValue(*v, Name(key), 3, value->data(), error);
  }

  bool Array(const char* key, int size, double* out, std::string* error) {
    const json* v = Find(key);
    if (!v) return Fail(error, Name(key) + ": required field missing");
    return ArrayValue(*v, Name(key), size, out, error);
  }

  const json* Object(const char* key) { return Find(key); }

  bool Finish(std::string* error) const {
    for (auto it = object_.begin(); it != object_.end(); ++it) {
      if (!used_.count(it.key())) return Fail(error, Name(it.key().c_str()) + ": unknown field");
    }
    return true;
  }

  static bool NumberValue(const json& v, const std::string& name, double* value,
                          std::string* error) {
    if (!v.is_number()) return Fail(error, name + ": must be a number, got " + v.type_name());
    const double d = v.get<double>();
    if (!std::isfinite(d)) return Fail(error, name + ": must be finite");
    *value = d;
    return true;
  }

  static bool ArrayValue(const json& v, const std::string& name, int size, double* out,
                         std::string* error) {
    if (!v.is_array() || static_cast<int>(v.size()) != size) {
      return Fail(error, name + ": must be an array of " + std::to_string(size) + " numbers");
    }
    for (int i = 0; i < size; ++i) {
      if (!NumberValue(v[static_cast<size_t>(i)], name + "[" + std::to_string(i) + "]", &out[i],
                       error)) {
        return false;
      }
    }
    return true;
  }

 private:
  const json* Find(const char* key) {
    used_.insert(key);
    auto it = object_.find(key);
    return it == object_.end() ? nullptr : &*it;
  }
  std::string Name(const char* key) const { return prefix_ + key; }

  const json& object_;
  std::string prefix_;
  std::set<std::string> used_;
};

template <typename T>
T ReadLE(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));  // the daemon runs on little-endian machines (x86-64, aarch64)
  return v;
}

template <typename T>
void AppendLE(std::string* out, T v) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  out->append(b, sizeof(T));
}

bool FiniteFloats(const float* v, int n) {
  for (int i = 0; i < n; ++i) {
    if (!std::isfinite(v[i])) return false;
  }
  return true;
}

}  // namespace

bool ParseObject(const std::string& body, nlohmann::json* object, std::string* error) {
  // nlohmann throws parse_error on syntax and out_of_range on number overflow (1e999): both are
  // the client's fault, so both become messages.
  json parsed;
  try {
    parsed = json::parse(body);
  } catch (const json::exception& e) {
    return Fail(error, std::string("malformed JSON: ") + e.what());
  }
  if (!parsed.is_object()) return Fail(error, "body must be a JSON object");
  *object = std::move(parsed);
  return true;
}

bool DecodeOdometry(const json& object, WheelOdometry* m, std::string* error) {
  Fields f(object, "");
  WheelOdometry out;
  if (!f.Stamp("stamp_ns", &out.stamp, error) ||
      !f.Vector3("linear_velocity_B", true, &out.linear_velocity_B, error) ||
      !f.Vector3("angular_velocity_B", true, &out.angular_velocity_B, error) ||
      !f.Finish(error)) {
    return false;
  }
  *m = out;
  return true;
}

bool DecodeGnss(const json& object, GnssFix* m, std::string* error) {
  Fields f(object, "");
  GnssFix out;
  if (!f.Stamp("stamp_ns", &out.stamp, error) ||
      !f.Number("latitude_deg", true, &out.latitude_deg, error) ||
      !f.Number("longitude_deg", true, &out.longitude_deg, error) ||
      !f.Number("altitude_m", true, &out.altitude_m, error) ||
      !f.Number("horizontal_sigma_m", false, &out.horizontal_sigma_m, error) ||
      !f.Number("vertical_sigma_m", false, &out.vertical_sigma_m, error) || !f.Finish(error)) {
    return false;
  }
  if (std::abs(out.latitude_deg) > 90.0) return Fail(error, "latitude_deg: must be in [-90, 90]");
  if (std::abs(out.longitude_deg) > 180.0) {
    return Fail(error, "longitude_deg: must be in [-180, 180]");
  }
  if (!(out.horizontal_sigma_m > 0.0)) return Fail(error, "horizontal_sigma_m: must be > 0");
  if (!(out.vertical_sigma_m > 0.0)) return Fail(error, "vertical_sigma_m: must be > 0");
  *m = out;
  return true;
}

bool DecodeCurbsJson(const json& object, CurbObservation* m, std::string* error) {
  Fields f(object, "");
  CurbObservation out;
  if (!f.Stamp("stamp_ns", &out.stamp, error)) return false;
  const json* points = f.Object("points_B");
  if (!points) return Fail(error, "points_B: required field missing");
  if (!points->is_array()) return Fail(error, "points_B: must be an array of [x, y, z]");
  out.points_B.reserve(points->size());
  for (size_t i = 0; i < points->size(); ++i) {
    double p[3];
    if (!Fields::ArrayValue((*points)[i], "points_B[" + std::to_string(i) + "]", 3, p, error)) {
      return false;
    }
    out.points_B.emplace_back(static_cast<float>(p[0]), static_cast<float>(p[1]),
                              static_cast<float>(p[2]));
    if (!out.points_B.back().allFinite()) {
      return Fail(error, "points_B[" + std::to_string(i) + "]: out of float range");
    }
  }
  if (!f.Finish(error)) return false;
  *m = std::move(out);
  return true;
}

bool DecodeCurbsBinary(const std::string& body, CurbObservation* m, std::string* error) {
  if (body.size() % 12 != 0) {
    return Fail(error, "body: " + std::to_string(body.size()) +
                           " bytes is not a multiple of 12 (float32 x y z per point)");
  }
  const size_t n = body.size() / 12;
  m->points_B.resize(n);
  for (size_t i = 0; i < n; ++i) {
    float v[3];
    std::memcpy(v, body.data() + i * 12, 12);
    if (!FiniteFloats(v, 3)) {
      return Fail(error, "body: byte " + std::to_string(i * 12) + ": point " + std::to_string(i) +
                             " is not finite");
    }
    m->points_B[i] = Eigen::Vector3f(v[0], v[1], v[2]);
  }
  return true;
}

bool DecodeLidarBinary(const std::string& body, LidarScan* m, std::string* error) {
  if (body.size() % 16 != 0) {
    return Fail(error, "body: " + std::to_string(body.size()) +
                           " bytes is not a multiple of 16 (float32 x y z intensity per point)");
  }
  const size_t n = body.size() / 16;
  m->points_L.resize(n);
  for (size_t i = 0; i < n; ++i) {
    float v[4];
    std::memcpy(v, body.data() + i * 16, 16);
    if (!FiniteFloats(v, 4)) {
      return Fail(error, "body: byte " + std::to_string(i * 16) + ": point " + std::to_string(i) +
                             " is not finite");
    }
    m->points_L[i] = LidarPoint{v[0], v[1], v[2], v[3]};
  }
  return true;
}

bool DecodeKeypoints(const std::string& body, CameraFrame* frame, std::string* error) {
  constexpr size_t kHeader = 16, kPerKeypoint = 24;
  if (body.size() < kHeader || body.compare(0, 4, "MZKP") != 0) {
    return Fail(error, "body: byte 0: not a keypoint body (magic 'MZKP' missing)");
  }
  const auto version = ReadLE<std::uint32_t>(body.data() + 4);
  const auto count = ReadLE<std::uint32_t>(body.data() + 8);
  const auto desc = ReadLE<std::uint32_t>(body.data() + 12);
  if (version != 1) return Fail(error, "body: byte 4: version " + std::to_string(version) + " (want 1)");
  // Found by fuzzing: descriptor_bytes 0 (with no keypoints) made a frame whose descriptors had
  // no size.
  if (desc == 0 || desc > 4096) {
    return Fail(error, "body: byte 12: descriptor_bytes " + std::to_string(desc) + " not in 1..4096");
  }
  const std::uint64_t want = kHeader + std::uint64_t{count} * (kPerKeypoint + desc);
  if (body.size() != want) {
    return Fail(error, "body: " + std::to_string(body.size()) + " bytes, the header announces " +
                           std::to_string(want));
  }
  frame->keypoints.resize(count);
  const char* p = body.data() + kHeader;
  for (std::uint32_t i = 0; i < count; ++i, p += kPerKeypoint) {
    float v[5];
    std::memcpy(v, p, 20);
    if (!FiniteFloats(v, 5)) {
      return Fail(error, "body: byte " + std::to_string(p - body.data()) + ": keypoint " +
                             std::to_string(i) + " is not finite");
    }
    Keypoint& k = frame->keypoints[i];
    k.x = v[0], k.y = v[1], k.size = v[2], k.angle = v[3], k.response = v[4];
    k.octave = ReadLE<std::int32_t>(p + 20);
  }
  frame->descriptor_bytes = static_cast<int>(desc);
  frame->descriptors.assign(reinterpret_cast<const std::uint8_t*>(p),
                            reinterpret_cast<const std::uint8_t*>(body.data() + body.size()));
  return true;
}

bool DecodeGrayImage(const std::string& body, int width, int height, CameraFrame* frame,
                     std::string* error) {
  if (width <= 0 || height <= 0 || width > 16384 || height > 16384) {
    return Fail(error, "width, height: must be in 1..16384");
  }
  const std::uint64_t want = std::uint64_t(width) * std::uint64_t(height);
  if (body.size() != want) {
    return Fail(error, "body: " + std::to_string(body.size()) + " bytes, width * height = " +
                           std::to_string(want));
  }
  frame->image.width = width;
  frame->image.height = height;
  frame->image.pixels.assign(body.begin(), body.end());
  return true;
}

bool ParseStampText(const std::string& text, const char* name, Stamp* stamp, std::string* error) {
  if (text.empty() || text.size() > 19 || text.find_first_not_of("0123456789") != std::string::npos) {
    return Fail(error, std::string(name) + ": must be a non-negative integer (nanoseconds)");
  }
  std::uint64_t v = 0;
  for (char c : text) v = v * 10 + static_cast<std::uint64_t>(c - '0');
  if (v > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max())) {
    return Fail(error, std::string(name) + ": out of range");
  }
  stamp->ns = static_cast<std::int64_t>(v);
  return true;
}

bool DecodePose(const json& object, Pose* pose, std::string* error) {
  if (!object.is_object()) return Fail(error, "pose: must be an object");
  Fields f(object, "pose.");
  Eigen::Vector3d t;
  double q[4];
  if (!f.Vector3("position", true, &t, error) || !f.Array("orientation", 4, q, error)) return false;
  f.Object("yaw_rad");
  f.Object("covariance");
  if (!f.Finish(error)) return false;
  Eigen::Quaterniond quat(q[3], q[0], q[1], q[2]);
  const double norm = quat.norm();
  if (std::abs(norm - 1.0) > 1e-3) {
    return Fail(error, "pose.orientation: must be a unit quaternion [qx, qy, qz, qw]");
  }
  quat.normalize();
  *pose = Pose(quat, t);
  return true;
}

bool DecodeInitialize(const json& object, InitializeRequest* request, std::string* error) {
  Fields f(object, "");
  InitializeRequest out;
  const bool has_pose = f.Has("pose"), has_gnss = f.Has("gnss");
  if (has_pose == has_gnss) return Fail(error, "give exactly one of 'pose' and 'gnss'");
  if (has_gnss) {
    const json* g = f.Object("gnss");
    if (!g->is_object()) return Fail(error, "gnss: must be an object");
    std::string why;
    if (!DecodeGnss(*g, &out.gnss, &why)) return Fail(error, "gnss." + why);
    out.stamp = out.gnss.stamp;
    return f.Finish(error) && (*request = out, true);
  }
  if (!f.Stamp("stamp_ns", &out.stamp, error)) return false;
  const json* p = f.Object("pose");
  if (!p->is_object()) return Fail(error, "pose: must be an object");
  // The pose object: position, orientation and an optional covariance (36 numbers, row-major).
  Fields pf(*p, "pose.");
  Eigen::Vector3d t;
  double q[4];
  if (!pf.Vector3("position", true, &t, error) || !pf.Array("orientation", 4, q, error)) {
    return false;
  }
  out.T_MB.covariance = Covariance6d::Identity();
  if (pf.Has("covariance")) {
    double c[36];
    if (!pf.Array("covariance", 36, c, error)) return false;
    out.T_MB.covariance = Eigen::Map<const Eigen::Matrix<double, 6, 6, Eigen::RowMajor>>(c);
    if (!out.T_MB.covariance.isApprox(out.T_MB.covariance.transpose(), 1e-9)) {
      return Fail(error, "pose.covariance: must be symmetric");
    }
    if (linalg::EigenvaluesSymmetric(out.T_MB.covariance).minCoeff() <= 0.0) {
      return Fail(error, "pose.covariance: must be positive definite");
    }
  } else {
    pf.Object("covariance");
  }
  if (!pf.Finish(error) || !f.Finish(error)) return false;
  Eigen::Quaterniond quat(q[3], q[0], q[1], q[2]);
  if (std::abs(quat.norm() - 1.0) > 1e-3) {
    return Fail(error, "pose.orientation: must be a unit quaternion [qx, qy, qz, qw]");
  }
  out.T_MB.pose = Pose(quat.normalized(), t);
  out.from_pose = true;
  *request = out;
  return true;
}

// ---- encoding ------------------------------------------------------------------------------------

json EncodeOdometry(const WheelOdometry& m) {
  const auto& v = m.linear_velocity_B;
  const auto& w = m.angular_velocity_B;
  return json{{"stamp_ns", m.stamp.ns},
              {"linear_velocity_B", {v.x(), v.y(), v.z()}},
              {"angular_velocity_B", {w.x(), w.y(), w.z()}}};
}

json EncodeGnss(const GnssFix& m) {
  return json{{"stamp_ns", m.stamp.ns},           {"latitude_deg", m.latitude_deg},
              {"longitude_deg", m.longitude_deg}, {"altitude_m", m.altitude_m},
              {"horizontal_sigma_m", m.horizontal_sigma_m},
              {"vertical_sigma_m", m.vertical_sigma_m}};
}

std::string EncodeCurbsBinary(const CurbObservation& m) {
  std::string out;
  out.reserve(m.points_B.size() * 12);
  for (const auto& p : m.points_B) {
    for (int i = 0; i < 3; ++i) AppendLE<float>(&out, p[i]);
  }
  return out;
}

std::string EncodeLidarBinary(const LidarScan& m) {
  std::string out;
  out.reserve(m.points_L.size() * 16);
  for (const auto& p : m.points_L) {
    AppendLE<float>(&out, p.x), AppendLE<float>(&out, p.y), AppendLE<float>(&out, p.z);
    AppendLE<float>(&out, p.intensity);
  }
  return out;
}

std::string EncodeKeypoints(const CameraFrame& frame) {
  std::string out = "MZKP";
  AppendLE<std::uint32_t>(&out, 1);
  AppendLE<std::uint32_t>(&out, static_cast<std::uint32_t>(frame.keypoints.size()));
  AppendLE<std::uint32_t>(&out, static_cast<std::uint32_t>(frame.descriptor_bytes));
  for (const Keypoint& k : frame.keypoints) {
    AppendLE<float>(&out, k.x), AppendLE<float>(&out, k.y), AppendLE<float>(&out, k.size);
    AppendLE<float>(&out, k.angle), AppendLE<float>(&out, k.response);
    AppendLE<std::int32_t>(&out, k.octave);
  }
  out.append(reinterpret_cast<const char*>(frame.descriptors.data()), frame.descriptors.size());
  return out;
}

json EncodePose(const PoseWithCovariance& T_MB) {
  const auto& t = T_MB.pose.translation();
  const auto& q = T_MB.pose.rotation();
  json cov = json::array();
  for (int r = 0; r < 6; ++r) {
    for (int c = 0; c < 6; ++c) cov.push_back(T_MB.covariance(r, c));
  }
  return json{{"position", {t.x(), t.y(), t.z()}},
              {"orientation", {q.x(), q.y(), q.z(), q.w()}},
              {"yaw_rad", T_MB.pose.yaw()},
              {"covariance", std::move(cov)}};
}

json EncodeFrameReport(const server::FrameReport& r) {
  json plugins = json::array();
  for (const auto& p : r.plugins) {
    plugins.push_back(json{{"plugin", p.plugin},
                           {"map_constraint", p.map_constraint},
                           {"accepted", p.accepted},
                           {"reason", p.reason},
                           {"stats", p.stats},
                           {"milliseconds", p.milliseconds},
                           {"constraints", p.constraints},
                           {"constraints_added", p.constraints_added}});
  }
  json out{{"stamp_ns", r.stamp.ns},
           {"type", plugin::ToString(r.type)},
           {"state", server::ToString(r.state)},
           {"has_pose", r.has_pose},
           {"localized", r.localized},
           {"constraints", r.constraints},
           {"plugins", std::move(plugins)},
           {"graph",
            {{"nodes", r.graph.nodes},
             {"iterations", r.graph.iterations},
             {"converged", r.graph.converged},
             {"solve_ms", r.graph.solve_ms},
             {"covariance_ms", r.graph.covariance_ms}}},
           {"total_ms", r.total_ms},
           {"event", r.event}};
  out["pose"] = r.has_pose ? EncodePose(r.T_MB) : json(nullptr);
  return out;
}

}  // namespace mozard::daemon
