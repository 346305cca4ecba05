#include "mozard/curbstones/detector.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numeric>
#include <unordered_map>

#include <fmt/format.h>
#include <pcl/ModelCoefficients.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/segmentation/sac_segmentation.h>

#include "mozard/core/config.h"
#include "mozard/core/session.h"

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
    if (inliers.indices.size() < 50 || coeff.values.size() != 4 || std::abs(coeff.values[2]) < 0.5) {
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
  std::vector<int> gap_count;         // prefix count of gaps > max_gap (size)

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
};

}  // namespace

bool CurbDetectorOptions::IsValid(std::string* error) const {
  auto fail = [&](const char* message) {
    if (error) *error = message;
    return false;
  };
  if (ring_mode != "auto" && ring_mode != "order" && ring_mode != "elevation") {
    return fail("ring_mode: must be auto, order or elevation");
  }
  if (expected_rings < 2 || expected_rings > 512) return fail("expected_rings: must be in [2, 512]");
  if (!(max_elevation_deg > min_elevation_deg)) {
    return fail("max_elevation_deg: must be > min_elevation_deg");
  }
  if (!(min_range_m >= 0)) return fail("min_range_m: must be >= 0");
  if (!(max_range_m > min_range_m)) return fail("max_range_m: must be > min_range_m");
  if (!(ground_cell_m > 0.1)) return fail("ground_cell_m: must be > 0.1");
  if (!(ground_plane_distance_m > 0)) return fail("ground_plane_distance_m: must be > 0");
  if (!(ground_max_height_m > 0)) return fail("ground_max_height_m: must be > 0");
  if (!(window_m > 0.05)) return fail("window_m: must be > 0.05");
  if (!(max_gap_m > 0)) return fail("max_gap_m: must be > 0");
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
  return true;
}

void ReadOptions(config::Section& s, CurbDetectorOptions* o) {
  s.Get("ring_mode", &o->ring_mode);
  s.Get("expected_rings", &o->expected_rings);
  s.Get("min_elevation_deg", &o->min_elevation_deg);
  s.Get("max_elevation_deg", &o->max_elevation_deg);
  s.Get("min_range_m", &o->min_range_m);
  s.Get("max_range_m", &o->max_range_m);
  s.Get("ground_cell_m", &o->ground_cell_m);
  s.Get("ground_plane_distance_m", &o->ground_plane_distance_m);
  s.Get("ground_max_height_m", &o->ground_max_height_m);
  s.Get("window_m", &o->window_m);
  s.Get("max_gap_m", &o->max_gap_m);
  s.Get("min_window_points", &o->min_window_points);
  s.Get("min_step_m", &o->min_step_m);
  s.Get("max_step_m", &o->max_step_m);
  s.Get("max_side_sigma_m", &o->max_side_sigma_m);
  s.Get("max_face_width_m", &o->max_face_width_m);
  s.Get("max_side_slope", &o->max_side_slope);
  s.Get("max_low_side_height_m", &o->max_low_side_height_m);
  s.Get("max_high_side_height_m", &o->max_high_side_height_m);
  s.Validate([&](std::string* e) { return o->IsValid(e); });
}

std::string CurbDetectionSummary::BriefReport() const {
  return fmt::format("{} points, {} rings ({}), ground {} ({} points), {} curb steps, {} curb points",
                     input_points, rings, ring_mode, ground_found ? "found" : "NOT found",
                     ground_points, steps, curb_points);
}

std::string SessionDetectionSummary::BriefReport() const {
  return fmt::format("{} scans, {} curb files written, {} curb points", scans, written, curb_points);
}

int ReconstructRings(const std::vector<LidarPoint>& pts, const CurbDetectorOptions& o,
                     std::vector<int>* ring, std::string* mode_used) {
  ring->assign(pts.size(), -1);
  auto plausible = [&](int n) { return n >= o.expected_rings * 3 / 4 && n <= o.expected_rings * 5 / 4; };
  if (o.ring_mode != "elevation") {
    // Point order: a ring ends where the azimuth wraps around (a jump of more than pi).
    int r = 0, in_ring = 0;
    double prev = 0.0;
    for (size_t i = 0; i < pts.size(); ++i) {
      const double az = std::atan2(double(pts[i].y), double(pts[i].x));
      if (i > 0 && std::abs(az - prev) > M_PI && in_ring > 100) ++r, in_ring = 0;
      (*ring)[i] = r;
      ++in_ring;
      prev = az;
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

bool CurbDetector::Detect(const std::vector<LidarPoint>& scan, const Pose& T_BL,
                          std::vector<Eigen::Vector3f>* curbs_B, CurbDetectionSummary* summary,
                          std::string* error) const {
  const CurbDetectorOptions& o = options_;
  if (!o.IsValid(error)) return false;
  CurbDetectionSummary sum;
  sum.input_points = int(scan.size());
  std::vector<LidarPoint> pts;
  pts.reserve(scan.size());
  for (const auto& p : scan) {
    if (std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z)) pts.push_back(p);
  }

  // 1. Rings.
  std::vector<int> ring_of;
  sum.rings = ReconstructRings(pts, o, &ring_of, &sum.ring_mode);

  // 2. Ground and heights above it.
  Ground ground;
  sum.ground_found = ground.Fit(pts, o);
  if (!sum.ground_found) {
    if (summary) *summary = sum;
    return true;  // no road surface: no curbs
  }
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
    ring.s.resize(n);
    ring.z.resize(n);
    ring.h.resize(n);
    ring.sum_z.assign(n + 1, 0.0);
    ring.sum_zz.assign(n + 1, 0.0);
    ring.sum_s.assign(n + 1, 0.0);
    ring.sum_ss.assign(n + 1, 0.0);
    ring.sum_sz.assign(n + 1, 0.0);
    ring.gap_count.assign(n, 0);
    for (int k = 0; k < n; ++k) {
      const LidarPoint& p = pts[m[k]];
      const double step = k ? std::hypot(p.x - pts[m[k - 1]].x, p.y - pts[m[k - 1]].y) : 0.0;
      ring.s[k] = k ? ring.s[k - 1] + step : 0.0;
      ring.gap_count[k] = (k ? ring.gap_count[k - 1] : 0) + (step > o.max_gap_m ? 1 : 0);
      ring.z[k] = p.z;
      ring.h[k] = h[m[k]];
      ring.sum_z[k + 1] = ring.sum_z[k] + p.z;
      ring.sum_zz[k + 1] = ring.sum_zz[k] + double(p.z) * p.z;
      ring.sum_s[k + 1] = ring.sum_s[k] + ring.s[k];
      ring.sum_ss[k + 1] = ring.sum_ss[k] + ring.s[k] * ring.s[k];
      ring.sum_sz[k + 1] = ring.sum_sz[k] + ring.s[k] * p.z;
    }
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
        const double step =
            B.At(ring.s[j]) - A.At(ring.s[i]) - 0.5 * (A.slope + B.slope) * face;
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
    if (!detector.Detect(scan.points_L, T_BL, &curbs_B, nullptr, error)) return false;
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
