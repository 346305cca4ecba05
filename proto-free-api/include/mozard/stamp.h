#pragma once
/// \file Time stamps: integer nanoseconds since an arbitrary epoch (the sensor clock).

#include <cmath>
#include <cstdint>
#include <string>

namespace mozard {

/// A point in time in integer nanoseconds. Integers keep stamps exact when they are used as keys
/// (file names, database rows) and when they are compared across streams.
struct Stamp {
  std::int64_t ns = 0;

  constexpr Stamp() = default;
  constexpr explicit Stamp(std::int64_t nanoseconds) : ns(nanoseconds) {}

  /// Rounds to the nearest nanosecond.
  static Stamp FromSeconds(double seconds) {
    return Stamp(static_cast<std::int64_t>(std::llround(seconds * 1e9)));
  }
  double ToSeconds() const { return static_cast<double>(ns) * 1e-9; }

  friend constexpr bool operator==(Stamp a, Stamp b) { return a.ns == b.ns; }
  friend constexpr bool operator!=(Stamp a, Stamp b) { return a.ns != b.ns; }
  friend constexpr bool operator<(Stamp a, Stamp b) { return a.ns < b.ns; }
  friend constexpr bool operator<=(Stamp a, Stamp b) { return a.ns <= b.ns; }
  friend constexpr bool operator>(Stamp a, Stamp b) { return a.ns > b.ns; }
  friend constexpr bool operator>=(Stamp a, Stamp b) { return a.ns >= b.ns; }
};

/// A signed time difference in nanoseconds.
struct Duration {
  std::int64_t ns = 0;
  constexpr Duration() = default;
  constexpr explicit Duration(std::int64_t nanoseconds) : ns(nanoseconds) {}
  static constexpr Duration Milliseconds(std::int64_t ms) { return Duration(ms * 1000000); }
  static Duration FromSeconds(double s) { return Duration(static_cast<std::int64_t>(std::llround(s * 1e9))); }
  double ToSeconds() const { return static_cast<double>(ns) * 1e-9; }
  friend constexpr bool operator<(Duration a, Duration b) { return a.ns < b.ns; }
  friend constexpr bool operator>(Duration a, Duration b) { return a.ns > b.ns; }
  friend constexpr bool operator<=(Duration a, Duration b) { return a.ns <= b.ns; }
  friend constexpr bool operator==(Duration a, Duration b) { return a.ns == b.ns; }
};

constexpr Duration operator-(Stamp a, Stamp b) { return Duration(a.ns - b.ns); }
constexpr Stamp operator+(Stamp a, Duration d) { return Stamp(a.ns + d.ns); }
constexpr Stamp operator-(Stamp a, Duration d) { return Stamp(a.ns - d.ns); }

/// The canonical text form of a stamp: the decimal nanosecond count (used in file names).
inline std::string ToString(Stamp s) { return std::to_string(s.ns); }

}  // namespace mozard
