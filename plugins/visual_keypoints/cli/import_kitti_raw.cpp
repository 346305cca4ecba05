// `mozard import kitti-raw DRIVE_DIR --out SESSION_DIR`: a KITTI raw drive (images, Velodyne scans,
// OXTS) -> a session directory.
#include <iostream>
#include <memory>

#include "mozard/core/command.h"
#include "mozard/visual/kitti_raw.h"

namespace {

int RunImportKittiRaw(const mozard::visual::KittiImportOptions& options) {
  std::string error;
  if (!options.IsValid(&error)) {
    std::cerr << "mozard import kitti-raw: " << error << "\n";
    return mozard::cli::kExitUsage;
  }
  mozard::visual::KittiImportSummary summary;
  if (!mozard::visual::ImportKittiRaw(options, &summary, &error)) {
    std::cerr << "mozard import kitti-raw: " << error << "\n";
    return mozard::cli::kExitBadInput;
  }
  std::cout << "imported " << options.drive_dir << " -> " << options.out_dir << ": " << summary.BriefReport()
            << "\n";
  return mozard::cli::kExitOk;
}

}  // namespace

MOZARD_COMMAND(import, "Import recorded data into a session directory (kitti-raw)", ([](CLI::App& app) {
  app.require_subcommand(1);
  auto options = std::make_shared<mozard::visual::KittiImportOptions>();
  CLI::App* kitti = app.add_subcommand(
      "kitti-raw", "A KITTI raw drive (image_00/01, velodyne_points, oxts, calib) -> session with OXTS ground truth");
  kitti->add_option("DRIVE_DIR", options->drive_dir, "The drive folder (image_00, oxts, calib)")
      ->required();
  kitti->add_option("--out", options->out_dir, "The session directory to create (empty or absent)")
      ->required();
  kitti->add_option("--name", options->name, "Session name (default: the drive folder's name)");
  kitti->add_option("--every", options->every, "Keep every N-th image frame (default 1)");
  kitti->add_option("--offset", options->offset, "... starting at frame OFFSET (0 <= OFFSET < N)");
  auto no_lidar = std::make_shared<bool>(false);
  kitti->add_flag("--no-lidar", *no_lidar,
                  "Do not import velodyne_points/data (the scans of the kept frames are imported by default)");
  auto no_deskew = std::make_shared<bool>(false);
  kitti->add_flag("--no-deskew", *no_deskew,
                  "Keep the scans as recorded (default: each sweep is motion-compensated to its stamp with the OXTS twist)");
  return [options, kitti, no_lidar, no_deskew]() -> int {
    options->lidar = !*no_lidar;
    options->deskew = !*no_deskew;
    if (kitti->parsed()) return RunImportKittiRaw(*options);
    return mozard::cli::kExitUsage;
  };
}));
