#pragma once
/// \file Test support shared by the plugins' tests (every mozard_add_test binary has tests/support
/// on its include path): an axis-aligned wall that hides map points behind it, the reference the
/// visibility tests check the plugins' candidate lists against.

#include <algorithm>
#include <cmath>
#include <utility>

#include <Eigen/Core>

namespace mozard::testing {

struct Wall {
  Eigen::Vector3d min, max;
  /// Points within this of the wall's far side are not hidden (they lie on it) [m].
  double clearance_m = 0.6;

  /// True when the segment from `from` to `to`, short of its last `clearance_m`, crosses the box.
  bool Hides(const Eigen::Vector3d& from, const Eigen::Vector3d& to) const {
    const Eigen::Vector3d d = to - from;
    double t0 = 0, t1 = 1 - clearance_m / d.norm();
    for (int k = 0; k < 3; ++k) {
      if (std::abs(d[k]) < 1e-12) {
        if (from[k] < min[k] || from[k] > max[k]) return false;
        continue;
      }
      double a = (min[k] - from[k]) / d[k], b = (max[k] - from[k]) / d[k];
      if (a > b) std::swap(a, b);
      t0 = std::max(t0, a), t1 = std::min(t1, b);
    }
    return t0 <= t1;
  }
};

}  // namespace mozard::testing
