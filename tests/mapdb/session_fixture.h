#pragma once
#include <optional>
// A small session directory on disk (session.yaml, ground_truth.tum, curbs/*.pcd) for the
// integration tests: a straight drive along +x with curbs 3.5 m left and right.
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "mozard/core/session.h"

namespace mozard::mapdb::test {

inline std::vector<session::StampedPose> StraightDrive(int n, double step_m, double y = 0.0) {
  std::vector<session::StampedPose> poses;
  for (int i = 0; i < n; ++i) {
    poses.push_back({Stamp(1000000000ll + i * 100000000ll), Pose::FromXYZYaw(i * step_m, y, 0, 0)});
  }
  return poses;
}

/// Writes the session; curb observations at every second pose (4 m of curb per side, 5 cm apart);
/// with `lidar`, a LiDAR scan at every fifth pose too, of a 2 m high wall 6 m to the left.
inline void WriteSession(const std::string& dir, const std::string& name, int n,
                         bool ground_truth = true,
                         std::optional<GeoReference> geo_reference = std::nullopt,
                         bool lidar = false) {
  session::SessionInfo info;
  info.name = name;
  info.rig.has_lidar = lidar;
  info.geo_reference = geo_reference;
  info.date = "2019-08-21";
  info.conditions = {"sunny", "dry"};
  session::SessionWriter w;
  std::string error;
  ASSERT_TRUE(w.Create(dir, info, &error)) << error;
  const auto poses = StraightDrive(n, 1.0);
  if (ground_truth) {
    ASSERT_TRUE(w.WriteGroundTruth(poses, &error)) << error;
  }
  for (int i = 0; i < n; i += 2) {
    CurbObservation obs;
    obs.stamp = poses[static_cast<std::size_t>(i)].stamp;
    for (int k = 0; k < 80; ++k) {
      const float x = -2.0f + 0.05f * static_cast<float>(k);
      obs.points_B.emplace_back(x, 3.5f, -1.6f);
      obs.points_B.emplace_back(x, -3.5f, -1.6f);
    }
    ASSERT_TRUE(w.WriteCurbs(obs, &error)) << error;
  }
  for (int i = 0; lidar && i < n; i += 5) {
    LidarScan scan;
    scan.stamp = poses[static_cast<std::size_t>(i)].stamp;
    for (int k = 0; k <= 100; ++k) {
      for (int h = 0; h <= 10; ++h) {
        scan.points_L.push_back({-5.0f + 0.1f * static_cast<float>(k), 6.0f,
                                 0.2f * static_cast<float>(h), 1.0f});
      }
    }
    ASSERT_TRUE(w.WriteLidar(scan, &error)) << error;
  }
}

}  // namespace mozard::mapdb::test
