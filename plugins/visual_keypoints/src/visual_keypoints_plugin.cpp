#include "mozard/visual/visual_keypoints_plugin.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <numeric>

#include <ceres/loss_function.h>

#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "pose_error.h"
#include "reprojection_error.h"
#include "stage_clock.h"
#include "worker_pool.h"

namespace mozard::visual {

std::vector<LandmarkMatch> SpreadSubset(const std::vector<LandmarkMatch>& matches,
                                        const std::vector<const CameraFrame*>& frame_of_camera,
                                        const std::vector<Camera>& cameras, int per_camera) {
  // Per camera: the image in about `per_camera` square cells; round after round, every cell gives
  // its next best match (smallest descriptor distance) until the camera has `per_camera`.
  std::vector<LandmarkMatch> subset;
  for (size_t cam = 0; cam < cameras.size(); ++cam) {
    const CameraFrame* frame = frame_of_camera[cam];
    if (!frame) continue;
    const CameraModel& model = cameras[cam].model();
    const double cell = std::sqrt(static_cast<double>(model.width) * model.height / per_camera);
    const int cols = std::max(1, static_cast<int>(std::ceil(model.width / cell)));
    const int rows = std::max(1, static_cast<int>(std::ceil(model.height / cell)));
    std::vector<std::vector<const LandmarkMatch*>> cells(static_cast<size_t>(cols) * rows);
    int total = 0;
    for (const LandmarkMatch& m : matches) {
      if (m.camera != static_cast<int>(cam)) continue;
      const Keypoint& kp = frame->keypoints[m.keypoint];
      const int c = std::clamp(static_cast<int>(kp.x / cell), 0, cols - 1);
      const int r = std::clamp(static_cast<int>(kp.y / cell), 0, rows - 1);
      cells[static_cast<size_t>(r) * cols + c].push_back(&m);
      ++total;
    }
    for (auto& members : cells)
      std::stable_sort(members.begin(), members.end(),
                       [](const LandmarkMatch* a, const LandmarkMatch* b) { return a->distance < b->distance; });
    const int wanted = std::min(per_camera, total);
    int taken = 0;
    for (size_t round = 0; taken < wanted; ++round) {
      for (const auto& members : cells) {
        if (round < members.size() && taken < wanted) {
          subset.push_back(*members[round]);
          ++taken;
        }
      }
    }
  }
  return subset;
}

bool GraphCostOptions::IsValid(std::string* error) const {
  if (cost != "pose" && cost != "reprojection_subset" && cost != "reprojection")
    return (*error = "cost: must be 'pose', 'reprojection_subset' or 'reprojection', got '" + cost + "'",
            false);
  if (factors_per_camera < 4) return (*error = "factors_per_camera: must be >= 4", false);
  if (pose_min_inliers < 0 || pose_min_inliers > 10000)
    return (*error = "pose_min_inliers: must be in [0, 10000]", false);
  return true;
}

void ReadOptions(config::Section& s, GraphCostOptions* o) {
  s.Get("cost", &o->cost);
  s.Get("pose_min_inliers", &o->pose_min_inliers);
  s.Get("factors_per_camera", &o->factors_per_camera);
  s.Validate([&](std::string* e) { return o->IsValid(e); });
}

bool VisualKeypointsOptions::IsValid(std::string* error) const {
  if (!(landmark_radius_m > 0)) return (*error = "landmark_radius_m: must be > 0", false);
  if (!(max_pose_gap_s > 0)) return (*error = "max_pose_gap_s: must be > 0", false);
  if (extraction_threads < 1 || extraction_threads > 64)
    return (*error = "extraction_threads: must be in [1, 64]", false);
  std::string e;
  if (!graph.IsValid(&e)) return (*error = "graph." + e, false);
  if (!features.IsValid(&e)) return (*error = "features." + e, false);
  if (!tracker.IsValid(&e)) return (*error = "tracker." + e, false);
  if (!mapping.IsValid(&e)) return (*error = "mapping." + e, false);
  if (!global.IsValid(&e)) return (*error = "global." + e, false);
  return true;
}

void ReadOptions(config::Section& s, VisualKeypointsOptions* o) {
  s.Get("landmark_radius_m", &o->landmark_radius_m);
  s.Get("max_pose_gap_s", &o->max_pose_gap_s);
  s.Get("extraction_threads", &o->extraction_threads);
  s.Get("drop_occluded", &o->drop_occluded);
  config::Section graph = s.Child("graph");
  ReadOptions(graph, &o->graph);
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
    if (o->extraction_threads < 1 || o->extraction_threads > 64)
      return (*e = "extraction_threads: must be in [1, 64]", false);
    return true;
  });
}

VisualKeypointsPlugin::VisualKeypointsPlugin()
    : extractor_(new FeatureExtractor(options_.features)),
      pool_(new internal::WorkerPool(options_.extraction_threads)) {}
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
  frame_extractors_.clear();
  if (!pool_ || pool_->threads() != options_.extraction_threads)
    pool_ = std::make_unique<internal::WorkerPool>(options_.extraction_threads);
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

  // 1. Keypoints: as given, or extracted from the images, one image per pool thread.
  const auto& input = *measurement.camera_frames;
  std::vector<int> camera_of_input(input.size(), -1);
  std::vector<CameraFrame> extracted(input.size());
  std::vector<int> to_extract;
  int unknown_cameras = 0;
  for (size_t i = 0; i < input.size(); ++i) {
    camera_of_input[i] = tracker_->CameraIndex(input[i].camera);
    if (camera_of_input[i] < 0) {
      ++unknown_cameras;
    } else if (input[i].keypoints.empty() && !input[i].image.empty()) {
      to_extract.push_back(static_cast<int>(i));
    }
  }
  while (frame_extractors_.size() < to_extract.size())
    frame_extractors_.push_back(std::make_unique<FeatureExtractor>(options_.features));
  std::vector<char> extract_ok(to_extract.size(), 0);
  std::vector<std::string> extract_error(to_extract.size());
  std::vector<double> extract_cpu(to_extract.size(), 0.0);
  const internal::StageClock extract_clock;
  pool_->Run(static_cast<int>(to_extract.size()), [&](int k) {
    const internal::StageClock clock;
    const CameraFrame& in = input[to_extract[k]];
    CameraFrame& out = extracted[to_extract[k]];
    out.stamp = in.stamp;
    out.camera = in.camera;
    extract_ok[k] = frame_extractors_[k]->Extract(in.image, &out, &extract_error[k]);
    extract_cpu[k] = clock.Cpu();
  });
  if (!to_extract.empty()) {
    result.stats["extract_wall_ms"] = extract_clock.Wall();
    result.stats["extract_cpu_ms"] = std::accumulate(extract_cpu.begin(), extract_cpu.end(), 0.0);
    result.stats["extract_cpu_max_ms"] = *std::max_element(extract_cpu.begin(), extract_cpu.end());
  }
  const internal::StageClock after_extraction;
  std::vector<const CameraFrame*> frames;
  std::vector<int> camera_of_frame;
  for (size_t i = 0, k = 0; i < input.size(); ++i) {
    if (camera_of_input[i] < 0) continue;
    const bool extract = k < to_extract.size() && to_extract[k] == static_cast<int>(i);
    if (extract && !extract_ok[k++]) continue;
    if (!extract && input[i].keypoints.empty()) continue;
    frames.push_back(extract ? &extracted[i] : &input[i]);
    camera_of_frame.push_back(camera_of_input[i]);
  }
  if (frames.empty()) {
    const auto failed = std::find_if(extract_error.begin(), extract_error.end(),
                                     [](const std::string& e) { return !e.empty(); });
    result.reason = failed != extract_error.end() ? "feature extraction failed: " + *failed
                    : unknown_cameras > 0         ? "no frame of a camera of the rig"
                                                  : "no keypoints and no image";
    return finish();
  }

  if (global) {
    // Without a pose: every landmark around the host's position hint (global_match.h).
    const GlobalMatchOptions& g = options_.global;
    // The landmarks the tracker would query around a pose anywhere within 3 sigma of the hint.
    const double radius = std::clamp(options_.landmark_radius_m + 3.0 * prior.position_hint_sigma_m,
                                     g.min_radius_m, g.max_radius_m);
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

  // 2. Map landmarks around the prior, 3. tracking.
  const internal::StageClock query_clock;
  const Eigen::Vector3d& t = prior.T_MB.pose.translation();
  std::vector<VisualLandmark> landmarks = map.Landmarks(Disc{t.x(), t.y(), options_.landmark_radius_m});
  result.stats["query_cpu_ms"] = query_clock.Cpu();
  if (options_.drop_occluded && !landmarks.empty()) {
    // Seen from the cameras' mean centre (they sit within a metre or two of each other).
    const internal::StageClock visibility_clock;
    Eigen::Vector3d centre_B = Eigen::Vector3d::Zero();
    for (const Camera& c : tracker_->cameras()) centre_B += c.T_BC().translation();
    centre_B /= static_cast<double>(std::max<std::size_t>(1, tracker_->cameras().size()));
    std::vector<Eigen::Vector3d> positions;
    positions.reserve(landmarks.size());
    for (const VisualLandmark& lm : landmarks) positions.push_back(lm.position);
    std::vector<std::uint8_t> visible;
    map.Visible(prior.T_MB.pose * centre_B, positions, &visible);
    std::size_t kept = 0;
    for (std::size_t i = 0; i < landmarks.size(); ++i) {
      if (i < visible.size() && !visible[i]) continue;
      if (kept != i) landmarks[kept] = std::move(landmarks[i]);
      ++kept;
    }
    result.stats["occluded"] = static_cast<double>(landmarks.size() - kept);
    landmarks.resize(kept);
    result.stats["visibility_cpu_ms"] = visibility_clock.Cpu();
  }
  last_summary_ = tracker_->Track(frames, camera_of_frame, prior.T_MB, landmarks);
  const TrackingSummary& s = last_summary_;
  result.stats["landmarks"] = s.landmarks;
  result.stats["candidates"] = s.candidates;
  result.stats["matched"] = s.matched;
  result.stats["inliers"] = s.inliers;
  result.stats["rms_px"] = s.final_rms_px;
  result.stats["prior_chi2"] = s.prior_chi2;
  result.stats["ransac_iterations"] = s.ransac_iterations;
  result.stats["match_cpu_ms"] = s.match_cpu_ms;
  result.stats["pose_cpu_ms"] = s.pose_cpu_ms;
  result.accepted = s.success;
  result.reason = s.success ? s.BriefReport() : s.reason;
  auto finish_after_extraction = [&]() {
    result.stats["after_extraction_cpu_ms"] = after_extraction.Cpu();
    result.stats["after_extraction_wall_ms"] = after_extraction.Wall();
    return finish();
  };
  if (!s.success) return finish_after_extraction();

  // 4. The graph's cost (GraphCostOptions).
  const internal::StageClock constraint_clock;
  const TrackerOptions& o = options_.tracker;
  const GraphCostOptions& g = options_.graph;
  if (g.cost == "pose" && s.inliers >= g.pose_min_inliers) {
    // The reprojection factors' robust loss in the large: a Huber on |S delta| at the value a
    // shift of every inlier's projection by huber_px reaches, sqrt(inliers) * huber_px / sigma.
    plugin::CostConstraint c;
    c.stamp = measurement.stamp;
    c.kind = "visual_pose";
    c.cost.reset(internal::PoseError::Create(s.T_MB, s.information));
    c.loss = std::make_shared<ceres::HuberLoss>(std::sqrt(static_cast<double>(s.inliers)) * o.huber_px /
                                                o.pixel_sigma);
    result.constraints.costs.push_back(std::move(c));
  } else {
    const auto loss = std::make_shared<ceres::HuberLoss>(o.huber_px / o.pixel_sigma);
    std::vector<const CameraFrame*> frame_of_camera(tracker_->cameras().size(), nullptr);
    for (size_t f = 0; f < frames.size(); ++f) frame_of_camera[camera_of_frame[f]] = frames[f];
    const std::vector<LandmarkMatch> factors =
        g.cost != "reprojection_subset"
            ? s.inlier_matches
            : SpreadSubset(s.inlier_matches, frame_of_camera, tracker_->cameras(), g.factors_per_camera);
    for (const LandmarkMatch& m : factors) {
      const Camera& camera = tracker_->cameras()[m.camera];
      const Keypoint& kp = frame_of_camera[m.camera]->keypoints[m.keypoint];
      plugin::CostConstraint c;
      c.stamp = measurement.stamp;
      c.kind = "reprojection";
      c.cost.reset(internal::ReprojectionError::Create(camera.intrinsics(), camera.T_BC(),
                                                       landmarks[m.landmark].position,
                                                       Eigen::Vector2d(kp.x, kp.y), o.pixel_sigma));
      c.loss = loss;
      result.constraints.costs.push_back(std::move(c));
    }
  }
  result.stats["constraints_cpu_ms"] = constraint_clock.Cpu();
  return finish_after_extraction();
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
