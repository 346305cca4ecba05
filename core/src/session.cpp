// session.yaml and the session directory (reader and writer).
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <yaml-cpp/yaml.h>

#include "mozard/core/session.h"

namespace fs = std::filesystem;

namespace mozard::session {
namespace {

constexpr int kFormatVersion = 1;

bool Fail(std::string* error, const std::string& text) {
  if (error) *error = text;
  return false;
}

// Reads session.yaml with positions in messages. Throws ParseError, caught in ReadSessionInfo.
struct ParseError {
  std::string text;
};

class YamlReader {
 public:
  explicit YamlReader(std::string path) : path_(std::move(path)) {}

  std::string Where(const YAML::Node& n) const {
    const auto m = n.Mark();
    if (m.is_null()) return path_;
    return path_ + ":" + std::to_string(m.line + 1) + ":" + std::to_string(m.column + 1);
  }
  [[noreturn]] void Throw(const YAML::Node& n, const std::string& what) const {
    throw ParseError{Where(n) + ": " + what};
  }
  void CheckKeys(const YAML::Node& map, const std::string& context,
                 const std::vector<std::string>& allowed) const {
    if (!map.IsMap()) Throw(map, context + " must be a mapping");
    for (const auto& kv : map) {
      // Found by fuzzing: a key that is a list or a mapping threw from as<std::string>.
      if (!kv.first.IsScalar()) Throw(kv.first, "a key of " + context + " is not a string");
      const std::string key = kv.first.Scalar();
      if (std::find(allowed.begin(), allowed.end(), key) == allowed.end())
        Throw(kv.first, "unknown key '" + key + "' in " + context);
    }
  }
  template <typename T>
  T Scalar(const YAML::Node& map, const std::string& key, const std::string& what) const {
    const YAML::Node n = map[key];
    if (!n.IsDefined()) Throw(map, "missing key '" + key + "'");
    if (!n.IsScalar()) Throw(n, "key '" + key + "' must be " + what);
    try {
      return n.as<T>();
    } catch (const YAML::Exception&) {
      Throw(n, "key '" + key + "' must be " + what + ", got '" + n.Scalar() + "'");
    }
  }
  std::vector<double> Numbers(const YAML::Node& map, const std::string& key, size_t min_n,
                              size_t max_n) const {
    const YAML::Node n = map[key];
    if (!n.IsDefined()) Throw(map, "missing key '" + key + "'");
    if (!n.IsSequence()) Throw(n, "key '" + key + "' must be a list of numbers");
    std::vector<double> v;
    for (const auto& e : n) {
      double x;
      try {
        x = e.as<double>();
      } catch (const YAML::Exception&) {
        Throw(e, "key '" + key + "' must hold numbers, got '" + (e.IsScalar() ? e.Scalar() : "?") + "'");
      }
      if (!std::isfinite(x)) Throw(e, "key '" + key + "' must hold finite numbers");
      v.push_back(x);
    }
    if (v.size() < min_n || v.size() > max_n)
      Throw(n, "key '" + key + "' must have " +
                   (min_n == max_n ? std::to_string(min_n)
                                   : std::to_string(min_n) + " to " + std::to_string(max_n)) +
                   " numbers, got " + std::to_string(v.size()));
    return v;
  }
  Pose ReadPose(const YAML::Node& map, const std::string& key) const {
    const YAML::Node n = map[key];
    if (!n.IsDefined()) Throw(map, "missing key '" + key + "'");
    CheckKeys(n, key, {"translation", "rotation_xyzw"});
    const auto t = Numbers(n, "translation", 3, 3);
    const auto q = Numbers(n, "rotation_xyzw", 4, 4);
    const Eigen::Quaterniond quat(q[3], q[0], q[1], q[2]);
    if (std::abs(quat.norm() - 1.0) > 1e-3) Throw(n["rotation_xyzw"], "rotation_xyzw must be a unit quaternion");
    return Pose(quat, Eigen::Vector3d(t[0], t[1], t[2]));
  }

 private:
  std::string path_;
};

void EmitPose(YAML::Emitter& out, const Pose& p) {
  const auto& t = p.translation();
  const auto& q = p.rotation();
  out << YAML::BeginMap;
  out << YAML::Key << "translation" << YAML::Value << YAML::Flow << YAML::BeginSeq << t.x() << t.y()
      << t.z() << YAML::EndSeq;
  out << YAML::Key << "rotation_xyzw" << YAML::Value << YAML::Flow << YAML::BeginSeq << q.x() << q.y()
      << q.z() << q.w() << YAML::EndSeq;
  out << YAML::EndMap;
}

// Lists "<stamp>.<ext>" files of a folder, sorted; an absent folder is an empty list.
bool ListStamps(const fs::path& dir, const std::string& ext, std::vector<Stamp>* stamps, std::string* error) {
  stamps->clear();
  std::error_code ec;
  if (!fs::exists(dir, ec)) return true;
  if (!fs::is_directory(dir, ec)) return Fail(error, dir.string() + ": expected a directory");
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (name.empty() || name[0] == '.') continue;
    if (!entry.is_regular_file()) return Fail(error, entry.path().string() + ": expected a file");
    const std::string stem = entry.path().stem().string();
    const bool numeric = !stem.empty() && std::all_of(stem.begin(), stem.end(), ::isdigit) && stem.size() <= 19;
    if (entry.path().extension() != ext || !numeric)
      return Fail(error, entry.path().string() + ": unexpected file name (expected <stamp_ns>" + ext + ")");
    stamps->push_back(Stamp(std::stoll(stem)));
  }
  if (ec) return Fail(error, dir.string() + ": " + ec.message());
  std::sort(stamps->begin(), stamps->end());
  return true;
}

bool ListCameraFolders(const fs::path& dir, const std::string& ext,
                       std::map<std::string, std::vector<Stamp>>* out, std::string* error) {
  out->clear();
  std::error_code ec;
  if (!fs::exists(dir, ec)) return true;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (name.empty() || name[0] == '.') continue;
    if (!entry.is_directory()) return Fail(error, entry.path().string() + ": expected a camera folder");
    if (!ListStamps(entry.path(), ext, &(*out)[name], error)) return false;
  }
  return true;
}

bool EnsureDir(const fs::path& dir, std::string* error) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return Fail(error, dir.string() + ": cannot create the directory: " + ec.message());
  return true;
}

}  // namespace

bool ReadSessionInfo(const std::string& path, SessionInfo* info, std::string* error) {
  std::ifstream in(path);
  if (!in) return Fail(error, path + ": cannot open the file");
  std::stringstream ss;
  ss << in.rdbuf();
  return ParseSessionInfo(ss.str(), path, info, error);
}

bool ParseSessionInfo(const std::string& text, const std::string& path, SessionInfo* info,
                      std::string* error) {
  YamlReader r(path);
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    return Fail(error, path + ":" + std::to_string(e.mark.line + 1) + ": YAML syntax error: " + e.msg);
  }
  try {
    SessionInfo out;
    r.CheckKeys(root, "session.yaml", {"format_version", "name", "date", "conditions", "geo_reference", "rig"});
    const int version = r.Scalar<int>(root, "format_version", "an integer");
    if (version != kFormatVersion)
      r.Throw(root["format_version"], "format_version " + std::to_string(version) +
                                          " is not supported (this MOZARD reads " +
                                          std::to_string(kFormatVersion) + ")");
    out.name = r.Scalar<std::string>(root, "name", "a string");
    if (out.name.empty()) r.Throw(root["name"], "name must not be empty");
    out.date = root["date"].IsDefined() ? r.Scalar<std::string>(root, "date", "a date string") : "";
    if (root["conditions"].IsDefined()) {
      const YAML::Node c = root["conditions"];
      if (!c.IsSequence()) r.Throw(c, "conditions must be a list of strings");
      for (const auto& e : c) {
        if (!e.IsScalar()) r.Throw(e, "conditions must be a list of strings");
        out.conditions.push_back(e.Scalar());
      }
    }
    if (root["geo_reference"].IsDefined()) {
      const YAML::Node g = root["geo_reference"];
      r.CheckKeys(g, "geo_reference", {"latitude_deg", "longitude_deg", "altitude_m"});
      GeoReference geo;
      geo.latitude_deg = r.Scalar<double>(g, "latitude_deg", "a number");
      geo.longitude_deg = r.Scalar<double>(g, "longitude_deg", "a number");
      geo.altitude_m = r.Scalar<double>(g, "altitude_m", "a number");
      if (!(std::abs(geo.latitude_deg) <= 90) || !(std::abs(geo.longitude_deg) <= 180) || !std::isfinite(geo.altitude_m))
        r.Throw(g, "geo_reference is out of range");
      out.geo_reference = geo;
    }
    if (root["rig"].IsDefined()) {
      const YAML::Node rig = root["rig"];
      r.CheckKeys(rig, "rig", {"cameras", "lidar"});
      if (rig["lidar"].IsDefined()) {
        r.CheckKeys(rig["lidar"], "rig.lidar", {"T_BL"});
        out.rig.has_lidar = true;
        out.rig.T_BL = r.ReadPose(rig["lidar"], "T_BL");
      }
      if (rig["cameras"].IsDefined()) {
        const YAML::Node cams = rig["cameras"];
        if (!cams.IsSequence()) r.Throw(cams, "rig.cameras must be a list");
        for (const auto& c : cams) {
          r.CheckKeys(c, "a camera", {"name", "model", "width", "height", "intrinsics", "distortion", "T_BC"});
          CameraModel cam;
          cam.name = r.Scalar<std::string>(c, "name", "a string");
          const std::string model = r.Scalar<std::string>(c, "model", "a string");
          if (!ParseCameraType(model, &cam.type))
            r.Throw(c["model"], "model must be 'pinhole-radtan' or 'equidistant', got '" + model + "'");
          cam.width = r.Scalar<int>(c, "width", "an integer");
          cam.height = r.Scalar<int>(c, "height", "an integer");
          const auto k = r.Numbers(c, "intrinsics", 4, 4);
          cam.fx = k[0], cam.fy = k[1], cam.cx = k[2], cam.cy = k[3];
          cam.distortion = r.Numbers(c, "distortion", 4, 5);
          cam.T_BC = r.ReadPose(c, "T_BC");
          std::string why;
          if (!cam.IsValid(&why)) r.Throw(c, why);
          out.rig.cameras.push_back(cam);
        }
      }
      std::string why;
      if (!out.rig.IsValid(&why)) r.Throw(rig, why);
    }
    *info = out;
    return true;
  } catch (const ParseError& e) {
    return Fail(error, e.text);
  } catch (const YAML::Exception& e) {  // any other yaml-cpp refusal: translated, never thrown on
    return Fail(error, path + ":" + std::to_string(e.mark.line + 1) + ":" +
                           std::to_string(e.mark.column + 1) + ": " + e.msg);
  }
}

bool WriteSessionInfo(const std::string& path, const SessionInfo& info, std::string* error) {
  std::string why;
  if (info.name.empty()) return Fail(error, path + ": the session needs a name");
  if (!info.rig.IsValid(&why)) return Fail(error, path + ": " + why);
  YAML::Emitter out;
  out.SetDoublePrecision(12);
  out << YAML::BeginMap;
  out << YAML::Key << "format_version" << YAML::Value << kFormatVersion;
  out << YAML::Key << "name" << YAML::Value << info.name;
  out << YAML::Key << "date" << YAML::Value << info.date;
  out << YAML::Key << "conditions" << YAML::Value << YAML::Flow << info.conditions;
  if (info.geo_reference) {
    out << YAML::Key << "geo_reference" << YAML::Value << YAML::BeginMap;
    out << YAML::Key << "latitude_deg" << YAML::Value << info.geo_reference->latitude_deg;
    out << YAML::Key << "longitude_deg" << YAML::Value << info.geo_reference->longitude_deg;
    out << YAML::Key << "altitude_m" << YAML::Value << info.geo_reference->altitude_m;
    out << YAML::EndMap;
  }
  out << YAML::Key << "rig" << YAML::Value << YAML::BeginMap;
  if (info.rig.has_lidar) {
    out << YAML::Key << "lidar" << YAML::Value << YAML::BeginMap << YAML::Key << "T_BL" << YAML::Value;
    EmitPose(out, info.rig.T_BL);
    out << YAML::EndMap;
  }
  out << YAML::Key << "cameras" << YAML::Value << YAML::BeginSeq;
  for (const auto& c : info.rig.cameras) {
    out << YAML::BeginMap;
    out << YAML::Key << "name" << YAML::Value << c.name;
    out << YAML::Key << "model" << YAML::Value << ToString(c.type);
    out << YAML::Key << "width" << YAML::Value << c.width;
    out << YAML::Key << "height" << YAML::Value << c.height;
    out << YAML::Key << "intrinsics" << YAML::Value << YAML::Flow << YAML::BeginSeq << c.fx << c.fy << c.cx
        << c.cy << YAML::EndSeq;
    out << YAML::Key << "distortion" << YAML::Value << YAML::Flow << c.distortion;
    out << YAML::Key << "T_BC" << YAML::Value;
    EmitPose(out, c.T_BC);
    out << YAML::EndMap;
  }
  out << YAML::EndSeq << YAML::EndMap << YAML::EndMap;
  std::ofstream f(path, std::ios::trunc);
  if (!f) return Fail(error, path + ": cannot create the file");
  f << out.c_str() << "\n";
  if (!f) return Fail(error, path + ": write error");
  return true;
}

// ---- reader ---------------------------------------------------------------------------------------

bool SessionReader::Open(const std::string& directory, std::string* error) {
  *this = SessionReader();
  const fs::path dir(directory);
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return Fail(error, directory + ": not a session directory (does not exist or is not a directory)");
  if (!fs::exists(dir / "session.yaml", ec))
    return Fail(error, directory + ": not a session directory (no session.yaml)");
  dir_ = directory;
  if (!ReadSessionInfo((dir / "session.yaml").string(), &info_, error)) return false;
  if (fs::exists(dir / "odometry.csv", ec) && !ReadOdometryCsv((dir / "odometry.csv").string(), &odometry_, error))
    return false;
  if (fs::exists(dir / "gnss.csv", ec) && !ReadGnssCsv((dir / "gnss.csv").string(), &gnss_, error)) return false;
  if (fs::exists(dir / "ground_truth.tum", ec) &&
      !ReadTum((dir / "ground_truth.tum").string(), &ground_truth_, error))
    return false;
  if (!ListStamps(dir / "curbs", ".pcd", &curb_stamps_, error)) return false;
  if (!ListStamps(dir / "lidar", ".bin", &lidar_stamps_, error)) return false;
  if (!ListCameraFolders(dir / "images", ".png", &image_stamps_, error)) return false;
  if (!ListCameraFolders(dir / "keypoints", ".kpt", &keypoint_stamps_, error)) return false;
  for (const auto* folders : {&image_stamps_, &keypoint_stamps_})
    for (const auto& [camera, stamps] : *folders)
      if (!info_.rig.FindCamera(camera))
        return Fail(error, directory + ": camera folder '" + camera + "' is not a camera of the rig in session.yaml");
  return true;
}

bool SessionReader::ReadCurbs(Stamp stamp, CurbObservation* obs, std::string* error) const {
  obs->stamp = stamp;
  return ReadPcd((fs::path(dir_) / "curbs" / (ToString(stamp) + ".pcd")).string(), &obs->points_B, error);
}

bool SessionReader::ReadLidar(Stamp stamp, LidarScan* scan, std::string* error) const {
  scan->stamp = stamp;
  return ReadKittiBin((fs::path(dir_) / "lidar" / (ToString(stamp) + ".bin")).string(), &scan->points_L, error);
}

bool SessionReader::ReadKeypoints(const std::string& camera, Stamp stamp, CameraFrame* frame,
                                  std::string* error) const {
  frame->stamp = stamp;
  frame->camera = camera;
  return session::ReadKeypoints((fs::path(dir_) / "keypoints" / camera / (ToString(stamp) + ".kpt")).string(),
                                frame, error);
}

std::string SessionReader::ImagePath(const std::string& camera, Stamp stamp) const {
  return (fs::path(dir_) / "images" / camera / (ToString(stamp) + ".png")).string();
}

// ---- writer ---------------------------------------------------------------------------------------

bool SessionWriter::Create(const std::string& directory, const SessionInfo& info, std::string* error) {
  const fs::path dir(directory);
  std::error_code ec;
  if (fs::exists(dir, ec)) {
    if (!fs::is_directory(dir, ec)) return Fail(error, directory + ": exists and is not a directory");
    if (!fs::is_empty(dir, ec)) return Fail(error, directory + ": exists and is not empty (refusing to overwrite)");
  }
  if (!EnsureDir(dir, error)) return false;
  dir_ = directory;
  return WriteSessionInfo((dir / "session.yaml").string(), info, error);
}

bool SessionWriter::WriteGroundTruth(const std::vector<StampedPose>& poses, std::string* error) {
  return WriteTum((fs::path(dir_) / "ground_truth.tum").string(), poses, error);
}
bool SessionWriter::WriteOdometry(const std::vector<WheelOdometry>& odometry, std::string* error) {
  return WriteOdometryCsv((fs::path(dir_) / "odometry.csv").string(), odometry, error);
}
bool SessionWriter::WriteGnss(const std::vector<GnssFix>& fixes, std::string* error) {
  return WriteGnssCsv((fs::path(dir_) / "gnss.csv").string(), fixes, error);
}
bool SessionWriter::WriteCurbs(const CurbObservation& obs, std::string* error) {
  const fs::path d = fs::path(dir_) / "curbs";
  return EnsureDir(d, error) && WritePcd((d / (ToString(obs.stamp) + ".pcd")).string(), obs.points_B, error);
}
bool SessionWriter::WriteLidar(const LidarScan& scan, std::string* error) {
  const fs::path d = fs::path(dir_) / "lidar";
  return EnsureDir(d, error) && WriteKittiBin((d / (ToString(scan.stamp) + ".bin")).string(), scan.points_L, error);
}
bool SessionWriter::WriteKeypoints(const CameraFrame& frame, std::string* error) {
  if (frame.camera.empty()) return Fail(error, dir_ + ": a keypoint frame needs a camera name");
  const fs::path d = fs::path(dir_) / "keypoints" / frame.camera;
  return EnsureDir(d, error) && session::WriteKeypoints((d / (ToString(frame.stamp) + ".kpt")).string(), frame, error);
}
std::string SessionWriter::ImageDirectory(const std::string& camera, std::string* error) {
  const fs::path d = fs::path(dir_) / "images" / camera;
  if (!EnsureDir(d, error)) return "";
  return d.string();
}

}  // namespace mozard::session
