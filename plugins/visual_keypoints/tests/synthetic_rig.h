#pragma once
// A synthetic surround-view rig and landmark field for the tracker tests and the benchmark:
// four equidistant fisheye cameras (front, left, rear, right), landmarks on the walls of a street,
// keypoints from projecting them with the true pose (plus pixel noise) and clutter keypoints.

#include <random>
#include <vector>

#include "mozard/map_elements.h"
#include "mozard/measurements.h"
#include "mozard/rig.h"

namespace mozard::visual::testing {

inline SensorRig SurroundRig() {
  SensorRig rig;
  const char* names[4] = {"front", "left", "rear", "right"};
  for (int i = 0; i < 4; ++i) {
    CameraModel m;
    m.name = names[i];
    m.type = CameraModel::Type::kEquidistant;
    m.width = 1280;
    m.height = 960;
    m.fx = m.fy = 360.0;
    m.cx = 640.0;
    m.cy = 480.0;
    m.distortion = {0.04, -0.01, 0.003, -0.0008};
    // Camera looks along +z; body x forward, y left, z up. Optical axis yawed by i * 90 degrees.
    const Eigen::Matrix3d R_base = (Eigen::Matrix3d() << 0, 0, 1, -1, 0, 0, 0, -1, 0).finished();
    const Eigen::Matrix3d R_yaw =
        Eigen::AngleAxisd(i * M_PI / 2.0, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    const Eigen::Vector3d t = R_yaw * Eigen::Vector3d(1.0, 0, 0) + Eigen::Vector3d(0.5, 0, 1.5);
    m.T_BC = Pose(Eigen::Quaterniond(R_yaw * R_base), t);
    rig.cameras.push_back(m);
  }
  return rig;
}

/// Landmarks on both sides of a straight street along x (walls at y = +-8 m, heights 0-8 m) and
/// scattered ahead/behind, with random 32-byte descriptors.
inline std::vector<VisualLandmark> StreetLandmarks(int count, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> along(-40, 40), height(0.2, 8.0), side(0, 1), jitter(-1, 1);
  std::uniform_int_distribution<int> byte(0, 255);
  std::vector<VisualLandmark> landmarks;
  for (int i = 0; i < count; ++i) {
    VisualLandmark lm;
    lm.id = LandmarkId(i);
    const double s = side(rng);
    if (s < 0.8) {
      lm.position = {along(rng), (s < 0.4 ? 8.0 : -8.0) + jitter(rng), height(rng)};
    } else {
      lm.position = {(s < 0.9 ? 30.0 : -30.0) + 5 * jitter(rng), 7 * jitter(rng), height(rng)};
    }
    lm.descriptor_bytes = 32;
    lm.descriptors.resize(32);
    for (auto& b : lm.descriptors) b = static_cast<std::uint8_t>(byte(rng));
    lm.observation_count = 3;
    landmarks.push_back(lm);
  }
  return landmarks;
}

/// Keypoints of one camera at the true pose: every visible landmark (descriptor with a few bits
/// flipped, pixel noise), then clutter keypoints with random descriptors up to `clutter` total.
inline CameraFrame RenderFrame(const CameraModel& model, const Pose& T_MB,
                               const std::vector<VisualLandmark>& landmarks, int total, double noise_px,
                               unsigned seed);

}  // namespace mozard::visual::testing

#include "mozard/visual/camera.h"

namespace mozard::visual::testing {

inline CameraFrame RenderFrame(const CameraModel& model, const Pose& T_MB,
                               const std::vector<VisualLandmark>& landmarks, int total, double noise_px,
                               unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_px);
  std::uniform_int_distribution<int> bit(0, 255);
  std::uniform_real_distribution<double> u(0, model.width - 1), v(0, model.height - 1);
  const Camera camera(model);
  const Pose T_CM = model.T_BC.inverse() * T_MB.inverse();
  CameraFrame frame;
  frame.camera = model.name;
  frame.descriptor_bytes = 32;
  for (const auto& lm : landmarks) {
    if (static_cast<int>(frame.keypoints.size()) >= total) break;
    const Eigen::Vector3d p_C = T_CM * lm.position;
    Eigen::Vector2d uv;
    if (p_C.z() < 0.3 || !camera.Project(p_C, &uv) || !camera.InImage(uv, 2)) continue;
    Keypoint kp;
    kp.x = static_cast<float>(uv.x() + noise(rng));
    kp.y = static_cast<float>(uv.y() + noise(rng));
    kp.size = 31;
    frame.keypoints.push_back(kp);
    std::vector<std::uint8_t> d = lm.descriptors;
    for (int k = 0; k < 6; ++k) d[bit(rng) % 32] ^= static_cast<std::uint8_t>(1u << (bit(rng) % 8));
    frame.descriptors.insert(frame.descriptors.end(), d.begin(), d.end());
  }
  while (static_cast<int>(frame.keypoints.size()) < total) {
    Keypoint kp;
    kp.x = static_cast<float>(u(rng));
    kp.y = static_cast<float>(v(rng));
    kp.size = 31;
    frame.keypoints.push_back(kp);
    for (int k = 0; k < 32; ++k) frame.descriptors.push_back(static_cast<std::uint8_t>(bit(rng)));
  }
  return frame;
}

/// The cameras of a rig, as the tracker takes them.
inline std::vector<Camera> Cameras(const SensorRig& rig) {
  std::vector<Camera> cameras;
  for (const auto& m : rig.cameras) cameras.emplace_back(m);
  return cameras;
}

/// The surround rig at a true pose in a street of landmarks, with each camera's rendered frame
/// (frame_ptrs point into frames: the scene moves but does not copy).
struct RenderedScene {
  SensorRig rig = SurroundRig();
  std::vector<VisualLandmark> landmarks;
  Pose truth;
  std::vector<CameraFrame> frames;
  std::vector<const CameraFrame*> frame_ptrs;
  std::vector<int> camera_of_frame;

  RenderedScene(const Pose& truth_MB, unsigned landmark_seed, int keypoints_per_camera, double noise_px,
                unsigned frame_seed)
      : landmarks(StreetLandmarks(4000, landmark_seed)), truth(truth_MB) {
    for (size_t c = 0; c < rig.cameras.size(); ++c)
      frames.push_back(RenderFrame(rig.cameras[c], truth, landmarks, keypoints_per_camera, noise_px,
                                   frame_seed + static_cast<unsigned>(c)));
    for (size_t c = 0; c < frames.size(); ++c) {
      frame_ptrs.push_back(&frames[c]);
      camera_of_frame.push_back(static_cast<int>(c));
    }
  }
  RenderedScene(const RenderedScene&) = delete;
  RenderedScene& operator=(const RenderedScene&) = delete;
  RenderedScene(RenderedScene&&) = default;
};

}  // namespace mozard::visual::testing
