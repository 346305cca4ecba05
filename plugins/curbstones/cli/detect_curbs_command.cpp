// `mozard detect-curbs`: the geometric LiDAR curb detector on one KITTI scan or on a session.
//
//   mozard detect-curbs --scan 000000.bin [--calib calib.yaml] --out curbs.pcd [--png top.png]
//                       [--labels curb_labels.csv --label-scan NAME]
//   mozard detect-curbs --session DIR [--overwrite]
//
// --scan: KITTI .bin or the raw extract's ASCII .txt. --labels: our labelled curbs
// (plugins/curbstones/tests/data/curb_labels.csv); the scan's polylines (its `scan` column ends
// with --label-scan, default: the scan's file name) are drawn into the PNG in green and the
// detections are scored against them (recall / precision, docs/curbstones.md).
//
// --calib: a YAML file with the LiDAR pose in the body frame (as in session.yaml's rig):
//   T_BL: {translation: [x, y, z], rotation_xyzw: [qx, qy, qz, qw]}
// --config: config/curbstones.yaml (its `detector:` block; other blocks are ignored).
#include <filesystem>
#include <iostream>
#include <memory>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>

#include "mozard/core/command.h"
#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "mozard/curbstones/curb_labels.h"
#include "mozard/curbstones/detector.h"

namespace mozard::curbstones {
namespace {

struct DetectArgs {
  std::string scan, calib, out, png, session, config, labels, label_scan;
  bool overwrite = false;
};

bool ReadCalib(const std::string& path, Pose* T_BL, std::string* error) {
  config::Section root;
  if (!config::Section::LoadFile(path, &root, error)) return false;
  if (!root.Has("T_BL")) {
    *error = path + ": missing key 'T_BL' ({translation: [x, y, z], rotation_xyzw: [...]})";
    return false;
  }
  config::Section t = root.Child("T_BL");
  std::vector<double> translation{0, 0, 0}, rotation{0, 0, 0, 1};
  t.Get("translation", &translation);
  t.Get("rotation_xyzw", &rotation);
  t.Validate([&](std::string* e) {
    if (translation.size() != 3) return (*e = "translation: needs 3 numbers", false);
    if (rotation.size() != 4) return (*e = "rotation_xyzw: needs 4 numbers", false);
    const double norm = std::sqrt(rotation[0] * rotation[0] + rotation[1] * rotation[1] +
                                  rotation[2] * rotation[2] + rotation[3] * rotation[3]);
    if (std::abs(norm - 1.0) > 1e-3) return (*e = "rotation_xyzw: not a unit quaternion", false);
    return true;
  });
  if (!root.Finish(error)) return false;
  *T_BL = Pose(Eigen::Quaterniond(rotation[3], rotation[0], rotation[1], rotation[2]).normalized(),
               Eigen::Vector3d(translation[0], translation[1], translation[2]));
  return true;
}

bool ReadDetectorConfig(const std::string& path, CurbDetectorOptions* options, std::string* error) {
  config::Section root;
  if (!config::Section::LoadFile(path, &root, error)) return false;
  for (const auto& key : root.Keys()) {
    if (key != "detector") root.Skip(key);
  }
  config::Section d = root.Child("detector");
  ReadOptions(d, options);
  return root.Finish(error);
}

// Top-down view of the scan in B: 0.1 m per pixel, 80 m x 80 m around the vehicle, x up.
// Scan points grey by height, curb points red, a 10 m grid, the vehicle as a green box.
bool RenderTopDown(const std::vector<LidarPoint>& scan, const Pose& T_BL,
                   const std::vector<Eigen::Vector3f>& curbs_B, const LabelledScan* labels,
                   const std::string& path, std::string* error) {
  constexpr int kSize = 800;
  constexpr double kScale = 10.0;  // pixels per metre
  cv::Mat image(kSize, kSize, CV_8UC3, cv::Scalar(0, 0, 0));
  auto pixel = [&](double x, double y) {
    return cv::Point(int(kSize / 2 - y * kScale), int(kSize / 2 - x * kScale));
  };
  for (int m = -40; m <= 40; m += 10) {
    cv::line(image, pixel(m, -40), pixel(m, 40), cv::Scalar(50, 50, 50));
    cv::line(image, pixel(-40, m), pixel(40, m), cv::Scalar(50, 50, 50));
  }
  for (const auto& p : scan) {
    const Eigen::Vector3d q = T_BL * Eigen::Vector3d(p.x, p.y, p.z);
    const cv::Point px = pixel(q.x(), q.y());
    if (px.x < 0 || px.y < 0 || px.x >= kSize || px.y >= kSize) continue;
    const int grey = std::clamp(int(90 + 60 * (q.z() - T_BL.translation().z() + 1.7)), 60, 255);
    image.at<cv::Vec3b>(px) = cv::Vec3b(grey, grey, grey);
  }
  if (labels) {  // labelled polylines are in the LiDAR frame
    for (const auto& curb : labels->curbs) {
      for (size_t k = 0; k + 1 < curb.vertices.size(); ++k) {
        const Eigen::Vector3d a =
            T_BL * Eigen::Vector3d(curb.vertices[k].x(), curb.vertices[k].y(), 0);
        const Eigen::Vector3d b =
            T_BL * Eigen::Vector3d(curb.vertices[k + 1].x(), curb.vertices[k + 1].y(), 0);
        cv::line(image, pixel(a.x(), a.y()), pixel(b.x(), b.y()), cv::Scalar(0, 255, 0), 3);
      }
    }
  }
  for (const auto& c : curbs_B)
    cv::circle(image, pixel(c.x(), c.y()), 2, cv::Scalar(0, 0, 255), -1);
  cv::rectangle(image, pixel(2.0, 0.9), pixel(-2.0, -0.9), cv::Scalar(0, 200, 0), 2);
  cv::putText(image,
              labels ? "x (forward) up, y (left) left, grid 10 m; red: curb points, green: labels"
                     : "x (forward) up, y (left) left, grid 10 m; red: curb points",
              {10, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255));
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

int Run(const DetectArgs& args) {
  std::string error;
  CurbDetectorOptions options;
  if (!args.config.empty() && !ReadDetectorConfig(args.config, &options, &error)) {
    std::cerr << "detect-curbs: " << error << "\n";
    return cli::kExitBadInput;
  }
  if (!options.IsValid(&error)) {
    std::cerr << "detect-curbs: detector options: " << error << "\n";
    return cli::kExitBadInput;
  }
  if (!args.session.empty()) {
    if (!args.scan.empty() || !args.out.empty() || !args.png.empty() || !args.calib.empty() ||
        !args.labels.empty()) {
      std::cerr << "detect-curbs: --session takes the LiDAR pose from session.yaml and writes "
                   "<session>/curbs/; do not combine it with --scan, --out, --png, --calib or "
                   "--labels\n";
      return cli::kExitUsage;
    }
    SessionDetectionSummary summary;
    if (!DetectSessionCurbs(args.session, options, args.overwrite, &summary, &error)) {
      std::cerr << "detect-curbs: " << error << "\n";
      return cli::kExitBadInput;
    }
    std::cout << "detect-curbs: " << args.session << ": " << summary.BriefReport() << "\n";
    return cli::kExitOk;
  }
  if (args.scan.empty() || (args.out.empty() && args.png.empty())) {
    std::cerr << "detect-curbs: give --scan SCAN.bin with --out CURBS.pcd (and/or --png), or "
                 "--session DIR\n";
    return cli::kExitUsage;
  }
  Pose T_BL = Pose::Identity();
  if (!args.calib.empty() && !ReadCalib(args.calib, &T_BL, &error)) {
    std::cerr << "detect-curbs: " << error << "\n";
    return cli::kExitBadInput;
  }
  std::vector<LidarPoint> scan;
  if (!ReadKittiScanFile(args.scan, &scan, &error)) {
    std::cerr << "detect-curbs: " << error << "\n";
    return cli::kExitBadInput;
  }
  // Labelled curbs of this scan (optional).
  LabelledScan labels;
  const bool have_labels = !args.labels.empty();
  if (have_labels) {
    std::vector<LabelledScan> all;
    if (!ReadCurbLabels(args.labels, &all, &error)) {
      std::cerr << "detect-curbs: " << error << "\n";
      return cli::kExitBadInput;
    }
    const std::string name = args.label_scan.empty()
                                 ? std::filesystem::path(args.scan).filename().string()
                                 : args.label_scan;
    bool found = false;
    for (const auto& l : all) {
      if (l.scan.size() >= name.size() &&
          l.scan.compare(l.scan.size() - name.size(), name.size(), name) == 0) {
        labels = l, found = true;
        break;
      }
    }
    if (!found) {
      std::cerr << "detect-curbs: " << args.labels << ": no labelled scan ends with '" << name
                << "' (pass --label-scan)\n";
      return cli::kExitBadInput;
    }
  }
  std::vector<Eigen::Vector3f> curbs;
  CurbDetectionSummary summary;
  if (!CurbDetector(options).Detect(scan, T_BL, &curbs, &summary, &error)) {
    std::cerr << "detect-curbs: " << error << "\n";
    return cli::kExitBadInput;
  }
  std::cout << "detect-curbs: " << args.scan << ": " << summary.BriefReport() << "\n";
  if (have_labels) {
    // The labels are in the LiDAR frame: score the detections there (p_L = T_BL^-1 p_B).
    const Pose T_LB = T_BL.inverse();
    std::vector<Eigen::Vector3f> curbs_L;
    for (const auto& c : curbs)
      curbs_L.push_back((T_LB * Eigen::Vector3d(c.cast<double>())).cast<float>());
    std::cout << "detect-curbs: against " << labels.scan << ": "
              << ScoreCurbDetections(labels, curbs_L).BriefReport() << "\n";
  }
  if (!args.out.empty() && !session::WritePcd(args.out, curbs, &error)) {
    std::cerr << "detect-curbs: " << error << "\n";
    return cli::kExitFailed;
  }
  if (!args.png.empty() &&
      !RenderTopDown(scan, T_BL, curbs, have_labels ? &labels : nullptr, args.png, &error)) {
    std::cerr << "detect-curbs: " << error << "\n";
    return cli::kExitFailed;
  }
  return cli::kExitOk;
}

const cli::CommandRegistration registration(
    "detect-curbs", "Detect curb points in LiDAR scans (KITTI .bin) with the geometric detector",
    [](CLI::App& app) -> cli::Runner {
      auto args = std::make_shared<DetectArgs>();
      app.add_option(
          "--scan", args->scan,
          "KITTI Velodyne scan (.bin, float32 x y z i, or the raw extract's ASCII .txt)");
      app.add_option("--labels", args->labels,
                     "labelled curbs (CSV): draw them, score against them");
      app.add_option("--label-scan", args->label_scan,
                     "the scan's name in the labels (default: the --scan file name)");
      app.add_option("--calib", args->calib, "YAML with T_BL (LiDAR in body); default identity");
      app.add_option("--out", args->out, "curb points in the body frame (.pcd)");
      app.add_option("--png", args->png, "top-down rendering of the scan and the curb points");
      app.add_option("--session", args->session, "fill <DIR>/curbs/ from <DIR>/lidar/");
      app.add_flag("--overwrite", args->overwrite, "replace existing curb files of the session");
      app.add_option("--config", args->config, "config/curbstones.yaml (its detector: block)");
      return [args]() { return Run(*args); };
    });

}  // namespace
}  // namespace mozard::curbstones
