#include "mozard/curbstones/parameterization.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <sstream>
#include <unordered_map>
#include <unordered_set>

#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <fmt/format.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/extract_clusters.h>

#include "mozard/core/config.h"
#include "mozard/core/linalg.h"
#include "mozard/core/session.h"
#include "mozard/curbstones/bspline.h"
#include "mozard/mapdb/codec.h"

namespace mozard::curbstones {
namespace {

constexpr int kDegree = 3;

// ---- 1. voxel means --------------------------------------------------------------------------

struct Voxel {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  int count = 0;  // raw points in the voxel
  int observations = 0;  // distinct observations (frames) of its points, up to the minimum
  VertexId vertex;  // the vertex most of the voxel's points came from
};

struct VoxelKeyHash {
  size_t operator()(const Eigen::Vector3i& k) const noexcept {
    return (size_t(k.x()) * 73856093u) ^ (size_t(k.y()) * 19349663u) ^ (size_t(k.z()) * 83492791u);
  }
};
struct VoxelKeyEq {
  bool operator()(const Eigen::Vector3i& a, const Eigen::Vector3i& b) const { return a == b; }
};

// Our own voxel grid rather than pcl::VoxelGrid: each voxel must carry the vertex tag of its
// points (pcl::VoxelGrid averages every field, labels included), and M coordinates need doubles.
/// Voxel means; `observations` counts the distinct frames of each voxel, up to min_observations
/// (all that is needed).
std::vector<Voxel> VoxelMeans(const std::vector<TaggedPoint>& points, double leaf,
                              int min_observations) {
  struct Acc {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    int count = 0;
    std::vector<std::pair<VertexId, int>> votes;
    std::vector<std::int64_t> observations;  // distinct, at most min_observations
  };
  std::unordered_map<Eigen::Vector3i, Acc, VoxelKeyHash, VoxelKeyEq> grid;
  std::vector<Eigen::Vector3i> order;  // first-seen order: deterministic output
  for (const auto& p : points) {
    if (!p.p_M.allFinite()) continue;
    const Eigen::Vector3i key = (p.p_M / leaf).array().floor().cast<int>();
    auto [it, inserted] = grid.try_emplace(key);
    if (inserted) order.push_back(key);
    Acc& a = it->second;
    a.sum += p.p_M;
    ++a.count;
    auto& seen = a.observations;
    if (static_cast<int>(seen.size()) < min_observations &&
        (seen.empty() || seen.back() != p.observation)) {
      // A frame's points arrive together, so a repeat is nearly always the last entry.
      if (std::find(seen.begin(), seen.end(), p.observation) == seen.end()) {
        seen.push_back(p.observation);
      }
    }
    auto vote = std::find_if(a.votes.begin(), a.votes.end(),
                             [&](const auto& v) { return v.first == p.vertex; });
    if (vote == a.votes.end()) {
      a.votes.emplace_back(p.vertex, 1);
    } else {
      ++vote->second;
    }
  }
  std::vector<Voxel> voxels;
  voxels.reserve(order.size());
  for (const auto& key : order) {
    const Acc& a = grid.at(key);
    Voxel v;
    v.mean = a.sum / a.count;
    v.count = a.count;
    v.observations = static_cast<int>(a.observations.size());
    v.vertex = std::max_element(a.votes.begin(), a.votes.end(), [](const auto& x, const auto& y) {
                 return x.second < y.second;
               })->first;
    voxels.push_back(v);
  }
  return voxels;
}

/// How many frames a voxel needs: min_voxel_observations, or min_voxel_fraction of the frames
/// whose vehicle was within visibility_range_m of it when that is fewer (at least 1).
class RequiredObservations {
 public:
  /// The origin of each distinct frame among the points that carry one.
  static std::vector<Eigen::Vector2d> FrameOrigins(const std::vector<TaggedPoint>& points) {
    std::vector<Eigen::Vector2d> out;
    std::unordered_set<std::int64_t> seen;
    std::int64_t last = 0;
    bool first = true;
    for (const TaggedPoint& p : points) {
      if (!p.has_origin) continue;
      if (!first && p.observation == last) continue;  // a frame's points arrive together
      first = false;
      last = p.observation;
      if (seen.insert(p.observation).second) out.push_back(p.origin_M);
    }
    return out;
  }
  RequiredObservations(const std::vector<Eigen::Vector2d>& origins, const ParameterizationOptions& o)
      : o_(o), bucket_(o.visibility_range_m) {
    for (const Eigen::Vector2d& q : origins) {
      if (q.allFinite()) origins_[Key(q, bucket_)].push_back(q);
    }
  }
  int operator()(const Eigen::Vector3d& voxel_mean) const {
    if (origins_.empty()) return o_.min_voxel_observations;
    // Voxels of one 2 m cell share the count (the range is tens of metres).
    const std::uint64_t cell = Key(voxel_mean.head<2>(), 2.0);
    auto cached = cache_.find(cell);
    if (cached != cache_.end()) return cached->second;
    const Eigen::Vector2d c = voxel_mean.head<2>();
    const double r2 = o_.visibility_range_m * o_.visibility_range_m;
    const auto bx = static_cast<std::int64_t>(std::floor(c.x() / bucket_));
    const auto by = static_cast<std::int64_t>(std::floor(c.y() / bucket_));
    int possible = 0;
    for (std::int64_t dx = -1; dx <= 1; ++dx) {
      for (std::int64_t dy = -1; dy <= 1; ++dy) {
        const auto it = origins_.find(Pack(bx + dx, by + dy));
        if (it == origins_.end()) continue;
        for (const Eigen::Vector2d& q : it->second) possible += (q - c).squaredNorm() <= r2;
      }
    }
    const int by_fraction =
        std::max(1, static_cast<int>(std::ceil(o_.min_voxel_fraction * possible - 1e-9)));
    const int required = std::min(o_.min_voxel_observations, by_fraction);
    cache_.emplace(cell, required);
    return required;
  }

 private:
  static std::uint64_t Pack(std::int64_t x, std::int64_t y) {
    return (static_cast<std::uint64_t>(static_cast<std::uint32_t>(x)) << 32) |
           static_cast<std::uint32_t>(y);
  }
  static std::uint64_t Key(const Eigen::Vector2d& q, double size) {
    return Pack(static_cast<std::int64_t>(std::floor(q.x() / size)),
                static_cast<std::int64_t>(std::floor(q.y() / size)));
  }
  const ParameterizationOptions& o_;
  double bucket_;
  std::unordered_map<std::uint64_t, std::vector<Eigen::Vector2d>> origins_;
  mutable std::unordered_map<std::uint64_t, int> cache_;
};

// ---- 2./3. clustering, sub-clusters, SVD ------------------------------------------------------

pcl::PointCloud<pcl::PointXYZ>::Ptr ToCloud(const std::vector<Eigen::Vector3d>& points,
                                            const Eigen::Vector3d& origin) {
  auto cloud = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  cloud->reserve(points.size());
  for (const auto& p : points) {
    const Eigen::Vector3f q = (p - origin).cast<float>();  // local coordinates keep float precision
    cloud->push_back(pcl::PointXYZ(q.x(), q.y(), q.z()));
  }
  return cloud;
}

// Connected components of `indices` (Euclidean clustering at `tolerance`).
std::vector<std::vector<int>> Components(const pcl::PointCloud<pcl::PointXYZ>::Ptr& cloud,
                                         const std::vector<int>& indices, double tolerance) {
  auto tree = pcl::make_shared<pcl::search::KdTree<pcl::PointXYZ>>();
  auto subset = pcl::make_shared<pcl::Indices>(indices.begin(), indices.end());
  tree->setInputCloud(cloud, subset);
  pcl::EuclideanClusterExtraction<pcl::PointXYZ> ec;
  ec.setClusterTolerance(tolerance);
  ec.setMinClusterSize(1);
  ec.setMaxClusterSize(std::numeric_limits<int>::max());
  ec.setSearchMethod(tree);
  ec.setInputCloud(cloud);
  ec.setIndices(subset);
  std::vector<pcl::PointIndices> found;
  ec.extract(found);
  std::vector<std::vector<int>> out;
  for (auto& c : found) {
    std::vector<int> idx(c.indices.begin(), c.indices.end());
    std::sort(idx.begin(), idx.end());
    out.push_back(std::move(idx));
  }
  std::sort(out.begin(), out.end());  // deterministic order
  return out;
}

// Principal axes of the xy coordinates by SVD of the centred data matrix.
// length: extent along the major axis; width: sqrt(12) * the standard deviation along the minor
// axis (the extent of a uniform spread; robust to single outliers); ratio: singular values.
struct Shape {
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  Eigen::Vector2d major = Eigen::Vector2d::UnitX();
  double length = 0, width = 0;
  double ratio = 1.0;    // sigma_major / sigma_minor (from the SVD)
  double major_min = 0;  // smallest projection on the major axis (relative to centre)
};

Shape ShapeOf(const std::vector<Eigen::Vector3d>& pts, const std::vector<int>& idx) {
  Shape s;
  for (int i : idx) s.centre += pts[i].head<2>();
  s.centre /= double(idx.size());
  Eigen::MatrixX2d centred(idx.size(), 2);
  for (size_t r = 0; r < idx.size(); ++r) centred.row(r) = (pts[idx[r]].head<2>() - s.centre).transpose();
  double sigma_major = 0, sigma_minor = 0;
  if (idx.size() >= 2) {
    // The right singular vectors of the centred points are the eigenvectors of their scatter.
    const linalg::SymmetricEigen<2> eig = linalg::EigenSymmetric(Eigen::Matrix2d(centred.transpose() * centred));
    s.major = eig.vectors.col(1);
    sigma_major = std::sqrt(std::max(0.0, eig.values(1)) / double(idx.size()));
    sigma_minor = std::sqrt(std::max(0.0, eig.values(0)) / double(idx.size()));
  }
  double lo = 1e300, hi = -1e300;
  for (size_t r = 0; r < idx.size(); ++r) {
    const double a = centred.row(r).dot(s.major);
    lo = std::min(lo, a), hi = std::max(hi, a);
  }
  s.length = hi - lo;
  s.width = std::sqrt(12.0) * sigma_minor;
  s.ratio = sigma_major / std::max(sigma_minor, 1e-9);
  s.major_min = lo;
  return s;
}

// ---- 4. spline fitting -------------------------------------------------------------------------

// Closest curve parameter to x, by Newton steps on (C(t) - x) . C'(t) = 0 from `t`.
double Project(const CurbSpline& s, const Eigen::Vector3d& x, double t) {
  for (int it = 0; it < 6; ++it) {
    const Eigen::Vector3d c = Evaluate(s, t), d1 = Derivative(s, t, 1), d2 = Derivative(s, t, 2);
    const double f = (c - x).dot(d1), df = d1.squaredNorm() + (c - x).dot(d2);
    if (!(df > 1e-12)) break;
    const double next = std::clamp(t - f / df, 0.0, 1.0);
    if (std::abs(next - t) < 1e-10) {
      t = next;
      break;
    }
    t = next;
  }
  return t;
}

// Global closest parameter: best of a coarse grid, then Newton.
double ProjectGlobal(const CurbSpline& s, const Eigen::Vector3d& x, const std::vector<double>& grid_u,
                     const std::vector<Eigen::Vector3d>& grid_p) {
  size_t best = 0;
  double best_d = 1e300;
  for (size_t i = 0; i < grid_p.size(); ++i) {
    const double d = (grid_p[i] - x).squaredNorm();
    if (d < best_d) best_d = d, best = i;
  }
  return Project(s, x, grid_u[best]);
}

void ParameterGrid(const CurbSpline& s, int per_span, std::vector<double>* u,
                   std::vector<Eigen::Vector3d>* p) {
  const int spans = int(s.control_points.size()) - s.degree;
  const int n = std::max(2, spans * per_span + 1);
  u->resize(n);
  p->resize(n);
  for (int i = 0; i < n; ++i) {
    (*u)[i] = double(i) / (n - 1);
    (*p)[i] = Evaluate(s, (*u)[i]);
  }
}

// Geodesic parameter of every point along the sub-cluster (graph of neighbours within `radius`),
// from one end to the other, normalized to [0, 1]; returns the geodesic length.
double GeodesicParameters(const std::vector<Eigen::Vector3d>& pts, double radius,
                          std::vector<double>* t) {
  const int m = int(pts.size());
  auto dijkstra = [&](int source, std::vector<double>* dist) {
    dist->assign(m, std::numeric_limits<double>::infinity());
    std::vector<char> done(m, 0);
    (*dist)[source] = 0;
    for (int round = 0; round < m; ++round) {
      int u = -1;
      for (int i = 0; i < m; ++i) {
        if (!done[i] && (u < 0 || (*dist)[i] < (*dist)[u])) u = i;
      }
      if (u < 0 || !std::isfinite((*dist)[u])) break;
      done[u] = 1;
      for (int v = 0; v < m; ++v) {
        if (done[v]) continue;
        const double d = (pts[u] - pts[v]).head<2>().norm();
        if (d <= radius && (*dist)[u] + d < (*dist)[v]) (*dist)[v] = (*dist)[u] + d;
      }
    }
  };
  auto farthest = [&](const std::vector<double>& dist) {
    int best = 0;
    for (int i = 0; i < m; ++i) {
      if (std::isfinite(dist[i]) && dist[i] > dist[best]) best = i;
    }
    return best;
  };
  std::vector<double> dist;
  dijkstra(0, &dist);
  const int end_a = farthest(dist);
  dijkstra(end_a, &dist);
  const double length = dist[farthest(dist)];
  t->resize(m);
  for (int i = 0; i < m; ++i) {
    (*t)[i] = length > 0 && std::isfinite(dist[i]) ? std::clamp(dist[i] / length, 0.0, 1.0) : 0.0;
  }
  return length;
}

// One weighted least-squares solve for the control points: sum_k r_k^T W_k r_k + bending energy,
// r_k = C(t_k) - x_k. With W_k = I this is point-distance minimization (PDM); with the
// tangent/normal weights of Wang et al. it is one squared-distance (SDM) step.
bool SolveControlPoints(const std::vector<Eigen::Vector3d>& x, const std::vector<double>& t,
                        const std::vector<Eigen::Matrix3d>* weights, double smoothing,
                        CurbSpline* s) {
  const int n = int(s->control_points.size());
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(3 * n, 3 * n);
  Eigen::VectorXd b = Eigen::VectorXd::Zero(3 * n);
  double basis[kDegree + 1];
  for (size_t k = 0; k < x.size(); ++k) {
    const int span = FindSpan(s->knots, kDegree, n, t[k]);
    BasisFunctions(s->knots, kDegree, span, t[k], basis);
    const Eigen::Matrix3d W = weights ? (*weights)[k] : Eigen::Matrix3d::Identity();
    const Eigen::Vector3d Wx = W * x[k];
    for (int j = 0; j <= kDegree; ++j) {
      const int cj = span - kDegree + j;
      b.segment<3>(3 * cj) += basis[j] * Wx;
      for (int l = 0; l <= kDegree; ++l) {
        const int cl = span - kDegree + l;
        A.block<3, 3>(3 * cj, 3 * cl) += basis[j] * basis[l] * W;
      }
    }
  }
  // Bending energy: smoothing * sum |P_{i-1} - 2 P_i + P_{i+1}|^2.
  const double coeff[3] = {1.0, -2.0, 1.0};
  for (int i = 1; i + 1 < n; ++i) {
    for (int a = 0; a < 3; ++a) {
      for (int c = 0; c < 3; ++c) {
        A.block<3, 3>(3 * (i - 1 + a), 3 * (i - 1 + c)) +=
            smoothing * coeff[a] * coeff[c] * Eigen::Matrix3d::Identity();
      }
    }
  }
  A.diagonal().array() += 1e-9 * (1.0 + A.diagonal().maxCoeff());  // keeps A definite
  const Eigen::LDLT<Eigen::MatrixXd> ldlt(A);
  if (ldlt.info() != Eigen::Success) return false;
  const Eigen::VectorXd p = ldlt.solve(b);
  if (!p.allFinite()) return false;
  for (int i = 0; i < n; ++i) s->control_points[i] = p.segment<3>(3 * i);
  return true;
}

// Wang, Pottmann, Liu (2006): the squared distance of x to the curve near its foot point C(t),
// to second order, is d/(d - rho) [(C - x).T]^2 + [(C - x).N]^2 for x on the convex side
// (d < 0) and [(C - x).N]^2 for 0 <= d < rho (rho the radius of curvature, d the signed distance
// towards the centre of curvature). In 3D we use the whole normal plane for the second term and
// keep a small floor on the tangent weight so the system stays well posed.
// A foot point at an end of the open curve: the distance is to that end point, all directions
// count (otherwise the ends could slide out along the tangent at little cost).
Eigen::Matrix3d SdmWeight(const CurbSpline& s, double t, const Eigen::Vector3d& x) {
  if (t <= 1e-9 || t >= 1.0 - 1e-9) return Eigen::Matrix3d::Identity();
  const Eigen::Vector3d c = Evaluate(s, t), d1 = Derivative(s, t, 1), d2 = Derivative(s, t, 2);
  const double speed = d1.norm();
  if (!(speed > 1e-12)) return Eigen::Matrix3d::Identity();
  const Eigen::Vector3d T = d1 / speed;
  const Eigen::Vector3d acc_normal = d2 - d2.dot(T) * T;  // curvature vector * speed^2
  const double kappa = acc_normal.norm() / (speed * speed);
  double alpha = 0.0;
  if (kappa > 1e-9) {
    const Eigen::Vector3d N = acc_normal.normalized();  // towards the centre of curvature
    const double rho = 1.0 / kappa;
    const double d = (x - c).dot(N);
    if (d < 0) alpha = -d / (-d + rho);
  }
  alpha = std::max(alpha, 0.05);
  return Eigen::Matrix3d::Identity() - (1.0 - alpha) * T * T.transpose();
}

// Fits a spline with `n` control points to x (initial parameters t). The points with the
// smallest and the largest initial parameter stay pinned to the curve's ends (t = 0 and 1):
// without them an open curve's ends slide out beyond the data at no cost.
bool FitSpline(const std::vector<Eigen::Vector3d>& x, std::vector<double> t, int n,
               const ParameterizationOptions& o, CurbSpline* s) {
  const size_t first = std::min_element(t.begin(), t.end()) - t.begin();
  const size_t last = std::max_element(t.begin(), t.end()) - t.begin();
  {
    const double t0 = t[first], t1 = t[last];
    if (!(t1 > t0)) return false;
    for (double& v : t) v = (v - t0) / (t1 - t0);
  }
  auto reproject = [&]() {
    for (size_t k = 0; k < x.size(); ++k) {
      t[k] = k == first ? 0.0 : k == last ? 1.0 : Project(*s, x[k], t[k]);
    }
  };
  s->degree = kDegree;
  s->knots = ClampedUniformKnots(n, kDegree);
  s->control_points.assign(n, Eigen::Vector3d::Zero());
  const double smoothing = o.smoothing_weight * double(x.size());
  // Point-distance minimization: the starting step.
  for (int it = 0; it < std::max(1, o.pdm_iterations); ++it) {
    if (!SolveControlPoints(x, t, nullptr, smoothing, s)) return false;
    reproject();
  }
  // Squared-distance minimization.
  std::vector<Eigen::Matrix3d> W(x.size());
  for (int it = 0; it < o.sdm_iterations; ++it) {
    for (size_t k = 0; k < x.size(); ++k) W[k] = SdmWeight(*s, t[k], x[k]);
    if (!SolveControlPoints(x, t, &W, smoothing, s)) return false;
    reproject();
  }
  return IsValidSpline(*s, nullptr);
}

int CountWithin(const pcl::KdTreeFLANN<pcl::PointXYZ>& tree, const pcl::PointCloud<pcl::PointXYZ>& q,
                double radius) {
  int count = 0;
  pcl::Indices idx(1);
  std::vector<float> d2(1);
  for (const auto& p : q.points) {
    if (tree.nearestKSearch(p, 1, idx, d2) > 0 && d2[0] <= radius * radius) ++count;
  }
  return count;
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t h = v.size() / 2;
  return v.size() % 2 ? v[h] : 0.5 * (v[h - 1] + v[h]);
}

}  // namespace

// ---- options -------------------------------------------------------------------------------------

bool ParameterizationOptions::IsValid(std::string* error) const {
  auto fail = [&](const char* message) {
    if (error) *error = message;
    return false;
  };
  if (!(voxel_leaf_m > 0.01 && voxel_leaf_m <= 10)) return fail("voxel_leaf_m: must be in (0.01, 10]");
  if (!(cluster_tolerance_m > 0 && cluster_tolerance_m <= 100)) {
    return fail("cluster_tolerance_m: must be in (0, 100]");
  }
  if (min_voxel_observations < 1) return fail("min_voxel_observations: must be >= 1");
  if (!(min_voxel_fraction >= 0.0 && min_voxel_fraction <= 1.0)) {
    return fail("min_voxel_fraction: must be in [0, 1]");
  }
  if (!(visibility_range_m > 0.0 && visibility_range_m <= 500.0)) {
    return fail("visibility_range_m: must be in (0, 500] m");
  }
  if (min_cluster_voxels < 1) return fail("min_cluster_voxels: must be >= 1");
  if (!(max_subcluster_extent_m > 1)) return fail("max_subcluster_extent_m: must be > 1");
  if (!(min_length_width_ratio >= 1)) return fail("min_length_width_ratio: must be >= 1");
  if (!(resplit_min_extent_m > 0)) return fail("resplit_min_extent_m: must be > 0");
  if (!(wide_segment_width_m > 0)) return fail("wide_segment_width_m: must be > 0");
  if (min_fit_voxels < 4) return fail("min_fit_voxels: must be >= 4 (degree + 1)");
  if (!(control_points_per_m > 0 && control_points_per_m <= 10)) {
    return fail("control_points_per_m: must be in (0, 10]");
  }
  if (min_control_points < 4) return fail("min_control_points: must be >= 4 (cubic)");
  if (wide_control_points < min_control_points) {
    return fail("wide_control_points: must be >= min_control_points");
  }
  if (ransac_iterations < 1) return fail("ransac_iterations: must be >= 1");
  if (!(ransac_subset_fraction > 0 && ransac_subset_fraction <= 1)) {
    return fail("ransac_subset_fraction: must be in (0, 1]");
  }
  if (pdm_iterations < 1) return fail("pdm_iterations: must be >= 1");
  if (sdm_iterations < 0) return fail("sdm_iterations: must be >= 0");
  if (!(smoothing_weight >= 0)) return fail("smoothing_weight: must be >= 0");
  if (!(inlier_distance_m > 0)) return fail("inlier_distance_m: must be > 0");
  if (!(score_sample_spacing_m > 0.001)) return fail("score_sample_spacing_m: must be > 0.001");
  if (!(min_goodness >= 0 && min_goodness <= 1)) return fail("min_goodness: must be in [0, 1]");
  if (!(refit_below_goodness >= 0 && refit_below_goodness <= 1)) {
    return fail("refit_below_goodness: must be in [0, 1]");
  }
  if (!(refit_min_gain >= 0 && refit_min_gain <= 1)) return fail("refit_min_gain: must be in [0, 1]");
  return true;
}

void ReadOptions(config::Section& s, ParameterizationOptions* o) {
  s.Get("voxel_leaf_m", &o->voxel_leaf_m);
  s.Get("cluster_tolerance_m", &o->cluster_tolerance_m);
  s.Get("min_voxel_observations", &o->min_voxel_observations);
  s.Get("min_voxel_fraction", &o->min_voxel_fraction);
  s.Get("visibility_range_m", &o->visibility_range_m);
  s.Get("min_cluster_voxels", &o->min_cluster_voxels);
  s.Get("max_subcluster_extent_m", &o->max_subcluster_extent_m);
  s.Get("min_length_width_ratio", &o->min_length_width_ratio);
  s.Get("resplit_min_extent_m", &o->resplit_min_extent_m);
  s.Get("wide_segment_width_m", &o->wide_segment_width_m);
  s.Get("min_fit_voxels", &o->min_fit_voxels);
  s.Get("control_points_per_m", &o->control_points_per_m);
  s.Get("min_control_points", &o->min_control_points);
  s.Get("wide_control_points", &o->wide_control_points);
  s.Get("ransac_iterations", &o->ransac_iterations);
  s.Get("ransac_subset_fraction", &o->ransac_subset_fraction);
  s.Get("pdm_iterations", &o->pdm_iterations);
  s.Get("sdm_iterations", &o->sdm_iterations);
  s.Get("smoothing_weight", &o->smoothing_weight);
  s.Get("inlier_distance_m", &o->inlier_distance_m);
  s.Get("score_sample_spacing_m", &o->score_sample_spacing_m);
  s.Get("min_goodness", &o->min_goodness);
  s.Get("refit_below_goodness", &o->refit_below_goodness);
  s.Get("refit_min_gain", &o->refit_min_gain);
  std::int64_t seed = static_cast<std::int64_t>(o->seed);
  s.Get("seed", &seed);
  o->seed = static_cast<std::uint64_t>(seed);
  s.Validate([&](std::string* e) { return o->IsValid(e); });
}

bool AttachOptions::IsValid(std::string* error) const {
  if (!(max_time_offset_s > 0)) {
    if (error) *error = "max_time_offset_s: must be > 0";
    return false;
  }
  return true;
}

bool CurbMapOptions::IsValid(std::string* error) const {
  if (!attach.IsValid(error) || !parameterization.IsValid(error)) return false;
  std::string why;
  if (!merge.IsValid(&why)) return (*error = "merge." + why, false);
  return true;
}

void ReadOptions(config::Section& s, CurbMapOptions* o) {
  s.Get("max_time_offset_s", &o->attach.max_time_offset_s);
  s.Validate([&](std::string* e) { return o->attach.IsValid(e); });
  ReadOptions(s, &o->parameterization);
  if (s.Has("merge")) {
    config::Section merge = s.Child("merge");
    ReadOptions(merge, &o->merge);
  }
}

// ---- summaries -----------------------------------------------------------------------------------

double ParameterizationSummary::CompressionVsVoxels() const {
  const std::int64_t stored = spline_bytes + fallback_bytes;
  return stored > 0 ? double(voxel_bytes) / double(stored) : 0.0;
}

double ParameterizationSummary::CompressionVsFloatVoxels() const {
  const std::int64_t stored = spline_bytes + fallback_bytes;
  std::int64_t points = 0;
  for (const auto& r : segment_reports) points += r.voxels;
  return stored > 0 ? double(points * kFloatPointBytes) / double(stored) : 0.0;
}

std::string ParameterizationSummary::BriefReport() const {
  return fmt::format(
      "curb parameterization: {} points -> {} voxels ({} sparse dropped), {} clusters, {} "
      "segments: {} splines, {} fallbacks ({} points); RMS {:.3f} m; GS min/median/mean "
      "{:.2f}/{:.2f}/{:.2f}; {} B stored ({:.1f}x vs the voxel means as float xyz, {:.1f}x vs "
      "them in the store's encoding)",
      input_points, voxels, sparse_voxels, clusters, segments, splines, fallbacks, fallback_points, rms_m,
      goodness_min, goodness_median, goodness_mean, spline_bytes + fallback_bytes,
      CompressionVsFloatVoxels(), CompressionVsVoxels());
}

std::string ParameterizationSummary::FullReport() const {
  std::ostringstream out;
  out << BriefReport() << "\n";
  out << fmt::format("  dropped voxels: {} sparse (< min_voxel_observations), {} in small clusters\n",
                     sparse_voxels, dropped_voxels);
  out << fmt::format("  bytes: splines {}, fallbacks {}, voxels {}, raw {}\n", spline_bytes,
                     fallback_bytes, voxel_bytes, raw_bytes);
  for (size_t i = 0; i < segment_reports.size(); ++i) {
    const auto& r = segment_reports[i];
    out << fmt::format("  segment {}: {} voxels, {:.1f} x {:.1f} m{}: ", i, r.voxels, r.length_m,
                       r.width_m, r.wide ? " (wide)" : "");
    if (r.spline) {
      out << fmt::format("spline, {} control points, GS {:.2f}, RMS {:.3f} m\n", r.control_points,
                         r.goodness, r.rms_m);
    } else {
      out << "raw points (" << r.fallback_reason << ")\n";
    }
  }
  return out.str();
}

std::string CurbMapSummary::BriefReport() const {
  return fmt::format("{} curb observations, {} attached ({} too far in time), {} points; ",
                     attach.observations, attach.attached, attach.dropped_far_in_time,
                     attach.points) +
         parameterization.BriefReport() +
         (merge.points_checked > 0 ? "; " + merge.BriefReport() : "");
}

// ---- measures ------------------------------------------------------------------------------------

double GoodnessScore(const CurbSpline& spline, const std::vector<Eigen::Vector3d>& points,
                     double inlier_distance, double sample_spacing) {
  return GoodnessFactors(spline, points, inlier_distance, sample_spacing, nullptr);
}

double GoodnessFactors(const CurbSpline& spline, const std::vector<Eigen::Vector3d>& points,
                       double inlier_distance, double sample_spacing, double* point_fraction) {
  if (point_fraction) *point_fraction = 0.0;
  if (points.empty() || !IsValidSpline(spline, nullptr)) return 0.0;
  SplineSamplerOptions so;
  so.spacing_m = sample_spacing;
  std::vector<Eigen::Vector3f> samples;
  SplineSampler(so).Sample(spline, &samples);
  if (samples.empty()) return 0.0;
  const Eigen::Vector3d origin = points.front();
  auto raw = ToCloud(points, origin);
  auto sam = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  for (const auto& q : samples) {
    const Eigen::Vector3f l = (q.cast<double>() - origin).cast<float>();
    sam->push_back(pcl::PointXYZ(l.x(), l.y(), l.z()));
  }
  pcl::KdTreeFLANN<pcl::PointXYZ> raw_tree, sample_tree;
  raw_tree.setInputCloud(raw);
  sample_tree.setInputCloud(sam);
  const double spline_inliers = CountWithin(raw_tree, *sam, inlier_distance);
  const double point_inliers = CountWithin(sample_tree, *raw, inlier_distance);
  if (point_fraction) *point_fraction = point_inliers / double(raw->size());
  return (spline_inliers / double(sam->size())) * (point_inliers / double(raw->size()));
}

double RmsDistance(const CurbSpline& spline, const std::vector<Eigen::Vector3d>& points) {
  if (points.empty() || !IsValidSpline(spline, nullptr)) return 0.0;
  std::vector<double> gu;
  std::vector<Eigen::Vector3d> gp;
  ParameterGrid(spline, 32, &gu, &gp);
  double sum = 0.0;
  for (const auto& x : points) {
    const double t = ProjectGlobal(spline, x, gu, gp);
    sum += (Evaluate(spline, t) - x).squaredNorm();
  }
  return std::sqrt(sum / double(points.size()));
}

// ---- the parameterization -----------------------------------------------------------------------

CurbParameterization::CurbParameterization(const ParameterizationOptions& options)
    : options_(options) {}

bool CurbParameterization::Run(const std::vector<TaggedPoint>& points, CurbLayers* layers,
                               ParameterizationSummary* summary, std::string* error,
                               const std::vector<Eigen::Vector2d>* frame_origins) const {
  const ParameterizationOptions& o = options_;
  if (!o.IsValid(error)) return false;
  ParameterizationSummary sum;
  sum.input_points = int(points.size());
  {
    CurbPoints all;
    all.points.reserve(points.size());
    for (const auto& p : points) all.points.push_back(p.p_M.cast<float>());
    sum.raw_bytes = mapdb::EncodedSize(all);
  }

  // 1. Voxel means; sparse voxels (isolated false detections) are dropped.
  std::vector<Voxel> voxels = VoxelMeans(points, o.voxel_leaf_m, o.min_voxel_observations);
  sum.voxels = int(voxels.size());
  const RequiredObservations required(
      frame_origins ? *frame_origins : RequiredObservations::FrameOrigins(points), o);
  voxels.erase(std::remove_if(voxels.begin(), voxels.end(),
                              [&](const Voxel& v) { return v.observations < required(v.mean); }),
               voxels.end());
  sum.sparse_voxels = sum.voxels - int(voxels.size());
  if (voxels.empty()) {
    if (summary) *summary = sum;
    return true;
  }
  std::vector<Eigen::Vector3d> pts(voxels.size());
  for (size_t i = 0; i < voxels.size(); ++i) pts[i] = voxels[i].mean;
  const Eigen::Vector3d origin = pts.front();
  const auto cloud = ToCloud(pts, origin);

  // 2. Euclidean clustering into large segments.
  std::vector<int> all(pts.size());
  std::iota(all.begin(), all.end(), 0);
  std::vector<std::vector<int>> clusters = Components(cloud, all, o.cluster_tolerance_m);
  sum.clusters = int(clusters.size());

  // 3. Sub-clusters of at most max_subcluster_extent_m along their main axis, split at the middle
  //    of that axis and re-connected (a split can separate parts that were joined elsewhere).
  std::vector<std::vector<int>> work, subclusters;
  for (auto& c : clusters) {
    if (int(c.size()) < o.min_cluster_voxels) {
      sum.dropped_voxels += int(c.size());
    } else {
      work.push_back(std::move(c));
    }
  }
  // Cuts into k pieces of equal extent along the main axis (k = 2 at least).
  auto split = [&](const std::vector<int>& idx, const Shape& shape) {
    const int k = std::max(2, int(std::ceil(shape.length / o.max_subcluster_extent_m)));
    std::vector<std::vector<int>> pieces(k);
    for (int i : idx) {
      const double a = (pts[i].head<2>() - shape.centre).dot(shape.major) - shape.major_min;
      pieces[std::clamp(int(a / shape.length * k), 0, k - 1)].push_back(i);
    }
    for (const auto& piece : pieces) {
      if (piece.empty()) continue;
      for (auto& comp : Components(cloud, piece, o.cluster_tolerance_m)) work.push_back(comp);
    }
  };
  std::vector<Shape> shapes;
  while (!work.empty()) {
    std::vector<int> idx = std::move(work.back());
    work.pop_back();
    const Shape shape = ShapeOf(pts, idx);
    const bool ratio_ok = shape.ratio >= o.min_length_width_ratio;
    if (shape.length > o.max_subcluster_extent_m ||
        (!ratio_ok && shape.length > o.resplit_min_extent_m && idx.size() >= 2)) {
      split(idx, shape);
      continue;
    }
    subclusters.push_back(std::move(idx));
    shapes.push_back(shape);
  }
  // Deterministic order: by the first voxel index.
  std::vector<size_t> order(subclusters.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(),
            [&](size_t a, size_t b) { return subclusters[a].front() < subclusters[b].front(); });

  std::mt19937_64 rng(o.seed);
  std::vector<double> goodness;
  double sq_sum = 0.0;
  int sq_count = 0;
  for (size_t oi : order) {
    const std::vector<int>& idx = subclusters[oi];
    const Shape& shape = shapes[oi];
    SegmentReport report;
    report.voxels = int(idx.size());
    report.centre_M = shape.centre;
    report.length_m = shape.length;
    report.width_m = shape.width;
    report.wide = shape.width > o.wide_segment_width_m;

    std::vector<Eigen::Vector3d> x(idx.size());
    std::unordered_map<std::int64_t, int> votes;
    for (size_t k = 0; k < idx.size(); ++k) {
      x[k] = pts[idx[k]];
      ++votes[voxels[idx[k]].vertex.value];
    }
    const VertexId source(std::max_element(votes.begin(), votes.end(), [](const auto& a, const auto& b) {
                            return a.second < b.second || (a.second == b.second && a.first > b.first);
                          })->first);

    CurbSpline best;
    double best_score = -1.0;
    const bool ratio_ok = shape.ratio >= o.min_length_width_ratio;
    if (!ratio_ok) {
      report.fallback_reason = "ratio";
    } else if (int(idx.size()) < o.min_fit_voxels) {
      report.fallback_reason = "too few points";
    } else {
      // 4. RANSAC-like spline fitting over random subsets.
      std::vector<double> t;
      const double geodesic = GeodesicParameters(x, o.cluster_tolerance_m, &t);
      const int subset = std::max(o.min_fit_voxels,
                                  int(std::lround(o.ransac_subset_fraction * double(x.size()))));
      const int subset_size = std::min(subset, int(x.size()));
      // At most half as many control points as fitted points, so each fit stays determined.
      auto capped = [&](int n) { return std::max(o.min_control_points, std::min(n, subset_size / 2)); };
      // Every subset holds the two ends of the segment (smallest and largest geodesic parameter).
      const int end_a = int(std::min_element(t.begin(), t.end()) - t.begin());
      const int end_b = int(std::max_element(t.begin(), t.end()) - t.begin());
      std::vector<int> perm;
      for (int k = 0; k < int(x.size()); ++k) {
        if (k != end_a && k != end_b) perm.push_back(k);
      }
      auto ransac = [&](int n) {
        for (int it = 0; it < o.ransac_iterations; ++it) {
          std::shuffle(perm.begin(), perm.end(), rng);
          perm.insert(perm.begin(), {end_a, end_b});
          std::vector<Eigen::Vector3d> xs(subset_size);
          std::vector<double> ts(subset_size);
          for (int k = 0; k < subset_size; ++k) xs[k] = x[perm[k]], ts[k] = t[perm[k]];
          perm.erase(perm.begin(), perm.begin() + 2);
          CurbSpline candidate;
          if (!FitSpline(xs, ts, n, o, &candidate)) continue;
          const double score =
              GoodnessScore(candidate, x, o.inlier_distance_m, o.score_sample_spacing_m);
          if (score > best_score) best_score = score, best = std::move(candidate);
        }
      };
      const int n_wide = capped(o.wide_control_points);
      const int n_length =
          capped(std::max(o.min_control_points, int(std::lround(o.control_points_per_m * geodesic))));
      ransac(report.wide ? n_wide : n_length);
      // A bend the SVD width does not reveal (a sub-cluster cut through a corner) lowers GS:
      // refit such a segment as a wide one, and keep that only when it scores clearly better.
      if (!report.wide && best_score >= 0 && best_score < o.refit_below_goodness &&
          n_wide > n_length) {
        const CurbSpline narrow = best;
        const double narrow_score = best_score;
        best_score = -1.0;
        ransac(n_wide);
        if (best_score < narrow_score + o.refit_min_gain) {
          best = narrow, best_score = narrow_score;
        } else {
          report.wide = true;
        }
      }
      if (best_score < 0) {
        report.fallback_reason = "fit";
      } else if (best_score < o.min_goodness) {
        report.fallback_reason = "score";
        report.goodness = best_score;
      }
    }

    {
      CurbPoints as_raw;  // the baseline: this segment's voxel means stored raw
      as_raw.points.reserve(x.size());
      for (const auto& p : x) as_raw.points.push_back(p.cast<float>());
      report.voxel_bytes = mapdb::EncodedSize(as_raw);
      sum.voxel_bytes += report.voxel_bytes;
    }
    if (report.fallback_reason.empty()) {
      best.session = SessionId();
      best.source_vertex = source;
      report.spline = true;
      report.goodness = best_score;
      report.control_points = int(best.control_points.size());
      report.rms_m = RmsDistance(best, x);
      sq_sum += report.rms_m * report.rms_m * double(x.size());
      sq_count += int(x.size());
      goodness.push_back(best_score);
      report.bytes = mapdb::EncodedSize(best);
      sum.spline_bytes += report.bytes;
      ++sum.splines;
      layers->splines.push_back(std::move(best));
    } else {
      // 5. Raw (voxelized) fallback.
      CurbPoints set;
      set.source_vertex = source;
      set.points.reserve(x.size());
      for (const auto& p : x) set.points.push_back(p.cast<float>());
      report.bytes = mapdb::EncodedSize(set);
      sum.fallback_bytes += report.bytes;
      sum.fallback_points += int(x.size());
      ++sum.fallbacks;
      layers->point_sets.push_back(std::move(set));
    }
    sum.segment_reports.push_back(std::move(report));
  }
  sum.segments = int(sum.segment_reports.size());
  sum.rms_m = sq_count > 0 ? std::sqrt(sq_sum / sq_count) : 0.0;
  if (!goodness.empty()) {
    sum.goodness_min = *std::min_element(goodness.begin(), goodness.end());
    sum.goodness_median = Median(goodness);
    sum.goodness_mean = std::accumulate(goodness.begin(), goodness.end(), 0.0) / goodness.size();
  }
  if (summary) *summary = std::move(sum);
  return true;
}

// ---- attaching observations and the map-building step ---------------------------------------------

void AttachObservations(const std::vector<MapVertex>& vertices,
                        const std::vector<CurbObservation>& observations,
                        const AttachOptions& options, std::vector<TaggedPoint>* out,
                        AttachSummary* summary) {
  AttachSummary s;
  const std::int64_t max_dt = Duration::FromSeconds(options.max_time_offset_s).ns;
  for (const auto& obs : observations) {
    ++s.observations;
    const auto it = std::lower_bound(vertices.begin(), vertices.end(), obs.stamp,
                                     [](const MapVertex& v, Stamp st) { return v.stamp < st; });
    const MapVertex* nearest = nullptr;
    std::int64_t best = std::numeric_limits<std::int64_t>::max();
    for (auto c = it == vertices.begin() ? it : it - 1; c != vertices.end() && c <= it; ++c) {
      const std::int64_t dt = std::llabs((c->stamp - obs.stamp).ns);
      if (dt < best) best = dt, nearest = &*c;
    }
    if (!nearest || best > max_dt) {
      ++s.dropped_far_in_time;
      continue;
    }
    ++s.attached;
    // The pose at the observation's stamp: interpolated between the two vertices around it (linear
    // in position, slerp in rotation) when they are at most 2 max_time_offset_s apart, else the
    // nearest vertex's. A base map at 100 Hz hardly differs; a sparse one (KITTI's OXTS extract,
    // 0.03-0.2 s between packets at 8 m/s) would otherwise put the curbs up to 0.8 m off.
    Pose T_MB = nearest->T_MB;
    if (it != vertices.begin() && it != vertices.end() && it->stamp != obs.stamp) {
      const MapVertex& a = *(it - 1);
      const MapVertex& b = *it;
      const std::int64_t gap = (b.stamp - a.stamp).ns;
      if (gap > 0 && gap <= 2 * max_dt) {
        const double f = static_cast<double>((obs.stamp - a.stamp).ns) / static_cast<double>(gap);
        T_MB = Pose(a.T_MB.rotation().slerp(f, b.T_MB.rotation()).normalized(),
                    (1 - f) * a.T_MB.translation() + f * b.T_MB.translation());
      }
    }
    for (const auto& p : obs.points_B) {
      if (!p.allFinite()) continue;
      out->push_back({T_MB * p.cast<double>(), nearest->id, obs.stamp.ns,
                      T_MB.translation().head<2>(), true});
      ++s.points;
    }
  }
  if (summary) *summary = s;
}

bool BuildCurbLayers(const plugin::MapBuildInput& input, const CurbMapOptions& options,
                     plugin::MapLayerSink* sink, CurbMapSummary* summary, std::string* error) {
  auto fail = [&](const std::string& message) {
    if (error) *error = message;
    return false;
  };
  std::string why;
  if (!options.IsValid(&why)) return fail("curbstones map options: " + why);
  if (!input.session) return fail("curbstones map building: no session given");
  if (!sink) return fail("curbstones map building: no map layer sink given");
  for (size_t i = 1; i < input.vertices.size(); ++i) {
    if (input.vertices[i].stamp < input.vertices[i - 1].stamp) {
      return fail("curbstones map building: vertices not sorted by stamp (index " +
                  std::to_string(i) + ")");
    }
  }
  CurbMapSummary s;
  std::vector<TaggedPoint> points;
  for (const Stamp stamp : input.session->curb_stamps()) {
    CurbObservation obs;
    if (!input.session->ReadCurbs(stamp, &obs, &why)) return fail(why);
    obs.stamp = stamp;
    AttachSummary one;
    AttachObservations(input.vertices, {obs}, options.attach, &points, &one);
    s.attach.observations += one.observations;
    s.attach.attached += one.attached;
    s.attach.dropped_far_in_time += one.dropped_far_in_time;
    s.attach.points += one.points;
  }
  // Every attached frame's origin, before merging leaves points out (min_voxel_fraction).
  const std::vector<Eigen::Vector2d> frame_origins = RequiredObservations::FrameOrigins(points);
  if (options.merge.enabled && input.existing && !points.empty()) {
    // Points along curbs the map already has are left out (session_merge.h).
    std::vector<Eigen::Vector3d> p_M(points.size());
    for (std::size_t i = 0; i < points.size(); ++i) p_M[i] = points[i].p_M;
    const std::vector<bool> covered =
        CoveredByExisting(p_M, *input.existing, options.merge.distance_m);
    std::vector<TaggedPoint> kept;
    kept.reserve(points.size());
    for (std::size_t i = 0; i < points.size(); ++i) {
      if (!covered[i]) kept.push_back(points[i]);
    }
    s.merge.points_checked = static_cast<int>(points.size());
    s.merge.points_covered = static_cast<int>(points.size() - kept.size());
    points = std::move(kept);
  }
  CurbLayers layers;
  if (!CurbParameterization(options.parameterization)
           .Run(points, &layers, &s.parameterization, &why, &frame_origins)) {
    return fail("curbstones map options: " + why);
  }
  for (auto& spline : layers.splines) {
    spline.session = input.session_id;
    sink->AddCurbSpline(spline);
  }
  for (auto& set : layers.point_sets) {
    set.session = input.session_id;
    sink->AddCurbPoints(set);
  }
  if (summary) *summary = std::move(s);
  return true;
}

}  // namespace mozard::curbstones
