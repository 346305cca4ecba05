#include "mozard/visual/visual_keypoints_plugin.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <map>

#include <ceres/loss_function.h>

#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "reprojection_error.h"

namespace mozard::visual {

bool VisualKeypointsOptions::IsValid(std::string* error) const {
  if (!(landmark_radius_m > 0)) return (*error = "landmark_radius_m: must be > 0", false);
  if (!(max_pose_gap_s > 0)) return (*error = "max_pose_gap_s: must be > 0", false);
  std::string e;
  if (!features.IsValid(&e)) return (*error = "features." + e, false);
  if (!tracker.IsValid(&e)) return (*error = "tracker." + e, false);
  if (!mapping.IsValid(&e)) return (*error = "mapping." + e, false);
  if (!global.IsValid(&e)) return (*error = "global." + e, false);
  return true;
}

void ReadOptions(config::Section& s, VisualKeypointsOptions* o) {
  s.Get("landmark_radius_m", &o->landmark_radius_m);
  s.Get("max_pose_gap_s", &o->max_pose_gap_s);
  config::Section features = s.Child("features");
  ReadOptions(features, &o->features);
  config::Section global = s.Child("global");
  ReadOptions(global, &o->global);
  config::Section tracker = s.Child("tracker");
  ReadOptions(tracker, &o->tracker);
  config::Section mapping = s.Child("mapping");
  ReadOptions(mapping, &o->mapping);
  s.Validate([&](std::string* e) {
    if (!(o->landmark_radius_m > 0)) return (*e = "landmark_radius_m: must be > 0", false);
    if (!(o->max_pose_gap_s > 0)) return (*e = "max_pose_gap_s: must be > 0", false);
    return true;
  });
}

VisualKeypointsPlugin::VisualKeypointsPlugin() : extractor_(new FeatureExtractor(options_.features)) {}
VisualKeypointsPlugin::~VisualKeypointsPlugin() = default;

bool VisualKeypointsPlugin::Configure(config::Section& section, std::string* error) {
  VisualKeypointsOptions options;
  ReadOptions(section, &options);
  if (!section.ok()) {
    *error = "visual_keypoints: invalid options at " + section.Where();
    return false;
  }
  return SetOptions(options, error);
}

bool VisualKeypointsPlugin::SetOptions(const VisualKeypointsOptions& options, std::string* error) {
  if (!options.IsValid(error)) return false;
  options_ = options;
  extractor_ = std::make_unique<FeatureExtractor>(options_.features);
  if (!rig_.cameras.empty()) return SetRig(rig_, error);
  return true;
}

bool VisualKeypointsPlugin::SetRig(const SensorRig& rig, std::string* error) {
  if (!rig.IsValid(error)) return false;
  if (rig.cameras.empty()) {
    *error = "visual_keypoints: the sensor rig has no cameras";
    return false;
  }
  rig_ = rig;
  std::vector<Camera> cameras;
  for (const auto& m : rig.cameras) cameras.emplace_back(m);
  tracker_ = std::make_unique<MapTracker>(options_.tracker, std::move(cameras));
  return true;
}

plugin::FrameResult VisualKeypointsPlugin::Process(const plugin::Measurement& measurement,
                                                   const plugin::Prior& prior,
                                                   const plugin::MapAccess& map) {
  const auto start = std::chrono::steady_clock::now();
  plugin::FrameResult result;
  auto finish = [&]() {
    result.milliseconds =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    return result;
  };
  last_summary_ = TrackingSummary();
  if (measurement.type != plugin::MeasurementType::kCameraFrames || !measurement.camera_frames) {
    result.reason = "not a camera frame measurement";
    return finish();
  }
  if (!tracker_) {
    result.reason = "no sensor rig set (SetRig)";
    return finish();
  }
  const bool global = !prior.valid && prior.has_position_hint && options_.global.enabled;
  if (!prior.valid && !global) {
    result.reason = "no pose prior yet (initializing)";
    return finish();
  }
  if (global && last_global_attempt_ && measurement.stamp >= *last_global_attempt_ &&
      (measurement.stamp - *last_global_attempt_).ToSeconds() < options_.global.min_interval_s) {
    result.reason = "no pose prior yet (initializing; next global match attempt within " +
                    std::to_string(options_.global.min_interval_s) + " s)";
    return finish();
  }
  if (global) last_global_attempt_ = measurement.stamp;

  // Keypoints: as given, or extracted from the image.
  std::vector<CameraFrame> extracted;
  extracted.reserve(measurement.camera_frames->size());
  std::vector<const CameraFrame*> frames;
  std::vector<int> camera_of_frame;
  int unknown_cameras = 0;
  for (const CameraFrame& frame : *measurement.camera_frames) {
    const int cam = tracker_->CameraIndex(frame.camera);
    if (cam < 0) {
      ++unknown_cameras;
      continue;
    }
    if (frame.keypoints.empty() && !frame.image.empty()) {
      extracted.push_back(frame);
      std::string error;
      if (!extractor_->Extract(frame.image, &extracted.back(), &error)) {
        extracted.pop_back();
        continue;
      }
      frames.push_back(&extracted.back());
    } else {
      frames.push_back(&frame);
    }
    camera_of_frame.push_back(cam);
  }
  if (frames.empty()) {
    result.reason = unknown_cameras > 0 ? "no frame of a camera of the rig" : "no keypoints and no image";
    return finish();
  }

  if (global) {
    // Without a pose: every landmark around the host's position hint (global_match.h).
    const GlobalMatchOptions& g = options_.global;
    const double radius =
        std::clamp(3.0 * prior.position_hint_sigma_m, g.min_radius_m, g.max_radius_m);
    const Eigen::Vector3d& h = prior.position_hint_M;
    const std::vector<VisualLandmark> around = map.Landmarks(Disc{h.x(), h.y(), radius});
    const GlobalMatchResult gm = MatchWithoutPose(g, *tracker_, frames, camera_of_frame, around);
    last_summary_ = gm.tracking;
    result.stats["global"] = 1.0;
    result.stats["landmarks"] = gm.landmarks;
    result.stats["matched"] = gm.matches;
    result.stats["global_ransac_inliers"] = gm.ransac_inliers;
    result.stats["global_rival_inliers"] = gm.rival_inliers;
    result.stats["inliers"] = gm.tracking.inliers;
    result.reason = gm.reason;
    const double off = (gm.T_MB.translation() - h).head<2>().norm();
    if (gm.success && off > radius) {
      char text[120];
      std::snprintf(text, sizeof(text), "; but %.1f m from the position hint (searched %.1f m)", off,
                    radius);
      result.reason += text;
      return finish();
    }
    if (!gm.success) return finish();
    // The host initializes from this pose (Prior::has_position_hint): a full-rank pose constraint.
    plugin::PoseConstraint c;
    c.stamp = measurement.stamp;
    c.T_MB = gm.T_MB;
    c.information = gm.information;
    result.constraints.poses.push_back(c);
    result.accepted = true;
    return finish();
  }

  const Eigen::Vector3d& t = prior.T_MB.pose.translation();
  const std::vector<VisualLandmark> landmarks =
      map.Landmarks(Disc{t.x(), t.y(), options_.landmark_radius_m});
  last_summary_ = tracker_->Track(frames, camera_of_frame, prior.T_MB, landmarks);
  const TrackingSummary& s = last_summary_;
  result.stats["landmarks"] = s.landmarks;
  result.stats["candidates"] = s.candidates;
  result.stats["matched"] = s.matched;
  result.stats["inliers"] = s.inliers;
  result.stats["rms_px"] = s.final_rms_px;
  result.stats["ransac_iterations"] = s.ransac_iterations;
  result.accepted = s.success;
  result.reason = s.success ? s.BriefReport() : s.reason;
  if (!s.success) return finish();

  const TrackerOptions& o = options_.tracker;
  const auto loss = std::make_shared<ceres::HuberLoss>(o.huber_px / o.pixel_sigma);
  for (const LandmarkMatch& m : s.inlier_matches) {
    const Camera& camera = tracker_->cameras()[m.camera];
    const CameraFrame* frame = nullptr;
    for (size_t f = 0; f < frames.size(); ++f)
      if (camera_of_frame[f] == m.camera) frame = frames[f];
    const Keypoint& kp = frame->keypoints[m.keypoint];
    plugin::CostConstraint c;
    c.stamp = measurement.stamp;
    c.kind = "reprojection";
    c.cost.reset(internal::ReprojectionError::Create(camera.intrinsics(), camera.T_BC(),
                                                     landmarks[m.landmark].position,
                                                     Eigen::Vector2d(kp.x, kp.y), o.pixel_sigma));
    c.loss = loss;
    result.constraints.costs.push_back(std::move(c));
  }
  return finish();
}

bool VisualKeypointsPlugin::BuildMapLayers(const plugin::MapBuildInput& input,
                                           plugin::MapLayerSink* sink, std::string* error) {
  last_build_ = MapBuildSummary();
  if (!input.session || !sink) {
    *error = "visual_keypoints: map building needs a session and a sink";
    return false;
  }
  const session::SessionReader& reader = *input.session;
  const SensorRig& rig = reader.info().rig;
  if (rig.cameras.empty()) return true;  // nothing visual in this session
  if (!rig.IsValid(error)) {
    *error = reader.directory() + "/session.yaml: " + *error;
    return false;
  }
  std::vector<Camera> cameras;
  for (const auto& m : rig.cameras) cameras.emplace_back(m);

  // Frames: all cameras' keypoint files (preferred) or images, grouped by stamp.
  std::map<Stamp, std::vector<std::pair<int, bool>>> by_stamp;  // camera index, from keypoints
  for (size_t c = 0; c < rig.cameras.size(); ++c) {
    const std::string& name = rig.cameras[c].name;
    const auto kp = reader.keypoint_stamps().find(name);
    const auto im = reader.image_stamps().find(name);
    if (kp != reader.keypoint_stamps().end() && !kp->second.empty()) {
      for (Stamp s : kp->second) by_stamp[s].push_back({static_cast<int>(c), true});
    } else if (im != reader.image_stamps().end()) {
      for (Stamp s : im->second) by_stamp[s].push_back({static_cast<int>(c), false});
    }
  }
  std::vector<session::StampedPose> trajectory;
  for (const MapVertex& v : input.vertices) trajectory.push_back({v.stamp, v.T_MB});
  std::sort(trajectory.begin(), trajectory.end(),
            [](const session::StampedPose& a, const session::StampedPose& b) { return a.stamp < b.stamp; });

  std::vector<MapBuildFrame> frames;
  for (const auto& [stamp, members] : by_stamp) {
    MapBuildFrame frame;
    frame.stamp = stamp;
    if (!InterpolatePose(trajectory, stamp, options_.max_pose_gap_s, &frame.T_MB)) continue;
    for (const auto& [cam, from_keypoints] : members) {
      CameraFrame f;
      f.stamp = stamp;
      f.camera = rig.cameras[cam].name;
      if (from_keypoints) {
        if (!reader.ReadKeypoints(f.camera, stamp, &f, error)) return false;
      } else {
        GrayImage image;
        if (!ReadGrayImage(reader.ImagePath(f.camera, stamp), &image, error)) return false;
        if (!extractor_->Extract(image, &f, error)) {
          *error = reader.ImagePath(f.camera, stamp) + ": " + *error;
          return false;
        }
      }
      frame.frames.push_back(std::move(f));
      frame.camera_of_frame.push_back(cam);
    }
    frames.push_back(std::move(frame));
  }

  const LandmarkMapBuilder builder(options_.mapping, cameras);
  std::vector<BuiltLandmark> built = builder.Build(frames, &last_build_);

  // Multi-session: landmarks of the existing map around this session's trajectory.
  std::vector<VisualLandmark> existing;
  if (input.existing && !trajectory.empty() && !built.empty()) {
    Eigen::Vector2d lo = trajectory.front().pose.translation().head<2>(), hi = lo;
    for (const auto& p : trajectory) {
      lo = lo.cwiseMin(p.pose.translation().head<2>());
      hi = hi.cwiseMax(p.pose.translation().head<2>());
    }
    const Eigen::Vector2d centre = 0.5 * (lo + hi);
    const double radius = 0.5 * (hi - lo).norm() + options_.mapping.max_depth_m;
    existing = input.existing->Landmarks(Disc{centre.x(), centre.y(), radius});
  }
  const std::vector<int> merges = builder.FindReobservations(built, existing);

  for (size_t i = 0; i < built.size(); ++i) {
    VisualLandmark& lm = built[i].landmark;
    if (merges[i] >= 0) {
      sink->UpdateLandmark(existing[merges[i]].id, lm.observation_count, lm.descriptors);
      ++last_build_.merged;
      continue;
    }
    lm.session = input.session_id;
    // The vertex closest in time to the landmark's first observation.
    const Stamp s = frames[built[i].frame].stamp;
    const auto& vs = input.vertices;
    auto it = std::lower_bound(vs.begin(), vs.end(), s,
                               [](const MapVertex& v, Stamp t) { return v.stamp < t; });
    if (it == vs.end() || (it != vs.begin() && (s - (it - 1)->stamp).ns < (it->stamp - s).ns)) --it;
    if (!vs.empty()) lm.source_vertex = it->id;
    sink->AddLandmark(lm);
  }
  return true;
}

}  // namespace mozard::visual
