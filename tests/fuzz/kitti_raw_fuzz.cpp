// The KITTI raw importer's text files (plugins/visual_keypoints/.../kitti_raw.h). The first byte
// chooses the file: 0 an OXTS packet, 1 timestamps.txt, 2 a Velodyne ASCII scan, 3 the three
// calibration files of calib/ (cam_to_cam, velo_to_cam, imu_to_velo, separated by a NUL byte).
#include <cmath>

#include "fuzz_target.h"
#include "mozard/visual/kitti_raw.h"

MOZARD_FUZZ_TARGET(kitti_raw) {
  using namespace mozard;
  if (size == 0) return 0;
  const std::string text = fuzz::Text(data + 1, size - 1);
  std::string error;
  switch (data[0] % 4) {
    case 0: {
      visual::OxtsPacket p;
      if (!visual::ParseOxtsPacket(text, "oxts.txt", &p, &error)) {
        MOZARD_FUZZ_CHECK(fuzz::StartsWith(error, "oxts.txt: "));
        return 0;
      }
      MOZARD_FUZZ_CHECK(std::abs(p.lat) <= 90 && std::abs(p.lon) <= 180);
      const Pose T = visual::OxtsPose(GeoReference{p.lat, p.lon, p.alt}, p);
      MOZARD_FUZZ_CHECK(T.translation().allFinite());
      return 0;
    }
    case 1: {
      std::vector<Stamp> stamps;
      if (!visual::ParseKittiTimestamps(text, "timestamps.txt", &stamps, &error)) {
        MOZARD_FUZZ_CHECK(fuzz::StartsWith(error, "timestamps.txt:"));
      }
      return 0;
    }
    case 2: {
      std::vector<LidarPoint> points;
      if (!visual::ParseKittiVelodyneText(text, "scan.txt", &points, &error)) {
        MOZARD_FUZZ_CHECK(fuzz::StartsWith(error, "scan.txt: ") || fuzz::StartsWith(error, "scan.txt:"));
        return 0;
      }
      MOZARD_FUZZ_CHECK(!points.empty());
      for (const auto& p : points) {
        MOZARD_FUZZ_CHECK(std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z) &&
                          std::isfinite(p.intensity));
      }
      return 0;
    }
    default: {
      visual::KittiCalibText calib;
      calib.cam_to_cam.name = "calib_cam_to_cam.txt";
      calib.velo_to_cam.name = "calib_velo_to_cam.txt";
      calib.imu_to_velo.name = "calib_imu_to_velo.txt";
      size_t begin = 0;
      for (visual::KittiCalibText::File* f : {&calib.cam_to_cam, &calib.velo_to_cam, &calib.imu_to_velo}) {
        if (begin > text.size()) break;
        const size_t end = f == &calib.imu_to_velo ? std::string::npos : text.find('\0', begin);
        f->text = text.substr(begin, end == std::string::npos ? std::string::npos : end - begin);
        begin = end == std::string::npos ? text.size() + 1 : end + 1;
      }
      SensorRig rig;
      if (!visual::ParseKittiRig(calib, &rig, &error)) {
        MOZARD_FUZZ_CHECK(fuzz::StartsWith(error, "calib_"));
        return 0;
      }
      std::string why;
      MOZARD_FUZZ_CHECK(rig.IsValid(&why));
      MOZARD_FUZZ_CHECK(rig.cameras.size() == 2);
      return 0;
    }
  }
}
