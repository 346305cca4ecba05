#pragma once
// Helpers shared by the mapdb tests: temporary map files and small synthetic sessions.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "mozard/mapdb/map_store.h"

namespace mozard::mapdb::test {

/// A fresh directory under the system temp dir, removed at the end of the test.
class TempDir {
 public:
  TempDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    std::string name = info ? info->name() : "x";
    std::replace(name.begin(), name.end(), '/', '_');  // parametrized tests: "Name/param"
    path_ = std::filesystem::temp_directory_path() /
            ("mozard_mapdb_" + name + "_" + std::to_string(::getpid()));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() { std::filesystem::remove_all(path_); }
  std::string File(const std::string& name) const { return (path_ / name).string(); }

 private:
  std::filesystem::path path_;
};

/// Vertices along a straight road from (x0, y0) with heading yaw, every `step` metres.
inline std::vector<MapVertex> Road(double x0, double y0, double yaw, int n, double step = 1.0) {
  std::vector<MapVertex> v(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    v[static_cast<std::size_t>(i)].stamp = Stamp(1000000000ll + i * 100000000ll);
    v[static_cast<std::size_t>(i)].T_MB =
        Pose::FromXYZYaw(x0 + i * step * std::cos(yaw), y0 + i * step * std::sin(yaw), 0.0, yaw);
  }
  return v;
}

inline CurbSpline Spline(double x, double y, double length = 4.0) {
  CurbSpline s;
  s.degree = 3;
  for (int i = 0; i < 5; ++i) s.control_points.emplace_back(x + length * i / 4.0, y + 0.1 * i, 0.1);
  s.knots = {0, 0, 0, 0, 0.5, 1, 1, 1, 1};
  return s;
}

inline VisualLandmark Landmark(double x, double y, std::uint8_t fill = 7) {
  VisualLandmark l;
  l.position = {x, y, 2.0};
  l.descriptor_bytes = 32;
  l.descriptors.assign(32, fill);
  l.observation_count = 3;
  return l;
}

template <typename T>
std::vector<std::int64_t> Ids(const std::vector<T>& v) {
  std::vector<std::int64_t> ids;
  for (const auto& e : v) ids.push_back(e.id.value);
  std::sort(ids.begin(), ids.end());
  return ids;
}

}  // namespace mozard::mapdb::test

namespace mozard::mapdb::test {
inline SessionRecord Rec(const std::string& name, const std::string& date = "",
                         std::vector<std::string> conditions = {}) {
  SessionRecord r;
  r.name = name;
  r.date = date;
  r.conditions = std::move(conditions);
  return r;
}
}  // namespace mozard::mapdb::test
