#include "mozard/curbstones/detector.h"

#include <fmt/format.h>
#include <pcl/ModelCoefficients.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/segmentation/sac_segmentation.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <numeric>
#include <random>
#include <unordered_map>

#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "mozard/core/linalg.h"

namespace mozard::curbstones {
namespace {

double Range(const LidarPoint& p) { return std::hypot(double(p.x), double(p.y)); }

// The ground: a plane z = a x + b y + c through the low points, plus a per-cell offset (the low
// percentile of the residuals of the cell's near-plane points) for slopes and road camber.
class Ground {
 public:
  bool Fit(const std::vector<LidarPoint>& pts, const CurbDetectorOptions& o) {
    auto cloud = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
    for (const auto& p : pts) {
      const double r = Range(p);
      if (r >= o.min_range_m && r <= std::min(o.max_range_m, 25.0)) {
        cloud->push_back(pcl::PointXYZ(p.x, p.y, p.z));
      }
    }
    if (cloud->size() < 100) return false;
    pcl::SACSegmentation<pcl::PointXYZ> sac;
    sac.setModelType(pcl::SACMODEL_PERPENDICULAR_PLANE);
    sac.setAxis(Eigen::Vector3f::UnitZ());
    sac.setEpsAngle(15.0 * M_PI / 180.0);
    sac.setMethodType(pcl::SAC_RANSAC);
    sac.setDistanceThreshold(o.ground_plane_distance_m);
    sac.setMaxIterations(200);
    sac.setProbability(0.999);
    pcl::PointIndices inliers;
    pcl::ModelCoefficients coeff;
    sac.setInputCloud(cloud);
    sac.segment(inliers, coeff);
    if (inliers.indices.size() < 50 || coeff.values.size() != 4 ||
        std::abs(coeff.values[2]) < 0.5) {
      return false;
    }
    // n . p + d = 0  ->  z = -(nx x + ny y + d) / nz
    a_ = -coeff.values[0] / coeff.values[2];
    b_ = -coeff.values[1] / coeff.values[2];
    c_ = -coeff.values[3] / coeff.values[2];
    cell_ = o.ground_cell_m;
    std::unordered_map<long long, std::vector<float>> residuals;
    for (const auto& p : pts) {
      const double r = p.z - Plane(p.x, p.y);
      if (std::abs(r) < 0.5) residuals[Key(p.x, p.y)].push_back(float(r));
    }
    for (auto& [key, res] : residuals) {
      if (res.size() < 5) continue;
      const size_t k = res.size() / 10;
      std::nth_element(res.begin(), res.begin() + k, res.end());
      offset_[key] = res[k];
    }
    return true;
  }

  double Height(double x, double y, double z) const {
    const auto it = offset_.find(Key(x, y));
    return z - Plane(x, y) - (it == offset_.end() ? 0.0 : it->second);
  }

 private:
  double Plane(double x, double y) const { return a_ * x + b_ * y + c_; }
  long long Key(double x, double y) const {
    const long long i = static_cast<long long>(std::floor(x / cell_));
    const long long j = static_cast<long long>(std::floor(y / cell_));
    return (i + (1LL << 20)) * (1LL << 21) + (j + (1LL << 20));
  }
  double a_ = 0, b_ = 0, c_ = 0, cell_ = 2.0;
  std::unordered_map<long long, float> offset_;
};

// Maximum height above ground per 0.25 m cell: a vertical obstacle (car side, wall) shows high
// points right above a low ring, a curb does not.
class HeightGrid {
 public:
  static constexpr double kCell = 0.25;
  void Add(double x, double y, double h) {
    float& m = max_.try_emplace(Key(Index(x), Index(y)), -1e9f).first->second;
    m = std::max(m, float(h));
  }
  double MaxAround(double x, double y) const {
    double m = -1e9;
    const long long i = Index(x), j = Index(y);
    for (long long di = -1; di <= 1; ++di) {
      for (long long dj = -1; dj <= 1; ++dj) {
        const auto it = max_.find(Key(i + di, j + dj));
        if (it != max_.end()) m = std::max(m, double(it->second));
      }
    }
    return m;
  }

 private:
  static long long Index(double v) { return static_cast<long long>(std::floor(v / kCell)); }
  static long long Key(long long i, long long j) {
    return (i + (1LL << 24)) * (1LL << 25) + (j + (1LL << 24));
  }
  std::unordered_map<long long, float> max_;
};

// One ring in azimuth order, with arc length along its xy trace and prefix sums for windows.
struct Ring {
  std::vector<int> idx;
  std::vector<double> s, z, h;
  std::vector<double> sum_z, sum_zz, sum_s, sum_ss, sum_sz;  // prefix sums (size + 1)
  std::vector<int> gap_count;  // prefix count of gaps > max_gap (size)

  struct Stats {
    int n = 0;
    double mean = 0, sigma = 0;
    double mean_s = 0, slope = 0;  // line z = mean + slope * (s - mean_s)
    double At(double s_query) const { return mean + slope * (s_query - mean_s); }
  };
  // Points [a, b] inclusive.
  Stats Window(int a, int b) const {
    Stats st;
    st.n = b - a + 1;
    if (st.n <= 0) return st;
    const double sz = sum_z[b + 1] - sum_z[a], szz = sum_zz[b + 1] - sum_zz[a];
    const double ss = sum_s[b + 1] - sum_s[a], sss = sum_ss[b + 1] - sum_ss[a];
    const double ssz = sum_sz[b + 1] - sum_sz[a];
    st.mean = sz / st.n;
    st.sigma = std::sqrt(std::max(0.0, szz / st.n - st.mean * st.mean));
    st.mean_s = ss / st.n;
    const double var_s = sss / st.n - st.mean_s * st.mean_s;
    st.slope = var_s > 1e-8 ? (ssz / st.n - st.mean_s * st.mean) / var_s : 0.0;
    return st;
  }
  bool Gapless(int a, int b) const { return a >= b || gap_count[b] - gap_count[a] == 0; }
  // Arc length along the ring, heights and the prefix sums of the points `idx` (set before).
  void Fill(const std::vector<LidarPoint>& pts, const std::vector<double>& h, double max_gap);
};

// A dense square grid centred on the sensor (the region of interest is a disc of a few tens of
// metres: a flat array is far faster than a hash map for 10^5 points).
template <typename T>
class DenseGrid {
 public:
  DenseGrid(double half_extent, double cell, T init)
      : half_(half_extent),
        cell_(cell),
        n_(std::max(1, int(std::ceil(2 * half_extent / cell)))),
        v_(size_t(n_) * n_, init) {}
  int Index(double x, double y) const {
    const double fx = (x + half_) / cell_, fy = (y + half_) / cell_;
    if (!(fx >= 0 && fy >= 0 && fx < n_ && fy < n_)) return -1;
    return int(fx) * n_ + int(fy);
  }
  int n() const { return n_; }
  double cell() const { return cell_; }
  double Centre(int i) const { return (i + 0.5) * cell_ - half_; }
  T& at(int index) { return v_[size_t(index)]; }
  const T& at(int index) const { return v_[size_t(index)]; }

 private:
  double half_, cell_;
  int n_;
  std::vector<T> v_;
};

// Ground for the lines method: the lowest point per cell; a plane z = a x + b y + c through the
// cell minima (least squares, outliers rejected: cells without ground, e.g. under a car, have
// high minima); per cell the lowest minimum of its 3x3 neighbourhood, clamped to the plane
// +- ground_max_height_m (a cell with only a car or a wall in it takes the plane).
class GridGround {
 public:
  GridGround(double half_extent, const CurbDetectorOptions& o)
      : o_(o),
        min_(half_extent, o.ground_grid_cell_m, kEmpty),
        ground_(half_extent, o.ground_grid_cell_m, 0.0f) {}

  bool Fit(const std::vector<LidarPoint>& pts) {
    for (const auto& p : pts) {
      const int k = min_.Index(p.x, p.y);
      if (k >= 0) min_.at(k) = std::min(min_.at(k), p.z);
    }
    const int n = min_.n();
    struct Cell {
      double x, y, z;
    };
    std::vector<Cell> cells;
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < n; ++j) {
        const float z = min_.at(i * n + j);
        const double x = min_.Centre(i), y = min_.Centre(j);
        const double r = std::hypot(x, y);
        if (z != kEmpty && r >= o_.min_range_m && r <= o_.max_range_m) cells.push_back({x, y, z});
      }
    }
    if (cells.size() < 10) return false;
    // Start from the lower half of the minima (the road is the lowest surface around), then
    // reject by residual.
    std::vector<double> zs;
    for (const auto& c : cells) zs.push_back(c.z);
    std::nth_element(zs.begin(), zs.begin() + zs.size() / 4, zs.end());
    double a = 0, b = 0, c0 = zs[zs.size() / 4];
    double tolerance = 0.5;
    for (int iteration = 0; iteration < 4; ++iteration) {
      Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
      Eigen::Vector3d rhs = Eigen::Vector3d::Zero();
      int used = 0;
      for (const auto& c : cells) {
        const double res = c.z - (a * c.x + b * c.y + c0);
        if (std::abs(res) > tolerance) continue;
        const Eigen::Vector3d row(c.x, c.y, 1.0);
        A += row * row.transpose();
        rhs += row * c.z;
        ++used;
      }
      if (used < 10) return false;
      const Eigen::Vector3d sol = A.ldlt().solve(rhs);
      if (!sol.allFinite()) return false;
      a = sol.x(), b = sol.y(), c0 = sol.z();
      tolerance = std::max(0.5 * tolerance, o_.ground_max_height_m);
    }
    if (std::hypot(a, b) > std::tan(15.0 * M_PI / 180.0)) return false;  // no road is that steep
    a_ = a, b_ = b, c_ = c0;
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < n; ++j) {
        float m = kEmpty;
        for (int di = -1; di <= 1; ++di) {
          for (int dj = -1; dj <= 1; ++dj) {
            const int ii = i + di, jj = j + dj;
            if (ii >= 0 && jj >= 0 && ii < n && jj < n) m = std::min(m, min_.at(ii * n + jj));
          }
        }
        const double plane = a_ * min_.Centre(i) + b_ * min_.Centre(j) + c_;
        const double g = m == kEmpty ? plane
                                     : std::clamp(double(m), plane - o_.ground_max_height_m,
                                                  plane + o_.ground_max_height_m);
        ground_.at(i * n + j) = float(g);
      }
    }
    return true;
  }

  double Height(double x, double y, double z) const {
    const int k = ground_.Index(x, y);
    return z - (k >= 0 ? double(ground_.at(k)) : a_ * x + b_ * y + c_);
  }
  // Height above the ground plane (no per-cell steps: for comparing nearby points).
  double PlaneHeight(double x, double y, double z) const { return z - (a_ * x + b_ * y + c_); }

 private:
  static constexpr float kEmpty = std::numeric_limits<float>::max();
  const CurbDetectorOptions& o_;
  DenseGrid<float> min_;
  DenseGrid<float> ground_;
  double a_ = 0, b_ = 0, c_ = 0;
};

// The maximum height above ground per 0.25 m cell, dense (see HeightGrid).
class DenseHeightGrid {
 public:
  explicit DenseHeightGrid(double half_extent) : grid_(half_extent, HeightGrid::kCell, -1e9f) {}
  void Add(double x, double y, double h) {
    const int k = grid_.Index(x, y);
    if (k >= 0) grid_.at(k) = std::max(grid_.at(k), float(h));
  }
  double MaxAround(double x, double y) const {
    const int k = grid_.Index(x, y);
    if (k < 0) return -1e9;
    const int n = grid_.n(), i = k / n, j = k % n;
    double m = -1e9;
    for (int ii = std::max(0, i - 1); ii <= std::min(n - 1, i + 1); ++ii) {
      for (int jj = std::max(0, j - 1); jj <= std::min(n - 1, j + 1); ++jj) {
        m = std::max(m, double(grid_.at(ii * n + jj)));
      }
    }
    return m;
  }

 private:
  DenseGrid<float> grid_;
};

// One ring's points in azimuth order with arc length and prefix sums (as Ring), and per point
// the statistics of the flat window ending at it and of the one starting at it, computed once.
// The lines method keeps its ring buffers across rings (no reallocation per ring).
using RingProfile = Ring;

void Ring::Fill(const std::vector<LidarPoint>& pts, const std::vector<double>& h_all,
                double max_gap) {
  const std::vector<int>& m = idx;
  const int n = int(m.size());
  s.resize(n);
  z.resize(n);
  h.resize(n);
  sum_z.assign(n + 1, 0.0);
  sum_zz.assign(n + 1, 0.0);
  sum_s.assign(n + 1, 0.0);
  sum_ss.assign(n + 1, 0.0);
  sum_sz.assign(n + 1, 0.0);
  gap_count.assign(n, 0);
  for (int k = 0; k < n; ++k) {
    const LidarPoint& p = pts[m[k]];
    const double step = k ? std::hypot(p.x - pts[m[k - 1]].x, p.y - pts[m[k - 1]].y) : 0.0;
    s[k] = k ? s[k - 1] + step : 0.0;
    gap_count[k] = (k ? gap_count[k - 1] : 0) + (step > max_gap ? 1 : 0);
    z[k] = p.z;
    h[k] = h_all[m[k]];
    sum_z[k + 1] = sum_z[k] + p.z;
    sum_zz[k + 1] = sum_zz[k] + double(p.z) * p.z;
    sum_s[k + 1] = sum_s[k] + s[k];
    sum_ss[k + 1] = sum_ss[k] + s[k] * s[k];
    sum_sz[k + 1] = sum_sz[k] + s[k] * p.z;
  }
}

// One curb crossing of a ring: the middle of its face (LiDAR frame).
struct StepCandidate {
  Eigen::Vector3d p;          // the middle of the face
  Eigen::Vector2d low, high;  // xy of the middle of the low and of the high side window
  bool strong = true;         // >= min_step_m and no obstacle (else: only extends a line)
};

// Steps along one ring (method lines): the same rules as the step method's loop, with the flat
// windows evaluated once per point instead of once per (i, j) pair.
void FindRingSteps(const std::vector<LidarPoint>& pts, const std::vector<int>& ring_points,
                   const std::vector<double>& h, const DenseHeightGrid& grid,
                   const CurbDetectorOptions& o, RingProfile* ring,
                   std::vector<StepCandidate>* out) {
  // Points closer than ring_spacing_m to the previous kept one add nothing to a curb step (an
  // HDL-64 samples the ground every few mm near the car): skip them.
  std::vector<int>& m = ring->idx;
  m.clear();
  for (const int i : ring_points) {
    if (!m.empty()) {
      const LidarPoint &p = pts[i], &q = pts[m.back()];
      const double dx = p.x - q.x, dy = p.y - q.y;
      if (dx * dx + dy * dy < o.ring_spacing_m * o.ring_spacing_m) continue;
    }
    m.push_back(i);
  }
  const int n = int(m.size());
  if (n < 2 * o.min_window_points) return;
  RingProfile& r = *ring;
  r.Fill(pts, h, o.max_gap_m);
  auto flat = [&](const Ring::Stats& st) {
    return st.sigma <= o.max_side_sigma_m && std::abs(st.slope) <= o.max_side_slope;
  };
  // Window ending at i: [before[i], i]; window starting at j: [j, after[j]]; -1 when not flat.
  std::vector<int> before(n, -1), after(n, -1);
  for (int i = 0, a = 0; i < n; ++i) {
    while (r.s[i] - r.s[a] > o.window_m) ++a;
    if (i - a + 1 >= o.min_window_points && r.Gapless(a, i) && flat(r.Window(a, i))) before[i] = a;
  }
  for (int j = n - 1, b = n - 1; j >= 0; --j) {
    while (r.s[b] - r.s[j] > o.window_m) --b;
    if (b - j + 1 >= o.min_window_points && r.Gapless(j, b) && flat(r.Window(j, b))) after[j] = b;
  }
  // The level and slope of each flat window at its inner end.
  std::vector<double> level_a(n, 0.0), slope_a(n, 0.0), level_b(n, 0.0), slope_b(n, 0.0);
  for (int k = 0; k < n; ++k) {
    if (before[k] >= 0) {
      const Ring::Stats A = r.Window(before[k], k);
      level_a[k] = A.At(r.s[k]), slope_a[k] = A.slope;
    }
    if (after[k] >= 0) {
      const Ring::Stats B = r.Window(k, after[k]);
      level_b[k] = B.At(r.s[k]), slope_b[k] = B.slope;
    }
  }
  const bool extend = o.line_extend_min_step_m > 0;
  const double min_step = extend ? std::min(o.min_step_m, o.line_extend_min_step_m) : o.min_step_m;
  for (int i = 0; i < n; ++i) {
    if (before[i] < 0) continue;
    const int a = before[i];
    // The first strong step across the face wins; else the first weak one (extend only).
    StepCandidate weak;
    int weak_j = -1;
    for (int j = i + 1;
         j < n && r.s[j] - r.s[i] <= o.max_face_width_m && r.gap_count[j] == r.gap_count[i]; ++j) {
      if (after[j] < 0) continue;
      const int b = after[j];
      const double face = r.s[j] - r.s[i];
      const double step = level_b[j] - level_a[i] - 0.5 * (slope_a[i] + slope_b[j]) * face;
      if (std::abs(step) < min_step || std::abs(step) > o.max_step_m) continue;
      const Ring::Stats A = r.Window(a, i), B = r.Window(j, b);
      const bool up = step > 0;
      const int lo_a = up ? a : j, lo_b = up ? i : b, hi_a = up ? j : a, hi_b = up ? b : i;
      const double h_low = r.Window(lo_a, lo_b).mean - r.z[lo_a] + r.h[lo_a];
      const double h_high = r.Window(hi_a, hi_b).mean - r.z[hi_a] + r.h[hi_a];
      if (h_low > o.max_low_side_height_m || h_high > o.max_high_side_height_m) continue;
      const LidarPoint& hp = pts[m[(hi_a + hi_b) / 2]];
      const bool strong =
          std::abs(step) >= o.min_step_m && grid.MaxAround(hp.x, hp.y) <= o.max_high_side_height_m;
      if (!strong && (!extend || weak_j >= 0)) continue;
      const LidarPoint &pi = pts[m[i]], &pj = pts[m[j]];
      const LidarPoint &pl = pts[m[(lo_a + lo_b) / 2]], &ph = pts[m[(hi_a + hi_b) / 2]];
      const StepCandidate c{Eigen::Vector3d(0.5 * (pi.x + pj.x), 0.5 * (pi.y + pj.y),
                                            0.5 * (A.At(r.s[i]) + B.At(r.s[j]))),
                            Eigen::Vector2d(pl.x, pl.y), Eigen::Vector2d(ph.x, ph.y), strong};
      if (!strong) {
        weak = c, weak_j = j;
        continue;
      }
      out->push_back(c);
      weak_j = -1;
      i = j;  // continue behind this step (the loop's ++i moves past j)
      break;
    }
    // A weak step does not skip the ring ahead: a strong one may start within its face.
    if (weak_j >= 0) out->push_back(weak);
  }
}

// A curb line in B: points c with |n . (c - origin)| small; t = d . c along it.
struct CurbLine {
  Eigen::Vector2d origin, d, n;  // d unit direction (x component >= 0), n = its normal
  std::vector<int> inliers;
  std::vector<std::pair<double, double>> extents;  // supported stretches [t0, t1]
  double support_m = 0;  // metres covered (0.5 m bins weighted by closeness, FitCurbLines)
};

// The stretches of positions t along a line where consecutive inliers are at most max_gap
// apart (t is sorted in place).
void SupportedStretches(std::vector<double>* t, double max_gap,
                        std::vector<std::pair<double, double>>* ext) {
  std::sort(t->begin(), t->end());
  ext->clear();
  size_t start = 0;
  for (size_t k = 1; k <= t->size(); ++k) {
    if (k == t->size() || (*t)[k] - (*t)[k - 1] > max_gap) {
      if ((*t)[k - 1] > (*t)[start]) ext->push_back({(*t)[start], (*t)[k - 1]});
      start = k;
    }
  }
}

constexpr double kSupportBin = 0.5;  // [m] along a curb line

// Sequential RANSAC on one side's candidates (body frame): the line whose inliers cover the
// most metres, refined by least squares; its inliers are removed and the next one searched.
std::vector<CurbLine> FitCurbLines(const std::vector<Eigen::Vector3d>& c,
                                   const CurbDetectorOptions& o, std::mt19937* rng) {
  std::vector<CurbLine> lines;
  std::vector<int> alive(c.size());
  std::iota(alive.begin(), alive.end(), 0);
  const double max_angle = o.line_max_angle_deg * M_PI / 180.0;
  std::vector<double> t;
  auto inliers_of = [&](const Eigen::Vector2d& origin, const Eigen::Vector2d& nrm,
                        std::vector<int>* in) {
    in->clear();
    for (const int k : alive) {
      if (std::abs(nrm.dot(c[k].head<2>() - origin)) <= o.line_inlier_m) in->push_back(k);
    }
  };
  // Support: the metres along the line covered by inliers, in bins of kSupportBin, each bin
  // weighted by its best inlier's closeness (1 - (r / line_inlier_m)^2): lines through a scatter
  // of candidates score low, lines along a dense, straight chain high.
  // Positions along a line relative to its origin lie within +-2 (max_range_m + max_lateral).
  const int half_bins =
      int(std::ceil(2.0 * (o.max_range_m + o.line_max_lateral_m) / kSupportBin)) + 1;
  std::vector<double> bins(size_t(2 * half_bins), 0.0);
  std::vector<int> touched;
  auto support_of = [&](const std::vector<int>& in, const Eigen::Vector2d& origin,
                        const Eigen::Vector2d& d, const Eigen::Vector2d& nrm) {
    touched.clear();
    for (const int k : in) {
      const Eigen::Vector2d q = c[k].head<2>() - origin;
      const double r = nrm.dot(q) / o.line_inlier_m;
      const int bin =
          std::clamp(int(std::floor(d.dot(q) / kSupportBin)) + half_bins, 0, 2 * half_bins - 1);
      if (bins[bin] == 0.0) touched.push_back(bin);
      bins[bin] = std::max(bins[bin], 1.0 - r * r + 1e-9);
    }
    double total = 0;
    for (const int bin : touched) total += bins[bin], bins[bin] = 0.0;
    return total * kSupportBin;
  };
  auto extents_of = [&](const std::vector<int>& in, const Eigen::Vector2d& d,
                        std::vector<std::pair<double, double>>* ext) {
    t.clear();
    for (const int k : in) t.push_back(d.dot(c[k].head<2>()));
    SupportedStretches(&t, o.line_max_gap_m, ext);
  };
  std::vector<int> in;
  for (int l = 0; l < o.line_max_per_side && alive.size() >= 3; ++l) {
    CurbLine best;
    std::uniform_int_distribution<size_t> pick(0, alive.size() - 1);
    for (int it = 0; it < o.line_iterations; ++it) {
      const int i = alive[pick(*rng)], j = alive[pick(*rng)];
      Eigen::Vector2d d = c[j].head<2>() - c[i].head<2>();
      const double len = d.norm();
      if (len < 2 * o.line_inlier_m) continue;
      d /= len;
      if (d.x() < 0) d = -d;
      if (std::atan2(std::abs(d.y()), d.x()) > max_angle) continue;
      const Eigen::Vector2d nrm(-d.y(), d.x());
      inliers_of(c[i].head<2>(), nrm, &in);
      if (in.size() < 3) continue;
      const double support = support_of(in, c[i].head<2>(), d, nrm);
      if (support > best.support_m) {
        best.origin = c[i].head<2>();
        best.d = d;
        best.n = nrm;
        best.support_m = support;
        best.inliers = in;
      }
    }
    if (best.support_m < o.line_min_support_m) break;
    // Least-squares refinement (total least squares on the inliers), twice.
    for (int r = 0; r < 2; ++r) {
      Eigen::Vector2d mean = Eigen::Vector2d::Zero();
      for (const int k : best.inliers) mean += c[k].head<2>();
      mean /= double(best.inliers.size());
      Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
      for (const int k : best.inliers) {
        const Eigen::Vector2d q = c[k].head<2>() - mean;
        cov += q * q.transpose();
      }
      auto eig = linalg::EigenSymmetric(Eigen::Matrix2d(cov));
      Eigen::Vector2d d = eig.vectors.col(1);
      if (d.x() < 0) d = -d;
      if (std::atan2(std::abs(d.y()), d.x()) > max_angle) break;
      const Eigen::Vector2d nrm(-d.y(), d.x());
      inliers_of(mean, nrm, &in);
      if (in.size() < 3) break;
      best.origin = mean;
      best.d = d;
      best.n = nrm;
      best.inliers = in;
    }
    best.support_m = support_of(best.inliers, best.origin, best.d, best.n);
    extents_of(best.inliers, best.d, &best.extents);
    // Remove the inliers from the candidates of the next line.
    std::vector<char> used(c.size(), 0);
    for (const int k : best.inliers) used[k] = 1;
    alive.erase(std::remove_if(alive.begin(), alive.end(), [&](int k) { return used[k] != 0; }),
                alive.end());
    if (best.support_m >= o.line_min_support_m) lines.push_back(std::move(best));
  }
  return lines;
}

// Tracking along the road (method lines, step 6): the cross-section of the ground across a curb
// line, slab after slab along it. Per slab (track_slab_m along the line) the lowest point per
// track_bin_m of offset across it; a rise is where this profile climbs by min_step_m ..
// max_step_m within track_max_face_m going outward (road -> pavement), the outer side staying
// up, the low side on the road and the high side no obstacle. This cue sees a curb the rings run
// along (beside the car the height jump is between rings, not along one) and, followed slab by
// slab from the line, a curb that bends or is not quite straight.
struct SlabProfile {
  float z = std::numeric_limits<float>::max();  // lowest height above the ground plane
  float h = 0.0f;                               // its height above ground
  float v = 0.0f;                               // its offset across the line
};

// A tracked curb: positions (t along the line, v outward offset from it) per slab with evidence.
struct TrackedCurb {
  std::vector<Eigen::Vector2d> tv;
};

// Points of the region of interest in the body frame: x, y, height above the ground plane and
// height above the local ground; sorted into bands of y (a counting sort), so that a corridor
// along a curb line visits only the bands it crosses.
using BodyPoint = Eigen::Vector4f;
class BodyCloud {
 public:
  static constexpr double kBand = 0.5;  // [m] of y
  explicit BodyCloud(double half_extent)
      : half_(half_extent), bands_(int(std::ceil(2 * half_extent / kBand))) {}
  void Reserve(size_t n) { unsorted_.reserve(n); }
  void Add(const BodyPoint& p) { unsorted_.push_back(p); }
  void Sort() {
    start_.assign(size_t(bands_) + 1, 0);
    for (const auto& p : unsorted_) ++start_[size_t(Band(p.y())) + 1];
    for (int b = 0; b < bands_; ++b) start_[size_t(b) + 1] += start_[size_t(b)];
    sorted_.resize(unsorted_.size());
    std::vector<int> next(start_.begin(), start_.end() - 1);
    for (const auto& p : unsorted_) sorted_[size_t(next[size_t(Band(p.y()))]++)] = p;
  }
  // The points with y in [y0, y1] (and some beyond: whole bands).
  template <typename F>
  void ForEachInY(double y0, double y1, F&& f) const {
    const int b1 = Band(y1);
    for (int k = start_[size_t(Band(y0))]; k < start_[size_t(b1) + 1]; ++k) f(sorted_[size_t(k)]);
  }

 private:
  int Band(double y) const { return std::clamp(int((y + half_) / kBand), 0, bands_ - 1); }
  double half_;
  int bands_;
  std::vector<BodyPoint> unsorted_, sorted_;
  std::vector<int> start_;
};

TrackedCurb TrackAlongLine(const BodyCloud& pts_B, const Eigen::Vector2d& origin,
                           const Eigen::Vector2d& d, const Eigen::Vector2d& n, double outward,
                           const std::vector<Eigen::Vector2d>& line_evidence,
                           const CurbDetectorOptions& o, std::vector<SlabProfile>* profile) {
  TrackedCurb track;
  const double slab = o.track_slab_m, bin = o.track_bin_m, half = o.track_corridor_m;
  const double t_lo = -(o.max_range_m + 1.0), t_hi = o.max_range_m + 1.0;  // t of the sensor ~ 0
  const int slabs = int(std::ceil((t_hi - t_lo) / slab));
  const int bins = int(std::ceil(2 * half / bin));
  profile->assign(size_t(slabs) * bins, SlabProfile());
  const double offset = n.dot(origin);
  // 1. Profiles: v = outward offset from the line (positive away from the vehicle). The
  // corridor's y range: the line's y at both ends of t, +- half / cos(angle).
  const double y_a = t_lo * d.y() + offset * n.y(), y_b = t_hi * d.y() + offset * n.y();
  const double margin = half / std::max(0.1, std::abs(n.y()));
  pts_B.ForEachInY(std::min(y_a, y_b) - margin, std::max(y_a, y_b) + margin,
                   [&](const BodyPoint& p) {
                     const double v = outward * (n.x() * p.x() + n.y() * p.y() - offset);
                     if (v <= -half || v >= half) return;
                     const double t = d.x() * p.x() + d.y() * p.y();
                     const int k = int((t - t_lo) / slab);
                     if (k < 0 || k >= slabs) return;
                     SlabProfile& cell = (*profile)[size_t(k) * bins + size_t((v + half) / bin)];
                     if (p.z() < cell.z) cell.z = p.z(), cell.h = p.w(), cell.v = float(v);
                   });
  // 2. Rises per slab (outward positions v), and the line's own candidates as evidence.
  const int max_face = std::max(1, int(std::lround(o.track_max_face_m / bin)));
  const int outer_bins = std::max(1, int(std::lround(0.3 / bin)));  // outer side: 0.3 m stays up
  const float kNone = std::numeric_limits<float>::max();
  std::vector<std::vector<double>> rises{size_t(slabs)};
  auto find_rises = [&](const SlabProfile* b, std::vector<double>* out) {
    for (int i = 0; i + 1 < bins; ++i) {
      if (b[i].z == kNone || b[i].h > o.max_low_side_height_m) continue;
      for (int w = 1; w <= max_face && i + w < bins; ++w) {
        if (b[i + w].z == kNone) continue;
        const double rise = b[i + w].z - b[i].z;
        if (rise < o.min_step_m || rise > o.max_step_m) continue;
        double outer_min = kNone, outer_max_h = b[i + w].h;
        for (int j = i + w + 1; j <= i + w + outer_bins && j < bins; ++j) {
          if (b[j].z == kNone) continue;
          outer_min = std::min(outer_min, double(b[j].z));
          outer_max_h = std::max(outer_max_h, double(b[j].h));
        }
        if (outer_min == kNone || outer_min - b[i].z < 0.75 * o.min_step_m) continue;
        if (outer_max_h > o.max_high_side_height_m) continue;
        // The face: from the lowest point of the last bin still low (below half the rise) to
        // the inner edge of the first bin up after it (empty bins between: the face is in the
        // gap); its middle is the curb's position.
        int lo = i, hi = i + w;
        for (int j = i + 1; j < i + w; ++j) {
          if (b[j].z != kNone && b[j].z < b[i].z + 0.5 * rise) lo = j;
        }
        for (int j = i + w - 1; j > lo; --j) {
          if (b[j].z != kNone) hi = j;
        }
        out->push_back(0.5 * (b[lo].v + (-half + hi * bin)));
        i += w;  // continue behind this rise
        break;
      }
    }
  };
  // Per slab its own cross-section; where that shows no rise (sparse rings, e.g. beside and
  // behind the car), the one over track_window_m around it (lowest point per bin). The slab's
  // own comes first: over a longer window a bending curb's rise moves outward.
  const int wn = int(std::lround(0.5 * (o.track_window_m / slab - 1.0)));
  std::vector<SlabProfile> merged{size_t(bins)};
  for (int k = 0; k < slabs; ++k) {
    find_rises(&(*profile)[size_t(k) * bins], &rises[size_t(k)]);
    if (!rises[size_t(k)].empty() || wn == 0) continue;
    std::fill(merged.begin(), merged.end(), SlabProfile());
    for (int kk = std::max(0, k - wn); kk <= std::min(slabs - 1, k + wn); ++kk) {
      const SlabProfile* c = &(*profile)[size_t(kk) * bins];
      for (int i = 0; i < bins; ++i) {
        if (c[i].z < merged[size_t(i)].z) merged[size_t(i)] = c[i];
      }
    }
    find_rises(merged.data(), &rises[size_t(k)]);
  }
  for (const Eigen::Vector2d& q : line_evidence) {
    const int k = int((d.dot(q) - t_lo) / slab);
    if (k >= 0 && k < slabs) rises[size_t(k)].push_back(outward * (n.dot(q) - offset));
  }
  // 3. Follow the curb from the slab of the line's middle candidate, forward and backward: per
  // slab the rise nearest to the prediction (the last positions, extrapolated along their own
  // direction) within track_tolerance_m; stop after track_max_gap_m without one.
  if (line_evidence.empty()) return track;
  std::vector<double> ts;
  for (const auto& q : line_evidence) ts.push_back(d.dot(q));
  std::nth_element(ts.begin(), ts.begin() + ts.size() / 2, ts.end());
  const int k0 = std::clamp(int((ts[ts.size() / 2] - t_lo) / slab), 0, slabs - 1);
  std::vector<Eigen::Vector2d> forward, backward;
  for (const int dir : {+1, -1}) {
    std::vector<Eigen::Vector2d>& out = dir > 0 ? forward : backward;
    double v_pred = 0.0, slope = 0.0, t_last = t_lo + (k0 + 0.5) * slab;
    bool any = false;
    if (dir < 0 && !forward.empty()) {  // backward from where the forward pass started
      v_pred = forward.front().y(), t_last = forward.front().x(), any = true;
    }
    for (int k = dir > 0 ? k0 : k0 - 1; k >= 0 && k < slabs; k += dir) {
      const double t = t_lo + (k + 0.5) * slab;
      if (any && std::abs(t - t_last) > o.track_max_gap_m) break;
      const double pred = v_pred + slope * (t - t_last);
      double best = o.track_tolerance_m, best_v = 0.0;
      bool found = false;
      for (const double v : rises[size_t(k)]) {
        if (std::abs(v - pred) <= best) best = std::abs(v - pred), best_v = v, found = true;
      }
      if (!found) {
        if (!any && std::abs(t - t_last) > o.track_max_gap_m) break;
        continue;
      }
      out.push_back({t, best_v});
      v_pred = best_v, t_last = t, any = true;
      // Direction: a least-squares line through the positions of the last 4 m (when they span
      // at least 2 m), its slope against the seed line at most 0.25 (14 degrees).
      const std::vector<Eigen::Vector2d>& hist = out;
      double st = 0, sv = 0, stt = 0, stv = 0, t_min = t, t_max = t;
      int m = 0;
      for (auto it = hist.rbegin(); it != hist.rend() && std::abs(it->x() - t) <= 4.0; ++it) {
        st += it->x(), sv += it->y(), stt += it->x() * it->x(), stv += it->x() * it->y(), ++m;
        t_min = std::min(t_min, it->x()), t_max = std::max(t_max, it->x());
      }
      slope = 0.0;
      if (m >= 3 && t_max - t_min >= 2.0) {
        const double var = stt / m - (st / m) * (st / m);
        if (var > 1e-9) slope = std::clamp((stv / m - (st / m) * (sv / m)) / var, -0.25, 0.25);
      }
    }
  }
  track.tv.assign(backward.rbegin(), backward.rend());
  track.tv.insert(track.tv.end(), forward.begin(), forward.end());
  return track;
}

// A tracked curb as output points every line_spacing_m (body frame): the positions smoothed by a
// running median of 5 (two wrong rises in a row do not bend the output); positions an earlier line
// of the same side already tracked (within track_tolerance_m: two RANSAC lines on one bending curb)
// are left out; the pieces of consecutive positions are joined linearly and extended by half a slab
// at both ends (a slab's rise stands for its whole length). Returns the number of points appended.
int EmitTrack(const TrackedCurb& tracked, const CurbLine& line, double outward, double z0,
              double dz, const CurbDetectorOptions& o, std::vector<Eigen::Vector2d>* covered,
              std::vector<Eigen::Vector3f>* curbs_B) {
  const double offset = line.n.dot(line.origin);
  auto xy = [&](double t, double v) {
    return Eigen::Vector2d(t * line.d + (offset + outward * v) * line.n);
  };
  std::vector<Eigen::Vector2d> tv = tracked.tv;
  for (size_t k = 0; k < tv.size(); ++k) {  // median over the 5 positions around (fewer at ends)
    double w[5];
    int m = 0;
    for (size_t j = k > 2 ? k - 2 : 0; j <= std::min(tv.size() - 1, k + 2); ++j) {
      w[m++] = tracked.tv[j].y();
    }
    std::nth_element(w, w + m / 2, w + m);
    tv[k].y() = w[m / 2];
  }
  const double tol2 = o.track_tolerance_m * o.track_tolerance_m;
  std::vector<char> keep(tv.size(), 1);
  for (size_t k = 0; k < tv.size(); ++k) {
    const Eigen::Vector2d q = xy(tv[k].x(), tv[k].y());
    for (const auto& c : *covered) {
      if ((c - q).squaredNorm() <= tol2) {
        keep[k] = 0;
        break;
      }
    }
  }
  int count = 0;
  auto emit = [&](double t, double v) {
    const Eigen::Vector2d q = xy(t, v);
    curbs_B->emplace_back(float(q.x()), float(q.y()), float(z0 + dz * t));
    ++count;
  };
  const double ext = 0.5 * o.track_slab_m;
  for (size_t first = 0; first < tv.size();) {
    if (!keep[first]) {
      ++first;
      continue;
    }
    size_t last = first;
    while (last + 1 < tv.size() && keep[last + 1]) ++last;
    for (double e = ext; e > 1e-9; e -= o.line_spacing_m) emit(tv[first].x() - e, tv[first].y());
    for (size_t k = first; k < last; ++k) {
      const double len = tv[k + 1].x() - tv[k].x();
      const int steps = std::max(1, int(std::floor(len / o.line_spacing_m)));
      for (int j = 0; j < steps; ++j) {
        const double f = double(j) / steps;
        emit(tv[k].x() + f * len, tv[k].y() + f * (tv[k + 1].y() - tv[k].y()));
      }
    }
    for (double e = 0.0; e <= ext + 1e-9; e += o.line_spacing_m)
      emit(tv[last].x() + e, tv[last].y());
    first = last + 1;
  }
  for (size_t k = 0; k < tv.size(); ++k) {
    if (keep[k]) covered->push_back(xy(tv[k].x(), tv[k].y()));
  }
  return count;
}
}  // namespace

bool CurbDetectorOptions::IsValid(std::string* error) const {
  auto fail = [&](const char* message) {
    if (error) *error = message;
    return false;
  };
  if (method != "lines" && method != "step") return fail("method: must be lines or step");
  if (ring_mode != "auto" && ring_mode != "order" && ring_mode != "elevation") {
    return fail("ring_mode: must be auto, order or elevation");
  }
  if (min_rings < 2) return fail("min_rings: must be >= 2");
  if (max_rings < min_rings || max_rings > 4096) {
    return fail("max_rings: must be in [min_rings, 4096]");
  }
  if (expected_rings < 2 || expected_rings > 512)
    return fail("expected_rings: must be in [2, 512]");
  if (!(max_elevation_deg > min_elevation_deg)) {
    return fail("max_elevation_deg: must be > min_elevation_deg");
  }
  if (!(min_range_m >= 0)) return fail("min_range_m: must be >= 0");
  if (!(max_range_m > min_range_m)) return fail("max_range_m: must be > min_range_m");
  if (!(ground_cell_m > 0.1)) return fail("ground_cell_m: must be > 0.1");
  if (!(ground_plane_distance_m > 0)) return fail("ground_plane_distance_m: must be > 0");
  if (!(ground_grid_cell_m >= 0.2 && ground_grid_cell_m <= 10.0)) {
    return fail("ground_grid_cell_m: must be in [0.2, 10]");
  }
  if (!(max_range_m <= 200.0)) return fail("max_range_m: must be <= 200");
  if (!(ground_max_height_m > 0)) return fail("ground_max_height_m: must be > 0");
  if (!(window_m > 0.05)) return fail("window_m: must be > 0.05");
  if (!(max_gap_m > 0)) return fail("max_gap_m: must be > 0");
  if (!(ring_spacing_m >= 0 && ring_spacing_m < window_m)) {
    return fail("ring_spacing_m: must be in [0, window_m)");
  }
  if (min_window_points < 2) return fail("min_window_points: must be >= 2");
  if (!(min_step_m > 0)) return fail("min_step_m: must be > 0");
  if (!(max_step_m > min_step_m)) return fail("max_step_m: must be > min_step_m");
  if (!(max_side_sigma_m > 0)) return fail("max_side_sigma_m: must be > 0");
  if (!(max_face_width_m > 0)) return fail("max_face_width_m: must be > 0");
  if (!(max_side_slope > 0)) return fail("max_side_slope: must be > 0");
  if (!(max_low_side_height_m > 0)) return fail("max_low_side_height_m: must be > 0");
  if (!(max_high_side_height_m > max_low_side_height_m)) {
    return fail("max_high_side_height_m: must be > max_low_side_height_m");
  }
  if (!(line_inlier_m > 0)) return fail("line_inlier_m: must be > 0");
  if (!(line_min_support_m > 0)) return fail("line_min_support_m: must be > 0");
  if (!(line_max_gap_m > 0)) return fail("line_max_gap_m: must be > 0");
  if (!(line_max_angle_deg > 0 && line_max_angle_deg <= 90)) {
    return fail("line_max_angle_deg: must be in (0, 90]");
  }
  if (!(line_min_lateral_m >= 0)) return fail("line_min_lateral_m: must be >= 0");
  if (!(line_max_lateral_m > line_min_lateral_m)) {
    return fail("line_max_lateral_m: must be > line_min_lateral_m");
  }
  if (line_max_per_side < 1 || line_max_per_side > 10) {
    return fail("line_max_per_side: must be in [1, 10]");
  }
  if (line_iterations < 1 || line_iterations > 100000) {
    return fail("line_iterations: must be in [1, 100000]");
  }
  if (!(line_spacing_m >= 0.01)) return fail("line_spacing_m: must be >= 0.01");
  if (!(line_extend_min_step_m >= 0 && line_extend_min_step_m < max_step_m)) {
    return fail("line_extend_min_step_m: must be in [0, max_step_m) (0: off)");
  }
  if (!(track_max_gap_m > 0 && track_max_gap_m <= 50)) {
    return fail("track_max_gap_m: must be in (0, 50]");
  }
  if (!(track_slab_m >= 0.05 && track_slab_m <= 5))
    return fail("track_slab_m: must be in [0.05, 5]");
  if (!(track_window_m >= track_slab_m && track_window_m <= 10)) {
    return fail("track_window_m: must be in [track_slab_m, 10]");
  }
  if (!(track_bin_m >= 0.01 && track_bin_m <= 0.5))
    return fail("track_bin_m: must be in [0.01, 0.5]");
  if (!(track_corridor_m >= 2 * track_bin_m && track_corridor_m <= 5)) {
    return fail("track_corridor_m: must be in [2 track_bin_m, 5]");
  }
  if (!(track_max_face_m >= track_bin_m && track_max_face_m < track_corridor_m)) {
    return fail("track_max_face_m: must be in [track_bin_m, track_corridor_m)");
  }
  if (!(track_tolerance_m > 0 && track_tolerance_m <= track_corridor_m)) {
    return fail("track_tolerance_m: must be in (0, track_corridor_m]");
  }
  return true;
}

void ReadOptions(config::Section& s, CurbDetectorOptions* o) {
  s.Get("method", &o->method);
  s.Get("ring_mode", &o->ring_mode);
  s.Get("min_rings", &o->min_rings);
  s.Get("max_rings", &o->max_rings);
  s.Get("expected_rings", &o->expected_rings);
  s.Get("min_elevation_deg", &o->min_elevation_deg);
  s.Get("max_elevation_deg", &o->max_elevation_deg);
  s.Get("min_range_m", &o->min_range_m);
  s.Get("max_range_m", &o->max_range_m);
  s.Get("ground_cell_m", &o->ground_cell_m);
  s.Get("ground_plane_distance_m", &o->ground_plane_distance_m);
  s.Get("ground_grid_cell_m", &o->ground_grid_cell_m);
  s.Get("ground_max_height_m", &o->ground_max_height_m);
  s.Get("window_m", &o->window_m);
  s.Get("max_gap_m", &o->max_gap_m);
  s.Get("ring_spacing_m", &o->ring_spacing_m);
  s.Get("min_window_points", &o->min_window_points);
  s.Get("min_step_m", &o->min_step_m);
  s.Get("max_step_m", &o->max_step_m);
  s.Get("max_side_sigma_m", &o->max_side_sigma_m);
  s.Get("max_face_width_m", &o->max_face_width_m);
  s.Get("max_side_slope", &o->max_side_slope);
  s.Get("max_low_side_height_m", &o->max_low_side_height_m);
  s.Get("max_high_side_height_m", &o->max_high_side_height_m);
  s.Get("line_inlier_m", &o->line_inlier_m);
  s.Get("line_min_support_m", &o->line_min_support_m);
  s.Get("line_max_gap_m", &o->line_max_gap_m);
  s.Get("line_max_angle_deg", &o->line_max_angle_deg);
  s.Get("line_min_lateral_m", &o->line_min_lateral_m);
  s.Get("line_max_lateral_m", &o->line_max_lateral_m);
  s.Get("line_max_per_side", &o->line_max_per_side);
  s.Get("line_iterations", &o->line_iterations);
  s.Get("line_spacing_m", &o->line_spacing_m);
  s.Get("line_extend_min_step_m", &o->line_extend_min_step_m);
  s.Get("track_along_road", &o->track_along_road);
  s.Get("track_max_gap_m", &o->track_max_gap_m);
  s.Get("track_slab_m", &o->track_slab_m);
  s.Get("track_window_m", &o->track_window_m);
  s.Get("track_bin_m", &o->track_bin_m);
  s.Get("track_corridor_m", &o->track_corridor_m);
  s.Get("track_max_face_m", &o->track_max_face_m);
  s.Get("track_tolerance_m", &o->track_tolerance_m);
  s.Validate([&](std::string* e) { return o->IsValid(e); });
}

std::string CurbDetectionSummary::BriefReport() const {
  std::string text = fmt::format(
      "{}: {} points, {} rings ({}), ground {} ({} points), {} curb steps", method, input_points,
      rings, ring_mode, ground_found ? "found" : "NOT found", ground_points, steps);
  if (method == "lines") text += fmt::format(", {} curb lines ({:.1f} m)", lines, line_length_m);
  return text + fmt::format(", {} curb points", curb_points);
}

std::string SessionDetectionSummary::BriefReport() const {
  return fmt::format("{} scans, {} curb files written, {} curb points", scans, written,
                     curb_points);
}

int ReconstructRings(const std::vector<LidarPoint>& pts, const CurbDetectorOptions& o,
                     std::vector<int>* ring, std::string* mode_used) {
  ring->assign(pts.size(), -1);
  auto plausible = [&](int n) { return n >= o.min_rings && n <= o.max_rings; };
  if (o.ring_mode != "elevation") {
    // Point order: a ring ends where the azimuth wraps around, i.e. the trace crosses the -x
    // axis (both points behind the sensor, y changes sign). A ring needs points over at least a
    // quarter turn before it can end (noise around the -x axis).
    int r = 0;
    double turned = 0.0, prev_az = 0.0;
    for (size_t i = 0; i < pts.size(); ++i) {
      const LidarPoint& p = pts[i];
      if (i > 0) {
        const LidarPoint& q = pts[i - 1];
        if (p.x < 0 && q.x < 0 && (p.y >= 0) != (q.y >= 0) && turned > M_PI / 2) {
          ++r, turned = 0.0;
        }
      }
      // Azimuth travelled within the ring (cheap: only every 64th point).
      if (i % 64 == 0) {
        const double az = std::atan2(double(p.y), double(p.x));
        double d = std::abs(az - prev_az);
        if (d > M_PI) d = 2 * M_PI - d;
        if (i > 0) turned += d;
        prev_az = az;
      }
      (*ring)[i] = r;
    }
    const int count = pts.empty() ? 0 : r + 1;
    if (o.ring_mode == "order" || plausible(count)) {
      if (mode_used) *mode_used = "order";
      return count;
    }
  }
  // Elevation angle, binned uniformly over the sensor's field of view.
  const double lo = o.min_elevation_deg * M_PI / 180.0, hi = o.max_elevation_deg * M_PI / 180.0;
  for (size_t i = 0; i < pts.size(); ++i) {
    const double el = std::atan2(double(pts[i].z), Range(pts[i]));
    const int b = int(std::lround((el - lo) / (hi - lo) * (o.expected_rings - 1)));
    (*ring)[i] = (b >= 0 && b < o.expected_rings) ? b : -1;
  }
  if (mode_used) *mode_used = "elevation";
  return o.expected_rings;
}

CurbDetector::CurbDetector(const CurbDetectorOptions& options) : options_(options) {}

namespace {

// The previous detector (method step), unchanged: the baseline of bench_curb_detector.
void DetectStep(const std::vector<LidarPoint>& pts, const CurbDetectorOptions& o, const Pose& T_BL,
                std::vector<Eigen::Vector3f>* curbs_B, CurbDetectionSummary& sum) {
  // 1. Rings.
  std::vector<int> ring_of;
  sum.rings = ReconstructRings(pts, o, &ring_of, &sum.ring_mode);

  // 2. Ground and heights above it.
  Ground ground;
  sum.ground_found = ground.Fit(pts, o);
  if (!sum.ground_found) return;  // no road surface: no curbs
  std::vector<double> h(pts.size());
  HeightGrid grid;
  for (size_t i = 0; i < pts.size(); ++i) {
    h[i] = ground.Height(pts[i].x, pts[i].y, pts[i].z);
    if (h[i] < o.ground_max_height_m) ++sum.ground_points;
    if (Range(pts[i]) <= o.max_range_m + 2.0) grid.Add(pts[i].x, pts[i].y, h[i]);
  }

  // 3. Steps along each ring.
  std::vector<std::vector<int>> members(std::max(sum.rings, 0));
  for (size_t i = 0; i < pts.size(); ++i) {
    const double r = Range(pts[i]);
    if (ring_of[i] >= 0 && ring_of[i] < sum.rings && r >= o.min_range_m && r <= o.max_range_m) {
      members[ring_of[i]].push_back(int(i));
    }
  }
  std::vector<char> is_curb(pts.size(), 0);
  for (auto& m : members) {
    if (int(m.size()) < 2 * o.min_window_points) continue;
    std::stable_sort(m.begin(), m.end(), [&](int a, int b) {
      return std::atan2(pts[a].y, pts[a].x) < std::atan2(pts[b].y, pts[b].x);
    });
    Ring ring;
    const int n = int(m.size());
    ring.idx = m;
    ring.Fill(pts, h, o.max_gap_m);
    // End of the window starting at each point (two pointers).
    std::vector<int> window_end(n);
    for (int j = 0, b = 0; j < n; ++j) {
      b = std::max(b, j);
      while (b + 1 < n && ring.s[b + 1] - ring.s[j] <= o.window_m) ++b;
      window_end[j] = b;
    }
    int a_begin = 0;  // start of the window before i (two pointers)
    for (int i = 0; i < n; ++i) {
      while (ring.s[i] - ring.s[a_begin] > o.window_m) ++a_begin;
      const int a = a_begin;
      if (i - a + 1 < o.min_window_points || !ring.Gapless(a, i)) continue;
      const Ring::Stats A = ring.Window(a, i);
      if (A.sigma > o.max_side_sigma_m || std::abs(A.slope) > o.max_side_slope) continue;
      // Search the other flat side across a face of at most max_face_width_m.
      // (A gap inside the face is an occlusion shadow's edge, not a curb: stop there.)
      for (int j = i + 1; j < n && ring.s[j] - ring.s[i] <= o.max_face_width_m &&
                          ring.gap_count[j] == ring.gap_count[i];
           ++j) {
        const int b = window_end[j];
        if (b - j + 1 < o.min_window_points || !ring.Gapless(j, b)) continue;
        const Ring::Stats B = ring.Window(j, b);
        if (B.sigma > o.max_side_sigma_m || std::abs(B.slope) > o.max_side_slope) continue;
        // The rise across the face, less what the sides' own slope explains (a tilted or
        // cambered road makes a ring rise smoothly: that is no curb).
        const double face = ring.s[j] - ring.s[i];
        const double step = B.At(ring.s[j]) - A.At(ring.s[i]) - 0.5 * (A.slope + B.slope) * face;
        if (std::abs(step) < o.min_step_m || std::abs(step) > o.max_step_m) continue;
        // Low side on the road, high side a pavement (not an obstacle).
        const bool up = step > 0;
        const int lo_a = up ? a : j, lo_b = up ? i : b, hi_a = up ? j : a, hi_b = up ? b : i;
        const double h_low = ring.Window(lo_a, lo_b).mean - ring.z[lo_a] + ring.h[lo_a];
        const double h_high = ring.Window(hi_a, hi_b).mean - ring.z[hi_a] + ring.h[hi_a];
        if (h_low > o.max_low_side_height_m || h_high > o.max_high_side_height_m) continue;
        const int hk = (hi_a + hi_b) / 2;
        const LidarPoint& hp = pts[m[hk]];
        if (grid.MaxAround(hp.x, hp.y) > o.max_high_side_height_m) continue;
        // The face: points between the two levels; and the edge point of the high side.
        const double lo_z = std::min(A.mean, B.mean), hi_z = std::max(A.mean, B.mean);
        for (int k = i + 1; k < j; ++k) {
          if (ring.z[k] > lo_z + 0.2 * (hi_z - lo_z) && ring.z[k] < hi_z + 0.2 * (hi_z - lo_z)) {
            is_curb[m[k]] = 1;
          }
        }
        is_curb[m[up ? j : i]] = 1;
        ++sum.steps;
        i = j;  // continue behind this step
        while (a_begin < i && ring.s[i] - ring.s[a_begin] > o.window_m) ++a_begin;
        break;
      }
    }
  }

  const Eigen::Matrix3f R = T_BL.rotationMatrix().cast<float>();
  const Eigen::Vector3f t = T_BL.translation().cast<float>();
  for (size_t i = 0; i < pts.size(); ++i) {
    if (!is_curb[i]) continue;
    curbs_B->push_back(R * Eigen::Vector3f(pts[i].x, pts[i].y, pts[i].z) + t);
    ++sum.curb_points;
  }
}

// Method lines: rings, grid ground, ring steps as candidates, curb lines per side.
void DetectLines(const std::vector<LidarPoint>& pts, const CurbDetectorOptions& o, const Pose& T_BL,
                 std::vector<Eigen::Vector3f>* curbs_B, CurbDetectionSummary& sum) {
  // 1. Rings.
  std::vector<int> ring_of;
  sum.rings = ReconstructRings(pts, o, &ring_of, &sum.ring_mode);

  // 2. Ground and heights above it (points within the region of interest only).
  const double half = o.max_range_m + 2.0;
  GridGround ground(half, o);
  sum.ground_found = ground.Fit(pts);
  if (!sum.ground_found) return;
  std::vector<double> h(pts.size(), 0.0);
  BodyCloud pts_B(o.max_range_m + 5.0);  // region of interest in B, for tracking along the road
  const bool track = o.track_along_road;
  const Eigen::Matrix3f R_f = T_BL.rotationMatrix().cast<float>();
  const Eigen::Vector3f t_f = T_BL.translation().cast<float>();
  if (track) pts_B.Reserve(pts.size());
  DenseHeightGrid obstacles(half);
  std::vector<std::vector<int>> members(std::max(sum.rings, 0));
  const double r2_min = o.min_range_m * o.min_range_m, r2_max = o.max_range_m * o.max_range_m;
  const double r2_grid = (o.max_range_m + 1.0) * (o.max_range_m + 1.0);
  for (size_t i = 0; i < pts.size(); ++i) {
    const LidarPoint& p = pts[i];
    const double r2 = double(p.x) * p.x + double(p.y) * p.y;
    if (r2 > r2_grid) continue;
    h[i] = ground.Height(p.x, p.y, p.z);
    if (h[i] < o.ground_max_height_m) ++sum.ground_points;
    obstacles.Add(p.x, p.y, h[i]);
    if (ring_of[i] >= 0 && ring_of[i] < sum.rings && r2 >= r2_min && r2 <= r2_max) {
      members[ring_of[i]].push_back(int(i));
    }
    if (track && r2 >= r2_min && r2 <= r2_max && h[i] < 2.0) {
      const Eigen::Vector3f b = R_f * Eigen::Vector3f(p.x, p.y, p.z) + t_f;
      pts_B.Add(BodyPoint(b.x(), b.y(), float(ground.PlaneHeight(p.x, p.y, p.z)), float(h[i])));
    }
  }
  if (track) pts_B.Sort();

  // 3. Steps along each ring. The point order is the azimuth order already; rings binned by
  // elevation are sorted by azimuth first.
  std::vector<StepCandidate> candidates;
  RingProfile profile;
  std::vector<std::pair<float, int>> by_azimuth;
  for (auto& m : members) {
    if (sum.ring_mode == "elevation") {
      by_azimuth.clear();
      for (const int i : m) by_azimuth.push_back({std::atan2(pts[i].y, pts[i].x), i});
      std::sort(by_azimuth.begin(), by_azimuth.end());
      for (size_t k = 0; k < m.size(); ++k) m[k] = by_azimuth[k].second;
    }
    FindRingSteps(pts, m, h, obstacles, o, &profile, &candidates);
  }
  sum.steps = int(candidates.size());

  // 4. Curb lines per side in the body frame, sampled along their supported extent.
  const Eigen::Matrix3d R = T_BL.rotationMatrix();
  const Eigen::Vector3d t = T_BL.translation();
  std::vector<Eigen::Vector3d> side[2], weak[2];
  for (const auto& c : candidates) {
    const Eigen::Vector3d b = R * c.p + t;
    const double lateral = std::abs(b.y());
    if (lateral < o.line_min_lateral_m || lateral > o.line_max_lateral_m) continue;
    // A curb along the road rises away from the vehicle: the low side (road) is nearer to the
    // vehicle's x axis than the high side (pavement).
    const double y_low = (R * Eigen::Vector3d(c.low.x(), c.low.y(), c.p.z()) + t).y();
    const double y_high = (R * Eigen::Vector3d(c.high.x(), c.high.y(), c.p.z()) + t).y();
    if (std::abs(y_low) >= std::abs(y_high)) continue;
    (c.strong ? side : weak)[b.y() > 0 ? 0 : 1].push_back(b);
  }
  std::mt19937 rng(13);  // deterministic: the same scan gives the same lines
  std::vector<SlabProfile> slab_profile;
  std::vector<Eigen::Vector2d> covered[2];  // per side: the positions tracked so far
  std::vector<double> along;
  for (int s = 0; s < 2; ++s) {
    const std::vector<Eigen::Vector3d>& cands = side[s];
    for (CurbLine& line : FitCurbLines(cands, o, &rng)) {
      // Weak steps (line_extend_min_step_m, or next to an obstacle) on the line extend its
      // stretches: a curb found by its clear steps is followed where it is lower or beside cars.
      // The line is refitted (total least squares) to its strong and weak inliers together.
      if (!weak[s].empty()) {
        std::vector<Eigen::Vector2d> members;
        for (const int k : line.inliers) members.push_back(cands[k].head<2>());
        for (const auto& w : weak[s]) {
          if (std::abs(line.n.dot(w.head<2>() - line.origin)) <= o.line_inlier_m) {
            members.push_back(w.head<2>());
          }
        }
        Eigen::Vector2d mean = Eigen::Vector2d::Zero();
        for (const auto& q : members) mean += q;
        mean /= double(members.size());
        Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
        for (const auto& q : members) cov += (q - mean) * (q - mean).transpose();
        Eigen::Vector2d d =
            linalg::EigenSymmetric(Eigen::Matrix2d(cov)).vectors.col(1);
        if (d.x() < 0) d = -d;
        if (std::atan2(std::abs(d.y()), d.x()) <= o.line_max_angle_deg * M_PI / 180.0) {
          line.origin = mean, line.d = d, line.n = Eigen::Vector2d(-d.y(), d.x());
        }
        along.clear();
        for (const auto& q : members) {
          if (std::abs(line.n.dot(q - line.origin)) <= o.line_inlier_m)
            along.push_back(line.d.dot(q));
        }
        SupportedStretches(&along, o.line_max_gap_m, &line.extents);
      }
      ++sum.lines;
      sum.line_length_m += line.support_m;
      // Height along the line: least squares z = z0 + dz * t over the inliers.
      double st = 0, stt = 0, sz = 0, stz = 0;
      for (const int k : line.inliers) {
        const double tk = line.d.dot(cands[k].head<2>());
        st += tk, stt += tk * tk, sz += cands[k].z(), stz += tk * cands[k].z();
      }
      const double n = double(line.inliers.size());
      const double var = stt / n - (st / n) * (st / n);
      const double dz = var > 1e-6 ? (stz / n - (st / n) * (sz / n)) / var : 0.0;
      const double z0 = sz / n - dz * st / n;
      const double offset = line.n.dot(line.origin);  // n . p = offset on the line
      if (track) {
        // 6. Follow the curb along the road from the line (cross-section rises, slab by slab):
        // the output is the tracked polyline, sampled every line_spacing_m.
        std::vector<Eigen::Vector2d> evidence;
        for (const int k : line.inliers) evidence.push_back(cands[k].head<2>());
        for (const auto& w : weak[s]) {
          if (std::abs(line.n.dot(w.head<2>() - line.origin)) <= o.line_inlier_m) {
            evidence.push_back(w.head<2>());
          }
        }
        const double outward = (s == 0) == (line.n.y() > 0) ? 1.0 : -1.0;
        const TrackedCurb tracked =
            TrackAlongLine(pts_B, line.origin, line.d, line.n, outward, evidence, o, &slab_profile);
        sum.curb_points += EmitTrack(tracked, line, outward, z0, dz, o, &covered[s], curbs_B);
        continue;
      }
      for (const auto& [t0, t1] : line.extents) {
        const int count = int(std::floor((t1 - t0) / o.line_spacing_m)) + 1;
        for (int k = 0; k < count; ++k) {
          const double tk = t0 + k * o.line_spacing_m;
          const Eigen::Vector2d q = tk * line.d + offset * line.n;
          curbs_B->emplace_back(float(q.x()), float(q.y()), float(z0 + dz * tk));
          ++sum.curb_points;
        }
      }
    }
  }
}

}  // namespace

bool CurbDetector::Detect(const std::vector<LidarPoint>& scan, const Pose& T_BL,
                          std::vector<Eigen::Vector3f>* curbs_B, CurbDetectionSummary* summary,
                          std::string* error) const {
  const CurbDetectorOptions& o = options_;
  if (!o.IsValid(error)) return false;
  if (curbs_B == nullptr) {
    if (error) *error = "detect: no output vector for the curb points";
    return false;
  }
  if (scan.empty()) {
    if (error) *error = "empty scan: no points to detect curbs in";
    return false;
  }
  for (size_t i = 0; i < scan.size(); ++i) {
    const LidarPoint& p = scan[i];
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) {
      if (error) {
        *error = fmt::format(
            "scan point {} of {} is not finite ({} {} {}): drop invalid returns "
            "before detection",
            i, scan.size(), p.x, p.y, p.z);
      }
      return false;
    }
  }
  CurbDetectionSummary sum;
  sum.method = o.method;
  sum.input_points = int(scan.size());
  if (o.method == "step") {
    DetectStep(scan, o, T_BL, curbs_B, sum);
  } else {
    DetectLines(scan, o, T_BL, curbs_B, sum);
  }
  if (summary) *summary = sum;
  return true;
}

bool DetectSessionCurbs(const std::string& dir, const CurbDetectorOptions& options, bool overwrite,
                        SessionDetectionSummary* summary, std::string* error) {
  session::SessionReader reader;
  if (!reader.Open(dir, error)) return false;
  const Pose T_BL = reader.info().rig.has_lidar ? reader.info().rig.T_BL : Pose::Identity();
  namespace fs = std::filesystem;
  const fs::path curbs = fs::path(dir) / "curbs";
  std::error_code ec;
  fs::create_directories(curbs, ec);
  if (ec) {
    if (error) *error = curbs.string() + ": cannot create: " + ec.message();
    return false;
  }
  if (!overwrite) {
    for (const Stamp stamp : reader.lidar_stamps()) {
      const fs::path out = curbs / (ToString(stamp) + ".pcd");
      if (fs::exists(out)) {
        if (error) *error = out.string() + ": exists (pass --overwrite to replace curb files)";
        return false;
      }
    }
  }
  const CurbDetector detector(options);
  SessionDetectionSummary sum;
  for (const Stamp stamp : reader.lidar_stamps()) {
    LidarScan scan;
    if (!reader.ReadLidar(stamp, &scan, error)) return false;
    std::vector<Eigen::Vector3f> curbs_B;
    if (!detector.Detect(scan.points_L, T_BL, &curbs_B, nullptr, error)) {
      const fs::path scan_file = fs::path(dir) / "lidar" / (ToString(stamp) + ".bin");
      if (error) *error = scan_file.string() + ": " + *error;
      return false;
    }
    ++sum.scans;
    if (!session::WritePcd((curbs / (ToString(stamp) + ".pcd")).string(), curbs_B, error)) {
      return false;
    }
    ++sum.written;
    sum.curb_points += static_cast<long long>(curbs_B.size());
  }
  if (summary) *summary = sum;
  return true;
}

}  // namespace mozard::curbstones
