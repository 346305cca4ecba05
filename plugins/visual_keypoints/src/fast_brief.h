#pragma once
// FAST corners on an image pyramid, oriented by their intensity centroid, described by 256
// steered binary intensity tests on a smoothed patch (BRIEF's Gaussian test pattern, drawn once
// from a fixed seed): the `fast_brief` detector of FeatureExtractor. Private to the plugin
// (OpenCV types in its interface).
#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>

#include <cstdint>
#include <vector>

namespace mozard::visual::internal {

struct FastBriefOptions {
  int max_features = 1000;
  int levels = 5;
  double scale = 1.3;
  int fast_threshold = 20;
  int edge_threshold = 19;  ///< no keypoint closer to a level's border [px] (at least the patch's 16)
  int grid_cols = 0, grid_rows = 0;  ///< both > 0: each level's keypoints spread over this grid
};

class FastBrief {
 public:
  static constexpr int kDescriptorBytes = 32;
  explicit FastBrief(const FastBriefOptions& options);
  /// Not thread safe (the level images are kept between calls: one extractor per thread).
  /// Keypoints in level-0 pixels (size = the patch's diameter at its level, angle in degrees,
  /// octave = level) and their descriptors (one row of 32 bytes each).
  void Extract(const cv::Mat& gray, std::vector<cv::KeyPoint>* keypoints, cv::Mat* descriptors) const;

 private:
  FastBriefOptions o_;
  // Reused between calls: fresh ~0.7 MB buffers per level would cost page faults every image.
  mutable std::vector<cv::Mat> levels_, blurred_;
  mutable std::vector<cv::KeyPoint> candidates_;
};

/// Indices of at most `n` of `keypoints`, strongest response first, spread over a cols x rows grid
/// of a width x height image: each cell keeps its strongest max(1, n / cells), then the strongest
/// leftovers fill up to n (all of them, sorted, when there are at most n).
std::vector<int> SpreadOverGrid(const std::vector<cv::KeyPoint>& keypoints, int width, int height, int cols,
                                int rows, int n);

/// The 256 test pairs (x1, y1, x2, y2 in pixels, inside the radius-13 disc), the same in every
/// process: a splitmix64 stream from a fixed seed through Box-Muller (no std distribution, whose
/// output the standard does not fix).
const std::vector<std::int8_t>& FastBriefPattern();

}  // namespace mozard::visual::internal
