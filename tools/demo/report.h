#pragma once
// The demo's report: report.md with the Table I layout and SVG plots.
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

/// "(s1;s2;s3)" for a map of sessions 1..n.
inline std::string MapLabel(int sessions) {
  std::string label = "(";
  for (int i = 1; i <= sessions; ++i) label += (i > 1 ? ";s" : "s") + std::to_string(i);
  return label + ")";
}

/// Writes report.md and the plots (trajectory_*.svg, error_*.svg, recall.svg) into `out_dir`.
bool WriteReport(const DemoResult& result, const sim::City& city, const std::vector<RunTrace>& traces,
                 const std::string& out_dir, std::string* error);

}  // namespace mozard::demo
