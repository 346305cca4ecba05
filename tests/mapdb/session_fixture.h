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

/// Writes the session; curb observations at every second pose (4 m of curb per side, 5 cm apart).
inline void WriteSession(const std::string& dir, const std::string& name, int n,
                         bool ground_truth = true,
                         std::optional<GeoReference> geo_reference = std::nullopt) {
  session::SessionInfo info;
  info.name = name;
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
}

}  // namespace mozard::mapdb::test
