// `mozard extract-markings`: the road-marking extractor on one scan, with a top-down picture.
//
//   mozard extract-markings --scan 000000.bin [--lidar-height 1.73] [--config road_markings.yaml]
//                           [--png top.png] [--out markings.pcd] [--range 30]
//   mozard extract-markings --session DIR --stamp NS ...   (the rig's T_BL from session.yaml)
//
// --scan: KITTI .bin or the raw extract's ASCII .txt, the LiDAR `--lidar-height` metres above the
// road, level (KITTI's HDL-64E: 1.73 m). --config: config/road_markings.yaml (its `extractor:`
// block; other blocks are ignored). The PNG shows the scan's ground returns by intensity (grey,
// relative to the scan's ground median), the marking points in yellow, the rest dark blue.
#include <algorithm>
#include <iostream>
#include <memory>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>

#include "mozard/core/command.h"
#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "mozard/road_markings/extractor.h"

namespace mozard::road_markings {
namespace {

struct ExtractArgs {
  std::string scan, session, config, png, out;
  std::int64_t stamp = -1;
  double lidar_height = 1.73;
  double range = 30.0;
  double pixel = 0.05;
};

bool LoadExtractorOptions(const std::string& path, MarkingExtractorOptions* o, std::string* error) {
  if (path.empty()) return true;
  config::Section root;
  if (!config::Section::LoadFile(path, &root, error)) return false;
  for (const std::string& key : root.Keys()) {
    if (key != "extractor") root.Skip(key);
  }
  if (root.Has("extractor")) {
    config::Section s = root.Child("extractor");
    ReadOptions(s, o);
  }
  return root.Finish(error);
}

bool Render(const LidarScan& scan, const Pose& T_BL, const MarkingExtraction& extraction,
            const ExtractArgs& args, std::string* error) {
  const int size = static_cast<int>(2 * args.range / args.pixel);
  cv::Mat image(size, size, CV_8UC3, cv::Scalar(0, 0, 0));
  const Eigen::Vector3d sensor = T_BL.translation();
  auto pixel = [&](const Eigen::Vector3d& p_B, int* u, int* v) {
    // x forward = up, y left = left.
    *u = static_cast<int>((args.range - (p_B.y() - sensor.y())) / args.pixel);
    *v = static_cast<int>((args.range - (p_B.x() - sensor.x())) / args.pixel);
    return *u >= 0 && *v >= 0 && *u < size && *v < size;
  };
  const double median = std::max(1e-6, static_cast<double>(extraction.median_ground_intensity));
  for (const LidarPoint& q : scan.points_L) {
    const Eigen::Vector3d p_B = T_BL * Eigen::Vector3d(q.x, q.y, q.z);
    int u, v;
    if (!pixel(p_B, &u, &v)) continue;
    if (std::abs(p_B.z()) < 0.3) {
      // Ground-level returns: grey from 0 to twice the ground median.
      const int g = static_cast<int>(std::clamp(q.intensity / (2 * median), 0.0, 1.0) * 200);
      image.at<cv::Vec3b>(v, u) = cv::Vec3b(g, g, g);
    } else {
      image.at<cv::Vec3b>(v, u) = cv::Vec3b(90, 40, 20);
    }
  }
  for (const MarkingPoint& m : extraction.points) {
    int u, v;
    if (pixel(m.p_B.cast<double>(), &u, &v)) cv::circle(image, cv::Point(u, v), 1, cv::Scalar(0, 230, 255), -1);
  }
  int u, v;
  if (pixel(sensor, &u, &v)) cv::circle(image, cv::Point(u, v), 6, cv::Scalar(0, 0, 255), 2);
  for (int r = 10; r <= static_cast<int>(args.range); r += 10)
    cv::circle(image, cv::Point(size / 2, size / 2), static_cast<int>(r / args.pixel), cv::Scalar(60, 60, 60), 1);
  try {
    if (!cv::imwrite(args.png, image)) {
      *error = args.png + ": cannot write the PNG";
      return false;
    }
  } catch (const cv::Exception& e) {
    *error = args.png + ": " + e.what();
    return false;
  }
  return true;
}

int Run(const ExtractArgs& args) {
  std::string error;
  MarkingExtractorOptions options;
  if (!LoadExtractorOptions(args.config, &options, &error)) {
    std::cerr << "extract-markings: " << error << "\n";
    return cli::kExitBadInput;
  }
  if (args.scan.empty() == args.session.empty()) {
    std::cerr << "extract-markings: give either --scan FILE or --session DIR --stamp NS\n";
    return cli::kExitUsage;
  }
  LidarScan scan;
  Pose T_BL = Pose::FromXYZYaw(0, 0, args.lidar_height, 0);
  if (!args.scan.empty()) {
    if (!session::ReadKittiScan(args.scan, &scan.points_L, &error)) {
      std::cerr << "extract-markings: " << error << "\n";
      return cli::kExitBadInput;
    }
  } else {
    session::SessionReader reader;
    if (!reader.Open(args.session, &error)) {
      std::cerr << "extract-markings: " << error << "\n";
      return cli::kExitBadInput;
    }
    T_BL = LidarInBody(reader.info().rig);
    if (!reader.ReadLidar(Stamp(args.stamp), &scan, &error)) {
      std::cerr << "extract-markings: " << error << "\n";
      return cli::kExitBadInput;
    }
  }
  MarkingExtractor extractor(options);
  MarkingExtraction extraction;
  extractor.Extract(scan, T_BL, &extraction);
  std::cout << "extract-markings: " << extraction.BriefReport() << "\n";
  if (!args.out.empty()) {
    std::vector<Eigen::Vector3f> points;
    for (const MarkingPoint& m : extraction.points) points.push_back(m.p_B);
    if (!session::WritePcd(args.out, points, &error)) {
      std::cerr << "extract-markings: " << error << "\n";
      return cli::kExitFailed;
    }
  }
  if (!args.png.empty() && !Render(scan, T_BL, extraction, args, &error)) {
    std::cerr << "extract-markings: " << error << "\n";
    return cli::kExitFailed;
  }
  return cli::kExitOk;
}

const cli::CommandRegistration registration(
    "extract-markings", "Extract road-marking points from a LiDAR scan (top-down PNG)",
    [](CLI::App& app) -> cli::Runner {
      auto args = std::make_shared<ExtractArgs>();
      app.add_option("--scan", args->scan, "KITTI scan (.bin, or the raw extract's ASCII .txt)");
      app.add_option("--lidar-height", args->lidar_height, "with --scan: LiDAR above the road [m]")
          ->check(CLI::Range(0.0, 10.0));
      app.add_option("--session", args->session, "a session directory (its rig's T_BL) ...");
      app.add_option("--stamp", args->stamp, "... and the stamp of one of its scans [ns]");
      app.add_option("--config", args->config, "config/road_markings.yaml (its extractor: block)");
      app.add_option("--png", args->png, "top-down picture of the scan and the marking points");
      app.add_option("--out", args->out, "marking points in the body frame (.pcd)");
      app.add_option("--range", args->range, "half width of the picture [m]")->check(CLI::Range(5.0, 150.0));
      return [args]() { return Run(*args); };
    });

}  // namespace
}  // namespace mozard::road_markings
