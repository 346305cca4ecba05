// Benchmark: visual map tracking time per 4-camera frame with ~1000 precomputed features per
// camera (the synthetic surround rig of the tests, 4000 map landmarks in the radius query), p50
// and p99 on one core, next to a baseline in the same run: global descriptor matching without the
// prior (cv::BFMatcher over all landmarks) + per-camera cv::solvePnPRansac, i.e. what tracking
// costs without the prior-guided local search. Then feature extraction per image (ORB, BRISK) on
// a real KITTI image (or a synthetic one when the data is absent).
//
//   visual_tracking_bench [frames=200] [--tracking-only]
#include <algorithm>
#include <chrono>
#include <ctime>
#include <cstdio>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "in_memory_map.h"
#include "mozard/visual/features.h"
#include "mozard/visual/map_tracker.h"
#include "mozard/visual/visual_keypoints_plugin.h"
#include "synthetic_rig.h"

namespace {

using Clock = std::chrono::steady_clock;
using namespace mozard;
using namespace mozard::visual;

struct Stats {
  double p50, p99, mean;
};

Stats Percentiles(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  double sum = 0;
  for (double x : v) sum += x;
  return {v[v.size() / 2], v[std::min(v.size() - 1, v.size() * 99 / 100)], sum / v.size()};
}

double Ms(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

// CPU time of this thread [ms]: on the shared 2-core machine the wall time includes waiting for
// the other processes; the thread's CPU time is what one core spends on the frame.
double ThreadCpuMs() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

// The baseline: match every keypoint against every landmark descriptor (no prior), then
// solvePnPRansac per camera on the undistorted points, keeping the camera with most inliers.
int BaselineTrack(const std::vector<CameraFrame>& frames, const std::vector<Camera>& cameras,
                  const std::vector<VisualLandmark>& landmarks, const cv::Mat& map_descriptors) {
  cv::BFMatcher matcher(cv::NORM_HAMMING);
  int best = 0;
  for (size_t c = 0; c < frames.size(); ++c) {
    const CameraFrame& f = frames[c];
    const cv::Mat d(static_cast<int>(f.keypoints.size()), 32, CV_8UC1,
                    const_cast<std::uint8_t*>(f.descriptors.data()));
    std::vector<std::vector<cv::DMatch>> knn;
    matcher.knnMatch(d, map_descriptors, knn, 2);
    std::vector<cv::Point3d> object;
    std::vector<cv::Point2d> image;
    for (const auto& m : knn) {
      if (m.size() < 2 || m[0].distance > 64 || m[0].distance > 0.9f * m[1].distance) continue;
      const Keypoint& kp = f.keypoints[m[0].queryIdx];
      Eigen::Vector3d b;
      if (!cameras[c].Unproject({kp.x, kp.y}, &b) || b.z() < 0.2) continue;
      const auto& p = landmarks[m[0].trainIdx].position;
      object.emplace_back(p.x(), p.y(), p.z());
      image.emplace_back(b.x() / b.z(), b.y() / b.z());
    }
    if (object.size() < 6) continue;
    cv::Mat rvec, tvec;
    std::vector<int> inliers;
    cv::solvePnPRansac(object, image, cv::Matx33d::eye(), cv::noArray(), rvec, tvec, false, 100,
                       4.0 / 360.0, 0.999, inliers, cv::SOLVEPNP_AP3P);
    best = std::max(best, static_cast<int>(inliers.size()));
  }
  return best;
}

}  // namespace

int main(int argc, char** argv) {
  cv::setNumThreads(1);
  const int frames_to_run = argc > 1 ? std::max(10, std::atoi(argv[1])) : 200;
  const bool tracking_only = argc > 2 && std::string(argv[2]) == "--tracking-only";
  const SensorRig rig = testing::SurroundRig();
  std::vector<Camera> cameras;
  for (const auto& m : rig.cameras) cameras.emplace_back(m);
  const auto landmarks = testing::StreetLandmarks(4000, 7);
  testing::InMemoryMap map;
  for (const auto& lm : landmarks) map.AddLandmark(lm);
  cv::Mat map_descriptors(static_cast<int>(landmarks.size()), 32, CV_8UC1);
  for (size_t i = 0; i < landmarks.size(); ++i)
    std::copy(landmarks[i].descriptors.begin(), landmarks[i].descriptors.end(), map_descriptors.ptr(static_cast<int>(i)));

  const MapTracker tracker(TrackerOptions(), cameras);
  VisualKeypointsPlugin plugin;
  std::string error;
  if (!plugin.SetRig(rig, &error)) {
    std::fprintf(stderr, "%s\n", error.c_str());
    return 1;
  }

  std::mt19937 rng(3);
  std::uniform_real_distribution<double> x(-15, 15), off(-0.3, 0.3), yaw(-0.3, 0.3);
  std::vector<double> track_ms, process_ms, baseline_ms, track_cpu_ms, process_cpu_ms;
  int successes = 0, total_inliers = 0, total_keypoints = 0, seeded = 0;
  for (int i = 0; i < frames_to_run; ++i) {
    const Pose truth = Pose::FromXYZRPY(x(rng), 0.5 * off(rng), 0.0, 0.0, 0.0, yaw(rng));
    std::vector<CameraFrame> frames;
    for (size_t c = 0; c < rig.cameras.size(); ++c)
      frames.push_back(testing::RenderFrame(rig.cameras[c], truth, landmarks, 1000, 0.7, 1000 * i + c));
    for (const auto& f : frames) total_keypoints += static_cast<int>(f.keypoints.size());
    PoseWithCovariance prior;
    prior.pose = truth.Boxplus((Vector6d() << off(rng), off(rng), 0.0, 0.0, 0.0, 0.2 * off(rng) / 3).finished());
    prior.covariance = Matrix6d::Zero();
    prior.covariance.diagonal() << 0.09, 0.09, 0.04, 1e-4, 1e-4, 4e-4;
    std::vector<const CameraFrame*> ptrs;
    std::vector<int> cams;
    for (size_t c = 0; c < frames.size(); ++c) {
      ptrs.push_back(&frames[c]);
      cams.push_back(static_cast<int>(c));
    }
    // The landmarks as the host hands them (radius query done before timing, as the tile cache does).
    const Eigen::Vector3d t = prior.pose.translation();
    const auto query = map.Landmarks(Disc{t.x(), t.y(), plugin.options().landmark_radius_m});

    double c0 = ThreadCpuMs();
    auto t0 = Clock::now();
    const TrackingSummary s = tracker.Track(ptrs, cams, prior, query);
    auto t1 = Clock::now();
    track_cpu_ms.push_back(ThreadCpuMs() - c0);
    track_ms.push_back(Ms(t0, t1));
    successes += s.success;
    seeded += s.seeded;
    total_inliers += s.inliers;

    plugin::Measurement m;
    m.type = plugin::MeasurementType::kCameraFrames;
    m.camera_frames = &frames;
    plugin::Prior p;
    p.valid = true;
    p.T_MB = prior;
    c0 = ThreadCpuMs();
    t0 = Clock::now();
    const plugin::FrameResult r = plugin.Process(m, p, map);
    t1 = Clock::now();
    process_cpu_ms.push_back(ThreadCpuMs() - c0);
    process_ms.push_back(Ms(t0, t1));
    (void)r;

    if (!tracking_only && i < std::min(frames_to_run, 30)) {  // the baseline is slow: fewer frames
      t0 = Clock::now();
      BaselineTrack(frames, cameras, landmarks, map_descriptors);
      t1 = Clock::now();
      baseline_ms.push_back(Ms(t0, t1));
    }
  }
  if (baseline_ms.empty()) baseline_ms.push_back(0.0);
  const Stats tr = Percentiles(track_ms), pr = Percentiles(process_ms), bl = Percentiles(baseline_ms);
  const Stats trc = Percentiles(track_cpu_ms), prc = Percentiles(process_cpu_ms);
  std::printf("visual map tracking, 4 cameras x %.0f keypoints, %zu landmarks in the query, %d frames, 1 thread\n",
              total_keypoints / (4.0 * frames_to_run), landmarks.size(), frames_to_run);
  std::printf("  %-52s p50 %7.2f ms  p99 %7.2f ms  mean %7.2f ms  (target <= 5 ms)\n",
              "MapTracker::Track, thread CPU time", trc.p50, trc.p99, trc.mean);
  std::printf("  %-52s p50 %7.2f ms  p99 %7.2f ms  mean %7.2f ms\n",
              "MapTracker::Track, wall time", tr.p50, tr.p99, tr.mean);
  std::printf("  %-52s p50 %7.2f ms  p99 %7.2f ms  mean %7.2f ms\n",
              "plugin Process (+ query, constraints), CPU time", prc.p50, prc.p99, prc.mean);
  std::printf("  %-52s p50 %7.2f ms  p99 %7.2f ms  mean %7.2f ms\n",
              "plugin Process (+ query, constraints), wall time", pr.p50, pr.p99, pr.mean);
  std::printf("  %-52s p50 %7.2f ms  p99 %7.2f ms  mean %7.2f ms  (%zu frames, wall)\n",
              "baseline: BFMatcher global + solvePnPRansac/camera", bl.p50, bl.p99, bl.mean, baseline_ms.size());
  std::printf("  paper (VIZARD map tracking, Xeon E3-1505M): 27-48 ms\n");
  std::printf("  localized %d/%d frames (%d seeded), %.0f inliers per frame\n", successes, frames_to_run,
              seeded, static_cast<double>(total_inliers) / frames_to_run);

  if (tracking_only) return 0;
  // Feature extraction per image.
  GrayImage image;
  const std::string kitti = std::string(MOZARD_SHARED_DIR) +
                            "/data/kitti-raw-2011-09-26-part1/image_00/data/0000000010.png";
  std::string source = "KITTI raw 1392x512";
  if (!std::filesystem::exists(kitti) || !ReadGrayImage(kitti, &image, &error)) {
    source = "synthetic noise 1280x960";
    image.width = 1280;
    image.height = 960;
    image.pixels.resize(1280 * 960);
    cv::Mat mat(960, 1280, CV_8UC1, image.pixels.data());
    cv::randu(mat, 0, 255);
    cv::GaussianBlur(mat, mat, {5, 5}, 1.5);
  }
  std::printf("feature extraction per image (%s), 1 thread\n", source.c_str());
  for (const std::string detector : {"orb", "brisk"}) {
    for (int n : {1000, 2000}) {
      FeatureOptions fo;
      fo.detector = detector;
      fo.max_features = n;
      const FeatureExtractor extractor(fo);
      std::vector<double> ms, cpu;
      CameraFrame f;
      f.camera = "cam";
      for (int i = 0; i < 20; ++i) {
        const double c0 = ThreadCpuMs();
        const auto t0 = Clock::now();
        extractor.Extract(image, &f, &error);
        ms.push_back(Ms(t0, Clock::now()));
        cpu.push_back(ThreadCpuMs() - c0);
      }
      const Stats s = Percentiles(ms), c = Percentiles(cpu);
      std::printf("  %-6s max %-5d -> %5zu keypoints   CPU p50 %7.2f ms  p99 %7.2f ms   wall p50 %7.2f ms\n",
                  detector.c_str(), n, f.keypoints.size(), c.p50, c.p99, s.p50);
    }
  }
  return 0;
}
