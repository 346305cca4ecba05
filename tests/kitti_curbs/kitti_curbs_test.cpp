// The curb loop on a real drive (issue 13, part 4), through the commands a user runs (the real
// binaries; docs/evaluation.md, "Curbs on a real drive (KITTI 2011-09-26)"):
//
//   mozard import kitti-raw DRIVE --out map   --every 2 --offset 0   (even frames: 10 scans)
//   mozard import kitti-raw DRIVE --out query --every 2 --offset 1   (odd frames: 9 scans)
//   mozard detect-curbs --session map ; mozard detect-curbs --session query
//   mozard-map create M --geo <the sessions' geo-reference>
//   mozard-map add-session M map --plugins curbstones[,visual_keypoints] --config kitti_curbs.yaml
//   mozard replay --map M --session query --plugins curbstones[,visual_keypoints] --config ...
//                 --out EST.tum --frames FRAMES.jsonl
//   mozard eval --estimate EST.tum --reference query/ground_truth.tum --frames FRAMES.jsonl
//               --interpolate 0.25 --hold 0.3
//
// Figures per query scan from FRAMES.jsonl: was the curb alignment accepted, and the planar and
// lateral error of the pose after that frame against the OXTS pose interpolated at its stamp.
// The curbs-only loop once more with the scans as recorded (--no-deskew). In-process, the curb
// plugin alone from the OXTS pose on the same map (its correction is then
// its error). MOZARD_KITTI_CURBS_PNG=FILE renders the top-down picture (map curbs, the query's
// curbs at the estimated poses, the OXTS trajectory).
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <fstream>
#include <iomanip>
#include <map>
#include <sstream>

#include <sys/wait.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "mozard/core/session.h"
#include "mozard/plugin.h"
#include "mozard/curbstones/bspline.h"
#include "mozard/mapdb/map_store.h"
#include "mozard/plugin_registry.h"
#include "mozard/server/localizer.h"
#include "mozard/visual/kitti_raw.h"
#include "mozard/visual/map_builder.h"

namespace mozard {
namespace {

namespace fs = std::filesystem;
const std::string kDrive = std::string(MOZARD_SHARED_DIR) + "/data/kitti-raw-2011-09-26-part1";
const std::string kConfig = std::string(MOZARD_SOURCE_DIR) + "/tests/kitti_curbs/kitti_curbs.yaml";
const std::string kConfigPmin08 = std::string(MOZARD_SOURCE_DIR) + "/tests/kitti_curbs/kitti_curbs_pmin08.yaml";

double Median(std::vector<double> v) {
  if (v.empty()) return std::numeric_limits<double>::infinity();
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

double Max(const std::vector<double>& v) {
  return v.empty() ? std::numeric_limits<double>::infinity() : *std::max_element(v.begin(), v.end());
}

struct QueryScan {
  Stamp stamp;
  bool accepted = false;
  bool has_pose = false;
  Pose T_MB;
  std::string reason;
  double planar = -1, lateral = -1;
};

struct RunFigures {
  std::vector<QueryScan> scans;
  std::vector<double> planar, lateral;  ///< of the accepted scans
  std::vector<double> all_planar, all_lateral;  ///< of every query scan with a pose
  int camera_frames = 0, camera_localized = 0;
  int accepted() const { return static_cast<int>(planar.size()); }
  std::string Report(const std::string& name) const {
    std::ostringstream s;
    s << name << ": curb alignment accepted " << accepted() << "/" << scans.size() << " query scans";
    if (!planar.empty())
      s << ", planar median " << Median(planar) << " m (max " << Max(planar) << "), lateral median "
        << Median(lateral) << " m (max " << Max(lateral) << ")";
    if (!all_planar.empty())
      s << "; pose at all " << all_planar.size() << " scans: planar median " << Median(all_planar)
        << " m (max " << Max(all_planar) << "), lateral median " << Median(all_lateral) << " m (max "
        << Max(all_lateral) << ")";
    if (camera_frames) s << "; camera frames localized " << camera_localized << "/" << camera_frames;
    return s.str();
  }
};

/// Runs a command line; its output goes to `log` (appended). Returns the exit code.
int Sh(const std::string& command, const fs::path& log) {
  const std::string full = command + " >>" + log.string() + " 2>&1";
  std::cout << "$ " << command << "\n";
  const int status = std::system(full.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

std::string Q(const fs::path& p) { return "'" + p.string() + "'"; }

/// The curb frames of FRAMES.jsonl (`mozard replay --frames`), with their errors against OXTS.
void ReadFrames(const fs::path& frames_path, const session::SessionReader& query, RunFigures* figures) {
  std::ifstream in(frames_path);
  ASSERT_TRUE(in) << frames_path;
  std::string line;
  const auto& truth = query.ground_truth();
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    const nlohmann::json j = nlohmann::json::parse(line);
    const std::string type = j.at("type");
    if (type == "camera_frames") {
      ++figures->camera_frames;
      figures->camera_localized += j.at("localized").get<bool>();
      continue;
    }
    if (type != "curbs") continue;
    QueryScan q;
    q.stamp = Stamp(j.at("stamp").get<std::int64_t>());
    if (j.contains("plugins") && j["plugins"].contains("curbstones")) {
      q.accepted = j["plugins"]["curbstones"].at("accepted").get<bool>();
      q.reason = j["plugins"]["curbstones"].value("reason", "");
    }
    q.has_pose = !j.at("T_MB").is_null();
    if (q.has_pose) {
      const auto& t = j["T_MB"]["t"];
      const auto& r = j["T_MB"]["q"];
      q.T_MB = Pose(Eigen::Quaterniond(r[3].get<double>(), r[0].get<double>(), r[1].get<double>(), r[2].get<double>())
                        .normalized(),
                    Eigen::Vector3d(t[0].get<double>(), t[1].get<double>(), t[2].get<double>()));
    }
    Pose T_true;
    if (q.has_pose && visual::InterpolatePose(truth, q.stamp, 0.25, &T_true)) {
      const Eigen::Vector3d d = q.T_MB.translation() - T_true.translation();
      q.planar = d.head<2>().norm();
      q.lateral = std::abs((T_true.rotation().conjugate() * d).y());
      figures->all_planar.push_back(q.planar);
      figures->all_lateral.push_back(q.lateral);
      if (q.accepted) {
        figures->planar.push_back(q.planar);
        figures->lateral.push_back(q.lateral);
      }
    }
    std::cout << "  scan " << q.stamp.ns << " [" << j.at("state").get<std::string>() << "] "
              << (q.accepted ? "accepted" : "rejected") << " planar " << q.planar << " lateral " << q.lateral
              << ": " << q.reason << "\n";
    figures->scans.push_back(q);
  }
}

/// The curb plugin alone on each query scan with the OXTS pose as its prior (sigma 0.3 m, 2 deg):
/// the correction it proposes is then its error. Separates the map and the alignment from the
/// estimator (odometry, GNSS initialization, the graph).
void TrackFromOxts(const mapdb::MapStore& store, const session::SessionReader& query, RunFigures* figures) {
  std::string error;
  server::LocalizerConfig config;
  ASSERT_TRUE(server::LoadLocalizerConfig(kConfig, {"curbstones"}, &config, &error)) << error;
  plugin::PluginHandle plugin = plugin::CreatePlugin("curbstones", "", &error);
  ASSERT_TRUE(plugin) << error;
  ASSERT_TRUE(plugin->Configure(*config.plugins.at(0).options, &error)) << error;
  ASSERT_TRUE(plugin->SetRig(query.info().rig, &error)) << error;
  const mapdb::StoreMapAccess access(&store);
  for (Stamp stamp : query.curb_stamps()) {
    CurbObservation obs;
    ASSERT_TRUE(query.ReadCurbs(stamp, &obs, &error)) << error;
    Pose T_true;
    ASSERT_TRUE(visual::InterpolatePose(query.ground_truth(), stamp, 0.25, &T_true));
    plugin::Prior prior;
    prior.valid = true;
    prior.stamp = stamp;
    prior.T_MB.pose = T_true;
    prior.T_MB.covariance = Matrix6d::Zero();
    prior.T_MB.covariance.diagonal() << 0.09, 0.09, 0.04, 1e-4, 1e-4, std::pow(2 * M_PI / 180, 2);
    plugin::Measurement m;
    m.type = plugin::MeasurementType::kCurbs;
    m.stamp = stamp;
    m.curbs = &obs;
    const plugin::FrameResult r = plugin->Process(m, prior, access);
    QueryScan q;
    q.stamp = stamp;
    q.accepted = r.accepted;
    q.reason = r.reason;
    q.has_pose = true;
    auto stat = [&](const char* key) {
      const auto it = r.stats.find(key);
      return it == r.stats.end() ? 0.0 : it->second;
    };
    const double cx = stat("correction_x_m"), cy = stat("correction_y_m");
    q.planar = std::hypot(cx, cy);
    q.lateral = std::abs(cy);
    if (q.accepted) {
      figures->planar.push_back(q.planar);
      figures->lateral.push_back(q.lateral);
    }
    std::cout << "  from OXTS: scan " << stamp.ns << " " << (q.accepted ? "accepted" : "rejected")
              << " score " << stat("score") << " correction x " << cx << " y " << cy << " yaw "
              << stat("correction_yaw_deg") << " deg, " << stat("input_points") << " input / "
              << stat("map_points") << " map points: " << r.reason << "\n";
    figures->scans.push_back(q);
  }
}

/// Top-down picture in M: map curbs (white), the query's detected curbs at the estimated pose
/// (green: alignment accepted, red: rejected), the OXTS trajectory (blue line) with the query
/// scans' estimated positions (yellow), 10 px per metre, grid 10 m, north up.
void Render(const std::string& path, const mapdb::MapStore& store, const session::SessionReader& query,
            const RunFigures& run) {
  const auto& truth = query.ground_truth();
  Eigen::Vector2d lo(1e9, 1e9), hi(-1e9, -1e9);
  for (const auto& p : truth) {
    lo = lo.cwiseMin(p.pose.translation().head<2>());
    hi = hi.cwiseMax(p.pose.translation().head<2>());
  }
  lo -= Eigen::Vector2d(25, 25);
  hi += Eigen::Vector2d(25, 25);
  const double scale = 10.0;
  const int width = static_cast<int>((hi.x() - lo.x()) * scale), height = static_cast<int>((hi.y() - lo.y()) * scale);
  cv::Mat image(height, width, CV_8UC3, cv::Scalar(20, 20, 20));
  auto px = [&](double x, double y) {
    return cv::Point(static_cast<int>((x - lo.x()) * scale), static_cast<int>((hi.y() - y) * scale));
  };
  for (double x = std::ceil(lo.x() / 10) * 10; x < hi.x(); x += 10)
    cv::line(image, px(x, lo.y()), px(x, hi.y()), cv::Scalar(45, 45, 45));
  for (double y = std::ceil(lo.y() / 10) * 10; y < hi.y(); y += 10)
    cv::line(image, px(lo.x(), y), px(hi.x(), y), cv::Scalar(45, 45, 45));
  const mapdb::StoreMapAccess access(&store);
  const Eigen::Vector2d c = 0.5 * (lo + hi);
  const Disc disc{c.x(), c.y(), 0.5 * (hi - lo).norm()};
  std::vector<Eigen::Vector3f> map_points;
  curbstones::SplineSampler sampler;
  sampler.Sample(access.CurbSplines(disc), disc, &map_points);
  curbstones::ClipPoints(access.CurbPointSets(disc), disc, &map_points);
  for (const auto& p : map_points) cv::circle(image, px(p.x(), p.y()), 1, cv::Scalar(230, 230, 230), -1);
  std::string error;
  for (const QueryScan& q : run.scans) {
    if (!q.has_pose) continue;
    CurbObservation obs;
    if (!query.ReadCurbs(q.stamp, &obs, &error)) continue;
    const cv::Scalar colour = q.accepted ? cv::Scalar(60, 220, 60) : cv::Scalar(60, 60, 230);
    for (const auto& p : obs.points_B) {
      const Eigen::Vector3d m = q.T_MB * p.cast<double>();
      image.at<cv::Vec3b>(std::clamp(px(m.x(), m.y()).y, 0, height - 1),
                          std::clamp(px(m.x(), m.y()).x, 0, width - 1)) =
          cv::Vec3b(static_cast<uchar>(colour[0]), static_cast<uchar>(colour[1]), static_cast<uchar>(colour[2]));
    }
  }
  for (size_t i = 1; i < truth.size(); ++i)
    cv::line(image, px(truth[i - 1].pose.translation().x(), truth[i - 1].pose.translation().y()),
             px(truth[i].pose.translation().x(), truth[i].pose.translation().y()), cv::Scalar(255, 140, 40), 2);
  for (const QueryScan& q : run.scans)
    if (q.has_pose) cv::circle(image, px(q.T_MB.translation().x(), q.T_MB.translation().y()), 4, cv::Scalar(0, 230, 255), 2);
  cv::putText(image, "KITTI 2011-09-26: white map curbs (10 even-frame scans, OXTS poses); query curbs at the",
              {10, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(255, 255, 255));
  cv::putText(image, "estimated pose: green accepted, red rejected; blue OXTS path; yellow estimates; grid 10 m, north up",
              {10, 40}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(255, 255, 255));
  cv::imwrite(path, image, {cv::IMWRITE_PNG_COMPRESSION, 9});
  std::cout << "wrote " << path << "\n";
}

TEST(KittiCurbs, CurbMapFromTheEvenScansTracksTheOddScans) {
  if (!fs::exists(kDrive + "/velodyne_points/data")) GTEST_SKIP() << "KITTI data absent: " << kDrive;
  const fs::path tmp = fs::temp_directory_path() / ("mozard_kitti_curbs_" + std::to_string(::getpid()));
  fs::remove_all(tmp);
  fs::create_directories(tmp);
  const fs::path log = tmp / "commands.log";
  const std::string mozard = MOZARD_EXE, mozard_map = MOZARD_MAP_EXE, config = Q(kConfig);
  std::string error;

  // 1. Import (images, scans, OXTS) and curb detection.
  ASSERT_EQ(Sh(mozard + " import kitti-raw " + Q(kDrive) + " --out " + Q(tmp / "map") + " --every 2 --offset 0", log), 0);
  ASSERT_EQ(Sh(mozard + " import kitti-raw " + Q(kDrive) + " --out " + Q(tmp / "query") + " --every 2 --offset 1", log), 0);
  ASSERT_EQ(Sh(mozard + " detect-curbs --session " + Q(tmp / "map"), log), 0);
  ASSERT_EQ(Sh(mozard + " detect-curbs --session " + Q(tmp / "query"), log), 0);
  session::SessionReader map_session, query;
  ASSERT_TRUE(map_session.Open((tmp / "map").string(), &error)) << error;
  ASSERT_TRUE(query.Open((tmp / "query").string(), &error)) << error;
  EXPECT_EQ(map_session.lidar_stamps().size(), 10u);
  EXPECT_EQ(map_session.curb_stamps().size(), 10u);
  ASSERT_EQ(query.curb_stamps().size(), 9u);
  ASSERT_TRUE(map_session.info().geo_reference.has_value());
  std::ostringstream geo;
  geo << std::setprecision(17) << map_session.info().geo_reference->latitude_deg << " "
      << map_session.info().geo_reference->longitude_deg << " " << map_session.info().geo_reference->altitude_m;

  // 2. Curbs alone (+ odometry; GNSS only to initialize) and curbs + visual keypoints, each with
  // the default config and, as an experiment (not a default), with P_min lowered to 0.8.
  const char* names[2] = {"curbs", "both"};
  const char* plugins[2] = {"curbstones", "curbstones,visual_keypoints"};
  for (int i = 0; i < 2; ++i) {
    const fs::path map = tmp / (std::string(names[i]) + ".mzmap");
    ASSERT_EQ(Sh(mozard_map + " create " + Q(map) + " --geo " + geo.str(), log), 0);
    ASSERT_EQ(Sh(mozard_map + " add-session " + Q(map) + " " + Q(tmp / "map") + " --plugins " + plugins[i] +
                     " --config " + config, log), 0);
  }
  RunFigures runs[4];
  for (int k = 0; k < 4; ++k) {
    const int i = k % 2;
    const std::string run = std::string(names[i]) + (k < 2 ? "" : "_pmin08");
    const fs::path map = tmp / (std::string(names[i]) + ".mzmap");
    const std::string run_config = k < 2 ? config : Q(kConfigPmin08);
    const fs::path est = tmp / (run + ".tum"), frames = tmp / (run + ".jsonl");
    ASSERT_EQ(Sh(mozard + " replay --map " + Q(map) + " --session " + Q(tmp / "query") + " --plugins " + plugins[i] +
                     " --config " + run_config + " --out " + Q(est) + " --frames " + Q(frames), log), 0);
    ASSERT_EQ(Sh(mozard + " eval --estimate " + Q(est) + " --reference " + Q(tmp / "query" / "ground_truth.tum") +
                     " --frames " + Q(frames) + " --interpolate 0.25 --hold 0.3", log), 0);
    std::cout << run << ":\n";
    ReadFrames(frames, query, &runs[k]);
  }
  const RunFigures& curbs = runs[0];
  const RunFigures& both = runs[1];
  std::cout << curbs.Report("KITTI curbs alone") << "\n" << both.Report("KITTI curbs + visual") << "\n"
            << runs[2].Report("KITTI curbs alone, P_min 0.8 (experiment)") << "\n"
            << runs[3].Report("KITTI curbs + visual, P_min 0.8 (experiment)") << "\n";

  // The same curbs-only loop with the scans as recorded (`--no-deskew`), for comparison.
  RunFigures raw;
  {
    for (const char* name : {"map_raw", "query_raw"})
      ASSERT_EQ(Sh(mozard + " import kitti-raw " + Q(kDrive) + " --out " + Q(tmp / name) + " --every 2 --offset " +
                       (std::string(name) == "map_raw" ? "0" : "1") + " --no-deskew && " + mozard +
                       " detect-curbs --session " + Q(tmp / name), log), 0);
    const fs::path map = tmp / "curbs_raw.mzmap";
    ASSERT_EQ(Sh(mozard_map + " create " + Q(map) + " --geo " + geo.str() + " && " + mozard_map + " add-session " +
                     Q(map) + " " + Q(tmp / "map_raw") + " --plugins curbstones --config " + config, log), 0);
    ASSERT_EQ(Sh(mozard + " replay --map " + Q(map) + " --session " + Q(tmp / "query_raw") +
                     " --plugins curbstones --config " + config + " --frames " + Q(tmp / "curbs_raw.jsonl"), log), 0);
    std::cout << "curbs_raw:\n";
    ReadFrames(tmp / "curbs_raw.jsonl", query, &raw);
    std::cout << raw.Report("KITTI curbs alone, scans not motion-compensated") << "\n";
  }

  // 3. The curb plugin alone from the OXTS pose, on the curb map.
  mapdb::MapStore curb_map;
  ASSERT_TRUE(curb_map.Open((tmp / "curbs.mzmap").string(), mapdb::OpenMode::kReadOnly, &error)) << error;
  RunFigures oxts;
  TrackFromOxts(curb_map, query, &oxts);
  std::cout << oxts.Report("KITTI curbs, plugin alone from the OXTS pose (error = its correction)") << "\n";
  {
    std::ifstream l(log);
    std::cout << "---- command output ----\n" << l.rdbuf() << "------------------------\n";
  }
  if (const char* png = std::getenv("MOZARD_KITTI_CURBS_PNG")) Render(png, curb_map, query, curbs);

  // The target (>= 80 % of the query scans accepted, lateral median <= 0.10 m), measured
  // 2026-12-16 after the line detector and the thresholds in metres: 8 of 9 accepted, lateral
  // median 0.025 m curbs alone (docs/evaluation.md, "Curbs on a real drive").
  EXPECT_EQ(curbs.scans.size(), 9u);
  EXPECT_GE(curbs.accepted(), 8);  // 8 / 9 = 89 % >= 80 %
  EXPECT_LE(Median(curbs.lateral), 0.10);
  EXPECT_LE(Median(curbs.planar), 0.35);  // along the road the curbs say little
  EXPECT_EQ(oxts.scans.size(), 9u);
  EXPECT_GE(oxts.accepted(), 8);
  EXPECT_LE(Median(oxts.lateral), 0.10);
  EXPECT_EQ(both.scans.size(), 9u);
  EXPECT_GE(both.accepted(), 6);
  // The visual sanity check against the prior (docs/visual.md, tracking step 4) refuses the few
  // camera frames whose tracked pose jumps from the curb-anchored prior: measured 2026-12-21,
  // 56/63 frames localized instead of 60 (recall 95.2 instead of 99.5 %), planar p90 0.087
  // instead of 0.155 m, the largest error 0.19 instead of 0.59 m, no pose 0.5 m off laterally
  // instead of one.
  EXPECT_GE(both.camera_localized, 45);
  EXPECT_LE(Median(both.all_lateral), 0.05);
  EXPECT_LT(Max(both.all_lateral), 0.5) << "a pose in the wrong lane";
  EXPECT_GE(runs[2].accepted(), 8);  // P_min 0.8: nothing more to gain since the new detector
  EXPECT_LE(Median(runs[2].lateral), 0.10);
  EXPECT_GE(runs[3].accepted(), 6);
  EXPECT_LE(Median(runs[3].lateral), 0.05);
  EXPECT_EQ(raw.scans.size(), 9u);
  EXPECT_GE(raw.accepted(), 7);
  EXPECT_LE(Median(raw.lateral), 0.10);
  fs::remove_all(tmp);
}

}  // namespace
}  // namespace mozard
