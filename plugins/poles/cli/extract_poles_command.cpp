// `mozard extract-poles`: the pole extractor on LiDAR scans, with a top-down PNG to look at.
//
//   mozard extract-poles --scan 000000.bin [--scan ...] [--config config/poles.yaml] [--png top.png]
//                        [--lidar-height 1.73]
//
// --scan: KITTI .bin or the raw extract's ASCII .txt, in the LiDAR frame; the body frame is taken
// as the LiDAR's, lowered by --lidar-height (so the ground is near z = 0; heights above ground
// are measured from the scan's own ground either way). One line per scan with the poles found;
// --png draws the first scan (points grey by height, poles as red circles of their radius x 5;
// --truth: known poles, x,y per line in the LiDAR frame, as green crosses).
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
                   const std::vector<Eigen::Vector2d>& truth_L, const std::string& path, std::string* error) {
  constexpr int kSize = 1000;
  constexpr double kScale = 10.0;  // pixels per metre: 100 m x 100 m
  cv::Mat image(kSize, kSize, CV_8UC3, cv::Scalar(0, 0, 0));
  auto pixel = [&](double x, double y) { return cv::Point(int(kSize / 2 - y * kScale), int(kSize / 2 - x * kScale)); };
  for (int m = -50; m <= 50; m += 10) {
    cv::line(image, pixel(m, -50), pixel(m, 50), cv::Scalar(50, 50, 50));
    cv::line(image, pixel(-50, m), pixel(50, m), cv::Scalar(50, 50, 50));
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
  for (const auto& d : poles)
    cv::circle(image, pixel(d.position_B.x(), d.position_B.y()), std::max(3, int(5 * d.radius_m * kScale)),
               cv::Scalar(0, 0, 255), 2);
  cv::putText(image, truth_L.empty() ? "x (forward) up, y (left) left, grid 10 m; red: poles (circle = radius x 5)"
                                  : "x up, y left, grid 10 m; red: poles (circle = radius x 5), green: --truth", {10, 20},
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
    const std::vector<PoleDetection> poles = extractor.Extract(scan, T_BL, &summary);
    std::cout << args.scans[i] << ": " << summary.BriefReport() << "\n";
    if (i == 0 && !args.png.empty() && !RenderTopDown(scan, T_BL, poles, truth, args.png, &error)) {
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
      app.add_option("--lidar-height", args->lidar_height, "the LiDAR's height above the road [m]");
      return [args]() { return Run(*args); };
    });

}  // namespace
}  // namespace mozard::poles
