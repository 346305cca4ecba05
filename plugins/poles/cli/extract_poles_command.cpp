// `mozard extract-poles`: the pole extractor on LiDAR scans, with a top-down PNG to look at.
//
//   mozard extract-poles --scan 000000.bin [--scan ...] [--config config/poles.yaml] [--png top.png]
//                        [--lidar-height 1.73]
//
// --scan: KITTI .bin or the raw extract's ASCII .txt, in the LiDAR frame; the body frame is taken
// as the LiDAR's, lowered by --lidar-height (so the ground is near z = 0; heights above ground
// are measured from the scan's own ground either way). One line per scan with the poles found;
// --png draws the first scan (points grey by height, poles as red circles of their radius x 5,
// the candidates dropped as small orange squares; --truth: known poles, x,y per line in the LiDAR
// frame, as green crosses; --png-half-width: the half side of the square drawn, default 50 m).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "mozard/core/command.h"
#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "mozard/poles/pole_extractor.h"

namespace mozard::poles {
namespace {

struct ExtractArgs {
  std::vector<std::string> scans;
  std::string config, png, truth;
  double lidar_height = 1.73;
  double png_half_width = 50;
};

bool ReadExtractorConfig(const std::string& path, PoleExtractorOptions* options, std::string* error) {
  config::Section root;
  if (!config::Section::LoadFile(path, &root, error)) return false;
  for (const auto& key : root.Keys())
    if (key != "extractor") root.Skip(key);
  config::Section extractor = root.Child("extractor");
  ReadOptions(extractor, options);
  return root.Finish(error);
}

// "x,y" per line (the LiDAR frame), '#' comments; false with file:line on a malformed line.
bool ReadTruth(const std::string& path, std::vector<Eigen::Vector2d>* out, std::string* error) {
  std::ifstream in(path);
  if (!in) return (*error = path + ": cannot open", false);
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (line.empty() || line[0] == '#') continue;
    double x = 0, y = 0;
    if (std::sscanf(line.c_str(), "%lf,%lf", &x, &y) != 2 || !std::isfinite(x) || !std::isfinite(y))
      return (*error = path + ":" + std::to_string(number) + ": expected 'x,y'", false);
    out->push_back({x, y});
  }
  return true;
}

bool RenderTopDown(const std::vector<LidarPoint>& scan, const Pose& T_BL, const std::vector<PoleDetection>& poles,
                   const std::vector<RejectedPole>& rejected, const std::vector<Eigen::Vector2d>& truth_L,
                   double half_width, const std::string& path, std::string* error) {
  constexpr int kSize = 1000;
  const double kScale = kSize / (2 * half_width);  // pixels per metre
  cv::Mat image(kSize, kSize, CV_8UC3, cv::Scalar(0, 0, 0));
  auto pixel = [&](double x, double y) { return cv::Point(int(kSize / 2 - y * kScale), int(kSize / 2 - x * kScale)); };
  const int grid = static_cast<int>(std::ceil(half_width / 10)) * 10;
  for (int m = -grid; m <= grid; m += 10) {
    cv::line(image, pixel(m, -grid), pixel(m, grid), cv::Scalar(50, 50, 50));
    cv::line(image, pixel(-grid, m), pixel(grid, m), cv::Scalar(50, 50, 50));
  }
  for (const auto& p : scan) {
    const Eigen::Vector3d q = T_BL * Eigen::Vector3d(p.x, p.y, p.z);
    const cv::Point px = pixel(q.x(), q.y());
    if (px.x < 0 || px.y < 0 || px.x >= kSize || px.y >= kSize) continue;
    const int grey = std::clamp(int(70 + 50 * q.z()), 50, 255);
    image.at<cv::Vec3b>(px) = cv::Vec3b(grey, grey, grey);
  }
  for (const auto& t : truth_L) {
    const Eigen::Vector3d q = T_BL * Eigen::Vector3d(t.x(), t.y(), 0);
    cv::drawMarker(image, pixel(q.x(), q.y()), cv::Scalar(0, 220, 0), cv::MARKER_CROSS, 14, 2);
  }
  for (const auto& r : rejected) {
    const cv::Point c = pixel(r.xy_B.x(), r.xy_B.y());
    cv::rectangle(image, c - cv::Point(2, 2), c + cv::Point(2, 2), cv::Scalar(0, 140, 255), cv::FILLED);
  }
  for (const auto& d : poles)
    cv::circle(image, pixel(d.position_B.x(), d.position_B.y()), std::max(3, int(5 * d.radius_m * kScale)),
               cv::Scalar(0, 0, 255), 2);
  cv::putText(image, truth_L.empty() ? "x (forward) up, y (left) left, grid 10 m; red: poles (circle = radius x 5)"
                                  : "x up, y left, grid 10 m; red: poles (radius x 5), orange: dropped, green: --truth", {10, 20},
              cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255));
  try {
    if (!cv::imwrite(path, image)) {
      *error = path + ": cannot write the PNG";
      return false;
    }
  } catch (const cv::Exception& e) {
    *error = path + ": " + e.what();
    return false;
  }
  return true;
}

int Run(const ExtractArgs& args) {
  std::string error;
  PoleExtractorOptions options;
  if (!args.config.empty() && !ReadExtractorConfig(args.config, &options, &error)) {
    std::cerr << "extract-poles: " << error << "\n";
    return cli::kExitBadInput;
  }
  if (!options.IsValid(&error)) {
    std::cerr << "extract-poles: " << error << "\n";
    return cli::kExitBadInput;
  }
  if (!(args.png_half_width >= 1 && args.png_half_width <= 200)) {
    std::cerr << "extract-poles: --png-half-width must be in [1, 200] m\n";
    return cli::kExitUsage;
  }
  if (args.scans.empty()) {
    std::cerr << "extract-poles: give --scan SCAN.bin (or .txt), repeatable\n";
    return cli::kExitUsage;
  }
  std::vector<Eigen::Vector2d> truth;
  if (!args.truth.empty() && !ReadTruth(args.truth, &truth, &error)) {
    std::cerr << "extract-poles: " << error << "\n";
    return cli::kExitBadInput;
  }
  PoleExtractor extractor(options);
  const Pose T_BL = Pose::FromXYZYaw(0, 0, args.lidar_height, 0);
  for (std::size_t i = 0; i < args.scans.size(); ++i) {
    std::vector<LidarPoint> scan;
    if (!session::ReadKittiScan(args.scans[i], &scan, &error)) {
      std::cerr << "extract-poles: " << error << "\n";
      return cli::kExitBadInput;
    }
    PoleExtractionSummary summary;
    std::vector<RejectedPole> rejected;
    const std::vector<PoleDetection> poles = extractor.Extract(scan, T_BL, &summary, &rejected);
    std::cout << args.scans[i] << ": " << summary.BriefReport() << "\n";
    if (i == 0 && !args.png.empty() &&
        !RenderTopDown(scan, T_BL, poles, rejected, truth, args.png_half_width, args.png, &error)) {
      std::cerr << "extract-poles: " << error << "\n";
      return cli::kExitFailed;
    }
  }
  return cli::kExitOk;
}

const cli::CommandRegistration registration(
    "extract-poles", "Extract poles (lamps, posts, trunks) from LiDAR scans; a top-down PNG",
    [](CLI::App& app) -> cli::Runner {
      auto args = std::make_shared<ExtractArgs>();
      app.add_option("--scan", args->scans, "KITTI scan (.bin or the raw extract's .txt); repeatable");
      app.add_option("--config", args->config, "config/poles.yaml (its extractor: block)");
      app.add_option("--png", args->png, "top-down rendering of the first scan with its poles");
      app.add_option("--truth", args->truth, "poles to draw in green: x,y per line in the LiDAR frame (CSV)");
      app.add_option("--png-half-width", args->png_half_width, "half the side of the PNG's square [m] (default 50)");
      app.add_option("--lidar-height", args->lidar_height, "the LiDAR's height above the road [m]");
      return [args]() { return Run(*args); };
    });

}  // namespace
}  // namespace mozard::poles
