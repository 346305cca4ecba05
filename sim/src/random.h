#pragma once
// Portable deterministic random numbers for the simulator: std::mt19937_64 is specified exactly by
// the standard, the distributions are not, so they are written out here.

#include <cmath>
#include <cstdint>
#include <random>

namespace mozard::sim::internal {

/// SplitMix64 finalizer: a good 64-bit hash.
inline std::uint64_t Mix(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}
inline std::uint64_t Hash(std::uint64_t a, std::uint64_t b) { return Mix(Mix(a) ^ (b * 0x632be59bd9b4e019ULL)); }
inline std::uint64_t Hash(std::uint64_t a, std::uint64_t b, std::uint64_t c) { return Hash(Hash(a, b), c); }
/// A uniform number in [0, 1) from a hash.
inline double HashUniform(std::uint64_t h) { return static_cast<double>(Mix(h) >> 11) * 0x1.0p-53; }

/// Stream ids so that every stream has its own generator.
enum Stream : std::uint64_t {
  kWorldStream = 1, kLandmarkStream, kSessionStream, kParkingStream, kCameraStream, kLidarStream,
  kOdometryStream, kGnssStream, kRtkStream, kDescriptorStream, kVisibilityStream,
  // Added later: their own streams, so the outputs of the streams above stay as they were.
  kFurnitureStream, kScanStream,
  kSiteStream  // hoardings, site cabins and demolitions (issue 15)
};

class Random {
 public:
  explicit Random(std::uint64_t seed) : engine_(Mix(seed)) {}
  Random(std::uint64_t seed, std::uint64_t stream, std::uint64_t sub = 0)
      : engine_(Hash(seed, stream, sub)) {}

  std::uint64_t Bits() { return engine_(); }
  /// [0, 1)
  double Uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  /// [0, n)
  int Index(int n) { return static_cast<int>(Uniform() * n); }
  bool Chance(double p) { return Uniform() < p; }
  double Normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u = 0;
    do u = Uniform(); while (u <= 0.0);
    const double v = Uniform();
    const double r = std::sqrt(-2.0 * std::log(u));
    spare_ = r * std::sin(2.0 * M_PI * v);
    has_spare_ = true;
    return r * std::cos(2.0 * M_PI * v);
  }
  double Normal(double sigma) { return sigma * Normal(); }
  /// Poisson by inversion (small means) or a rounded normal (large means).
  int Poisson(double mean) {
    if (mean <= 0) return 0;
    if (mean > 60) return std::max(0, static_cast<int>(std::lround(mean + std::sqrt(mean) * Normal())));
    const double l = std::exp(-mean);
    int k = 0;
    double p = Uniform();
    while (p > l) {
      ++k;
      p *= Uniform();
    }
    return k;
  }

 private:
  std::mt19937_64 engine_;
  bool has_spare_ = false;
  double spare_ = 0;
};

}  // namespace mozard::sim::internal
