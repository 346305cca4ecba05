#include "mozard/visual/features.h"

#include <algorithm>

#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>

#include "fast_brief.h"
#include "mozard/core/config.h"

namespace mozard::visual {

bool FeatureOptions::IsValid(std::string* error) const {
  if (detector != "orb" && detector != "brisk" && detector != "fast_brief")
    return (*error = "detector: must be 'orb', 'fast_brief' or 'brisk', got '" + detector + "'", false);
  if (max_features < 10) return (*error = "max_features: must be >= 10", false);
  if (pyramid_levels < 1 || pyramid_levels > 16)
    return (*error = "pyramid_levels: must be in [1, 16]", false);
  if (!(scale_factor > 1.0) || scale_factor > 2.0)
    return (*error = "scale_factor: must be in (1, 2]", false);
  if (fast_threshold < 1 || fast_threshold > 255)
    return (*error = "fast_threshold: must be in [1, 255]", false);
  if (edge_threshold < 1) return (*error = "edge_threshold: must be >= 1", false);
  if (grid_cols < 0 || grid_rows < 0 || grid_cols > 64 || grid_rows > 64)
    return (*error = "grid_cols, grid_rows: must be in [0, 64]", false);
  if ((grid_cols == 0) != (grid_rows == 0))
    return (*error = "grid_cols, grid_rows: both 0 (no grid) or both > 0", false);
  if (grid_cols * grid_rows > max_features)
    return (*error = "grid_cols x grid_rows: more cells than max_features", false);
  return true;
}

void ReadOptions(config::Section& s, FeatureOptions* o) {
  s.Get("detector", &o->detector);
  s.Get("max_features", &o->max_features);
  s.Get("pyramid_levels", &o->pyramid_levels);
  s.Get("scale_factor", &o->scale_factor);
  s.Get("fast_threshold", &o->fast_threshold);
  s.Get("edge_threshold", &o->edge_threshold);
  s.Get("grid_cols", &o->grid_cols);
  s.Get("grid_rows", &o->grid_rows);
  s.Validate([&](std::string* e) { return o->IsValid(e); });
}

struct FeatureExtractor::Impl {
  FeatureOptions options;
  cv::Ptr<cv::Feature2D> detector;
  std::unique_ptr<internal::FastBrief> fast_brief;
};

namespace {

// Grid spread: the detector keeps this many times max_features candidates for the cells to choose from.
constexpr int kGridCandidates = 4;

}  // namespace

FeatureExtractor::FeatureExtractor(const FeatureOptions& options) : impl_(new Impl) {
  impl_->options = options;
  if (options.detector == "fast_brief") {
    internal::FastBriefOptions f;
    f.max_features = options.max_features;
    f.levels = options.pyramid_levels;
    f.scale = options.scale_factor;
    f.fast_threshold = options.fast_threshold;
    f.edge_threshold = options.edge_threshold;
    f.grid_cols = options.grid_cols;
    f.grid_rows = options.grid_rows;
    impl_->fast_brief = std::make_unique<internal::FastBrief>(f);
  } else if (options.detector == "brisk") {
    impl_->detector = cv::BRISK::create(options.fast_threshold, std::max(1, options.pyramid_levels / 2));
  } else {
    const bool grid = options.grid_cols > 0 && options.grid_rows > 0;
    impl_->detector = cv::ORB::create(options.max_features * (grid ? kGridCandidates : 1),
                                      static_cast<float>(options.scale_factor),
                                      options.pyramid_levels, options.edge_threshold, 0, 2,
                                      cv::ORB::HARRIS_SCORE, 31, options.fast_threshold);
  }
}

FeatureExtractor::~FeatureExtractor() = default;

bool FeatureExtractor::Extract(const GrayImage& image, CameraFrame* frame, std::string* error) const {
  if (image.width <= 0 || image.height <= 0 ||
      image.pixels.size() != static_cast<size_t>(image.width) * image.height) {
    *error = "camera '" + frame->camera + "': image is empty or its size does not match its pixels";
    return false;
  }
  const cv::Mat mat(image.height, image.width, CV_8UC1, const_cast<std::uint8_t*>(image.pixels.data()));
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
  try {
    const FeatureOptions& o = impl_->options;
    if (impl_->fast_brief) {
      impl_->fast_brief->Extract(mat, &keypoints, &descriptors);
    } else if (o.detector == "brisk") {
      impl_->detector->detect(mat, keypoints);
      cv::KeyPointsFilter::retainBest(keypoints, o.max_features);
      impl_->detector->compute(mat, keypoints, descriptors);
    } else if (o.grid_cols > 0 && o.grid_rows > 0) {
      // Candidates, the grid's choice, then descriptors of the chosen only.
      std::vector<cv::KeyPoint> candidates;
      impl_->detector->detect(mat, candidates);
      for (int i : internal::SpreadOverGrid(candidates, image.width, image.height, o.grid_cols, o.grid_rows, o.max_features))
        keypoints.push_back(candidates[i]);
      impl_->detector->compute(mat, keypoints, descriptors);
    } else {
      impl_->detector->detectAndCompute(mat, cv::noArray(), keypoints, descriptors);
    }
  } catch (const cv::Exception& e) {
    *error = "camera '" + frame->camera + "': feature extraction failed: " + e.what();
    return false;
  }
  frame->descriptor_kind = impl_->fast_brief                     ? DescriptorKind::kFastBrief
                           : impl_->options.detector == "brisk" ? DescriptorKind::kBrisk
                                                                : DescriptorKind::kOrb;
  frame->keypoints.clear();
  frame->keypoints.reserve(keypoints.size());
  for (const auto& k : keypoints)
    frame->keypoints.push_back({k.pt.x, k.pt.y, k.size, k.angle, k.response, k.octave});
  frame->descriptor_bytes = descriptors.empty() ? (impl_->options.detector == "brisk" ? 64 : 32)
                                                : descriptors.cols;
  frame->descriptors.resize(keypoints.size() * frame->descriptor_bytes);
  for (int r = 0; r < descriptors.rows; ++r)
    std::copy(descriptors.ptr<std::uint8_t>(r), descriptors.ptr<std::uint8_t>(r) + descriptors.cols,
              frame->descriptors.begin() + static_cast<size_t>(r) * descriptors.cols);
  return true;
}

bool ReadGrayImage(const std::string& path, GrayImage* image, std::string* error) {
  cv::Mat mat;
  try {
    mat = cv::imread(path, cv::IMREAD_GRAYSCALE);
  } catch (const cv::Exception& e) {
    *error = path + ": cannot decode image: " + e.what();
    return false;
  }
  if (mat.empty()) {
    *error = path + ": cannot read image (missing or not an image)";
    return false;
  }
  image->width = mat.cols;
  image->height = mat.rows;
  image->pixels.resize(static_cast<size_t>(mat.cols) * mat.rows);
  for (int r = 0; r < mat.rows; ++r)
    std::copy(mat.ptr<std::uint8_t>(r), mat.ptr<std::uint8_t>(r) + mat.cols,
              image->pixels.begin() + static_cast<size_t>(r) * mat.cols);
  return true;
}

bool WriteGrayImage(const std::string& path, const GrayImage& image, std::string* error) {
  const cv::Mat mat(image.height, image.width, CV_8UC1, const_cast<std::uint8_t*>(image.pixels.data()));
  try {
    if (cv::imwrite(path, mat)) return true;
  } catch (const cv::Exception& e) {
    *error = path + ": cannot write image: " + e.what();
    return false;
  }
  *error = path + ": cannot write image";
  return false;
}

}  // namespace mozard::visual
