// Marking extraction (extractor.h): ground by a lowest-point grid checked against a fitted plane,
// an intensity background per cell from histograms, and an adaptive contrast test.
#include "mozard/road_markings/extractor.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include <fmt/format.h>

#include "mozard/core/config.h"

namespace mozard::road_markings {
namespace {

constexpr int kBins = 64;  // intensity histogram bins over [0, brightest ground return]
constexpr float kEmpty = std::numeric_limits<float>::infinity();

bool Fail(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

/// Interpolated quantile q of a histogram with `n` samples and bin width `bw`.
float HistogramQuantile(const std::uint32_t* h, std::uint32_t n, double q, float bw) {
  const double target = q * n;
  double cum = 0;
  for (int b = 0; b < kBins; ++b) {
    if (h[b] == 0) continue;
    if (cum + h[b] >= target) return static_cast<float>((b + (target - cum) / h[b]) * bw);
    cum += h[b];
  }
  return kBins * bw;
}

/// Least-squares plane z = a + b x + c y over the cells whose lowest point lies within `band` of
/// the previous plane.
Eigen::Vector3d FitPlane(const std::vector<Eigen::Vector3f>& cells, const Eigen::Vector3d& previous,
                         double band) {
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (const Eigen::Vector3f& c : cells) {
    const double predicted = previous[0] + previous[1] * c.x() + previous[2] * c.y();
    if (std::abs(c.z() - predicted) > band) continue;
    const Eigen::Vector3d row(1.0, c.x(), c.y());
    A += row * row.transpose();
    b += row * static_cast<double>(c.z());
  }
  if (A(0, 0) < 3 || std::abs(A.determinant()) < 1e-9) return previous;
  return A.ldlt().solve(b);
}

}  // namespace

bool MarkingExtractorOptions::IsValid(std::string* error) const {
  if (!(min_range_m >= 0)) return Fail(error, "min_range_m: must be >= 0");
  if (!(max_range_m > min_range_m)) return Fail(error, "max_range_m: must be > min_range_m");
  if (!(max_range_m <= 200)) return Fail(error, "max_range_m: must be <= 200");
  if (!(ground_cell_m >= 0.05 && ground_cell_m <= 5)) return Fail(error, "ground_cell_m: must be in [0.05, 5]");
  if (!(ground_tolerance_m > 0)) return Fail(error, "ground_tolerance_m: must be > 0");
  if (!(max_cell_height_range_m >= ground_tolerance_m))
    return Fail(error, "max_cell_height_range_m: must be >= ground_tolerance_m");
  if (!(ground_plane_tolerance_m > 0)) return Fail(error, "ground_plane_tolerance_m: must be > 0");
  if (!(background_cell_m >= ground_cell_m && background_cell_m <= 20))
    return Fail(error, "background_cell_m: must be in [ground_cell_m, 20]");
  if (!(min_contrast_sigmas >= 0)) return Fail(error, "min_contrast_sigmas: must be >= 0");
  if (!(min_contrast_ratio >= 1)) return Fail(error, "min_contrast_ratio: must be >= 1");
  if (min_background_samples < 1) return Fail(error, "min_background_samples: must be >= 1");
  return true;
}

void ReadOptions(config::Section& s, MarkingExtractorOptions* o) {
  s.Get("min_range_m", &o->min_range_m);
  s.Get("max_range_m", &o->max_range_m);
  s.Get("ground_cell_m", &o->ground_cell_m);
  s.Get("ground_tolerance_m", &o->ground_tolerance_m);
  s.Get("max_cell_height_range_m", &o->max_cell_height_range_m);
  s.Get("ground_plane_tolerance_m", &o->ground_plane_tolerance_m);
  s.Get("background_cell_m", &o->background_cell_m);
  s.Get("min_contrast_sigmas", &o->min_contrast_sigmas);
  s.Get("min_contrast_ratio", &o->min_contrast_ratio);
  s.Get("min_background_samples", &o->min_background_samples);
  s.Validate([o](std::string* e) { return o->IsValid(e); });
}

std::string MarkingExtraction::BriefReport() const {
  return fmt::format("{} marking points of {} ({} in range, {} ground; ground median intensity {:.3f})",
                     points.size(), input_points, in_range, ground_points, median_ground_intensity);
}

bool CheckScan(const LidarScan& scan, const std::string& what, std::string* error) {
  if (scan.points_L.empty()) return Fail(error, what + ": empty scan (no points)");
  for (std::size_t i = 0; i < scan.points_L.size(); ++i) {
    const LidarPoint& p = scan.points_L[i];
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z) || !std::isfinite(p.intensity))
      return Fail(error, fmt::format("{}: point {} is not finite ({} {} {} {})", what, i, p.x, p.y,
                                     p.z, p.intensity));
  }
  return true;
}

struct MarkingExtractor::Buffers {
  // Points in range, body frame, relative to the sensor's xy.
  std::vector<Eigen::Vector3f> p;
  std::vector<float> intensity;
  std::vector<int> fine, coarse;
  std::vector<std::uint8_t> ground;
  std::vector<float> fine_min, fine_max;
  std::vector<int> fine_touched;
  std::vector<std::uint32_t> hist;  // coarse cells x kBins
  std::vector<float> threshold, median, sigma;
  std::vector<int> coarse_touched;
  std::vector<Eigen::Vector3f> cells;
};

MarkingExtractor::MarkingExtractor(const MarkingExtractorOptions& options)
    : options_(options), buffers_(std::make_shared<Buffers>()) {}

void MarkingExtractor::Extract(const LidarScan& scan, const Pose& T_BL, MarkingExtraction* out) {
  Buffers& b = *buffers_;
  const MarkingExtractorOptions& o = options_;
  *out = MarkingExtraction();
  out->input_points = static_cast<int>(scan.points_L.size());

  const Eigen::Matrix3f R = T_BL.rotationMatrix().cast<float>();
  const Eigen::Vector3f t = T_BL.translation().cast<float>();
  const float r_min2 = static_cast<float>(o.min_range_m * o.min_range_m);
  const float r_max = static_cast<float>(o.max_range_m);
  const float r_max2 = r_max * r_max;
  const int nf = static_cast<int>(std::ceil(2 * o.max_range_m / o.ground_cell_m));
  const int nc = static_cast<int>(std::ceil(2 * o.max_range_m / o.background_cell_m));
  const float inv_fine = static_cast<float>(1.0 / o.ground_cell_m);
  const float inv_coarse = static_cast<float>(1.0 / o.background_cell_m);

  // 1. Points in range, in B around the sensor; the lowest point per ground cell.
  b.p.clear(), b.intensity.clear(), b.fine.clear(), b.coarse.clear();
  b.fine_min.assign(static_cast<std::size_t>(nf) * nf, kEmpty);
  b.fine_max.assign(b.fine_min.size(), -kEmpty);
  b.fine_touched.clear();
  for (const LidarPoint& q : scan.points_L) {
    const Eigen::Vector3f p_B = R * Eigen::Vector3f(q.x, q.y, q.z) + t;
    const float dx = p_B.x() - t.x(), dy = p_B.y() - t.y();
    const float r2 = dx * dx + dy * dy;
    if (r2 < r_min2 || r2 >= r_max2) continue;
    const int ix = std::min(nf - 1, static_cast<int>((dx + r_max) * inv_fine));
    const int iy = std::min(nf - 1, static_cast<int>((dy + r_max) * inv_fine));
    const int cell = iy * nf + ix;
    float& lowest = b.fine_min[cell];
    if (lowest == kEmpty) b.fine_touched.push_back(cell);
    lowest = std::min(lowest, p_B.z());
    b.fine_max[cell] = std::max(b.fine_max[cell], p_B.z());
    b.p.emplace_back(dx, dy, p_B.z());
    b.intensity.push_back(q.intensity);
    b.fine.push_back(cell);
    b.coarse.push_back(std::min(nc - 1, static_cast<int>((dy + r_max) * inv_coarse)) * nc +
                       std::min(nc - 1, static_cast<int>((dx + r_max) * inv_coarse)));
  }
  out->in_range = static_cast<int>(b.p.size());
  if (b.p.empty()) return;

  // 2. The ground plane through the cells' lowest points: from their median height, narrowing.
  b.cells.clear();
  for (int cell : b.fine_touched) {
    const float cx = ((cell % nf) + 0.5f) / inv_fine - r_max, cy = ((cell / nf) + 0.5f) / inv_fine - r_max;
    b.cells.emplace_back(cx, cy, b.fine_min[cell]);
  }
  std::vector<float> heights(b.cells.size());
  for (std::size_t i = 0; i < b.cells.size(); ++i) heights[i] = b.cells[i].z();
  std::nth_element(heights.begin(), heights.begin() + heights.size() / 2, heights.end());
  Eigen::Vector3d plane(heights[heights.size() / 2], 0, 0);
  for (double band : {1.0, 0.5, o.ground_plane_tolerance_m}) plane = FitPlane(b.cells, plane, band);

  // 3. Ground points: near their cell's lowest point, in a cell without anything standing in it
  //    (the foot of a wall or a car is as low as the road beside it), near the plane.
  const float tol = static_cast<float>(o.ground_tolerance_m);
  const float spread = static_cast<float>(o.max_cell_height_range_m);
  const float plane_tol = static_cast<float>(o.ground_plane_tolerance_m);
  b.ground.assign(b.p.size(), 0);
  float brightest = 0;
  for (std::size_t i = 0; i < b.p.size(); ++i) {
    const int cell = b.fine[i];
    const float lowest = b.fine_min[cell];
    if (b.p[i].z() - lowest > tol || b.fine_max[cell] - lowest > spread) continue;
    const float cx = ((cell % nf) + 0.5f) / inv_fine - r_max, cy = ((cell / nf) + 0.5f) / inv_fine - r_max;
    const float expected = static_cast<float>(plane[0] + plane[1] * cx + plane[2] * cy);
    if (std::abs(lowest - expected) > plane_tol) continue;
    b.ground[i] = 1;
    brightest = std::max(brightest, b.intensity[i]);
    ++out->ground_points;
  }
  if (out->ground_points == 0 || !(brightest > 0)) return;

  // 4. Intensity histograms of the ground per background cell.
  const float bw = brightest / (kBins - 1);
  const float inv_bw = 1.0f / bw;
  b.hist.assign(static_cast<std::size_t>(nc) * nc * kBins, 0);
  b.coarse_touched.clear();
  std::vector<std::uint32_t> total(kBins, 0);
  for (std::size_t i = 0; i < b.p.size(); ++i) {
    if (!b.ground[i]) continue;
    const int bin = std::clamp(static_cast<int>(b.intensity[i] * inv_bw), 0, kBins - 1);
    std::uint32_t* h = &b.hist[static_cast<std::size_t>(b.coarse[i]) * kBins];
    if (std::all_of(h, h + kBins, [](std::uint32_t v) { return v == 0; })) b.coarse_touched.push_back(b.coarse[i]);
    ++h[bin];
    ++total[bin];
  }
  out->median_ground_intensity =
      HistogramQuantile(total.data(), static_cast<std::uint32_t>(out->ground_points), 0.5, bw);

  // 5. Per background cell: median and robust sigma of its 3 x 3 neighbourhood -> threshold.
  b.threshold.assign(static_cast<std::size_t>(nc) * nc, kEmpty);
  b.median.assign(b.threshold.size(), 0.0f);
  b.sigma.assign(b.threshold.size(), 1.0f);
  std::uint32_t sum[kBins];
  for (int cell : b.coarse_touched) {
    std::fill(sum, sum + kBins, 0u);
    const int cx = cell % nc, cy = cell / nc;
    std::uint32_t n = 0;
    for (int yy = std::max(0, cy - 1); yy <= std::min(nc - 1, cy + 1); ++yy) {
      for (int xx = std::max(0, cx - 1); xx <= std::min(nc - 1, cx + 1); ++xx) {
        const std::uint32_t* h = &b.hist[static_cast<std::size_t>(yy * nc + xx) * kBins];
        for (int k = 0; k < kBins; ++k) sum[k] += h[k], n += h[k];
      }
    }
    if (n < static_cast<std::uint32_t>(o.min_background_samples)) continue;
    const float median = HistogramQuantile(sum, n, 0.5, bw);
    const float sigma = std::max(0.5f * bw, (HistogramQuantile(sum, n, 0.75, bw) -
                                             HistogramQuantile(sum, n, 0.25, bw)) / 1.349f);
    b.threshold[cell] = std::max(median + static_cast<float>(o.min_contrast_sigmas) * sigma,
                                 static_cast<float>(o.min_contrast_ratio) * median);
    b.median[cell] = median;
    b.sigma[cell] = sigma;
  }

  // 6. Marking points: ground points above their cell's threshold.
  for (std::size_t i = 0; i < b.p.size(); ++i) {
    if (!b.ground[i]) continue;
    const int cell = b.coarse[i];
    if (!(b.intensity[i] >= b.threshold[cell])) continue;
    MarkingPoint m;
    m.p_B = Eigen::Vector3f(b.p[i].x() + t.x(), b.p[i].y() + t.y(), b.p[i].z());
    m.intensity = b.intensity[i];
    m.contrast = (b.intensity[i] - b.median[cell]) / b.sigma[cell];
    out->points.push_back(m);
  }
}

}  // namespace mozard::road_markings
