#pragma once
// The KITTI visual experiment's common steps (tests/kitti_visual and bench/visual_tracking): the
// shared drive imported twice (even frames = mapping session, odd frames = query session), the
// landmark map of the even frames built with their OXTS poses, and the odometry prediction the
// query frames get (OXTS velocities with a speed error and a yaw-rate bias).
#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

#include "in_memory_map.h"
#include "mozard/core/session.h"
#include "mozard/visual/kitti_raw.h"
#include "mozard/visual/visual_keypoints_plugin.h"

namespace mozard::visual::testing {

inline std::string KittiDrive() {
  return std::string(MOZARD_SHARED_DIR) + "/data/kitti-raw-2011-09-26-part1";
}
inline bool KittiDrivePresent() { return std::filesystem::exists(KittiDrive() + "/image_00/data"); }

/// Imports the drive into `dir`/map (even frames) and `dir`/query (odd frames) and opens both.
inline bool ImportEvenOdd(const std::filesystem::path& dir, session::SessionReader* map_session,
                          session::SessionReader* query_session, std::string* error) {
  KittiImportSummary summary;
  return ImportKittiRaw({KittiDrive(), (dir / "map").string(), "kitti-even", 2, 0}, &summary, error) &&
         ImportKittiRaw({KittiDrive(), (dir / "query").string(), "kitti-odd", 2, 1}, &summary, error) &&
         map_session->Open((dir / "map").string(), error) &&
         query_session->Open((dir / "query").string(), error);
}

/// The landmark map of `session` from its OXTS poses, built by `plugin` into `map`.
inline bool BuildLandmarkMap(VisualKeypointsPlugin& plugin, const session::SessionReader& session,
                             InMemoryMap* map, std::string* error) {
  plugin::MapBuildInput input;
  input.session = &session;
  input.session_id = SessionId(1);
  for (size_t i = 0; i < session.ground_truth().size(); ++i) {
    const auto& p = session.ground_truth()[i];
    input.vertices.push_back({VertexId(static_cast<std::int64_t>(i)), SessionId(1), p.stamp, p.pose});
  }
  return plugin.BuildMapLayers(input, map, error);
}

/// Body motion from t0 to t1 by integrating the odometry (piecewise constant twist), the speed
/// scaled by `speed_scale` and `yaw_rate_bias` [rad/s] added: the prediction of a real odometry.
inline Pose IntegrateOdometry(const std::vector<WheelOdometry>& odo, Stamp t0, Stamp t1,
                              double speed_scale, double yaw_rate_bias) {
  Pose delta;
  const double step = 0.01;
  for (double t = t0.ToSeconds(); t < t1.ToSeconds() - 1e-9; t += step) {
    const double dt = std::min(step, t1.ToSeconds() - t);
    const Stamp s = Stamp::FromSeconds(t);
    auto it = std::lower_bound(odo.begin(), odo.end(), s,
                               [](const WheelOdometry& w, Stamp x) { return w.stamp < x; });
    if (it == odo.end()) --it;
    if (it != odo.begin() && (s - (it - 1)->stamp).ns < (it->stamp - s).ns) --it;
    Vector6d xi;
    Eigen::Vector3d w = it->angular_velocity_B;
    w.z() += yaw_rate_bias;
    xi << speed_scale * it->linear_velocity_B * dt, w * dt;
    delta = delta.Boxplus(xi);
  }
  return delta;
}

}  // namespace mozard::visual::testing
