#pragma once
/// \file Import of a KITTI raw drive (unsynced or synced extract: image_00/image_01 grey stereo,
/// oxts/data, calib/*.txt) into a MOZARD session directory:
///
///   ground_truth.tum   T_MB of the OXTS unit (B = IMU: x forward, y left, z up) at each OXTS
///                      packet, in the ENU frame of the first packet (the geo-reference)
///   gnss.csv           the OXTS fixes (sigma from the packet's position accuracy)
///   odometry.csv       the OXTS body velocities and rates (vf vl vu, wf wl wu)
///   images/<cam>/<stamp>.png   the raw (distorted) images of image_00 and image_01
///   lidar/<stamp>.bin  the Velodyne scans (velodyne_points/data/NNNNNNNNNN.txt of the raw
///                      extract, ASCII "x y z reflectance" per line, or .bin of the synced
///                      extract), in the Velodyne frame L
///   session.yaml       the rig: both cameras as pinhole-radtan with K, D and
///                      T_BC = (T_cam0_velo * T_velo_imu)^-1 (* T_cam0_camX for camera X), and the
///                      LiDAR with T_BL = T_velo_imu^-1 (calib_imu_to_velo.txt)
///
/// Time: each image frame k gets the stamp of image_00/timestamps.txt line k for all cameras
/// (the stereo pair is grouped; the cameras of the unsynced drive differ by ~1 ms). OXTS packets
/// carry no time: packet n is at t(frame 0) + 0.01 s * n (the data set's README). Scan k belongs to
/// image frame k (the cameras are triggered by the spinning Velodyne) and gets the same stamp.
///
/// The session is written into a staging directory beside `out_dir` and renamed into place at
/// the end: a failed import leaves nothing behind.

#include <optional>
#include <string>
#include <vector>

#include "mozard/geodesy.h"
#include "mozard/measurements.h"
#include "mozard/pose.h"
#include "mozard/rig.h"
#include "mozard/stamp.h"

namespace mozard::visual {

struct KittiImportOptions {
  std::string drive_dir;  ///< the drive folder (with image_00, oxts, calib)
  std::string out_dir;    ///< the session directory to create (empty or absent)
  std::string name;       ///< session name; empty: the drive folder's name (+ frame selection)
  int every = 1;          ///< keep image frames k with k % every == offset
  int offset = 0;
  bool lidar = true;      ///< import velodyne_points/data (when the drive has it)
  bool deskew = true;     ///< motion-compensate each sweep to its stamp (DeskewKittiScan)

  bool IsValid(std::string* error) const;
};

struct KittiImportSummary {
  int frames = 0;         ///< image frames kept
  int images = 0;         ///< image files written
  int missing_images = 0; ///< frames of a camera without a file (as in the source)
  int oxts_packets = 0;
  int scans = 0;          ///< LiDAR scans written (of the kept frames)
  int deskewed = 0;       ///< of those, motion-compensated
  double sweep_period_s = 0;  ///< median image_00 frame interval (one Velodyne revolution)
  long long lidar_points = 0;
  double length_m = 0;    ///< path length of the OXTS trajectory
  std::string BriefReport() const;
};

/// One OXTS packet (the fields MOZARD uses).
struct OxtsPacket {
  int index = 0;  ///< packet number (100 Hz)
  double lat = 0, lon = 0, alt = 0, roll = 0, pitch = 0, yaw = 0;
  double vf = 0, vl = 0, vu = 0, wf = 0, wl = 0, wu = 0;
  double pos_accuracy = 0;
};

/// Parses an oxts/data/NNNNNNNNNN.txt file (30 numbers).
bool ReadOxtsPacket(const std::string& path, OxtsPacket* packet, std::string* error);
/// The same on the file's text (`path` names it in messages); so are the other Parse* below.
bool ParseOxtsPacket(const std::string& text, const std::string& path, OxtsPacket* packet,
                     std::string* error);
/// T_MB of the OXTS unit in the ENU frame of `origin` (R = Rz(yaw) Ry(pitch) Rx(roll)).
Pose OxtsPose(const GeoReference& origin, const OxtsPacket& packet);
/// Reads image_0X/timestamps.txt ("YYYY-MM-DD hh:mm:ss.nnnnnnnnn" per line) as UTC nanoseconds.
bool ReadKittiTimestamps(const std::string& path, std::vector<Stamp>* stamps, std::string* error);
bool ParseKittiTimestamps(const std::string& text, const std::string& path, std::vector<Stamp>* stamps,
                          std::string* error);
/// A Velodyne scan of the raw extract: ASCII, one point per line "x y z reflectance" (metres,
/// Velodyne frame). Errors name the file and line: not a number, not 4 columns, NaN/Inf, no points.
bool ReadKittiVelodyneText(const std::string& path, std::vector<LidarPoint>* points, std::string* error);
bool ParseKittiVelodyneText(const std::string& bytes, const std::string& path,
                            std::vector<LidarPoint>* points, std::string* error);
/// The scan of image frame `frame` in `velodyne_dir` (NNNNNNNNNN.txt or .bin); false with
/// `*found = false` and no error when the frame has no scan; an error when it has both.
bool ReadKittiScan(const std::string& velodyne_dir, size_t frame, std::vector<LidarPoint>* points,
                   bool* found, std::string* error);
/// Motion compensation of one Velodyne sweep to its stamp. KITTI stamps a sweep when the laser faces
/// forward (it triggers the cameras there) and cuts it at the back, so a point at azimuth phi from
/// the body's forward direction was measured dir * phi / (2 pi) * period later than the stamp
/// (phi in (-pi, pi]); dir is the sweep direction, read from the point order (+1 when the azimuth
/// increases from point to point, as in the raw extract). Each point is moved into B at the stamp
/// with the body motion of constant twist (v_B, w_B) over that time. Returns dir (0: no order
/// found, nothing changed).
int DeskewKittiScan(std::vector<LidarPoint>* points, const Pose& T_BL, const Eigen::Vector3d& v_B,
                    const Eigen::Vector3d& w_B, double period_s);
/// The rig of cameras image_00 and image_01 from calib/ (B = the IMU frame), and the Velodyne
/// (T_BL = T_velo_imu^-1).
bool ReadKittiRig(const std::string& calib_dir, SensorRig* rig, std::string* error);
/// The three calibration files of calib/ in memory: each one's name (for messages) and text.
struct KittiCalibText {
  struct File {
    std::string name, text;
  };
  File cam_to_cam;   ///< calib_cam_to_cam.txt
  File velo_to_cam;  ///< calib_velo_to_cam.txt
  File imu_to_velo;  ///< calib_imu_to_velo.txt
};
bool ParseKittiRig(const KittiCalibText& calib, SensorRig* rig, std::string* error);

/// Imports a drive; false with a message naming the file when an input is missing or broken.
bool ImportKittiRaw(const KittiImportOptions& options, KittiImportSummary* summary, std::string* error);

}  // namespace mozard::visual
