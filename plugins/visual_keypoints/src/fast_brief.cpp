#include "fast_brief.h"

#include <algorithm>
#include <array>
#include <cmath>

#include <opencv2/imgproc.hpp>

namespace mozard::visual::internal {
namespace {

constexpr int kPairs = 256;
constexpr int kPatternRadius = 13;   // test points inside this disc: rotated, they stay inside
constexpr int kMomentRadius = 15;    // the intensity centroid's disc
constexpr int kAngleBins = 32;       // the pattern is rotated in steps of 360/32 degrees
constexpr int kMinBorder = kMomentRadius + 1;
// The level is smoothed before the tests (single-pixel tests are sensitive to noise). 5 x 5 with
// sigma 1.5 px: on the KITTI frames as many inliers as ORB's 7 x 7 with sigma 2 and 1 ms less per
// image (docs/visual.md).
constexpr int kBlurSize = 5;
constexpr double kBlurSigma = 1.5;

struct SplitMix64 {
  std::uint64_t state;
  std::uint64_t Next() {
    std::uint64_t z = (state += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
  }
  double Uniform() { return (static_cast<double>(Next() >> 11) + 0.5) * (1.0 / 9007199254740992.0); }
};

std::vector<std::int8_t> MakePattern() {
  // BRIEF's "G II" sampling: both points of a test i.i.d. isotropic Gaussian around the centre,
  // sigma = S / 5 for a patch of side S = 31; points outside the radius-13 disc drawn again.
  SplitMix64 rng{0x4D4F5A415244ULL};  // "MOZARD"
  const double sigma = 31.0 / 5.0;
  std::vector<std::int8_t> p;
  p.reserve(kPairs * 4);
  auto point = [&](int* x, int* y) {
    for (;;) {
      const double r = std::sqrt(-2.0 * std::log(rng.Uniform())), t = 2.0 * M_PI * rng.Uniform();
      *x = static_cast<int>(std::lround(sigma * r * std::cos(t)));
      *y = static_cast<int>(std::lround(sigma * r * std::sin(t)));
      if (*x * *x + *y * *y <= kPatternRadius * kPatternRadius) return;
    }
  };
  while (static_cast<int>(p.size()) < kPairs * 4) {
    int x1, y1, x2, y2;
    point(&x1, &y1);
    point(&x2, &y2);
    if (x1 == x2 && y1 == y2) continue;
    p.insert(p.end(), {static_cast<std::int8_t>(x1), static_cast<std::int8_t>(y1), static_cast<std::int8_t>(x2),
                       static_cast<std::int8_t>(y2)});
  }
  return p;
}

// The pattern rotated to each angle bin, as (dx, dy) pairs.
struct RotatedPatterns {
  std::array<std::vector<std::int8_t>, kAngleBins> bins;
  RotatedPatterns() {
    const auto& p = FastBriefPattern();
    for (int b = 0; b < kAngleBins; ++b) {
      const double a = 2.0 * M_PI * b / kAngleBins, c = std::cos(a), s = std::sin(a);
      auto& r = bins[b];
      r.resize(p.size());
      for (std::size_t i = 0; i < p.size(); i += 2) {
        r[i] = static_cast<std::int8_t>(std::lround(c * p[i] - s * p[i + 1]));
        r[i + 1] = static_cast<std::int8_t>(std::lround(s * p[i] + c * p[i + 1]));
      }
    }
  }
};

// Half-widths of the moment disc per row offset.
std::array<int, kMomentRadius + 1> DiscRows() {
  std::array<int, kMomentRadius + 1> u{};
  for (int v = 0; v <= kMomentRadius; ++v)
    u[v] = static_cast<int>(std::floor(std::sqrt(kMomentRadius * kMomentRadius - v * v + 0.5)));
  return u;
}

// Orientation [rad] of the intensity centroid of the disc around (x, y).
float CentroidAngle(const cv::Mat& img, int x, int y, const std::array<int, kMomentRadius + 1>& rows) {
  const std::size_t step = img.step;
  const std::uint8_t* c = img.ptr<std::uint8_t>(y) + x;
  int m10 = 0, m01 = 0;
  for (int u = -kMomentRadius; u <= kMomentRadius; ++u) m10 += u * c[u];
  for (int v = 1; v <= kMomentRadius; ++v) {
    const std::uint8_t* up = c - v * step;
    const std::uint8_t* down = c + v * step;
    int sum = 0;
    for (int u = -rows[v]; u <= rows[v]; ++u) {
      m10 += u * (up[u] + down[u]);
      sum += down[u] - up[u];
    }
    m01 += v * sum;
  }
  return std::atan2(static_cast<float>(m01), static_cast<float>(m10));
}

// The strongest `n` of `kps` (by FAST score), spread over a cols x rows grid when both > 0.
void Select(std::vector<cv::KeyPoint>* kps, int n, int width, int height, int cols, int rows) {
  if (static_cast<int>(kps->size()) <= n) return;
  if (cols <= 0 || rows <= 0) {
    std::nth_element(kps->begin(), kps->begin() + n, kps->end(),
                     [](const cv::KeyPoint& a, const cv::KeyPoint& b) { return a.response > b.response; });
    kps->resize(n);
    return;
  }
  std::vector<cv::KeyPoint> kept;
  kept.reserve(n);
  for (int i : SpreadOverGrid(*kps, width, height, cols, rows, n)) kept.push_back((*kps)[i]);
  kps->swap(kept);
}

}  // namespace

std::vector<int> SpreadOverGrid(const std::vector<cv::KeyPoint>& keypoints, int width, int height, int cols,
                                int rows, int n) {
  std::vector<int> order(keypoints.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
  std::stable_sort(order.begin(), order.end(),
                   [&](int a, int b) { return keypoints[a].response > keypoints[b].response; });
  if (static_cast<int>(keypoints.size()) <= n) return order;
  const int quota = std::max(1, n / (cols * rows));
  std::vector<int> used(static_cast<std::size_t>(cols) * rows, 0);
  std::vector<int> kept, rest;
  kept.reserve(n);
  for (int i : order) {
    const int c = std::clamp(static_cast<int>(keypoints[i].pt.x * cols / width), 0, cols - 1);
    const int r = std::clamp(static_cast<int>(keypoints[i].pt.y * rows / height), 0, rows - 1);
    int& u = used[static_cast<std::size_t>(r) * cols + c];
    if (u < quota && static_cast<int>(kept.size()) < n) {
      kept.push_back(i);
      ++u;
    } else {
      rest.push_back(i);
    }
  }
  for (std::size_t k = 0; k < rest.size() && static_cast<int>(kept.size()) < n; ++k) kept.push_back(rest[k]);
  return kept;
}

const std::vector<std::int8_t>& FastBriefPattern() {
  static const std::vector<std::int8_t> pattern = MakePattern();
  return pattern;
}

FastBrief::FastBrief(const FastBriefOptions& options) : o_(options) {}

void FastBrief::Extract(const cv::Mat& gray, std::vector<cv::KeyPoint>* keypoints, cv::Mat* descriptors) const {
  static const RotatedPatterns rotated;
  static const auto disc_rows = DiscRows();
  const int border = std::max(o_.edge_threshold, kMinBorder);
  // Features per level in proportion to the level's area (as ORB shares them).
  std::vector<double> share(o_.levels);
  for (int l = 0; l < o_.levels; ++l) share[l] = std::pow(o_.scale, -2.0 * l);
  keypoints->clear();
  levels_.resize(o_.levels);
  blurred_.resize(o_.levels);
  std::vector<int> level_begin(o_.levels + 1, 0);
  for (int l = 0; l < o_.levels; ++l) {
    const cv::Size size(static_cast<int>(std::lround(gray.cols * std::pow(o_.scale, -l))),
                        static_cast<int>(std::lround(gray.rows * std::pow(o_.scale, -l))));
    if (size.width <= 2 * border || size.height <= 2 * border) {
      for (int rest = l; rest < o_.levels; ++rest) level_begin[rest + 1] = static_cast<int>(keypoints->size());
      break;
    }
    if (l == 0) {
      levels_[0] = gray;
    } else {
      cv::resize(levels_[l - 1], levels_[l], size, 0, 0, cv::INTER_LINEAR);
    }
    const cv::Mat& level = levels_[l];
    // This level's share of what is still to be found: a level with fewer corners than its
    // share leaves the rest to the levels after it.
    double remaining_share = 0;
    for (int r = l; r < o_.levels; ++r) remaining_share += share[r];
    const int still = o_.max_features - static_cast<int>(keypoints->size());
    const int n = l + 1 == o_.levels ? still : static_cast<int>(std::lround(still * share[l] / remaining_share));
    std::vector<cv::KeyPoint>& kps = candidates_;
    cv::FAST(level, kps, o_.fast_threshold, true);
    kps.erase(std::remove_if(kps.begin(), kps.end(),
                             [&](const cv::KeyPoint& k) {
                               return k.pt.x < border || k.pt.y < border || k.pt.x >= level.cols - border ||
                                      k.pt.y >= level.rows - border;
                             }),
              kps.end());
    Select(&kps, n, level.cols, level.rows, o_.grid_cols, o_.grid_rows);
    const float to_level0 = static_cast<float>(std::pow(o_.scale, l));
    for (auto& k : kps) {
      k.angle = CentroidAngle(level, static_cast<int>(k.pt.x), static_cast<int>(k.pt.y), disc_rows);
      k.octave = l;
      k.size = 31.0f * to_level0;
      k.pt *= to_level0;
      keypoints->push_back(k);
    }
    level_begin[l + 1] = static_cast<int>(keypoints->size());
    if (!kps.empty()) cv::GaussianBlur(level, blurred_[l], cv::Size(kBlurSize, kBlurSize), kBlurSigma, kBlurSigma, cv::BORDER_REFLECT_101);
  }
  descriptors->create(static_cast<int>(keypoints->size()), kDescriptorBytes, CV_8UC1);
  std::vector<int> offsets(static_cast<std::size_t>(kAngleBins) * kPairs * 2);
  for (int l = 0; l < o_.levels; ++l) {
    if (level_begin[l] == level_begin[l + 1]) continue;
    const cv::Mat& b = blurred_[l];
    // The rotated tests as offsets into this level's rows.
    const int step = static_cast<int>(b.step);
    for (int bin = 0; bin < kAngleBins; ++bin) {
      const std::int8_t* p = rotated.bins[bin].data();
      int* out = offsets.data() + static_cast<std::size_t>(bin) * kPairs * 2;
      for (int t = 0; t < kPairs * 2; ++t) out[t] = p[2 * t + 1] * step + p[2 * t];
    }
    const float to_level = static_cast<float>(std::pow(o_.scale, -l));
    for (int i = level_begin[l]; i < level_begin[l + 1]; ++i) {
      cv::KeyPoint& k = (*keypoints)[i];
      const int x = static_cast<int>(std::lround(k.pt.x * to_level)), y = static_cast<int>(std::lround(k.pt.y * to_level));
      float a = k.angle;  // radians until here
      int bin = static_cast<int>(std::lround(a * (kAngleBins / (2.0 * M_PI))));
      bin = ((bin % kAngleBins) + kAngleBins) % kAngleBins;
      const int* q = offsets.data() + static_cast<std::size_t>(bin) * kPairs * 2;
      const std::uint8_t* c = b.ptr<std::uint8_t>(y) + x;
      std::uint8_t* d = descriptors->ptr<std::uint8_t>(i);
      for (int byte = 0; byte < kDescriptorBytes; ++byte, q += 16) {
        std::uint8_t bits = 0;
        for (int bit = 0; bit < 8; ++bit) bits |= static_cast<std::uint8_t>((c[q[2 * bit]] < c[q[2 * bit + 1]]) << bit);
        d[byte] = bits;
      }
      a *= static_cast<float>(180.0 / M_PI);
      k.angle = a < 0 ? a + 360.0f : a;
    }
  }
  levels_[0] = cv::Mat();  // the caller's image: not kept
}

}  // namespace mozard::visual::internal
