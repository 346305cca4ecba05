// The KITTI experiment through the real path: `mozard-map add-session` (mapdb::AddSessionToMap
// with the visual_keypoints plugin as builder, into an SQLite map file) for the even frames, then
// `mozard replay` (server::RunReplay: collator, Localizer initialized from GNSS, pose graph with
// odometry and the plugin's reprojection factors) for the odd frames. Recall and median position
// error against OXTS over the camera frames.
#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <map>

#include <gtest/gtest.h>

#include "mozard/core/session.h"
#include "mozard/mapdb/add_session.h"
#include "mozard/mapdb/map_store.h"
#include "mozard/server/replay.h"
#include "mozard/visual/kitti_raw.h"
#include "mozard/visual/map_builder.h"
#include "mozard/visual/visual_keypoints_plugin.h"

namespace mozard::visual {
namespace {

namespace fs = std::filesystem;
const std::string kDrive = std::string(MOZARD_SHARED_DIR) + "/data/kitti-raw-2011-09-26-part1";
// The drive starts creeping (0.4 m over the first four fixes), so the default heading from motion
// initializes ~1 s in (91.7 % of the camera frames from the first one); this test is about the
// visual tracking, so it initializes from the map vertex (the map is the same drive's).
const char* kPluginYaml =
    "localizer: {estimator: {init_heading: map_vertex}}\n"
    "plugins:\n  visual_keypoints:\n    features:\n      max_features: 2000\n";

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

TEST(KittiVisualReplay, MapStoreAndHostLocalizeTheOddFrames) {
  if (!fs::exists(kDrive + "/image_00/data")) GTEST_SKIP() << "KITTI data absent: " << kDrive;
  const fs::path tmp = fs::temp_directory_path() / ("mozard_kitti_replay_" + std::to_string(::getpid()));
  fs::remove_all(tmp);
  std::string error;
  KittiImportSummary import_summary;
  ASSERT_TRUE(ImportKittiRaw({kDrive, (tmp / "map").string(), "kitti-even", 2, 0}, &import_summary, &error))
      << error;
  ASSERT_TRUE(ImportKittiRaw({kDrive, (tmp / "query").string(), "kitti-odd", 2, 1}, &import_summary, &error))
      << error;
  session::SessionReader map_session, query_session;
  ASSERT_TRUE(map_session.Open((tmp / "map").string(), &error)) << error;
  ASSERT_TRUE(query_session.Open((tmp / "query").string(), &error)) << error;

  // 1. mozard-map add-session: the even frames with their OXTS poses.
  mapdb::MapStore store;
  mapdb::MapCreateOptions create;
  create.geo_reference = map_session.info().geo_reference;
  create.name = "kitti";
  ASSERT_TRUE(store.Create((tmp / "map.mzmap").string(), create, &error)) << error;
  VisualKeypointsPlugin builder;
  VisualKeypointsOptions options;
  options.features.max_features = 2000;
  ASSERT_TRUE(builder.SetOptions(options, &error)) << error;
  mapdb::AddSessionSummary added;
  ASSERT_TRUE(mapdb::AddSessionToMap(store, map_session, map_session.ground_truth(), {&builder},
                                     mapdb::AddSessionOptions(), &added, &error))
      << error;
  std::cout << "add-session: " << added.BriefReport() << "; " << builder.last_build_summary().BriefReport()
            << "\n";
  ASSERT_GT(added.elements, 500);

  // 2. mozard replay of the odd frames against the map, with only this plugin (VIZARD mode), with
  //    the default graph cost (one pose constraint per frame) and with one factor per inlier.
  for (const std::string cost : {"pose", "reprojection"}) {
    SCOPED_TRACE("graph cost " + cost);
    server::LocalizerConfig config;
    const std::string yaml = std::string(kPluginYaml) + "    graph: {cost: " + cost + "}\n";
    ASSERT_TRUE(server::ParseLocalizerConfig(yaml, "kitti.yaml", {"visual_keypoints"}, &config, &error))
        << error;
    server::ReplayOptions replay;
    replay.session_dir = (tmp / "query").string();
    replay.plugins = {"visual_keypoints"};
    const mapdb::StoreMapAccess access(&store);
    int camera_frames = 0, localized = 0;
    std::vector<double> errors, planar_errors, frame_ms, graph_ms, plugin_ms;
    std::map<std::string, std::vector<double>> stage_ms;  // the plugin's stage times
    server::ReplaySummary summary;
    const auto& truth = query_session.ground_truth();
    ASSERT_TRUE(server::RunReplay(
        replay, config, access, &summary, &error, [&](const server::FrameReport& report) {
          if (report.type != plugin::MeasurementType::kCameraFrames) return;
          ++camera_frames;
          frame_ms.push_back(report.total_ms);
          graph_ms.push_back(report.graph.solve_ms + report.graph.covariance_ms);
          for (const auto& p : report.plugins) {
            plugin_ms.push_back(p.milliseconds);
            for (const char* key : {"extract_wall_ms", "query_cpu_ms", "after_extraction_cpu_ms"})
              if (p.stats.count(key)) stage_ms[key].push_back(p.stats.at(key));
          }
          Pose T_true;
          const bool has_truth = InterpolatePose(truth, report.stamp, 0.25, &T_true);
          if (std::getenv("MOZARD_KITTI_FRAMES") && has_truth && report.has_pose) {  // one line per frame
            std::cout << "  frame " << report.stamp.ToSeconds() << (report.localized ? " " : " NOT localized ")
                      << "planar " << (report.T_MB.pose.translation() - T_true.translation()).head<2>().norm();
            for (const auto& p : report.plugins)
              std::cout << " " << p.plugin << ": " << p.reason
                        << (p.stats.count("prior_chi2") ? " chi2 " + std::to_string(p.stats.at("prior_chi2")) : "");
            std::cout << "\n";
          }
          if (!report.localized || !report.has_pose) return;
          ++localized;
          if (has_truth) {
            errors.push_back((report.T_MB.pose.translation() - T_true.translation()).norm());
            planar_errors.push_back((report.T_MB.pose.translation() - T_true.translation()).head<2>().norm());
          }
        }))
        << error;
    std::sort(errors.begin(), errors.end());
    std::sort(planar_errors.begin(), planar_errors.end());
    const double median = errors.empty() ? 1e9 : errors[errors.size() / 2];
    const double planar_median = planar_errors.empty() ? 1e9 : planar_errors[planar_errors.size() / 2];
    const double recall = camera_frames ? static_cast<double>(localized) / camera_frames : 0.0;
    std::cout << "replay: " << summary.BriefReport() << "\nKITTI visual (replay, graph cost " << cost
              << "): " << localized << "/"
              << camera_frames << " camera frames localized (recall " << 100 * recall
              << " %), median position error " << median << " m, planar " << planar_median
              << " m; per camera frame (wall, median): " << Median(frame_ms) << " ms, plugin "
              << Median(plugin_ms) << " ms, graph " << Median(graph_ms) << " ms; plugin stages:";
    for (const auto& [key, v] : stage_ms) std::cout << " " << key << " " << Median(v);
    std::cout << "\n";
    EXPECT_GE(camera_frames, 55);
    EXPECT_GE(recall, 0.95);
    EXPECT_LE(median, 0.3);
    EXPECT_LE(planar_median, 0.05);
  }
  fs::remove_all(tmp);
}

}  // namespace
}  // namespace mozard::visual
