#pragma once
/// \file A plugin::MapLayerSink that keeps the curb elements written to it (map-building tests).

#include <vector>

#include "mozard/plugin.h"

namespace mozard::curbstones::testing {

class RecordingSink : public plugin::MapLayerSink {
 public:
  void AddCurbSpline(const CurbSpline& s) override { splines.push_back(s); }
  void AddCurbPoints(const CurbPoints& p) override { points.push_back(p); }
  void AddLandmark(const VisualLandmark&) override {}
  void UpdateLandmark(LandmarkId, int, const std::vector<std::uint8_t>&) override {}
  void AddGeneric(const GenericElement&) override {}
  std::vector<CurbSpline> splines;
  std::vector<CurbPoints> points;
};

}  // namespace mozard::curbstones::testing
