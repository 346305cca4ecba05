#pragma once
/// \file The daemon's wire format (docs/api.md): strict decoding of request bodies into
/// measurements, and encoding of measurements (for `mozard feed`) and results into JSON.
///
/// Decoders never throw: they return false and write a message that names the field. Every
/// number must be finite, every field known, every type exact (an integer stamp, a 3-array).

#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "mozard/measurements.h"
#include "mozard/pose.h"
#include "mozard/server/localizer.h"

namespace mozard::daemon {

/// Media type of binary bodies.
inline constexpr const char* kOctetStream = "application/octet-stream";
/// Media type of a keypoint body (the .kpt layout of core/session.h).
inline constexpr const char* kKeypointsType = "application/x-mozard-kpt";

// ---- decoding (server side) ----------------------------------------------------------------------

/// Parses a JSON object body; false with "malformed JSON: ..." or "body must be a JSON object".
bool ParseObject(const std::string& body, nlohmann::json* object, std::string* error);

bool DecodeOdometry(const nlohmann::json& object, WheelOdometry* m, std::string* error);
bool DecodeGnss(const nlohmann::json& object, GnssFix* m, std::string* error);
/// {"stamp_ns": n, "points_B": [[x, y, z], ...]}
bool DecodeCurbsJson(const nlohmann::json& object, CurbObservation* m, std::string* error);
/// float32 little-endian x y z per point (12 bytes each).
bool DecodeCurbsBinary(const std::string& body, CurbObservation* m, std::string* error);
/// float32 little-endian x y z intensity per point (16 bytes each, KITTI .bin).
bool DecodeLidarBinary(const std::string& body, LidarScan* m, std::string* error);
/// The .kpt layout: "MZKP", uint32 version 1, uint32 count, uint32 descriptor_bytes, then per
/// keypoint float32 x y size angle response + int32 octave, then count * descriptor_bytes bytes.
bool DecodeKeypoints(const std::string& body, CameraFrame* frame, std::string* error);
/// Row-major 8-bit grey pixels of a width x height image.
bool DecodeGrayImage(const std::string& body, int width, int height, CameraFrame* frame,
                     std::string* error);
/// A query parameter holding a non-negative decimal integer stamp.
bool ParseStampText(const std::string& text, const char* name, Stamp* stamp, std::string* error);

/// POST /v1/initialize: either a pose or a GNSS fix.
struct InitializeRequest {
  bool from_pose = false;
  Stamp stamp;
  PoseWithCovariance T_MB;  ///< from_pose
  GnssFix gnss;             ///< !from_pose
};
bool DecodeInitialize(const nlohmann::json& object, InitializeRequest* request, std::string* error);

// ---- encoding ------------------------------------------------------------------------------------

nlohmann::json EncodeOdometry(const WheelOdometry& m);
nlohmann::json EncodeGnss(const GnssFix& m);
std::string EncodeCurbsBinary(const CurbObservation& m);
std::string EncodeLidarBinary(const LidarScan& m);
std::string EncodeKeypoints(const CameraFrame& frame);

/// {"position": [x,y,z], "orientation": [qx,qy,qz,qw], "yaw_rad", "covariance": 36 numbers}
nlohmann::json EncodePose(const PoseWithCovariance& T_MB);
/// The pose report served by /v1/pose and the stream: stamp, state, pose, plugins, graph.
nlohmann::json EncodeFrameReport(const server::FrameReport& report);
/// Inverse of EncodePose's position + orientation (used by the feed client and tests).
bool DecodePose(const nlohmann::json& object, Pose* pose, std::string* error);

}  // namespace mozard::daemon
