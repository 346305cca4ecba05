#pragma once
/// \file Labelled curbs of real scans and the detector's score against them (docs/curbstones.md,
/// "Labelled curbs": how they were made, and "Scores").
///
/// Labels: polylines in the scan's LiDAR frame (x forward, y left), one CSV line per vertex:
/// `scan,polyline,side,x_m,y_m` (scan: a path relative to the shared data folder; side: left
/// for y > 0, right for y < 0). Lines starting with '#' are comments; the first other line is the
/// header.
///
/// Score of one scan's detections (2-D, in the labels' frame):
///  - recall: the labelled polylines are sampled every `sample_spacing_m`; the share of samples
///    with a detection within `recall_distance_m`;
///  - precision: a detection is evaluated when it lies on the side (sign of y) of a labelled
///    polyline and its projection onto that polyline's chord (first to last vertex) falls between
///    the first and the last vertex; the share of evaluated detections within
///    `precision_distance_m` of a labelled polyline. Detections elsewhere (beyond the labelled
///    stretch, on an unlabelled side) are not evaluated.

#include <Eigen/Core>
#include <string>
#include <vector>

#include "mozard/measurements.h"

namespace mozard::curbstones {

struct LabelledCurb {
  int id = 0;
  bool left = true;                       ///< side: y > 0 (left) or y < 0 (right)
  std::vector<Eigen::Vector2d> vertices;  ///< [m], LiDAR frame, at least 2
};

struct LabelledScan {
  std::string scan;  ///< relative to the shared data folder
  std::vector<LabelledCurb> curbs;
};

/// Reads the label CSV; false with a message naming the file and line on any malformed line,
/// a polyline with fewer than 2 vertices, a side other than left/right or a vertex on the wrong
/// side of the x axis.
bool ReadCurbLabels(const std::string& path, std::vector<LabelledScan>* scans, std::string* error);

/// A KITTI scan: `.bin` (float32 x y z intensity) or the raw extract's ASCII `.txt`
/// (`x y z reflectance` per line). False with a message naming the file and line.
bool ReadKittiScanFile(const std::string& path, std::vector<LidarPoint>* points,
                       std::string* error);

struct CurbScoreOptions {
  double recall_distance_m = 0.20;     ///< a labelled sample is found within this of a detection
  double precision_distance_m = 0.30;  ///< a detection is right within this of a labelled curb
  double sample_spacing_m = 0.10;      ///< sampling of the labelled polylines
};

struct CurbScore {
  int label_samples = 0;
  int label_samples_found = 0;
  int evaluated_detections = 0;
  int correct_detections = 0;
  double Recall() const {
    return label_samples ? double(label_samples_found) / label_samples : 0.0;
  }
  double Precision() const {
    return evaluated_detections ? double(correct_detections) / evaluated_detections : 0.0;
  }
  void Add(const CurbScore& other);
  std::string BriefReport() const;
};

/// Scores detections (x, y in the labels' frame; z ignored) of one scan.
CurbScore ScoreCurbDetections(const LabelledScan& labels,
                              const std::vector<Eigen::Vector3f>& detections,
                              const CurbScoreOptions& options = {});

}  // namespace mozard::curbstones
