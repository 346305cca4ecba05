// Pole extraction on real KITTI scans (docs/poles.md, "Real scans"). Skips when the data in
// ../shared/data is absent (KITTI: non-commercial licence, never copied into the repository).
//
// Sequence 00, scans 0-5, against poles_gt_00.csv (the PRBonn pole map of the whole sequence,
// x = z, y = -x of the camera-0 world frame). A ground-truth pole counts for the recall of a scan
// when it is within the extractor's range [min_range_m, max_range_m] of the LiDAR and in its line
// of sight: the scan has a return within 0.5 m (horizontally) of the pole between 0.3 and 1.9 m
// above the road (the LiDAR is 1.73 m above the road; fixed, so that the count does not change
// with the extractor's options). A detection is
// correct when a ground-truth pole (any, seen or not) lies within 1 m (the repository's own
// matching tolerance); precision counts the detections within range.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "mozard/core/session.h"
#include "mozard/poles/pole_extractor.h"
#include "mozard/visual/kitti_raw.h"

namespace mozard::poles {
namespace {

namespace fs = std::filesystem;
constexpr double kLidarHeightM = 1.73;  // KITTI's Velodyne above the road
constexpr double kMatchM = 1.0;
constexpr double kSightMinM = 0.3, kSightMaxM = 1.9;  // line of sight: a return this high near the pole

std::string DataDir() { return std::string(MOZARD_SHARED_DIR) + "/data"; }

// Rows of 12 numbers (3x4 row-major) as 4x4 matrices; `prefix` selects lines of calib.txt.
std::vector<Eigen::Matrix4d> ReadMatrices(const std::string& path, const std::string& prefix = "") {
  std::vector<Eigen::Matrix4d> out;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    if (!prefix.empty()) {
      if (line.rfind(prefix, 0) != 0) continue;
      line = line.substr(prefix.size());
    }
    std::istringstream s(line);
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) s >> m(r, c);
    if (s) out.push_back(m);
  }
  return out;
}

std::vector<Eigen::Vector2d> ReadGroundTruth(const std::string& path) {
  std::vector<Eigen::Vector2d> out;
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    double x = 0, y = 0;
    if (std::sscanf(line.c_str(), "%lf,%lf", &x, &y) == 2) out.push_back({x, y});
  }
  return out;
}

struct Score {
  int visible = 0, found = 0, detections = 0, correct = 0;
};

TEST(PolesKitti, Sequence00PrecisionAndRecallAtOneMetre) {
  const std::string dir = DataDir() + "/kitti-00-first6";
  if (!fs::exists(dir + "/poles_gt_00.csv")) GTEST_SKIP() << dir << " is absent";
  const auto calib = ReadMatrices(dir + "/calib.txt", "Tr: ");
  const auto poses = ReadMatrices(dir + "/poses_first6.txt");
  const auto gt = ReadGroundTruth(dir + "/poles_gt_00.csv");
  ASSERT_EQ(calib.size(), 1u);
  ASSERT_EQ(poses.size(), 6u);
  ASSERT_EQ(gt.size(), 598u);
  PoleExtractor extractor;
  const PoleExtractorOptions& o = extractor.options();
  const Pose T_BL = Pose::FromXYZYaw(0, 0, kLidarHeightM, 0);
  Score total;
  for (int i = 0; i < 6; ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "/velodyne/%06d.bin", i);
    std::vector<LidarPoint> scan;
    std::string error;
    ASSERT_TRUE(session::ReadKittiBin(dir + name, &scan, &error)) << error;
    const std::vector<PoleDetection> poles = extractor.Extract(scan, T_BL);
    // The velodyne frame of scan i in the ground truth's frame (x = z, y = -x of camera-0 world).
    const Eigen::Matrix4d T_WV = poses[i] * calib[0];
    auto to_gt = [&](const Eigen::Vector3d& p_V) {
      const Eigen::Vector4d w = T_WV * p_V.homogeneous();
      return Eigen::Vector2d(w.z(), -w.x());
    };
    const Eigen::Vector2d sensor = to_gt(Eigen::Vector3d::Zero());
    Score s;
    for (const auto& d : poles) {
      const Eigen::Vector2d p = to_gt(d.position_B - T_BL.translation());
      ++s.detections;
      if (std::getenv("MOZARD_POLES_DEBUG")) {
        double nearest = 1e9;
        Eigen::Vector2d ng;
        for (const auto& g : gt)
          if ((g - p).norm() < nearest) nearest = (g - p).norm(), ng = g;
        std::printf("  det B (%.1f, %.1f) gt-frame (%.1f, %.1f) nearest gt (%.1f, %.1f) at %.2f m\n", d.position_B.x(),
                    d.position_B.y(), p.x(), p.y(), ng.x(), ng.y(), nearest);
      }
      for (const auto& g : gt)
        if ((g - p).norm() <= kMatchM) {
          ++s.correct;
          break;
        }
    }
    // The scan's slab points in the ground-truth frame, for the line of sight.
    std::vector<Eigen::Vector2d> slab;
    for (const auto& q : scan) {
      const double h = q.z + kLidarHeightM;
      if (h >= kSightMinM && h <= kSightMaxM) slab.push_back(to_gt(Eigen::Vector3d(q.x, q.y, q.z)));
    }
    // MOZARD_POLES_DEBUG=DIR: the ground-truth poles in the scan's body frame, for
    // `mozard extract-poles --scan ... --truth DIR/00_<scan>_truth.csv --png ...`.
    const char* debug_dir = std::getenv("MOZARD_POLES_DEBUG");
    std::ofstream truth_csv;
    if (debug_dir) truth_csv.open(std::string(debug_dir) + "/00_" + std::to_string(i) + "_truth.csv");
    const Eigen::Matrix4d T_VW = T_WV.inverse();
    for (const auto& g : gt) {
      if (truth_csv) {
        const Eigen::Vector4d w(-g.y(), T_WV(1, 3), g.x(), 1.0);
        const Eigen::Vector4d v = T_VW * w;
        truth_csv << v.x() << "," << v.y() << "\n";
      }
      const double range = (g - sensor).norm();
      if (range < o.min_range_m || range > o.max_range_m) continue;
      bool seen = false;
      for (const auto& q : slab)
        if ((q - g).squaredNorm() <= 0.25) {
          seen = true;
          break;
        }
      if (!seen) continue;
      ++s.visible;
      for (const auto& d : poles)
        if ((to_gt(d.position_B - T_BL.translation()) - g).norm() <= kMatchM) {
          ++s.found;
          break;
        }
    }
    std::printf("00/%06d: %d poles detected, %d correct; %d ground-truth poles in range and sight, %d found\n", i,
                s.detections, s.correct, s.visible, s.found);
    total.visible += s.visible, total.found += s.found, total.detections += s.detections, total.correct += s.correct;
  }
  const double recall = static_cast<double>(total.found) / std::max(1, total.visible);
  const double precision = static_cast<double>(total.correct) / std::max(1, total.detections);
  std::printf("sequence 00, 6 scans: recall %.3f (%d/%d), precision %.3f (%d/%d) at %.1f m\n", recall, total.found,
              total.visible, precision, total.correct, total.detections, kMatchM);
  ASSERT_GT(total.visible, 20);
  // Floors below the figures measured on 2026-12-21 (docs/poles.md): recall 0.772 (88/114),
  // precision 0.730 (89/122) with isolation judged per height layer; the extractor that judged
  // it over one 0.3-1.9 m slab had 0.096 (11/114) and 0.632 (12/19): most of sequence 00's poles
  // stand beside hedges, parked cars and facades and are isolated only above them.
  EXPECT_GE(recall, 0.70);
  EXPECT_GE(precision, 0.65);
}

TEST(PolesKitti, Raw20110926CountsPerScan) {
  const std::string dir = DataDir() + "/kitti-raw-2011-09-26-part1/velodyne_points/data";
  if (!fs::exists(dir)) GTEST_SKIP() << dir << " is absent";
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().extension() == ".txt") files.push_back(e.path().string());
  std::sort(files.begin(), files.end());
  ASSERT_EQ(files.size(), 19u);
  PoleExtractor extractor;
  const Pose T_BL = Pose::FromXYZYaw(0, 0, kLidarHeightM, 0);
  int total = 0;
  for (const auto& f : files) {
    std::vector<LidarPoint> scan;
    std::string error;
    ASSERT_TRUE(session::ReadKittiScan(f, &scan, &error)) << error;
    PoleExtractionSummary summary;
    const auto poles = extractor.Extract(scan, T_BL, &summary);
    std::printf("%s: %s\n", fs::path(f).filename().c_str(), summary.BriefReport().c_str());
    total += static_cast<int>(poles.size());
  }
  std::printf("2011-09-26: %d poles in 19 scans (%.1f per scan)\n", total, total / 19.0);
  // 178 measured on 2026-12-21 (114 with the single-slab isolation): no ground truth here, so a
  // band; a count outside it means the extractor changed and docs/poles.md needs new figures.
  EXPECT_GE(total, 150);
  EXPECT_LE(total, 210);
}

// Repeatability on the 2011-09-26 drive, scans the extractor was not tuned on (its parameters
// were frozen before this was measured; docs/poles.md): there is no pole ground truth, but the
// OXTS poses (RTK) place every scan in the world. A pole of scan i within the extractor's range of
// scan j's sensor is *found again* when scan j has a pole within 0.5 m of it in the world. Poles
// that scan j does not see (occluded, hidden in a hedge from there) count as not found, so this
// is a floor on how often the same pole is extracted twice, not a precision.
TEST(PolesKitti, Raw20110926RepeatabilityInTheWorld) {
  const std::string drive = DataDir() + "/kitti-raw-2011-09-26-part1";
  if (!fs::exists(drive + "/velodyne_points/data")) GTEST_SKIP() << drive << " is absent";
  constexpr double kRepeatM = 0.5;
  SensorRig rig;
  std::string error;
  ASSERT_TRUE(visual::ReadKittiRig(drive + "/calib", &rig, &error)) << error;
  std::vector<Stamp> stamps;
  ASSERT_TRUE(visual::ReadKittiTimestamps(drive + "/image_00/timestamps.txt", &stamps, &error)) << error;
  ASSERT_FALSE(stamps.empty());
  std::vector<visual::OxtsPacket> packets;
  for (const auto& e : fs::directory_iterator(drive + "/oxts/data")) {
    visual::OxtsPacket p;
    ASSERT_TRUE(visual::ReadOxtsPacket(e.path().string(), &p, &error)) << error;
    p.index = std::stoi(e.path().stem().string());
    packets.push_back(p);
  }
  std::sort(packets.begin(), packets.end(), [](const auto& a, const auto& b) { return a.index < b.index; });
  ASSERT_GE(packets.size(), 2u);
  const GeoReference origin{packets.front().lat, packets.front().lon, packets.front().alt};
  // Packet n at t(frame 0) + 0.01 s * n (the data set's README); the pose at a frame's time
  // linear between the two packets around it (slerp for the rotation).
  auto packet_time = [&](const visual::OxtsPacket& p) { return 0.01 * p.index; };
  const double period_s = (stamps.back() - stamps.front()).ToSeconds() / static_cast<double>(stamps.size() - 1);
  PoleExtractor extractor;
  const PoleExtractorOptions& o = extractor.options();
  const Pose T_BL_extract = Pose::FromXYZYaw(0, 0, kLidarHeightM, 0);  // as in the count test above
  struct ScanPoles {
    int frame = 0;
    Eigen::Vector2d sensor;
    std::vector<Eigen::Vector2d> poles;  // in the world (ENU of the first packet)
  };
  std::vector<ScanPoles> scans;
  for (size_t k = 0; k < stamps.size(); ++k) {
    std::vector<LidarPoint> points;
    bool found = false;
    if (!visual::ReadKittiScan(drive + "/velodyne_points/data", k, &points, &found, &error)) {
      ASSERT_FALSE(found) << error;
      continue;
    }
    const double t = (stamps[k] - stamps.front()).ToSeconds();
    const auto after = std::lower_bound(packets.begin(), packets.end(), t,
                                        [&](const visual::OxtsPacket& p, double v) { return packet_time(p) < v; });
    ASSERT_TRUE(after != packets.begin() && after != packets.end()) << "frame " << k << " outside the OXTS packets";
    const auto before = after - 1;
    ASSERT_LE(packet_time(*after) - packet_time(*before), 0.2) << "frame " << k << ": OXTS gap";
    const double f = (t - packet_time(*before)) / (packet_time(*after) - packet_time(*before));
    const Pose a = visual::OxtsPose(origin, *before), b = visual::OxtsPose(origin, *after);
    const Pose T_MB(a.rotation().slerp(f, b.rotation()), (1 - f) * a.translation() + f * b.translation());
    // The sweep motion-compensated to its stamp as `mozard import kitti-raw` does (nearest packet's twist).
    const auto& twist = f < 0.5 ? *before : *after;
    visual::DeskewKittiScan(&points, rig.T_BL, {twist.vf, twist.vl, twist.vu}, {twist.wf, twist.wl, twist.wu},
                            period_s);
    const std::vector<PoleDetection> poles = extractor.Extract(points, T_BL_extract);
    ScanPoles s;
    s.frame = static_cast<int>(k);
    const Pose T_ML = T_MB * rig.T_BL;
    s.sensor = T_ML.translation().head<2>();
    for (const auto& d : poles) s.poles.push_back((T_ML * (d.position_B - T_BL_extract.translation())).head<2>());
    scans.push_back(std::move(s));
  }
  ASSERT_EQ(scans.size(), 19u);
  // Found again, over every ordered pair of scans, and over neighbouring scans only; at 0.5 m and,
  // for comparison, at 1 m (the matching tolerance of the sequence-00 test).
  struct Count {
    int expected = 0, again = 0;
    double Share() const { return static_cast<double>(again) / std::max(1, expected); }
  };
  Count all, near, all_1m, near_1m;
  int total = 0;
  for (size_t i = 0; i < scans.size(); ++i) {
    total += static_cast<int>(scans[i].poles.size());
    Count scan;
    for (size_t j = 0; j < scans.size(); ++j) {
      if (i == j) continue;
      const bool neighbours = (i > j ? i - j : j - i) == 1;
      for (const auto& p : scans[i].poles) {
        const double range = (p - scans[j].sensor).norm();
        if (range < o.min_range_m || range > o.max_range_m) continue;
        double nearest = 1e9;
        for (const auto& q : scans[j].poles) nearest = std::min(nearest, (q - p).norm());
        const bool hit = nearest <= kRepeatM, hit_1m = nearest <= 1.0;
        ++all.expected, ++scan.expected, ++all_1m.expected, all.again += hit, scan.again += hit, all_1m.again += hit_1m;
        if (neighbours) ++near.expected, ++near_1m.expected, near.again += hit, near_1m.again += hit_1m;
      }
    }
    if (std::getenv("MOZARD_POLES_DEBUG") && i + 1 < scans.size())
      for (const auto& p : scans[i].poles) {
        double best = 1e9;
        Eigen::Vector2d d(0, 0);
        for (const auto& q : scans[i + 1].poles)
          if ((q - p).norm() < best) best = (q - p).norm(), d = q - p;
        std::printf("  %d->%d pole (%.1f, %.1f) range %.1f: nearest in next %.2f m (%.2f, %.2f)\n", scans[i].frame,
                    scans[i + 1].frame, p.x(), p.y(), (p - scans[i].sensor).norm(), best, d.x(), d.y());
      }
    std::printf("frame %3d: %2zu poles, found again in the other scans %d of %d times\n", scans[i].frame,
                scans[i].poles.size(), scan.again, scan.expected);
  }
  std::printf("2011-09-26 (motion-compensated): %d poles in 19 scans (%.1f per scan); found again within %.1f m: "
              "%.3f (%d / %d) over all pairs of scans in range, %.3f (%d / %d) in the neighbouring scan; within "
              "1 m: %.3f, %.3f\n",
              total, total / 19.0, kRepeatM, all.Share(), all.again, all.expected, near.Share(), near.again,
              near.expected, all_1m.Share(), near_1m.Share());
  const int expected = all.expected;
  const double repeat = all.Share(), near_repeat = near.Share();
  ASSERT_GT(expected, 500);
  // Floors below the figures measured on 2026-12-21 with the parameters frozen (docs/poles.md):
  // 0.231 (400 / 1734) over all pairs in range, 0.465 (152 / 327) in the neighbouring scan.
  EXPECT_GE(repeat, 0.20);
  EXPECT_GE(near_repeat, 0.40);
}

}  // namespace
}  // namespace mozard::poles
