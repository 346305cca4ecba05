// The curb detector on real KITTI scans against our labelled curbs (tests/data/curb_labels.csv,
// docs/curbstones.md "Labelled curbs"), on the same scans thinned to 32 and 16 rings, and the
// label reader's errors. Skips when ../shared/data is absent.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "mozard/curbstones/curb_labels.h"
#include "mozard/curbstones/detector.h"

namespace mozard::curbstones {
namespace {

const std::string kData = std::string(MOZARD_SHARED_DIR) + "/data";
const std::string kLabels =
    std::string(MOZARD_SOURCE_DIR) + "/plugins/curbstones/tests/data/curb_labels.csv";

// Every k-th ring of a scan in KITTI point order.
std::vector<LidarPoint> KeepEveryKthRing(const std::vector<LidarPoint>& scan, int k, int* rings) {
  std::vector<int> ring;
  *rings = ReconstructRings(scan, CurbDetectorOptions(), &ring);
  std::vector<LidarPoint> out;
  for (size_t i = 0; i < scan.size(); ++i) {
    if (ring[i] % k == 0) out.push_back(scan[i]);
  }
  return out;
}

struct SetScore {
  CurbScore score;
  int scans = 0;
};

// Detects on every labelled scan (thinned to every k-th ring) and sums the scores.
SetScore ScoreLabelledSet(const CurbDetectorOptions& options, int keep_every) {
  std::vector<LabelledScan> labels;
  std::string error;
  EXPECT_TRUE(ReadCurbLabels(kLabels, &labels, &error)) << error;
  SetScore set;
  const CurbDetector detector(options);
  for (const auto& l : labels) {
    std::vector<LidarPoint> scan;
    if (!ReadKittiScanFile(kData + "/" + l.scan, &scan, &error)) {
      ADD_FAILURE() << error;
      continue;
    }
    int rings = 0;
    scan = KeepEveryKthRing(scan, keep_every, &rings);
    std::vector<Eigen::Vector3f> curbs;
    CurbDetectionSummary summary;
    if (!detector.Detect(scan, Pose::Identity(), &curbs, &summary, &error)) {
      ADD_FAILURE() << l.scan << ": " << error;
      continue;
    }
    // The rings come from the data: a thinned scan has a k-th of them (+1: KITTI's first ring
    // is split at the start of the file).
    EXPECT_NEAR(summary.rings, (rings + keep_every - 1) / keep_every, 1) << l.scan;
    const CurbScore s = ScoreCurbDetections(l, curbs);
    std::cout << options.method << " every " << keep_every << ". ring, " << l.scan << ": "
              << s.BriefReport() << "\n";
    set.score.Add(s);
    ++set.scans;
  }
  return set;
}

bool HaveData() {
  return std::filesystem::exists(kData +
                                 "/kitti-raw-2011-09-26-part1/velodyne_points/data/0000000084.txt");
}

TEST(CurbDetectorLabelled, LinesScoreOnTheLabelledScans) {
  if (!HaveData()) GTEST_SKIP() << "no " << kData;
  const SetScore lines = ScoreLabelledSet(CurbDetectorOptions(), 1);
  ASSERT_GE(lines.scans, 11);
  std::cout << "lines: " << lines.score.BriefReport() << "\n";
  // Measured 2026-12-16 on the 11 labelled scans (docs/curbstones.md): recall 0.876, precision
  // 0.937 (the target: 0.85 / 0.85).
  EXPECT_GE(lines.score.Precision(), 0.92);
  EXPECT_GE(lines.score.Recall(), 0.86);
  // Tracking along the road is what lifts the straight lines' figures (0.781 / 0.882).
  CurbDetectorOptions straight;
  straight.track_along_road = false;
  const SetScore lines_only = ScoreLabelledSet(straight, 1);
  std::cout << "lines without tracking: " << lines_only.score.BriefReport() << "\n";
  EXPECT_GT(lines.score.Recall(), lines_only.score.Recall() + 0.08);
  EXPECT_GT(lines.score.Precision(), lines_only.score.Precision());
  // ... and it beats the previous detector (method step, its own thresholds) on both.
  CurbDetectorOptions step;
  step.method = "step";
  step.min_step_m = 0.06;
  step.max_side_slope = 0.08;
  const SetScore baseline = ScoreLabelledSet(step, 1);
  std::cout << "step: " << baseline.score.BriefReport() << "\n";
  EXPECT_GT(lines.score.Precision(), baseline.score.Precision() + 0.2);
  EXPECT_GT(lines.score.Recall(), baseline.score.Recall());
}

TEST(CurbDetectorLabelled, RingsFromTheDataAt32And16Beams) {
  if (!HaveData()) GTEST_SKIP() << "no " << kData;
  // Measured 2026-12-16 (11 scans): 32 beams recall 0.850 precision 0.938; 16 beams 0.661 /
  // 0.922 (below the 0.85 recall: at 16 beams the rings are 1.4 degrees apart, few cross
  // a low curb).
  const struct {
    int k;
    double recall, precision;
  } floors[] = {{2, 0.84, 0.92}, {4, 0.64, 0.90}};
  for (const auto& f : floors) {
    SCOPED_TRACE("every " + std::to_string(f.k) + ". ring");
    const SetScore thinned = ScoreLabelledSet(CurbDetectorOptions(), f.k);
    ASSERT_GE(thinned.scans, 11);
    std::cout << "lines, " << 64 / f.k << " beams: " << thinned.score.BriefReport() << "\n";
    EXPECT_GE(thinned.score.Precision(), f.precision);
    EXPECT_GE(thinned.score.Recall(), f.recall);
  }
}

std::string WriteFile(const std::string& name, const std::string& text) {
  const std::string path = (std::filesystem::temp_directory_path() / name).string();
  std::ofstream(path) << text;
  return path;
}

TEST(CurbLabels, ReadsPolylinesAndNamesBadLines) {
  std::vector<LabelledScan> scans;
  std::string error;
  const std::string ok =
      WriteFile("mozard_labels_ok.csv",
                "# comment\nscan,polyline,side,x_m,y_m\n"
                "a.bin,1,left,0,3\na.bin,1,left,10,3.2\n"
                "a.bin,2,right,0,-3\na.bin,2,right,5,-3\nb.txt,1,left,1,2\nb.txt,1,left,2,2\n");
  ASSERT_TRUE(ReadCurbLabels(ok, &scans, &error)) << error;
  ASSERT_EQ(scans.size(), 2u);
  ASSERT_EQ(scans[0].curbs.size(), 2u);
  EXPECT_TRUE(scans[0].curbs[0].left);
  EXPECT_EQ(scans[0].curbs[0].vertices.size(), 2u);
  EXPECT_FALSE(scans[0].curbs[1].left);

  const std::pair<std::string, std::string> bad[] = {
      {"scan,polyline,side,x_m,y_m\na.bin,1,left,0,3\n", "needs at least 2 vertices"},
      {"scan,polyline,side,x_m,y_m\na.bin,1,up,0,3\n", ":2: side must be left or right"},
      {"scan,polyline,side,x_m,y_m\na.bin,1,left,0,-3\n", ":2: a left curb vertex needs y > 0"},
      {"scan,polyline,side,x_m,y_m\na.bin,x,left,0,3\n", ":2: polyline must be an integer"},
      {"scan,polyline,side,x_m,y_m\na.bin,1,left,0\n", ":2: needs 5 comma-separated fields"},
      {"scan,side,x_m,y_m\n", ":1: header must be"},
  };
  for (const auto& [text, message] : bad) {
    const std::string path = WriteFile("mozard_labels_bad.csv", text);
    EXPECT_FALSE(ReadCurbLabels(path, &scans, &error)) << text;
    EXPECT_NE(error.find(message), std::string::npos) << error;
  }
  EXPECT_FALSE(ReadCurbLabels("/nonexistent/labels.csv", &scans, &error));
  EXPECT_NE(error.find("cannot open"), std::string::npos) << error;
}

TEST(CurbLabels, ScoreCountsSamplesAndDetectionsWithinTheLabelledStretch) {
  LabelledScan l;
  l.curbs.push_back({1, true, {{0, 3}, {10, 3}}});
  // Detections: on the curb from 0.05 to 4.05 m, one 0.25 m off (recall no, precision yes), one
  // 1 m off, one beyond the labelled stretch (not evaluated), one on the right (no label there).
  std::vector<Eigen::Vector3f> det;
  for (int i = 0; i <= 40; ++i) det.emplace_back(0.05f + 0.1f * i, 3.0f, 0.0f);
  det.emplace_back(8.0f, 3.25f, 0.0f);
  det.emplace_back(9.0f, 4.0f, 0.0f);
  det.emplace_back(12.0f, 3.0f, 0.0f);
  det.emplace_back(5.0f, -3.0f, 0.0f);
  const CurbScore s = ScoreCurbDetections(l, det);
  EXPECT_EQ(s.label_samples, 101);
  EXPECT_EQ(s.label_samples_found, 43);  // the samples 0.0 .. 4.2 m
  EXPECT_EQ(s.evaluated_detections, 41 + 2);
  EXPECT_EQ(s.correct_detections, 41 + 1);
  EXPECT_NEAR(s.Recall(), 43.0 / 101, 1e-12);
}

TEST(KittiScanFile, ReadsAsciiAndNamesTheBadLine) {
  std::vector<LidarPoint> pts;
  std::string error;
  ASSERT_TRUE(
      ReadKittiScanFile(WriteFile("mozard_scan.txt", "1 2 3 0.5\n4 5 6 0.1\n"), &pts, &error))
      << error;
  ASSERT_EQ(pts.size(), 2u);
  EXPECT_FLOAT_EQ(pts[1].y, 5.0f);
  EXPECT_FALSE(
      ReadKittiScanFile(WriteFile("mozard_scan_bad.txt", "1 2 3 0.5\n4 5\n"), &pts, &error));
  EXPECT_NE(error.find(":2: 2 columns, expected 4 ('x y z reflectance')"), std::string::npos) << error;
  EXPECT_FALSE(ReadKittiScanFile("scan.pcd", &pts, &error));
  EXPECT_NE(error.find("unknown scan format"), std::string::npos) << error;
}

}  // namespace
}  // namespace mozard::curbstones
