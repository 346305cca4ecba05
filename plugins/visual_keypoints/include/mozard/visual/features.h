#pragma once
/// \file Keypoints with binary descriptors on grey images: OpenCV's ORB (default), the plugin's own
/// `fast_brief` (FAST on a pyramid, steered BRIEF) or BRISK; and the Hamming distance the matchers use.

#include <algorithm>
#include <cstdint>
#include <memory>
#include <string>

#include "mozard/measurements.h"

namespace mozard::config {
class Section;
}

namespace mozard::visual {

struct FeatureOptions {
  /// "orb" (OpenCV's ORB), "fast_brief" (FAST corners on a pyramid, intensity-centroid
  /// orientation, 256 steered BRIEF tests; ~35 % less CPU on KITTI images: docs/visual.md) or
  /// "brisk". A map's landmarks carry the descriptors of the detector that built it: localize
  /// with the same one.
  std::string detector = "orb";
  int max_features = 1000;       ///< per image (BRISK: strongest kept)
  int pyramid_levels = 5;        ///< pyramid levels (BRISK: octaves = levels / 2)
  double scale_factor = 1.3;     ///< pyramid scale (5 levels x 1.3: a 2.9x scale range)
  int fast_threshold = 20;       ///< FAST threshold / BRISK AGAST threshold
  int edge_threshold = 19;       ///< border without features [px]
  /// Spread over the image: with both > 0, each of the grid_cols x grid_rows cells of the image
  /// (fast_brief: of each pyramid level) keeps its strongest share of max_features, the rest
  /// filled with the strongest leftovers (ORB: from 4 x max_features candidates); 0 x 0: the
  /// strongest corners wherever they are.
  int grid_cols = 0;
  int grid_rows = 0;

  bool IsValid(std::string* error) const;
};
void ReadOptions(config::Section& section, FeatureOptions* options);

/// Detects keypoints and computes binary descriptors.
class FeatureExtractor {
 public:
  explicit FeatureExtractor(const FeatureOptions& options);
  ~FeatureExtractor();
  FeatureExtractor(const FeatureExtractor&) = delete;
  FeatureExtractor& operator=(const FeatureExtractor&) = delete;

  /// Fills keypoints, descriptor_bytes and descriptors of `frame` from `image`.
  bool Extract(const GrayImage& image, CameraFrame* frame, std::string* error) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Reads a PNG (or any format OpenCV decodes) as an 8-bit grey image.
bool ReadGrayImage(const std::string& path, GrayImage* image, std::string* error);
bool WriteGrayImage(const std::string& path, const GrayImage& image, std::string* error);

/// Bits set in a 64-bit word (SWAR: the build has no -mpopcnt, where __builtin_popcountll
/// becomes a slow library call).
inline int PopCount64(std::uint64_t x) {
  x = x - ((x >> 1) & 0x5555555555555555ULL);
  x = (x & 0x3333333333333333ULL) + ((x >> 2) & 0x3333333333333333ULL);
  x = (x + (x >> 4)) & 0x0F0F0F0F0F0F0F0FULL;
  return static_cast<int>((x * 0x0101010101010101ULL) >> 56);
}

/// Hamming distance of two binary descriptors of `bytes` bytes.
inline int HammingDistance(const std::uint8_t* a, const std::uint8_t* b, int bytes) {
  int d = 0;
  int i = 0;
  for (; i + 8 <= bytes; i += 8) {
    std::uint64_t x, y;
    __builtin_memcpy(&x, a + i, 8);
    __builtin_memcpy(&y, b + i, 8);
    d += PopCount64(x ^ y);
  }
  for (; i < bytes; ++i) d += __builtin_popcount(static_cast<unsigned>(a[i] ^ b[i]));
  return d;
}

/// Smallest Hamming distance of descriptor `d` to the `count` descriptors of `set` (a landmark's,
/// `bytes` each, row-major); 1 << 20 when there are none.
inline int MinHammingDistance(const std::uint8_t* d, const std::uint8_t* set, int count, int bytes) {
  int best = 1 << 20;
  for (int j = 0; j < count; ++j) best = std::min(best, HammingDistance(d, set + j * bytes, bytes));
  return best;
}

}  // namespace mozard::visual
