#pragma once
/// \file The session directory: one recorded drive on disk (documented in docs/formats.md).
///
///   session.yaml                      name, date, conditions, sensor rig, optional geo-reference
///   ground_truth.tum                  reference T_MB per stamp (optional)
///   odometry.csv                      wheel odometry: stamp_ns,vx,vy,vz,wx,wy,wz
///   gnss.csv                          stamp_ns,lat_deg,lon_deg,alt_m,sigma_h_m,sigma_v_m (optional)
///   curbs/<stamp_ns>.pcd              curb points in the body frame (optional)
///   lidar/<stamp_ns>.bin              raw scans, KITTI float32 x y z i, LiDAR frame (optional)
///   images/<camera>/<stamp_ns>.png    grey images (optional)
///   keypoints/<camera>/<stamp_ns>.kpt precomputed keypoints + binary descriptors (optional)
///
/// Readers never crash on a broken file: they return false with a message naming the file and the
/// line (text) or byte offset (binary).

#include <map>
#include <optional>
#include <string>
#include <vector>

#include "mozard/geodesy.h"
#include "mozard/measurements.h"
#include "mozard/pose.h"
#include "mozard/rig.h"
#include "mozard/stamp.h"

namespace mozard::session {

/// A pose at a stamp (one line of a TUM trajectory).
struct StampedPose {
  Stamp stamp;
  Pose pose;
};

/// The contents of session.yaml.
struct SessionInfo {
  std::string name;
  std::string date;                     ///< ISO 8601 date, "2019-08-21"
  std::vector<std::string> conditions;  ///< free tags: "sunny", "rain", "winter", ...
  SensorRig rig;
  std::optional<GeoReference> geo_reference;  ///< origin of the ENU frame the poses are in
};

// ---- single files ------------------------------------------------------------------------------
// Each Read* returns false and fills `error` ("<file>:<line>: ..." or "<file>: byte <n>: ...").
// Each Parse* is its reader on the file's bytes already in memory (what Read* calls after reading
// the file); `path` is only the name used in messages.

bool ReadSessionInfo(const std::string& path, SessionInfo* info, std::string* error);
bool ParseSessionInfo(const std::string& text, const std::string& path, SessionInfo* info,
                      std::string* error);
bool WriteSessionInfo(const std::string& path, const SessionInfo& info, std::string* error);

/// TUM: "t x y z qx qy qz qw" per line, t in seconds; '#' starts a comment. Stamps must increase.
bool ReadTum(const std::string& path, std::vector<StampedPose>* poses, std::string* error);
bool ParseTum(const std::string& text, const std::string& path, std::vector<StampedPose>* poses,
              std::string* error);
bool WriteTum(const std::string& path, const std::vector<StampedPose>& poses, std::string* error);

bool ReadOdometryCsv(const std::string& path, std::vector<WheelOdometry>* odometry, std::string* error);
bool ParseOdometryCsv(const std::string& text, const std::string& path,
                      std::vector<WheelOdometry>* odometry, std::string* error);
bool WriteOdometryCsv(const std::string& path, const std::vector<WheelOdometry>& odometry,
                      std::string* error);

bool ReadGnssCsv(const std::string& path, std::vector<GnssFix>* fixes, std::string* error);
bool ParseGnssCsv(const std::string& text, const std::string& path, std::vector<GnssFix>* fixes,
                  std::string* error);
bool WriteGnssCsv(const std::string& path, const std::vector<GnssFix>& fixes, std::string* error);

/// PCD v0.7 with float fields x y z (others ignored), DATA ascii or binary. Written as binary.
bool ReadPcd(const std::string& path, std::vector<Eigen::Vector3f>* points, std::string* error);
bool ParsePcd(const std::string& bytes, const std::string& path, std::vector<Eigen::Vector3f>* points,
              std::string* error);
bool WritePcd(const std::string& path, const std::vector<Eigen::Vector3f>& points, std::string* error);

/// KITTI Velodyne .bin: float32 x y z intensity, little endian, no header. A file that is empty,
/// not a multiple of 16 bytes or holds a NaN/Inf is refused (and an empty scan is not written).
bool ReadKittiBin(const std::string& path, std::vector<LidarPoint>* points, std::string* error);
bool ParseKittiBin(const std::string& bytes, const std::string& path, std::vector<LidarPoint>* points,
                   std::string* error);
bool WriteKittiBin(const std::string& path, const std::vector<LidarPoint>& points, std::string* error);
/// A Velodyne scan of KITTI's raw extract: ASCII, one point per line "x y z reflectance" (metres,
/// Velodyne frame). Errors name the file and line: not a number, not 4 columns, NaN/Inf, out of
/// the range of a float, no points.
bool ReadKittiText(const std::string& path, std::vector<LidarPoint>* points, std::string* error);
/// ReadKittiText on the file's bytes (`path` only names it in messages): for tests and fuzzing.
bool ParseKittiText(const std::string& bytes, const std::string& path, std::vector<LidarPoint>* points,
                    std::string* error);
/// A KITTI scan by its extension: `.bin` (ReadKittiBin) or the raw extract's ASCII `.txt`
/// (ReadKittiText); anything else is refused ("unknown scan format").
bool ReadKittiScan(const std::string& path, std::vector<LidarPoint>* points, std::string* error);

/// .kpt: "MZKP" magic, uint32 version (1), uint32 count, uint32 descriptor_bytes, then per
/// keypoint float32 x y size angle response and int32 octave, then count * descriptor_bytes bytes.
/// Fills keypoints, descriptor_bytes and descriptors of `frame` (stamp and camera untouched).
bool ReadKeypoints(const std::string& path, CameraFrame* frame, std::string* error);
bool ParseKeypoints(const std::string& bytes, const std::string& path, CameraFrame* frame,
                    std::string* error);
bool WriteKeypoints(const std::string& path, const CameraFrame& frame, std::string* error);

// ---- the directory -----------------------------------------------------------------------------

/// Read access to a session directory. Open() reads session.yaml, the small text files and the
/// lists of per-stamp files; the per-stamp files are read on demand.
class SessionReader {
 public:
  bool Open(const std::string& directory, std::string* error);

  const std::string& directory() const { return dir_; }
  const SessionInfo& info() const { return info_; }
  const std::vector<WheelOdometry>& odometry() const { return odometry_; }
  const std::vector<GnssFix>& gnss() const { return gnss_; }
  /// Empty when the session has no ground_truth.tum.
  const std::vector<StampedPose>& ground_truth() const { return ground_truth_; }
  bool has_ground_truth() const { return !ground_truth_.empty(); }

  /// Stamps with a file, sorted.
  const std::vector<Stamp>& curb_stamps() const { return curb_stamps_; }
  const std::vector<Stamp>& lidar_stamps() const { return lidar_stamps_; }
  /// Per camera name.
  const std::map<std::string, std::vector<Stamp>>& image_stamps() const { return image_stamps_; }
  const std::map<std::string, std::vector<Stamp>>& keypoint_stamps() const { return keypoint_stamps_; }

  bool ReadCurbs(Stamp stamp, CurbObservation* obs, std::string* error) const;
  bool ReadLidar(Stamp stamp, LidarScan* scan, std::string* error) const;
  bool ReadKeypoints(const std::string& camera, Stamp stamp, CameraFrame* frame, std::string* error) const;
  /// Path of an image file (images are decoded by the modality that uses them).
  std::string ImagePath(const std::string& camera, Stamp stamp) const;

 private:
  std::string dir_;
  SessionInfo info_;
  std::vector<WheelOdometry> odometry_;
  std::vector<GnssFix> gnss_;
  std::vector<StampedPose> ground_truth_;
  std::vector<Stamp> curb_stamps_, lidar_stamps_;
  std::map<std::string, std::vector<Stamp>> image_stamps_, keypoint_stamps_;
};

/// Writes a session directory. Create() makes the directory (which must be empty or absent) and
/// writes session.yaml; the other writes can come in any order.
class SessionWriter {
 public:
  bool Create(const std::string& directory, const SessionInfo& info, std::string* error);

  bool WriteGroundTruth(const std::vector<StampedPose>& poses, std::string* error);
  bool WriteOdometry(const std::vector<WheelOdometry>& odometry, std::string* error);
  bool WriteGnss(const std::vector<GnssFix>& fixes, std::string* error);
  bool WriteCurbs(const CurbObservation& obs, std::string* error);
  bool WriteLidar(const LidarScan& scan, std::string* error);
  bool WriteKeypoints(const CameraFrame& frame, std::string* error);
  /// Directory images of `camera` go to (created); the caller encodes PNGs there as <stamp_ns>.png.
  std::string ImageDirectory(const std::string& camera, std::string* error);

  const std::string& directory() const { return dir_; }

 private:
  std::string dir_;
};

}  // namespace mozard::session
