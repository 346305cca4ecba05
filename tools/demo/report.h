#pragma once
/// \file The demo's report: report.md and report.html with the Table I layout and SVG plots, and
/// the stretches without localization found in the frames of each run.
#include <string>
#include <vector>

#include "demo.h"
#include "mozard/core/session.h"
#include "mozard/sim/simulator.h"

namespace mozard::demo {

/// Per-frame trace of one run, for the plots.
struct TracePoint {
  Stamp stamp;
  double x = 0, y = 0;
  bool curb = false, visual = false, localized = false;
};

struct RunTrace {
  std::string system;
  int map_sessions = 0, session = 0;
  std::vector<TracePoint> frames;
  std::vector<session::StampedPose> reference, estimate;
  /// Poses of frames that a map constraint localized with a horizontal sigma below the demo's
  /// bound: what the session contributes when it joins the map.
  std::vector<session::StampedPose> localized;
};

/// What one frame of a run says about being localized.
struct FrameOutcome {
  Stamp stamp;
  bool localized = false;
  std::string state;                 ///< the estimator's state after the frame
  /// Why not: "plugin: reason" of each plugin that rejected the frame, else the frame's event.
  std::vector<std::string> reasons;
};

/// The stretches of the drive (`reference`, sorted) that no localized frame covers, a localized
/// frame covering `hold_s` after its stamp; stretches shorter than `min_length_m` are left out.
/// `frames` sorted by stamp.
std::vector<LostStretch> FindLostStretches(const std::vector<FrameOutcome>& frames,
                                           const std::vector<session::StampedPose>& reference,
                                           double hold_s, double min_length_m);

/// A plot for the HTML report: its title and the SVG document's text.
struct HtmlPlot {
  std::string title;
  std::string svg;
};

/// The self-contained report.html (inline CSS, `plots` inline, tables as HTML tables): Table I in
/// the paper's layout (maps as rows, sessions as columns, MOZARD and VIZARD in each cell), the
/// recall by modality, the runtimes and the stretches without localization. Every text is
/// escaped; the plots are trusted SVG written by this module.
std::string HtmlReport(const DemoResult& result, const std::vector<HtmlPlot>& plots);

/// "(s1;s2;s3)" for a map of sessions 1..n.
inline std::string MapLabel(int sessions) {
  std::string label = "(";
  for (int i = 1; i <= sessions; ++i) label += (i > 1 ? ";s" : "s") + std::to_string(i);
  return label + ")";
}

/// Writes report.md, report.html and the plots (trajectory_*.svg, error_over_distance.svg,
/// recall.svg) into `out_dir`.
bool WriteReport(const DemoResult& result, const sim::City& city, const std::vector<RunTrace>& traces,
                 const std::string& out_dir, std::string* error);

}  // namespace mozard::demo
