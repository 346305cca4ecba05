#include "mozard/visual/kitti_raw.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <cstring>
#include <fstream>
#include <iterator>
#include <map>
#include <sstream>

#include "mozard/core/linalg.h"
#include "mozard/core/session.h"

#include <unistd.h>

namespace mozard::visual {
namespace fs = std::filesystem;

bool KittiImportOptions::IsValid(std::string* error) const {
  if (drive_dir.empty()) return (*error = "drive_dir: must be given", false);
  if (out_dir.empty()) return (*error = "out: must be given", false);
  if (every < 1) return (*error = "every: must be >= 1", false);
  if (offset < 0 || offset >= every) return (*error = "offset: must be in [0, every)", false);
  return true;
}

std::string KittiImportSummary::BriefReport() const {
  std::ostringstream s;
  s << frames << " frames, " << images << " images (" << missing_images << " missing in the source), "
    << scans << " LiDAR scans (" << lidar_points << " points, " << deskewed << " motion-compensated), " << oxts_packets << " OXTS packets, "
    << std::round(length_m * 10) / 10 << " m";
  return s.str();
}

namespace {

// Days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's days_from_civil).
std::int64_t DaysFromCivil(std::int64_t y, unsigned m, unsigned d) {
  y -= m <= 2;
  const std::int64_t era = (y >= 0 ? y : y - 399) / 400;
  const unsigned yoe = static_cast<unsigned>(y - era * 400);
  const unsigned doy = (153 * (m + (m > 2 ? -3 : 9)) + 2) / 5 + d - 1;
  const unsigned doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
  return era * 146097 + static_cast<std::int64_t>(doe) - 719468;
}

// "KEY: v1 v2 ..." lines of a KITTI calibration file.
bool ParseCalibFile(const std::string& text, const std::string& path,
                    std::map<std::string, std::vector<double>>* values, std::string* error) {
  std::istringstream in(text);
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    const auto colon = line.find(':');
    if (colon == std::string::npos) continue;
    const std::string key = line.substr(0, colon);
    if (key == "calib_time") continue;
    std::istringstream s(line.substr(colon + 1));
    std::vector<double> v;
    double x;
    while (s >> x) v.push_back(x);
    if (!s.eof()) return (*error = path + ":" + std::to_string(number) + ": '" + key + "' is not a list of numbers", false);
    (*values)[key] = v;
  }
  return true;
}

bool Need(const std::map<std::string, std::vector<double>>& values, const std::string& path,
          const std::string& key, size_t count, const std::vector<double>** out, std::string* error) {
  const auto it = values.find(key);
  if (it == values.end()) return (*error = path + ": missing '" + key + "'", false);
  if (it->second.size() != count)
    return (*error = path + ": '" + key + "' must have " + std::to_string(count) + " numbers, has " +
                     std::to_string(it->second.size()),
            false);
  *out = &it->second;
  return true;
}

/// [R | T] as a pose; R must be a rotation to the files' few digits (then re-orthonormalized).
bool PoseFromRT(const std::vector<double>& R, const std::vector<double>& T, const std::string& where,
                Pose* out, std::string* error) {
  Eigen::Matrix3d m;
  m << R[0], R[1], R[2], R[3], R[4], R[5], R[6], R[7], R[8];
  const Eigen::Vector3d t(T[0], T[1], T[2]);
  if (!m.allFinite() || !t.allFinite()) return (*error = where + ": not finite", false);
  if ((m.transpose() * m - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-3 || !(m.determinant() > 0)) {
    return (*error = where + ": not a rotation matrix (must be orthonormal with determinant +1, to 1e-3)", false);
  }
  *out = Pose(Eigen::Quaterniond(linalg::NearestRotation(m)).normalized(), t);
  return true;
}

}  // namespace

bool ReadText(const std::string& path, const char* what, std::string* text, std::string* error) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return (*error = path + ": cannot open" + what, false);
  text->assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  if (in.bad()) return (*error = path + ": read error", false);
  return true;
}

bool ReadOxtsPacket(const std::string& path, OxtsPacket* p, std::string* error) {
  std::string text;
  return ReadText(path, "", &text, error) && ParseOxtsPacket(text, path, p, error);
}

bool ParseOxtsPacket(const std::string& text, const std::string& path, OxtsPacket* p,
                     std::string* error) {
  std::istringstream in(text);
  std::vector<double> v;
  double x;
  while (in >> x) v.push_back(x);
  if (!in.eof() || v.size() < 25)
    return (*error = path + ": expected 30 numbers of an OXTS packet, read " + std::to_string(v.size()) +
                     (in.eof() ? "" : " before a non-number"),
            false);
  for (double d : v)
    if (!std::isfinite(d)) return (*error = path + ": non-finite value", false);
  p->lat = v[0];
  p->lon = v[1];
  p->alt = v[2];
  p->roll = v[3];
  p->pitch = v[4];
  p->yaw = v[5];
  p->vf = v[8];
  p->vl = v[9];
  p->vu = v[10];
  p->wf = v[20];
  p->wl = v[21];
  p->wu = v[22];
  p->pos_accuracy = v[23];
  if (std::abs(p->lat) > 90 || std::abs(p->lon) > 180)
    return (*error = path + ": latitude/longitude out of range", false);
  return true;
}

Pose OxtsPose(const GeoReference& origin, const OxtsPacket& p) {
  const Eigen::Vector3d t = GeodeticToEnu(origin, p.lat, p.lon, p.alt);
  return Pose::FromXYZRPY(t.x(), t.y(), t.z(), p.roll, p.pitch, p.yaw);
}

bool ReadKittiTimestamps(const std::string& path, std::vector<Stamp>* stamps, std::string* error) {
  std::string text;
  return ReadText(path, "", &text, error) && ParseKittiTimestamps(text, path, stamps, error);
}

bool ParseKittiTimestamps(const std::string& text, const std::string& path, std::vector<Stamp>* stamps,
                          std::string* error) {
  std::istringstream in(text);
  stamps->clear();
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (line.empty()) continue;
    int Y, M, D, h, m;
    char frac[16] = {0};
    int sec;
    // Years 1970..2261: nanoseconds since 1970 fit an int64 (until April 2262).
    if (std::sscanf(line.c_str(), "%d-%d-%d %d:%d:%d.%15[0-9]", &Y, &M, &D, &h, &m, &sec, frac) != 7 ||
        Y < 1970 || Y > 2261 || M < 1 || M > 12 || D < 1 || D > 31 || h < 0 || h > 23 || m < 0 ||
        m > 59 || sec < 0 || sec > 60)
      return (*error = path + ":" + std::to_string(number) +
                       ": expected 'YYYY-MM-DD hh:mm:ss.nnnnnnnnn', got '" + line + "'",
              false);
    std::string f(frac);
    f.resize(9, '0');
    const std::int64_t ns = ((DaysFromCivil(Y, M, D) * 24 + h) * 60 + m) * 60 + sec;
    stamps->push_back(Stamp(ns * 1000000000LL + std::stoll(f)));
  }
  return true;
}

bool ReadKittiVelodyneText(const std::string& path, std::vector<LidarPoint>* points, std::string* error) {
  return session::ReadKittiText(path, points, error);
}

bool ParseKittiVelodyneText(const std::string& bytes, const std::string& path,
                            std::vector<LidarPoint>* points, std::string* error) {
  return session::ParseKittiText(bytes, path, points, error);
}

bool ReadKittiScan(const std::string& velodyne_dir, size_t frame, std::vector<LidarPoint>* points,
                   bool* found, std::string* error) {
  char name[32];
  std::snprintf(name, sizeof(name), "%010zu", frame);
  const fs::path txt = fs::path(velodyne_dir) / (std::string(name) + ".txt");
  const fs::path bin = fs::path(velodyne_dir) / (std::string(name) + ".bin");
  std::error_code ec;
  const bool has_txt = fs::exists(txt, ec), has_bin = fs::exists(bin, ec);
  *found = has_txt || has_bin;
  if (!*found) return false;
  if (has_txt && has_bin)
    return (*error = bin.string() + ": frame " + std::to_string(frame) + " has both a .txt and a .bin scan; keep one",
            false);
  if (has_txt) return ReadKittiVelodyneText(txt.string(), points, error);
  if (!session::ReadKittiBin(bin.string(), points, error)) return false;
  if (points->empty()) return (*error = bin.string() + ": no points (an empty scan file)", false);
  return true;
}

int DeskewKittiScan(std::vector<LidarPoint>* points, const Pose& T_BL, const Eigen::Vector3d& v_B,
                    const Eigen::Vector3d& w_B, double period_s) {
  if (points->size() < 2 || !(period_s > 0)) return 0;
  // The body's forward direction in L, and the azimuth of each point from it.
  const Pose T_LB = T_BL.inverse();
  const Eigen::Vector3d x_L = T_LB.rotation() * Eigen::Vector3d::UnitX();
  const double forward = std::atan2(x_L.y(), x_L.x());
  auto wrap = [](double a) { return std::atan2(std::sin(a), std::cos(a)); };
  std::vector<double> azimuth(points->size());
  for (size_t i = 0; i < points->size(); ++i)
    azimuth[i] = wrap(std::atan2((*points)[i].y, (*points)[i].x) - forward);
  // Sweep direction: the sign of most small steps between consecutive points (a ring's end
  // jumps by ~2 pi and is not counted).
  long long up = 0, down = 0;
  for (size_t i = 1; i < azimuth.size(); ++i) {
    const double d = wrap(azimuth[i] - azimuth[i - 1]);
    if (std::abs(d) > 0.05 || d == 0) continue;
    (d > 0 ? up : down)++;
  }
  if (up == down) return 0;
  const int dir = up > down ? 1 : -1;
  for (size_t i = 0; i < points->size(); ++i) {
    LidarPoint& p = (*points)[i];
    const double dt = dir * azimuth[i] / (2 * M_PI) * period_s;
    const Eigen::Vector3d rotation = w_B * dt;
    const double angle = rotation.norm();
    const Eigen::Quaterniond q =
        angle > 1e-12 ? Eigen::Quaterniond(Eigen::AngleAxisd(angle, rotation / angle)) : Eigen::Quaterniond::Identity();
    const Pose motion(q, v_B * dt);  // T_B(stamp)_B(stamp + dt)
    const Eigen::Vector3d p_L = T_LB * (motion * (T_BL * Eigen::Vector3d(p.x, p.y, p.z)));
    p.x = static_cast<float>(p_L.x());
    p.y = static_cast<float>(p_L.y());
    p.z = static_cast<float>(p_L.z());
  }
  return dir;
}

bool ReadKittiRig(const std::string& calib_dir, SensorRig* rig, std::string* error) {
  KittiCalibText calib;
  calib.cam_to_cam.name = (fs::path(calib_dir) / "calib_cam_to_cam.txt").string();
  calib.velo_to_cam.name = (fs::path(calib_dir) / "calib_velo_to_cam.txt").string();
  calib.imu_to_velo.name = (fs::path(calib_dir) / "calib_imu_to_velo.txt").string();
  const char* what = " (a KITTI calibration file is expected)";
  for (KittiCalibText::File* f : {&calib.cam_to_cam, &calib.velo_to_cam, &calib.imu_to_velo})
    if (!ReadText(f->name, what, &f->text, error)) return false;
  return ParseKittiRig(calib, rig, error);
}

bool ParseKittiRig(const KittiCalibText& calib, SensorRig* rig, std::string* error) {
  const std::string& cam_path = calib.cam_to_cam.name;
  const std::string& velo_path = calib.velo_to_cam.name;
  const std::string& imu_path = calib.imu_to_velo.name;
  std::map<std::string, std::vector<double>> cam, velo, imu;
  if (!ParseCalibFile(calib.cam_to_cam.text, cam_path, &cam, error) ||
      !ParseCalibFile(calib.velo_to_cam.text, velo_path, &velo, error) ||
      !ParseCalibFile(calib.imu_to_velo.text, imu_path, &imu, error))
    return false;
  const std::vector<double>*R, *T;
  if (!Need(velo, velo_path, "R", 9, &R, error) || !Need(velo, velo_path, "T", 3, &T, error)) return false;
  Pose T_C0V, T_VI;
  if (!PoseFromRT(*R, *T, velo_path + ": 'R'/'T'", &T_C0V, error)) return false;
  if (!Need(imu, imu_path, "R", 9, &R, error) || !Need(imu, imu_path, "T", 3, &T, error)) return false;
  if (!PoseFromRT(*R, *T, imu_path + ": 'R'/'T'", &T_VI, error)) return false;
  const Pose T_BC0 = (T_C0V * T_VI).inverse();
  rig->has_lidar = true;
  rig->T_BL = T_VI.inverse();
  rig->cameras.clear();
  for (const std::string id : {"00", "01"}) {
    const std::vector<double>*S, *K, *D, *Rx, *Tx;
    if (!Need(cam, cam_path, "S_" + id, 2, &S, error) || !Need(cam, cam_path, "K_" + id, 9, &K, error) ||
        !Need(cam, cam_path, "D_" + id, 5, &D, error) || !Need(cam, cam_path, "R_" + id, 9, &Rx, error) ||
        !Need(cam, cam_path, "T_" + id, 3, &Tx, error))
      return false;
    CameraModel m;
    m.name = "image_" + id;
    m.type = CameraModel::Type::kPinholeRadTan;
    m.width = static_cast<int>(std::lround((*S)[0]));
    m.height = static_cast<int>(std::lround((*S)[1]));
    m.fx = (*K)[0];
    m.fy = (*K)[4];
    m.cx = (*K)[2];
    m.cy = (*K)[5];
    m.distortion = *D;
    // p_X = R_0X p_0 + T_0X: T_CX_C0 = [R_0X | T_0X].
    Pose T_0X;
    if (!PoseFromRT(*Rx, *Tx, cam_path + ": 'R_" + id + "'/'T_" + id + "'", &T_0X, error)) return false;
    m.T_BC = T_BC0 * T_0X.inverse();
    if (!m.IsValid(error)) return (*error = cam_path + ": " + *error, false);
    rig->cameras.push_back(m);
  }
  return true;
}

bool ImportKittiRaw(const KittiImportOptions& o, KittiImportSummary* summary, std::string* error) {
  *summary = KittiImportSummary();
  if (!o.IsValid(error)) return false;
  const fs::path drive(o.drive_dir);
  if (!fs::is_directory(drive)) return (*error = o.drive_dir + ": not a directory", false);

  session::SessionInfo info;
  if (!ReadKittiRig((drive / "calib").string(), &info.rig, error)) return false;

  std::vector<Stamp> stamps;
  if (!ReadKittiTimestamps((drive / "image_00" / "timestamps.txt").string(), &stamps, error)) return false;
  if (stamps.empty()) return (*error = (drive / "image_00" / "timestamps.txt").string() + ": no time stamps", false);

  // OXTS packets by index (the file name), in order.
  const fs::path oxts_dir = drive / "oxts" / "data";
  if (!fs::is_directory(oxts_dir)) return (*error = oxts_dir.string() + ": missing (OXTS packets)", false);
  std::vector<OxtsPacket> packets;
  for (const auto& entry : fs::directory_iterator(oxts_dir)) {
    if (entry.path().extension() != ".txt") continue;
    OxtsPacket p;
    try {
      p.index = std::stoi(entry.path().stem().string());
    } catch (const std::exception&) {
      return (*error = entry.path().string() + ": file name is not a packet number", false);
    }
    if (!ReadOxtsPacket(entry.path().string(), &p, error)) return false;
    packets.push_back(p);
  }
  std::sort(packets.begin(), packets.end(), [](const OxtsPacket& a, const OxtsPacket& b) { return a.index < b.index; });
  if (packets.size() < 2) return (*error = oxts_dir.string() + ": fewer than 2 OXTS packets", false);

  GeoReference origin{packets.front().lat, packets.front().lon, packets.front().alt};
  info.geo_reference = origin;
  info.name = o.name.empty() ? drive.filename().string() +
                                   (o.every > 1 ? "-every" + std::to_string(o.every) + "-" + std::to_string(o.offset) : "")
                             : o.name;
  if (info.name.empty()) info.name = "kitti-raw";
  // The date of the first frame (YYYY-MM-DD).
  {
    const std::int64_t days = stamps.front().ns / 1000000000LL / 86400;
    std::int64_t z = days + 719468;
    const std::int64_t era = (z >= 0 ? z : z - 146096) / 146097;
    const unsigned doe = static_cast<unsigned>(z - era * 146097);
    const unsigned yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
    const unsigned doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    const unsigned mp = (5 * doy + 2) / 153;
    const unsigned d = doy - (153 * mp + 2) / 5 + 1;
    const unsigned m = mp < 10 ? mp + 3 : mp - 9;
    const std::int64_t y = static_cast<std::int64_t>(yoe) + era * 400 + (m <= 2);
    char date[64];
    std::snprintf(date, sizeof(date), "%04lld-%02u-%02u", static_cast<long long>(y), m, d);
    info.date = date;
  }
  info.conditions = {"kitti-raw"};

  std::vector<session::StampedPose> truth;
  std::vector<WheelOdometry> odometry;
  std::vector<GnssFix> gnss;
  for (const OxtsPacket& p : packets) {
    const Stamp s = stamps.front() + Duration(static_cast<std::int64_t>(p.index) * 10000000LL);
    const Pose T_MB = OxtsPose(origin, p);
    if (!truth.empty()) summary->length_m += (T_MB.translation() - truth.back().pose.translation()).norm();
    truth.push_back({s, T_MB});
    WheelOdometry w;
    w.stamp = s;
    w.linear_velocity_B = {p.vf, p.vl, p.vu};
    w.angular_velocity_B = {p.wf, p.wl, p.wu};
    odometry.push_back(w);
    GnssFix g;
    g.stamp = s;
    g.latitude_deg = p.lat;
    g.longitude_deg = p.lon;
    g.altitude_m = p.alt;
    g.horizontal_sigma_m = std::max(0.02, p.pos_accuracy);
    g.vertical_sigma_m = 2.0 * g.horizontal_sigma_m;
    gnss.push_back(g);
  }
  summary->oxts_packets = static_cast<int>(packets.size());

  // Everything goes into a staging directory beside out_dir, renamed into place at the end.
  const fs::path out(o.out_dir);
  std::error_code ec;
  if (fs::exists(out, ec) && (!fs::is_directory(out, ec) || !fs::is_empty(out, ec)))
    return (*error = o.out_dir + ": exists and is not an empty directory (refusing to overwrite)", false);
  const fs::path stage = out.parent_path() / ("." + out.filename().string() + ".importing-" +
                                              std::to_string(static_cast<long long>(::getpid())));
  fs::remove_all(stage, ec);
  struct StageGuard {
    fs::path path;
    bool keep = false;
    ~StageGuard() {
      std::error_code ignored;
      if (!keep) fs::remove_all(path, ignored);
    }
  } guard{stage};

  session::SessionWriter writer;
  if (!writer.Create(stage.string(), info, error) || !writer.WriteGroundTruth(truth, error) ||
      !writer.WriteOdometry(odometry, error) || !writer.WriteGnss(gnss, error))
    return false;

  for (const CameraModel& cam : info.rig.cameras) {
    const std::string dir = writer.ImageDirectory(cam.name, error);
    if (dir.empty()) return false;
    for (size_t k = 0; k < stamps.size(); ++k) {
      if (static_cast<int>(k % o.every) != o.offset) continue;
      char file[32];
      std::snprintf(file, sizeof(file), "%010zu.png", k);
      const fs::path src = drive / cam.name / "data" / file;
      if (!fs::exists(src)) {
        ++summary->missing_images;
        continue;
      }
      fs::copy_file(src, fs::path(dir) / (ToString(stamps[k]) + ".png"), fs::copy_options::overwrite_existing, ec);
      if (ec) return (*error = src.string() + ": cannot copy into the session: " + ec.message(), false);
      ++summary->images;
    }
  }

  // Velodyne scans: frame k's scan gets frame k's image_00 stamp (the README of the data set).
  const fs::path velodyne = drive / "velodyne_points" / "data";
  if (o.lidar && fs::is_directory(velodyne, ec)) {
    // One revolution per image frame (the cameras are triggered by the Velodyne).
    std::vector<double> intervals;
    for (size_t k = 1; k < stamps.size(); ++k) intervals.push_back((stamps[k] - stamps[k - 1]).ToSeconds());
    if (!intervals.empty()) {
      std::nth_element(intervals.begin(), intervals.begin() + intervals.size() / 2, intervals.end());
      summary->sweep_period_s = intervals[intervals.size() / 2];
    }
    for (const auto& entry : fs::directory_iterator(velodyne)) {
      const std::string stem = entry.path().stem().string();
      const std::string ext = entry.path().extension().string();
      if (ext != ".txt" && ext != ".bin") continue;
      if (stem.empty() || !std::all_of(stem.begin(), stem.end(), [](char c) { return c >= '0' && c <= '9'; }))
        return (*error = entry.path().string() + ": file name is not a frame number (NNNNNNNNNN" + ext + ")", false);
      if (std::stoull(stem) >= stamps.size())
        return (*error = entry.path().string() + ": frame " + stem + " has no line in " +
                         (drive / "image_00" / "timestamps.txt").string() + " (" + std::to_string(stamps.size()) +
                         " frames)",
                false);
    }
    for (size_t k = 0; k < stamps.size(); ++k) {
      if (static_cast<int>(k % o.every) != o.offset) continue;
      LidarScan scan;
      bool found = false;
      if (!ReadKittiScan(velodyne.string(), k, &scan.points_L, &found, error)) {
        if (!found) continue;
        return false;
      }
      scan.stamp = stamps[k];
      if (o.deskew) {
        // The body's twist at the stamp: the OXTS packet nearest in time.
        const auto it = std::min_element(odometry.begin(), odometry.end(), [&](const WheelOdometry& a, const WheelOdometry& b) {
          return std::llabs((a.stamp - scan.stamp).ns) < std::llabs((b.stamp - scan.stamp).ns);
        });
        if (DeskewKittiScan(&scan.points_L, info.rig.T_BL, it->linear_velocity_B, it->angular_velocity_B,
                            summary->sweep_period_s) != 0)
          ++summary->deskewed;
      }
      if (!writer.WriteLidar(scan, error)) return false;
      ++summary->scans;
      summary->lidar_points += static_cast<long long>(scan.points_L.size());
    }
  }

  if (fs::exists(out, ec)) fs::remove(out, ec);  // empty (checked above)
  fs::rename(stage, out, ec);
  if (ec) return (*error = o.out_dir + ": cannot move the imported session into place: " + ec.message(), false);
  guard.keep = true;
  for (size_t k = 0; k < stamps.size(); ++k) summary->frames += static_cast<int>(k % o.every) == o.offset;
  return true;
}

}  // namespace mozard::visual
