#include "mozard/visual/features.h"

#include <cmath>
#include <cstdio>
#include <random>

#include "fast_brief.h"

#include <gtest/gtest.h>

namespace mozard::visual {
namespace {

// A textured test image: random grey rectangles on a gradient.
GrayImage TexturedImage() {
  GrayImage image;
  image.width = 640;
  image.height = 480;
  image.pixels.resize(640 * 480);
  for (int v = 0; v < 480; ++v)
    for (int u = 0; u < 640; ++u) image.pixels[v * 640 + u] = static_cast<std::uint8_t>((u + v) / 5);
  std::mt19937 rng(4);
  std::uniform_int_distribution<int> x(0, 600), y(0, 440), s(5, 40), g(0, 255);
  for (int i = 0; i < 300; ++i) {
    const int x0 = x(rng), y0 = y(rng), w = s(rng), h = s(rng), grey = g(rng);
    for (int v = y0; v < std::min(480, y0 + h); ++v)
      for (int u = x0; u < std::min(640, x0 + w); ++u) image.pixels[v * 640 + u] = static_cast<std::uint8_t>(grey);
  }
  return image;
}

TEST(FeatureExtractor, EveryDetectorGivesBinaryDescriptors) {
  const GrayImage image = TexturedImage();
  for (const std::string detector : {"fast_brief", "orb", "brisk"}) {
    FeatureOptions options;
    options.detector = detector;
    options.max_features = 300;
    const FeatureExtractor extractor(options);
    CameraFrame frame;
    frame.camera = "cam";
    std::string error;
    ASSERT_TRUE(extractor.Extract(image, &frame, &error)) << error;
    EXPECT_GT(frame.keypoints.size(), 50u) << detector;
    EXPECT_LE(frame.keypoints.size(), 300u) << detector;
    EXPECT_EQ(frame.descriptor_bytes, detector == "brisk" ? 64 : 32);
    EXPECT_EQ(frame.descriptors.size(), frame.keypoints.size() * frame.descriptor_bytes);
    for (const auto& kp : frame.keypoints) {
      EXPECT_GE(kp.x, 0);
      EXPECT_LT(kp.x, 640);
      EXPECT_GE(kp.y, 0);
      EXPECT_LT(kp.y, 480);
      if (detector == "fast_brief") {
        // Outside the border, angle in [0, 360), the patch's diameter at its level.
        EXPECT_GE(kp.x, 19 * 0.99);
        EXPECT_LE(kp.x, 640 - 19);
        EXPECT_GE(kp.angle, 0);
        EXPECT_LT(kp.angle, 360);
        EXPECT_GE(kp.octave, 0);
        EXPECT_LT(kp.octave, 5);
        EXPECT_NEAR(kp.size, 31 * std::pow(1.3, kp.octave), 1e-3);
      }
    }
  }
}

// FNV-1a of the 1024 bytes of the pattern as first drawn (2026-12-21).
constexpr std::uint64_t kFastBriefPatternHash = 0x90d92549634db429ULL;

// The test pattern is part of the map format: landmarks stored with fast_brief descriptors match
// only queries described with the same pattern. Its checksum may never change.
TEST(FastBrief, ThePatternIsFixedAndInsideThePatch) {
  const auto& p = internal::FastBriefPattern();
  ASSERT_EQ(p.size(), 256u * 4);
  std::uint64_t hash = 1469598103934665603ULL;  // FNV-1a
  for (std::int8_t v : p) {
    EXPECT_LE(std::abs(v), 13);
    hash = (hash ^ static_cast<std::uint8_t>(v)) * 1099511628211ULL;
  }
  for (std::size_t i = 0; i < p.size(); i += 4) {
    EXPECT_LE(p[i] * p[i] + p[i + 1] * p[i + 1], 169);
    EXPECT_FALSE(p[i] == p[i + 2] && p[i + 1] == p[i + 3]) << "test " << i / 4 << " compares a pixel with itself";
  }
  EXPECT_EQ(hash, kFastBriefPatternHash) << "the fast_brief pattern changed: stored maps no longer match";
}

// Rotation invariance: the image turned by 90 degrees (an exact pixel permutation) gives the
// same corners, turned, and their descriptors match the originals'.
TEST(FastBrief, DescriptorsSurviveARotationOfTheImage) {
  const GrayImage image = TexturedImage();
  GrayImage turned;
  turned.width = image.height;
  turned.height = image.width;
  turned.pixels.resize(image.pixels.size());
  // turned(u', v') = image(u, v) with u' = H - 1 - v, v' = u (90 degrees clockwise).
  for (int v = 0; v < image.height; ++v)
    for (int u = 0; u < image.width; ++u)
      turned.pixels[static_cast<std::size_t>(u) * turned.width + (image.height - 1 - v)] =
          image.pixels[static_cast<std::size_t>(v) * image.width + u];
  FeatureOptions options;
  options.detector = "fast_brief";
  options.max_features = 400;
  options.grid_cols = options.grid_rows = 0;
  options.pyramid_levels = 1;
  const FeatureExtractor extractor(options);
  CameraFrame a, b;
  a.camera = b.camera = "cam";
  std::string error;
  ASSERT_TRUE(extractor.Extract(image, &a, &error)) << error;
  ASSERT_TRUE(extractor.Extract(turned, &b, &error)) << error;
  int pairs = 0, matched = 0, unrelated = 0, unrelated_close = 0;
  for (std::size_t i = 0; i < a.keypoints.size(); ++i) {
    const double u = image.height - 1 - a.keypoints[i].y, v = a.keypoints[i].x;
    for (std::size_t j = 0; j < b.keypoints.size(); ++j) {
      const int d = HammingDistance(&a.descriptors[i * 32], &b.descriptors[j * 32], 32);
      if (std::hypot(b.keypoints[j].x - u, b.keypoints[j].y - v) < 0.5) {
        ++pairs;
        matched += d < 40;
      } else if (j % 37 == i % 37) {  // a sample of unrelated pairs
        ++unrelated;
        unrelated_close += d < 40;
      }
    }
  }
  ASSERT_GT(pairs, 100);
  EXPECT_GT(matched, 0.8 * pairs) << matched << " of " << pairs;
  // The image's rectangles repeat their corners, so a few unrelated corners look alike; far fewer.
  EXPECT_LT(unrelated_close, 0.05 * unrelated) << unrelated_close << " of " << unrelated;
  std::printf("rotated 90 deg: %d of %d corner pairs match (Hamming < 40), %d of %d unrelated pairs\n", matched, pairs,
              unrelated_close, unrelated);
}

TEST(FeatureExtractor, RejectsBadInputsWithAMessage) {
  FeatureOptions options;
  std::string error;
  options.detector = "sift";
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_EQ(error.rfind("detector:", 0), 0u);
  const FeatureExtractor extractor{FeatureOptions()};
  CameraFrame frame;
  frame.camera = "front";
  GrayImage broken;
  broken.width = 10;
  broken.height = 10;
  EXPECT_FALSE(extractor.Extract(broken, &frame, &error));
  EXPECT_NE(error.find("front"), std::string::npos);
  GrayImage image;
  EXPECT_FALSE(ReadGrayImage("/nonexistent/image.png", &image, &error));
  EXPECT_NE(error.find("/nonexistent/image.png"), std::string::npos);
}

// Strong texture on the left half, faint texture on the right: the detector alone keeps mostly
// the strong corners, the grid keeps the share of every cell that has corners.
TEST(FeatureExtractor, GridSpreadsTheKeypointsOverTheImage) {
  GrayImage image;
  image.width = 640;
  image.height = 480;
  image.pixels.assign(640 * 480, 128);
  std::mt19937 rng(5);
  std::uniform_int_distribution<int> x(0, 300), y(0, 440), s(5, 30), g(0, 255), faint(20, 35);
  for (int i = 0; i < 600; ++i) {
    const bool right = i % 4 != 0;  // 150 strong rectangles on the left, 450 faint ones on the right
    const int x0 = x(rng) + (right ? 320 : 0), y0 = y(rng), w = s(rng), h = s(rng);
    const int grey = right ? 128 + (i % 2 == 1 ? faint(rng) : -faint(rng)) : g(rng);
    for (int v = y0; v < std::min(480, y0 + h); ++v)
      for (int u = x0; u < std::min(640, x0 + w); ++u) image.pixels[v * 640 + u] = static_cast<std::uint8_t>(grey);
  }
  auto right_share = [&](int cols, int rows) {
    FeatureOptions options;
    options.max_features = 400;
    options.fast_threshold = 10;
    options.grid_cols = cols;
    options.grid_rows = rows;
    std::string error;
    EXPECT_TRUE(options.IsValid(&error)) << error;
    const FeatureExtractor extractor(options);
    CameraFrame frame;
    frame.camera = "cam";
    EXPECT_TRUE(extractor.Extract(image, &frame, &error)) << error;
    EXPECT_LE(frame.keypoints.size(), 400u);
    EXPECT_GT(frame.keypoints.size(), 300u);
    EXPECT_EQ(frame.descriptors.size(), frame.keypoints.size() * 32);
    int right = 0;
    for (const auto& kp : frame.keypoints) right += kp.x >= 320;
    return static_cast<double>(right) / frame.keypoints.size();
  };
  const double without = right_share(0, 0), with = right_share(4, 4);
  EXPECT_LT(without, 0.3);
  EXPECT_GT(with, 0.4);
  // Both grid sizes or none.
  FeatureOptions half;
  half.grid_cols = 4;
  half.grid_rows = 0;
  std::string error;
  EXPECT_FALSE(half.IsValid(&error));
  EXPECT_EQ(error.rfind("grid_cols", 0), 0u) << error;
}

TEST(HammingDistance, CountsDifferingBits) {
  std::uint8_t a[32] = {0}, b[32] = {0};
  EXPECT_EQ(HammingDistance(a, b, 32), 0);
  b[0] = 0xFF;
  b[31] = 0x01;
  b[17] = 0x10;
  EXPECT_EQ(HammingDistance(a, b, 32), 10);
  EXPECT_EQ(HammingDistance(a, b, 3), 8);
  EXPECT_EQ(PopCount64(~0ULL), 64);
}

}  // namespace
}  // namespace mozard::visual
