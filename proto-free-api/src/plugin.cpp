#include "mozard/plugin.h"

#include <cstdio>

namespace mozard::plugin {

const char* ToString(MeasurementType type) {
  switch (type) {
    case MeasurementType::kWheelOdometry: return "wheel_odometry";
    case MeasurementType::kGnss: return "gnss";
    case MeasurementType::kCurbs: return "curbs";
    case MeasurementType::kLidarScan: return "lidar_scan";
    case MeasurementType::kCameraFrames: return "camera_frames";
  }
  return "unknown";
}

std::string FrameResult::BriefReport() const {
  std::string text = accepted ? "accepted" : "rejected";
  if (!reason.empty()) text += " (" + reason + ")";
  for (const auto& [key, value] : stats) {
    char buf[64];
    std::snprintf(buf, sizeof(buf), " %s=%.4g", key.c_str(), value);
    text += buf;
  }
  char buf[32];
  std::snprintf(buf, sizeof(buf), " %.2f ms", milliseconds);
  return text + buf;
}

}  // namespace mozard::plugin
