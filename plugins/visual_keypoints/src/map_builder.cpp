#include "mozard/visual/map_builder.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <sstream>
#include <unordered_map>

#include <Eigen/Dense>

#include "mozard/core/config.h"
#include "mozard/visual/features.h"
#include "mozard/core/linalg.h"

namespace mozard::visual {

bool MapBuilderOptions::IsValid(std::string* error) const {
  if (max_hamming < 1) return (*error = "max_hamming: must be >= 1", false);
  if (!(ratio > 0 && ratio <= 1)) return (*error = "ratio: must be in (0, 1]", false);
  if (!(epipolar_threshold_px > 0)) return (*error = "epipolar_threshold_px: must be > 0", false);
  if (temporal_window < 1) return (*error = "temporal_window: must be >= 1", false);
  if (!(max_reprojection_px > 0)) return (*error = "max_reprojection_px: must be > 0", false);
  if (!(min_parallax_deg >= 0)) return (*error = "min_parallax_deg: must be >= 0", false);
  if (min_track_length < 2) return (*error = "min_track_length: must be >= 2", false);
  if (!(min_depth_m > 0)) return (*error = "min_depth_m: must be > 0", false);
  if (!(max_depth_m > min_depth_m)) return (*error = "max_depth_m: must be > min_depth_m", false);
  if (!(merge_distance_m >= 0)) return (*error = "merge_distance_m: must be >= 0", false);
  if (merge_max_hamming < 0) return (*error = "merge_max_hamming: must be >= 0", false);
  return true;
}

void ReadOptions(config::Section& s, MapBuilderOptions* o) {
  s.Get("max_hamming", &o->max_hamming);
  s.Get("ratio", &o->ratio);
  s.Get("epipolar_threshold_px", &o->epipolar_threshold_px);
  s.Get("temporal_window", &o->temporal_window);
  s.Get("stereo", &o->stereo);
  s.Get("max_reprojection_px", &o->max_reprojection_px);
  s.Get("min_parallax_deg", &o->min_parallax_deg);
  s.Get("min_track_length", &o->min_track_length);
  s.Get("min_depth_m", &o->min_depth_m);
  s.Get("max_depth_m", &o->max_depth_m);
  s.Get("merge_distance_m", &o->merge_distance_m);
  s.Get("merge_max_hamming", &o->merge_max_hamming);
  s.Validate([&](std::string* e) { return o->IsValid(e); });
}

std::string MapBuildSummary::BriefReport() const {
  std::ostringstream s;
  s << frames << " frames, " << observations << " keypoints, " << links << " links, " << tracks
    << " tracks -> " << landmarks << " landmarks (rejected: " << rejected_length << " short, "
    << rejected_parallax << " parallax, " << rejected_reprojection << " reprojection, "
    << rejected_depth << " depth)";
  if (merged > 0) s << ", " << merged << " merged into existing landmarks";
  return s.str();
}

namespace {

struct UnionFind {
  std::vector<int> parent;
  explicit UnionFind(int n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  int Find(int x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  }
  void Unite(int a, int b) { parent[Find(a)] = Find(b); }
};

// One image of the build: its keypoints' bearings and the camera pose in M.
struct View {
  int frame, camera;
  const CameraFrame* keypoints;
  Pose T_MC;
  std::vector<Eigen::Vector3d> bearings;  // unit, in C; zero when not unprojectable
  int offset;                             // first global observation index
};

// Mutual best matches between two views under the epipolar constraint of their known poses.
int MatchViews(const View& a, const View& b, const std::vector<Camera>& cameras,
               const MapBuilderOptions& o, UnionFind* tracks) {
  const Pose T_AB = a.T_MC.inverse() * b.T_MC;
  const Eigen::Matrix3d E = Skew(T_AB.translation()) * T_AB.rotationMatrix();
  if (T_AB.translation().norm() < 1e-3) return 0;  // no baseline: epipolar geometry undefined
  const double f = cameras[a.camera].model().fx;
  const double threshold = o.epipolar_threshold_px / f;
  const int bytes = a.keypoints->descriptor_bytes;
  if (bytes != b.keypoints->descriptor_bytes || bytes <= 0 ||
      !DescriptorKindsComparable(a.keypoints->descriptor_kind, b.keypoints->descriptor_kind))
    return 0;
  const int na = static_cast<int>(a.bearings.size()), nb = static_cast<int>(b.bearings.size());
  std::vector<int> best_b(na, -1), best_a_dist(nb, 1 << 20), best_a(nb, -1);
  std::vector<int> best_b_dist(na, 1 << 20);
  // Epipolar lines in A of every keypoint of B, normalized so that |l.head<2>| = 1 for the
  // distance in the normalized image plane (bearings scaled to z = 1).
  std::vector<Eigen::Vector3d> lines(nb);
  for (int j = 0; j < nb; ++j) {
    const Eigen::Vector3d& fb = b.bearings[j];
    if (fb.isZero()) {
      lines[j].setZero();
      continue;
    }
    const Eigen::Vector3d l = E * fb;
    const double n = l.head<2>().norm();
    lines[j] = n > 1e-12 ? Eigen::Vector3d(l / n) : Eigen::Vector3d::Zero();
  }
  for (int i = 0; i < na; ++i) {
    const Eigen::Vector3d& fa = a.bearings[i];
    if (fa.isZero() || fa.z() < 0.1) continue;
    const Eigen::Vector3d xa = fa / fa.z();
    const std::uint8_t* da = a.keypoints->descriptors.data() + static_cast<size_t>(i) * bytes;
    int best = 1 << 20, second = 1 << 20, arg = -1;
    for (int j = 0; j < nb; ++j) {
      if (lines[j].isZero() || std::abs(xa.dot(lines[j])) > threshold) continue;
      // The ray of B must point the same way as the ray of A (in front of both cameras):
      // checked by triangulation later; here only the descriptor decides.
      const int d = HammingDistance(da, b.keypoints->descriptors.data() + static_cast<size_t>(j) * bytes,
                                    bytes);
      if (d < best) {
        second = best;
        best = d;
        arg = j;
      } else if (d < second) {
        second = d;
      }
    }
    if (arg < 0 || best > o.max_hamming || (second < (1 << 20) && best >= o.ratio * second)) continue;
    best_b[i] = arg;
    best_b_dist[i] = best;
    if (best < best_a_dist[arg]) {
      best_a_dist[arg] = best;
      best_a[arg] = i;
    }
  }
  int links = 0;
  for (int i = 0; i < na; ++i) {
    const int j = best_b[i];
    if (j >= 0 && best_a[j] == i) {
      tracks->Unite(a.offset + i, b.offset + j);
      ++links;
    }
  }
  return links;
}

struct Observation {
  int view, keypoint;
};

// Least-squares intersection of rays (centre c, unit direction d), then Gauss-Newton on the
// reprojection errors.
bool Triangulate(const std::vector<View>& views, const std::vector<Camera>& cameras,
                 const std::vector<Observation>& obs, Eigen::Vector3d* p_M) {
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (const auto& o : obs) {
    const View& v = views[o.view];
    const Eigen::Vector3d d = v.T_MC.rotation() * v.bearings[o.keypoint];
    const Eigen::Matrix3d P = Eigen::Matrix3d::Identity() - d * d.transpose();
    A += P;
    b += P * v.T_MC.translation();
  }
  const auto eigen = linalg::EigenSymmetric(Eigen::Matrix3d(A));
  if (eigen.values(0) < 1e-6 * eigen.values(2)) return false;  // parallel rays
  Eigen::Vector3d p = A.ldlt().solve(b);
  for (int it = 0; it < 5; ++it) {
    Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
    Eigen::Vector3d g = Eigen::Vector3d::Zero();
    for (const auto& o : obs) {
      const View& v = views[o.view];
      const Pose T_CM = v.T_MC.inverse();
      const Eigen::Vector3d p_C = T_CM * p;
      Eigen::Vector2d uv;
      Eigen::Matrix<double, 2, 3> J;
      if (!cameras[v.camera].Project(p_C, &uv, &J)) return false;
      const Keypoint& kp = v.keypoints->keypoints[o.keypoint];
      const Eigen::Vector2d r = uv - Eigen::Vector2d(kp.x, kp.y);
      const Eigen::Matrix<double, 2, 3> Jp = J * T_CM.rotationMatrix();
      H += Jp.transpose() * Jp;
      g += Jp.transpose() * r;
    }
    const Eigen::Vector3d step = H.ldlt().solve(-g);
    if (!step.allFinite()) return false;
    p += step;
    if (step.norm() < 1e-6) break;
  }
  *p_M = p;
  return p.allFinite();
}

double ReprojectionError(const View& v, const Camera& camera, int keypoint, const Eigen::Vector3d& p_M) {
  Eigen::Vector2d uv;
  if (!camera.Project(v.T_MC.inverse() * p_M, &uv)) return std::numeric_limits<double>::infinity();
  const Keypoint& kp = v.keypoints->keypoints[keypoint];
  return (uv - Eigen::Vector2d(kp.x, kp.y)).norm();
}

}  // namespace

LandmarkMapBuilder::LandmarkMapBuilder(const MapBuilderOptions& options, std::vector<Camera> cameras)
    : options_(options), cameras_(std::move(cameras)) {}

std::vector<BuiltLandmark> LandmarkMapBuilder::Build(const std::vector<MapBuildFrame>& frames,
                                                     MapBuildSummary* summary) const {
  const MapBuilderOptions& o = options_;
  *summary = MapBuildSummary();
  summary->frames = static_cast<int>(frames.size());

  // 1. Views with bearings; frame f's views are views_of_frame[f].
  std::vector<View> views;
  std::vector<std::vector<int>> views_of_frame(frames.size());
  int total = 0;
  for (size_t f = 0; f < frames.size(); ++f) {
    for (size_t i = 0; i < frames[f].frames.size(); ++i) {
      const int cam = frames[f].camera_of_frame[i];
      View v;
      v.frame = static_cast<int>(f);
      v.camera = cam;
      v.keypoints = &frames[f].frames[i];
      v.T_MC = frames[f].T_MB * cameras_[cam].T_BC();
      v.offset = total;
      v.bearings.resize(v.keypoints->keypoints.size(), Eigen::Vector3d::Zero());
      for (size_t k = 0; k < v.bearings.size(); ++k) {
        const Keypoint& kp = v.keypoints->keypoints[k];
        Eigen::Vector3d b;
        if (cameras_[cam].Unproject({kp.x, kp.y}, &b)) v.bearings[k] = b;
      }
      total += static_cast<int>(v.bearings.size());
      views_of_frame[f].push_back(static_cast<int>(views.size()));
      views.push_back(std::move(v));
    }
  }
  summary->observations = total;

  // 2. Link keypoints: stereo within a frame, temporal to the previous frames (same camera).
  UnionFind uf(total);
  for (size_t f = 0; f < frames.size(); ++f) {
    const auto& mine = views_of_frame[f];
    if (o.stereo)
      for (size_t i = 0; i < mine.size(); ++i)
        for (size_t j = i + 1; j < mine.size(); ++j)
          summary->links += MatchViews(views[mine[i]], views[mine[j]], cameras_, o, &uf);
    for (int back = 1; back <= o.temporal_window && back <= static_cast<int>(f); ++back)
      for (int a : mine)
        for (int b : views_of_frame[f - back])
          if (views[a].camera == views[b].camera)
            summary->links += MatchViews(views[b], views[a], cameras_, o, &uf);
  }

  // 3. Tracks = connected components with >= 2 observations.
  std::vector<int> view_of_obs(total);
  for (size_t v = 0; v < views.size(); ++v)
    for (size_t k = 0; k < views[v].bearings.size(); ++k) view_of_obs[views[v].offset + k] = static_cast<int>(v);
  std::unordered_map<int, std::vector<Observation>> components;
  for (int i = 0; i < total; ++i) {
    const int root = uf.Find(i);
    const int v = view_of_obs[i];
    components[root].push_back({v, i - views[v].offset});
  }

  // 4. Triangulate and filter each track.
  std::vector<BuiltLandmark> out;
  const double min_parallax = o.min_parallax_deg * M_PI / 180.0;
  for (auto& [root, obs] : components) {
    (void)root;
    if (obs.size() < 2) continue;
    ++summary->tracks;
    if (static_cast<int>(obs.size()) < o.min_track_length) {
      ++summary->rejected_length;
      continue;
    }
    Eigen::Vector3d p;
    if (!Triangulate(views, cameras_, obs, &p)) {
      ++summary->rejected_parallax;
      continue;
    }
    // One observation per image (the best), then drop the worst observation while it is bad.
    std::sort(obs.begin(), obs.end(), [&](const Observation& a, const Observation& b) {
      if (a.view != b.view) return a.view < b.view;
      return ReprojectionError(views[a.view], cameras_[views[a.view].camera], a.keypoint, p) <
             ReprojectionError(views[b.view], cameras_[views[b.view].camera], b.keypoint, p);
    });
    obs.erase(std::unique(obs.begin(), obs.end(),
                          [](const Observation& a, const Observation& b) { return a.view == b.view; }),
              obs.end());
    bool ok = static_cast<int>(obs.size()) >= o.min_track_length && Triangulate(views, cameras_, obs, &p);
    while (ok) {
      int worst = -1;
      double worst_error = 0;
      for (size_t i = 0; i < obs.size(); ++i) {
        const double e = ReprojectionError(views[obs[i].view], cameras_[views[obs[i].view].camera],
                                           obs[i].keypoint, p);
        if (e > worst_error) {
          worst_error = e;
          worst = static_cast<int>(i);
        }
      }
      if (worst_error <= o.max_reprojection_px) break;
      obs.erase(obs.begin() + worst);
      ok = static_cast<int>(obs.size()) >= o.min_track_length && Triangulate(views, cameras_, obs, &p);
    }
    if (!ok) {
      ++summary->rejected_reprojection;
      continue;
    }
    // Depth in every camera, and parallax: the largest angle between two rays.
    bool depth_ok = true;
    std::vector<Eigen::Vector3d> rays;
    for (const auto& ob : obs) {
      const View& v = views[ob.view];
      const Eigen::Vector3d p_C = v.T_MC.inverse() * p;
      const double depth = p_C.norm();
      depth_ok &= p_C.z() > 0 && depth >= o.min_depth_m && depth <= o.max_depth_m;
      rays.push_back((p - v.T_MC.translation()).normalized());
    }
    if (!depth_ok) {
      ++summary->rejected_depth;
      continue;
    }
    double parallax = 0;
    for (size_t i = 0; i < rays.size(); ++i)
      for (size_t j = i + 1; j < rays.size(); ++j)
        parallax = std::max(parallax, std::acos(std::clamp(rays[i].dot(rays[j]), -1.0, 1.0)));
    if (parallax < min_parallax) {
      ++summary->rejected_parallax;
      continue;
    }
    // Descriptor: the medoid of the track's descriptors.
    const int bytes = views[obs[0].view].keypoints->descriptor_bytes;
    auto desc = [&](const Observation& ob) {
      return views[ob.view].keypoints->descriptors.data() + static_cast<size_t>(ob.keypoint) * bytes;
    };
    size_t medoid = 0;
    int best_sum = 1 << 30;
    for (size_t i = 0; i < obs.size(); ++i) {
      int sum = 0;
      for (size_t j = 0; j < obs.size(); ++j) sum += HammingDistance(desc(obs[i]), desc(obs[j]), bytes);
      if (sum < best_sum) {
        best_sum = sum;
        medoid = i;
      }
    }
    BuiltLandmark b;
    b.landmark.position = p;
    b.landmark.descriptor_bytes = bytes;
    b.landmark.descriptor_kind = views[obs[medoid].view].keypoints->descriptor_kind;
    b.landmark.descriptors.assign(desc(obs[medoid]), desc(obs[medoid]) + bytes);
    b.landmark.observation_count = static_cast<int>(obs.size());
    b.frame = views[obs[0].view].frame;
    double sum2 = 0;
    for (const auto& ob : obs) {
      const double e = ReprojectionError(views[ob.view], cameras_[views[ob.view].camera], ob.keypoint, p);
      sum2 += e * e;
    }
    b.rms_px = std::sqrt(sum2 / obs.size());
    out.push_back(std::move(b));
  }
  std::sort(out.begin(), out.end(), [](const BuiltLandmark& a, const BuiltLandmark& b) {
    if (a.frame != b.frame) return a.frame < b.frame;
    return std::lexicographical_compare(a.landmark.position.data(), a.landmark.position.data() + 3,
                                        b.landmark.position.data(), b.landmark.position.data() + 3);
  });
  summary->landmarks = static_cast<int>(out.size());
  return out;
}

std::vector<int> LandmarkMapBuilder::FindReobservations(const std::vector<BuiltLandmark>& built,
                                                        const std::vector<VisualLandmark>& existing) const {
  std::vector<int> result(built.size(), -1);
  if (existing.empty() || options_.merge_distance_m <= 0) return result;
  // Spatial hash of the existing landmarks with cells of the merge distance.
  const double cell = options_.merge_distance_m;
  auto key = [&](const Eigen::Vector3d& p) {
    const auto ix = static_cast<std::int64_t>(std::floor(p.x() / cell));
    const auto iy = static_cast<std::int64_t>(std::floor(p.y() / cell));
    const auto iz = static_cast<std::int64_t>(std::floor(p.z() / cell));
    return std::make_tuple(ix, iy, iz);
  };
  struct Hash {
    size_t operator()(const std::tuple<std::int64_t, std::int64_t, std::int64_t>& k) const {
      return std::get<0>(k) * 73856093u ^ std::get<1>(k) * 19349663u ^ std::get<2>(k) * 83492791u;
    }
  };
  std::unordered_map<std::tuple<std::int64_t, std::int64_t, std::int64_t>, std::vector<int>, Hash> grid;
  for (size_t i = 0; i < existing.size(); ++i) grid[key(existing[i].position)].push_back(static_cast<int>(i));
  std::vector<bool> taken(existing.size(), false);
  for (size_t b = 0; b < built.size(); ++b) {
    const VisualLandmark& lm = built[b].landmark;
    const auto [kx, ky, kz] = key(lm.position);
    int best = -1, best_distance = options_.merge_max_hamming + 1;
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          auto it = grid.find({kx + dx, ky + dy, kz + dz});
          if (it == grid.end()) continue;
          for (int e : it->second) {
            const VisualLandmark& ex = existing[e];
            if (taken[e] || ex.descriptor_bytes != lm.descriptor_bytes ||
                !DescriptorKindsComparable(ex.descriptor_kind, lm.descriptor_kind) ||
                (ex.position - lm.position).norm() > options_.merge_distance_m)
              continue;
            const int bytes = ex.descriptor_bytes;
            for (size_t j = 0; j + bytes <= ex.descriptors.size(); j += bytes) {
              const int d = HammingDistance(lm.descriptors.data(), ex.descriptors.data() + j, bytes);
              if (d < best_distance) {
                best_distance = d;
                best = e;
              }
            }
          }
        }
    if (best >= 0) {
      result[b] = best;
      taken[best] = true;
    }
  }
  return result;
}

bool InterpolatePose(const std::vector<session::StampedPose>& poses, Stamp stamp, double max_gap_s,
                     Pose* pose) {
  if (poses.empty()) return false;
  const auto it = std::lower_bound(poses.begin(), poses.end(), stamp,
                                   [](const session::StampedPose& p, Stamp s) { return p.stamp < s; });
  if (it != poses.end() && it->stamp == stamp) {
    *pose = it->pose;
    return true;
  }
  if (it == poses.begin() || it == poses.end()) return false;
  const session::StampedPose& a = *(it - 1);
  const session::StampedPose& b = *it;
  if ((stamp - a.stamp).ToSeconds() > max_gap_s || (b.stamp - stamp).ToSeconds() > max_gap_s) return false;
  const double s = static_cast<double>((stamp - a.stamp).ns) / static_cast<double>((b.stamp - a.stamp).ns);
  *pose = Pose(a.pose.rotation().slerp(s, b.pose.rotation()).normalized(),
               (1 - s) * a.pose.translation() + s * b.pose.translation());
  return true;
}

}  // namespace mozard::visual
