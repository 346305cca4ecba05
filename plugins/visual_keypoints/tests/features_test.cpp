#include "mozard/visual/features.h"

#include <random>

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

TEST(FeatureExtractor, OrbAndBriskGiveBinaryDescriptors) {
  const GrayImage image = TexturedImage();
  for (const std::string detector : {"orb", "brisk"}) {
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
    EXPECT_EQ(frame.descriptor_bytes, detector == "orb" ? 32 : 64);
    EXPECT_EQ(frame.descriptors.size(), frame.keypoints.size() * frame.descriptor_bytes);
    for (const auto& kp : frame.keypoints) {
      EXPECT_GE(kp.x, 0);
      EXPECT_LT(kp.x, 640);
    }
  }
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
