// Readers and writers of the single files of a session directory. Every reader validates sizes and
// numbers before using them and reports "<file>:<line>: ..." (text) or "<file>: byte <n>: ..."
// (binary) on anything malformed.
#include <cmath>
#include <cstdint>
#include <charconv>
#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>
#include <sstream>

#include "mozard/core/session.h"

namespace mozard::session {
namespace {

bool Fail(std::string* error, const std::string& text) {
  if (error) *error = text;
  return false;
}

std::string At(const std::string& path, size_t line) { return path + ":" + std::to_string(line); }

// Splits a line at `sep` (or at whitespace when sep == ' '), keeping empty fields for `sep`.
std::vector<std::string> Split(const std::string& line, char sep) {
  std::vector<std::string> out;
  if (sep == ' ') {
    std::istringstream ss(line);
    std::string f;
    while (ss >> f) out.push_back(f);
    return out;
  }
  std::string f;
  std::istringstream ss(line);
  while (std::getline(ss, f, sep)) out.push_back(f);
  if (!line.empty() && line.back() == sep) out.push_back("");
  return out;
}

bool ParseDouble(const std::string& s, double* v) {
  if (s.empty()) return false;
  char* end = nullptr;
  errno = 0;
  *v = std::strtod(s.c_str(), &end);
  return end == s.c_str() + s.size() && errno == 0 && std::isfinite(*v);
}

bool ParseInt64(const std::string& s, std::int64_t* v) {
  if (s.empty()) return false;
  char* end = nullptr;
  errno = 0;
  const long long x = std::strtoll(s.c_str(), &end, 10);
  if (end != s.c_str() + s.size() || errno != 0) return false;
  *v = x;
  return true;
}

std::string Trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r");
  if (b == std::string::npos) return "";
  const auto e = s.find_last_not_of(" \t\r");
  return s.substr(b, e - b + 1);
}

// Reads a CSV file with a header line equal to `header`; calls `row` with the parsed numbers of
// each data line (the first field as an int64 stamp, the rest as doubles).
template <typename RowFn>
bool ParseCsv(const std::string& text, const std::string& path, const std::string& header,
              size_t columns, RowFn row, std::string* error) {
  std::istringstream in(text);
  std::string line;
  size_t n = 0;
  bool saw_header = false;
  std::int64_t last_stamp = std::numeric_limits<std::int64_t>::min();
  while (std::getline(in, line)) {
    ++n;
    line = Trim(line);
    if (line.empty() || line[0] == '#') continue;
    if (!saw_header) {
      if (line != header)
        return Fail(error, At(path, n) + ": expected the header '" + header + "', got '" + line + "'");
      saw_header = true;
      continue;
    }
    const auto fields = Split(line, ',');
    if (fields.size() != columns)
      return Fail(error, At(path, n) + ": expected " + std::to_string(columns) + " fields, got " +
                             std::to_string(fields.size()));
    std::int64_t stamp;
    if (!ParseInt64(Trim(fields[0]), &stamp))
      return Fail(error, At(path, n) + ": field 1 (stamp_ns) is not an integer: '" + fields[0] + "'");
    if (stamp <= last_stamp)
      return Fail(error, At(path, n) + ": stamps must increase (" + std::to_string(stamp) +
                             " after " + std::to_string(last_stamp) + ")");
    last_stamp = stamp;
    std::vector<double> values(columns - 1);
    for (size_t i = 1; i < columns; ++i)
      if (!ParseDouble(Trim(fields[i]), &values[i - 1]))
        return Fail(error, At(path, n) + ": field " + std::to_string(i + 1) +
                               " is not a finite number: '" + fields[i] + "'");
    std::string row_error;
    if (!row(Stamp(stamp), values, &row_error)) return Fail(error, At(path, n) + ": " + row_error);
  }
  if (!saw_header) return Fail(error, path + ": empty file (expected the header '" + header + "')");
  return true;
}

bool WriteText(const std::string& path, const std::string& text, std::string* error) {
  // Write to a temporary file and rename, so a crash never leaves a half-written file.
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) return Fail(error, tmp + ": cannot create the file");
    out << text;
    out.flush();
    if (!out) return Fail(error, tmp + ": write error");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) return Fail(error, path + ": cannot rename " + tmp);
  return true;
}

bool WriteBinary(const std::string& path, const std::string& bytes, std::string* error) {
  return WriteText(path, bytes, error);
}

bool ReadAll(const std::string& path, std::string* bytes, std::string* error) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Fail(error, path + ": cannot open the file");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return Fail(error, path + ": read error");
  *bytes = ss.str();
  return true;
}

std::string Num(double v) {
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%.9g", v);
  return buf;
}

}  // namespace

// ---- TUM ------------------------------------------------------------------------------------------

bool ReadTum(const std::string& path, std::vector<StampedPose>* poses, std::string* error) {
  std::string text;
  return ReadAll(path, &text, error) && ParseTum(text, path, poses, error);
}

bool ParseTum(const std::string& text, const std::string& path, std::vector<StampedPose>* poses,
              std::string* error) {
  std::istringstream in(text);
  poses->clear();
  std::string line;
  size_t n = 0;
  while (std::getline(in, line)) {
    ++n;
    line = Trim(line);
    if (line.empty() || line[0] == '#') continue;
    const auto f = Split(line, ' ');
    if (f.size() != 8)
      return Fail(error, At(path, n) + ": expected 8 fields 't x y z qx qy qz qw', got " +
                             std::to_string(f.size()));
    double v[8];
    for (int i = 0; i < 8; ++i)
      if (!ParseDouble(f[i], &v[i]))
        return Fail(error, At(path, n) + ": field " + std::to_string(i + 1) +
                               " is not a finite number: '" + f[i] + "'");
    const Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
    if (std::abs(q.norm() - 1.0) > 1e-3)
      return Fail(error, At(path, n) + ": the quaternion is not of unit length (norm " +
                             Num(q.norm()) + ")");
    const Stamp s = Stamp::FromSeconds(v[0]);
    if (!poses->empty() && s <= poses->back().stamp)
      return Fail(error, At(path, n) + ": stamps must increase");
    poses->push_back({s, Pose(q, Eigen::Vector3d(v[1], v[2], v[3]))});
  }
  return true;
}

bool WriteTum(const std::string& path, const std::vector<StampedPose>& poses, std::string* error) {
  std::string text = "# t x y z qx qy qz qw (T_MB, seconds and metres)\n";
  char buf[256];
  for (const auto& p : poses) {
    const auto& t = p.pose.translation();
    const auto& q = p.pose.rotation();
    // Seconds with 9 decimals keep the integer nanoseconds exact.
    std::snprintf(buf, sizeof(buf), "%lld.%09lld %.6f %.6f %.6f %.9f %.9f %.9f %.9f\n",
                  static_cast<long long>(p.stamp.ns / 1000000000),
                  static_cast<long long>(std::llabs(p.stamp.ns % 1000000000)), t.x(), t.y(), t.z(),
                  q.x(), q.y(), q.z(), q.w());
    if (p.stamp.ns < 0) return Fail(error, path + ": negative stamps cannot be written as TUM");
    text += buf;
  }
  return WriteText(path, text, error);
}

// ---- odometry and GNSS ---------------------------------------------------------------------------

static const char* kOdometryHeader = "stamp_ns,vx,vy,vz,wx,wy,wz";
static const char* kGnssHeader = "stamp_ns,lat_deg,lon_deg,alt_m,sigma_h_m,sigma_v_m";

bool ReadOdometryCsv(const std::string& path, std::vector<WheelOdometry>* odometry, std::string* error) {
  std::string text;
  return ReadAll(path, &text, error) && ParseOdometryCsv(text, path, odometry, error);
}

bool ParseOdometryCsv(const std::string& text, const std::string& path,
                      std::vector<WheelOdometry>* odometry, std::string* error) {
  odometry->clear();
  return ParseCsv(
      text, path, kOdometryHeader, 7,
      [&](Stamp s, const std::vector<double>& v, std::string*) {
        WheelOdometry o;
        o.stamp = s;
        o.linear_velocity_B = {v[0], v[1], v[2]};
        o.angular_velocity_B = {v[3], v[4], v[5]};
        odometry->push_back(o);
        return true;
      },
      error);
}

bool WriteOdometryCsv(const std::string& path, const std::vector<WheelOdometry>& odometry,
                      std::string* error) {
  std::string text = std::string(kOdometryHeader) + "\n";
  for (const auto& o : odometry) {
    text += std::to_string(o.stamp.ns);
    for (int i = 0; i < 3; ++i) text += "," + Num(o.linear_velocity_B[i]);
    for (int i = 0; i < 3; ++i) text += "," + Num(o.angular_velocity_B[i]);
    text += "\n";
  }
  return WriteText(path, text, error);
}

bool ReadGnssCsv(const std::string& path, std::vector<GnssFix>* fixes, std::string* error) {
  std::string text;
  return ReadAll(path, &text, error) && ParseGnssCsv(text, path, fixes, error);
}

bool ParseGnssCsv(const std::string& text, const std::string& path, std::vector<GnssFix>* fixes,
                  std::string* error) {
  fixes->clear();
  return ParseCsv(
      text, path, kGnssHeader, 6,
      [&](Stamp s, const std::vector<double>& v, std::string* e) {
        if (v[0] < -90 || v[0] > 90) return (*e = "latitude must be in [-90, 90]", false);
        if (v[1] < -180 || v[1] > 180) return (*e = "longitude must be in [-180, 180]", false);
        if (!(v[3] > 0) || !(v[4] > 0)) return (*e = "sigmas must be positive", false);
        fixes->push_back({s, v[0], v[1], v[2], v[3], v[4]});
        return true;
      },
      error);
}

bool WriteGnssCsv(const std::string& path, const std::vector<GnssFix>& fixes, std::string* error) {
  std::string text = std::string(kGnssHeader) + "\n";
  char buf[200];
  for (const auto& f : fixes) {
    std::snprintf(buf, sizeof(buf), "%lld,%.10f,%.10f,%.4f,%.4f,%.4f\n",
                  static_cast<long long>(f.stamp.ns), f.latitude_deg, f.longitude_deg, f.altitude_m,
                  f.horizontal_sigma_m, f.vertical_sigma_m);
    text += buf;
  }
  return WriteText(path, text, error);
}

// ---- PCD ------------------------------------------------------------------------------------------

bool ReadPcd(const std::string& path, std::vector<Eigen::Vector3f>* points, std::string* error) {
  std::string bytes;
  return ReadAll(path, &bytes, error) && ParsePcd(bytes, path, points, error);
}

bool ParsePcd(const std::string& bytes, const std::string& path, std::vector<Eigen::Vector3f>* points,
              std::string* error) {
  points->clear();
  size_t pos = 0, line_no = 0;
  std::vector<std::string> fields;
  std::vector<int> sizes, counts;
  std::vector<char> types;
  long long width = -1, height = 1, npoints = -1;
  std::string data;
  while (pos < bytes.size() && data.empty()) {
    const size_t eol = bytes.find('\n', pos);
    if (eol == std::string::npos) return Fail(error, At(path, line_no + 1) + ": header ends without DATA");
    const std::string line = Trim(bytes.substr(pos, eol - pos));
    pos = eol + 1;
    ++line_no;
    if (line.empty() || line[0] == '#') continue;
    auto f = Split(line, ' ');
    // Trim leaves other white space (\v, \f) that Split drops: such a line has no fields.
    if (f.empty()) return Fail(error, At(path, line_no) + ": a header line of white space only");
    const std::string key = f[0];
    f.erase(f.begin());
    auto ints = [&](std::vector<int>* out) {
      out->clear();
      for (const auto& s : f) {
        std::int64_t v;
        if (!ParseInt64(s, &v) || v <= 0 || v > 1 << 20) return false;
        out->push_back(static_cast<int>(v));
      }
      return !out->empty();
    };
    std::int64_t v = 0;
    if (key == "VERSION") {
    } else if (key == "FIELDS") {
      fields = f;
    } else if (key == "SIZE") {
      if (!ints(&sizes)) return Fail(error, At(path, line_no) + ": bad SIZE line");
    } else if (key == "COUNT") {
      if (!ints(&counts)) return Fail(error, At(path, line_no) + ": bad COUNT line");
    } else if (key == "TYPE") {
      types.clear();
      for (const auto& s : f) {
        if (s != "F" && s != "I" && s != "U") return Fail(error, At(path, line_no) + ": bad TYPE '" + s + "'");
        types.push_back(s[0]);
      }
    } else if (key == "WIDTH") {
      if (f.size() != 1 || !ParseInt64(f[0], &v) || v < 0) return Fail(error, At(path, line_no) + ": bad WIDTH");
      width = v;
    } else if (key == "HEIGHT") {
      if (f.size() != 1 || !ParseInt64(f[0], &v) || v < 1) return Fail(error, At(path, line_no) + ": bad HEIGHT");
      height = v;
    } else if (key == "VIEWPOINT") {
    } else if (key == "POINTS") {
      if (f.size() != 1 || !ParseInt64(f[0], &v) || v < 0) return Fail(error, At(path, line_no) + ": bad POINTS");
      npoints = v;
    } else if (key == "DATA") {
      if (f.size() != 1) return Fail(error, At(path, line_no) + ": bad DATA line");
      data = f[0];
    } else {
      return Fail(error, At(path, line_no) + ": unknown PCD header key '" + key + "'");
    }
  }
  if (data.empty()) return Fail(error, path + ": no DATA line in the header");
  if (fields.empty()) return Fail(error, path + ": no FIELDS line in the header");
  if (counts.empty()) counts.assign(fields.size(), 1);
  if (sizes.size() != fields.size() || types.size() != fields.size() || counts.size() != fields.size())
    return Fail(error, path + ": FIELDS, SIZE, TYPE and COUNT must have the same length");
  // Found by fuzzing: without POINTS and WIDTH the count was -1 (reserve threw), and
  // WIDTH * HEIGHT could overflow.
  long long area = -1;
  if (width >= 0 && __builtin_mul_overflow(width, height, &area))
    return Fail(error, path + ": WIDTH * HEIGHT is too large");
  if (npoints < 0 && area < 0) return Fail(error, path + ": no POINTS and no WIDTH in the header");
  if (npoints < 0) npoints = area;
  if (area >= 0 && area != npoints)
    return Fail(error, path + ": WIDTH * HEIGHT (" + std::to_string(area) +
                           ") differs from POINTS (" + std::to_string(npoints) + ")");
  int ix = -1, iy = -1, iz = -1;
  std::vector<size_t> offsets;
  size_t stride = 0;
  size_t scalars = 0;
  for (size_t i = 0; i < fields.size(); ++i) {
    if (fields[i] == "x") ix = static_cast<int>(i);
    if (fields[i] == "y") iy = static_cast<int>(i);
    if (fields[i] == "z") iz = static_cast<int>(i);
    offsets.push_back(stride);
    stride += static_cast<size_t>(sizes[i]) * counts[i];
    scalars += counts[i];
  }
  if (ix < 0 || iy < 0 || iz < 0) return Fail(error, path + ": FIELDS must include x y z");
  for (int i : {ix, iy, iz})
    if (types[i] != 'F' || sizes[i] != 4 || counts[i] != 1)
      return Fail(error, path + ": x y z must be float32 (TYPE F, SIZE 4, COUNT 1)");
  points->reserve(static_cast<size_t>(std::min<long long>(npoints, 10000000)));
  if (data == "binary") {
    const size_t need = static_cast<size_t>(npoints) * stride;
    if (npoints > 0 && stride > 0 && need / stride != static_cast<size_t>(npoints))
      return Fail(error, path + ": POINTS is too large");
    if (bytes.size() - pos < need)
      return Fail(error, path + ": byte " + std::to_string(bytes.size()) + ": truncated binary data (" +
                             std::to_string(need) + " bytes expected after the header at byte " +
                             std::to_string(pos) + ")");
    for (long long k = 0; k < npoints; ++k) {
      const char* base = bytes.data() + pos + static_cast<size_t>(k) * stride;
      float xyz[3];
      std::memcpy(&xyz[0], base + offsets[ix], 4);
      std::memcpy(&xyz[1], base + offsets[iy], 4);
      std::memcpy(&xyz[2], base + offsets[iz], 4);
      if (!std::isfinite(xyz[0]) || !std::isfinite(xyz[1]) || !std::isfinite(xyz[2]))
        return Fail(error, path + ": byte " + std::to_string(pos + k * stride) + ": point " +
                               std::to_string(k) + " is not finite");
      points->emplace_back(xyz[0], xyz[1], xyz[2]);
    }
  } else if (data == "ascii") {
    for (long long k = 0; k < npoints; ++k) {
      const size_t eol = bytes.find('\n', pos);
      const std::string line = Trim(bytes.substr(pos, eol == std::string::npos ? std::string::npos : eol - pos));
      ++line_no;
      if (pos >= bytes.size())
        return Fail(error, At(path, line_no) + ": truncated: " + std::to_string(npoints) +
                               " points announced, " + std::to_string(k) + " found");
      pos = eol == std::string::npos ? bytes.size() : eol + 1;
      const auto f = Split(line, ' ');
      if (f.size() != scalars)
        return Fail(error, At(path, line_no) + ": expected " + std::to_string(scalars) + " values, got " +
                               std::to_string(f.size()));
      // Map field index -> scalar index.
      auto scalar_index = [&](int field) {
        size_t s = 0;
        for (int i = 0; i < field; ++i) s += counts[i];
        return s;
      };
      double x, y, z;
      if (!ParseDouble(f[scalar_index(ix)], &x) || !ParseDouble(f[scalar_index(iy)], &y) ||
          !ParseDouble(f[scalar_index(iz)], &z))
        return Fail(error, At(path, line_no) + ": x y z must be finite numbers");
      // Found by fuzzing (corpus/pcd/crash-beyond-float32): 6.7e79 is a finite double but
      // float32 infinity, so an "accepted" point was not finite.
      constexpr double kFloatMax = std::numeric_limits<float>::max();
      if (!(std::abs(x) <= kFloatMax && std::abs(y) <= kFloatMax && std::abs(z) <= kFloatMax))
        return Fail(error, At(path, line_no) + ": x y z must fit in float32 (|v| <= 3.4e38)");
      points->emplace_back(static_cast<float>(x), static_cast<float>(y), static_cast<float>(z));
    }
  } else {
    return Fail(error, path + ": DATA '" + data + "' is not supported (ascii or binary)");
  }
  return true;
}

bool WritePcd(const std::string& path, const std::vector<Eigen::Vector3f>& points, std::string* error) {
  std::string out =
      "# .PCD v0.7 - MOZARD curb points\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n";
  out += "WIDTH " + std::to_string(points.size()) + "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n";
  out += "POINTS " + std::to_string(points.size()) + "\nDATA binary\n";
  const size_t header = out.size();
  out.resize(header + points.size() * 12);
  for (size_t i = 0; i < points.size(); ++i) std::memcpy(&out[header + i * 12], points[i].data(), 12);
  return WriteBinary(path, out, error);
}

// ---- KITTI .bin -----------------------------------------------------------------------------------

bool ReadKittiBin(const std::string& path, std::vector<LidarPoint>* points, std::string* error) {
  std::string bytes;
  return ReadAll(path, &bytes, error) && ParseKittiBin(bytes, path, points, error);
}

bool ParseKittiBin(const std::string& bytes, const std::string& path, std::vector<LidarPoint>* points,
                   std::string* error) {
  if (bytes.empty()) return Fail(error, path + ": no points (an empty scan file)");
  if (bytes.size() % 16 != 0)
    return Fail(error, path + ": byte " + std::to_string(bytes.size() - bytes.size() % 16) +
                           ": truncated (size " + std::to_string(bytes.size()) +
                           " is not a multiple of 16 bytes per point)");
  points->resize(bytes.size() / 16);
  for (size_t i = 0; i < points->size(); ++i) {
    float v[4];
    std::memcpy(v, bytes.data() + i * 16, 16);
    if (!std::isfinite(v[0]) || !std::isfinite(v[1]) || !std::isfinite(v[2]) || !std::isfinite(v[3]))
      return Fail(error, path + ": byte " + std::to_string(i * 16) + ": point " + std::to_string(i) +
                             " is not finite");
    (*points)[i] = {v[0], v[1], v[2], v[3]};
  }
  return true;
}

bool WriteKittiBin(const std::string& path, const std::vector<LidarPoint>& points, std::string* error) {
  if (points.empty()) return Fail(error, path + ": refusing to write a scan without points (readers refuse it)");
  std::string out(points.size() * 16, '\0');
  for (size_t i = 0; i < points.size(); ++i) {
    const float v[4] = {points[i].x, points[i].y, points[i].z, points[i].intensity};
    std::memcpy(&out[i * 16], v, 16);
  }
  return WriteBinary(path, out, error);
}

bool ReadKittiText(const std::string& path, std::vector<LidarPoint>* points, std::string* error) {
  points->clear();
  std::ifstream in(path, std::ios::binary);
  if (!in) return (*error = path + ": cannot open", false);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) return (*error = path + ": read error", false);
  return ParseKittiText(bytes, path, points, error);
}

bool ParseKittiText(const std::string& bytes, const std::string& path, std::vector<LidarPoint>* points,
                    std::string* error) {
  points->clear();
  auto is_space = [](char c) { return c == ' ' || c == '\t' || c == '\r'; };
  const char* p = bytes.data();
  const char* const end = p + bytes.size();
  int line = 0;
  while (p < end) {
    ++line;
    const char* eol = static_cast<const char*>(std::memchr(p, '\n', static_cast<size_t>(end - p)));
    if (!eol) eol = end;
    double v[4];
    int columns = 0;
    const char* q = p;
    while (true) {
      while (q < eol && is_space(*q)) ++q;
      if (q >= eol) break;
      if (columns == 4)
        return (*error = path + ":" + std::to_string(line) + ": more than 4 columns (expected 'x y z reflectance')",
                false);
      if (*q == '+') ++q;  // from_chars does not take a leading '+'
      const auto [next, ec] = std::from_chars(q, eol, v[columns]);
      if (ec == std::errc::result_out_of_range ||
          (ec == std::errc() && std::isfinite(v[columns]) && !std::isfinite(static_cast<float>(v[columns])))) {
        const char* token_end = q;
        while (token_end < eol && !is_space(*token_end)) ++token_end;
        return (*error = path + ":" + std::to_string(line) + ": column " + std::to_string(columns + 1) + ": '" +
                         std::string(q, token_end) + "' is out of the range of a float",
                false);
      }
      if (ec != std::errc() || (next < eol && !is_space(*next))) {
        const char* token_end = q;
        while (token_end < eol && !is_space(*token_end)) ++token_end;
        return (*error = path + ":" + std::to_string(line) + ": column " + std::to_string(columns + 1) +
                         ": '" + std::string(q, token_end) + "' is not a number",
                false);
      }
      if (!std::isfinite(v[columns]))
        return (*error = path + ":" + std::to_string(line) + ": column " + std::to_string(columns + 1) +
                         " is not finite (NaN or Inf)",
                false);
      ++columns;
      q = next;
    }
    if (columns != 0 && columns != 4)
      return (*error = path + ":" + std::to_string(line) + ": " + std::to_string(columns) +
                       " columns, expected 4 ('x y z reflectance')",
              false);
    if (columns == 4)
      points->push_back({static_cast<float>(v[0]), static_cast<float>(v[1]), static_cast<float>(v[2]),
                         static_cast<float>(v[3])});
    p = eol + 1;
  }
  if (points->empty()) return (*error = path + ": no points (an empty scan file)", false);
  return true;
}

bool ReadKittiScan(const std::string& path, std::vector<LidarPoint>* points, std::string* error) {
  auto ends_with = [&](const char* suffix) {
    const std::size_t n = std::strlen(suffix);
    return path.size() >= n && path.compare(path.size() - n, n, suffix) == 0;
  };
  if (ends_with(".bin")) return ReadKittiBin(path, points, error);
  if (ends_with(".txt")) return ReadKittiText(path, points, error);
  return Fail(error, path + ": unknown scan format (KITTI .bin or the raw extract's ASCII .txt)");
}

// ---- keypoints ------------------------------------------------------------------------------------

namespace {
constexpr char kKptMagic[4] = {'M', 'Z', 'K', 'P'};
constexpr std::uint32_t kKptVersion = 1;
constexpr size_t kKptHeader = 16;
constexpr size_t kKptRecord = 24;
}  // namespace

bool ReadKeypoints(const std::string& path, CameraFrame* frame, std::string* error) {
  std::string bytes;
  return ReadAll(path, &bytes, error) && ParseKeypoints(bytes, path, frame, error);
}

bool ParseKeypoints(const std::string& bytes, const std::string& path, CameraFrame* frame,
                    std::string* error) {
  if (bytes.size() < kKptHeader)
    return Fail(error, path + ": byte " + std::to_string(bytes.size()) + ": truncated header (16 bytes expected)");
  if (std::memcmp(bytes.data(), kKptMagic, 4) != 0)
    return Fail(error, path + ": byte 0: not a keypoint file (magic 'MZKP' missing)");
  std::uint32_t version, count, desc;
  std::memcpy(&version, bytes.data() + 4, 4);
  std::memcpy(&count, bytes.data() + 8, 4);
  std::memcpy(&desc, bytes.data() + 12, 4);
  if (version != kKptVersion)
    return Fail(error, path + ": byte 4: unsupported version " + std::to_string(version));
  if (desc == 0 || desc > 1024)
    return Fail(error, path + ": byte 12: descriptor size " + std::to_string(desc) + " out of range 1..1024");
  const std::uint64_t need = kKptHeader + std::uint64_t(count) * (kKptRecord + desc);
  if (bytes.size() != need)
    return Fail(error, path + ": byte " + std::to_string(std::min<std::uint64_t>(bytes.size(), need)) +
                           ": size " + std::to_string(bytes.size()) + " does not match " +
                           std::to_string(count) + " keypoints (" + std::to_string(need) + " bytes)");
  frame->keypoints.resize(count);
  for (std::uint32_t i = 0; i < count; ++i) {
    const char* r = bytes.data() + kKptHeader + size_t(i) * kKptRecord;
    Keypoint& k = frame->keypoints[i];
    std::memcpy(&k.x, r, 4);
    std::memcpy(&k.y, r + 4, 4);
    std::memcpy(&k.size, r + 8, 4);
    std::memcpy(&k.angle, r + 12, 4);
    std::memcpy(&k.response, r + 16, 4);
    std::memcpy(&k.octave, r + 20, 4);
    if (!std::isfinite(k.x) || !std::isfinite(k.y) || !std::isfinite(k.size) || !std::isfinite(k.angle) ||
        !std::isfinite(k.response))
      return Fail(error, path + ": byte " + std::to_string(kKptHeader + i * kKptRecord) + ": keypoint " +
                             std::to_string(i) + " has a value that is not finite");
  }
  frame->descriptor_bytes = static_cast<int>(desc);
  const size_t dstart = kKptHeader + size_t(count) * kKptRecord;
  frame->descriptors.assign(bytes.begin() + static_cast<std::ptrdiff_t>(dstart), bytes.end());
  return true;
}

bool WriteKeypoints(const std::string& path, const CameraFrame& frame, std::string* error) {
  if (frame.descriptor_bytes <= 0 || frame.descriptor_bytes > 1024)
    return Fail(error, path + ": descriptor_bytes must be in 1..1024");
  if (frame.descriptors.size() != frame.keypoints.size() * size_t(frame.descriptor_bytes))
    return Fail(error, path + ": descriptors must hold keypoints.size() * descriptor_bytes bytes");
  std::string out(kKptHeader + frame.keypoints.size() * kKptRecord, '\0');
  std::memcpy(&out[0], kKptMagic, 4);
  const std::uint32_t header[3] = {kKptVersion, static_cast<std::uint32_t>(frame.keypoints.size()),
                                   static_cast<std::uint32_t>(frame.descriptor_bytes)};
  std::memcpy(&out[4], header, 12);
  for (size_t i = 0; i < frame.keypoints.size(); ++i) {
    const Keypoint& k = frame.keypoints[i];
    char* r = &out[kKptHeader + i * kKptRecord];
    std::memcpy(r, &k.x, 4);
    std::memcpy(r + 4, &k.y, 4);
    std::memcpy(r + 8, &k.size, 4);
    std::memcpy(r + 12, &k.angle, 4);
    std::memcpy(r + 16, &k.response, 4);
    std::memcpy(r + 20, &k.octave, 4);
  }
  out.append(frame.descriptors.begin(), frame.descriptors.end());
  return WriteBinary(path, out, error);
}

}  // namespace mozard::session
