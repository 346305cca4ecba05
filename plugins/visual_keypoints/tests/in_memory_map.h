#pragma once
// An in-memory map for tests: MapLayerSink that stores landmarks (ids assigned in order) and
// MapAccess that answers radius queries over them by brute force.

#include <algorithm>
#include <vector>

#include "mozard/plugin.h"

namespace mozard::visual::testing {

class InMemoryMap : public plugin::MapAccess, public plugin::MapLayerSink {
 public:
  // MapLayerSink
  void AddCurbSpline(const CurbSpline&) override {}
  void AddCurbPoints(const CurbPoints&) override {}
  void AddLandmark(const VisualLandmark& landmark) override {
    landmarks_.push_back(landmark);
    landmarks_.back().id = LandmarkId(next_id_++);
  }
  void UpdateLandmark(LandmarkId id, int added_observations,
                      const std::vector<std::uint8_t>& extra_descriptors) override {
    ++updates_;
    for (auto& lm : landmarks_)
      if (lm.id == id) {
        lm.observation_count += added_observations;
        lm.descriptors.insert(lm.descriptors.end(), extra_descriptors.begin(), extra_descriptors.end());
      }
  }
  void AddGeneric(const GenericElement&) override {}

  // MapAccess
  std::vector<MapVertex> Vertices(const Disc&) const override { return {}; }
  std::vector<CurbSpline> CurbSplines(const Disc&) const override { return {}; }
  std::vector<CurbPoints> CurbPointSets(const Disc&) const override { return {}; }
  std::vector<VisualLandmark> Landmarks(const Disc& disc) const override {
    ++queries_;
    std::vector<VisualLandmark> out;
    for (const auto& lm : landmarks_) {
      const double dx = lm.position.x() - disc.x, dy = lm.position.y() - disc.y;
      if (dx * dx + dy * dy <= disc.radius * disc.radius) out.push_back(lm);
    }
    return out;
  }
  std::vector<GenericElement> Generic(const std::string&, const Disc&) const override { return {}; }
  bool GetGeoReference(GeoReference*) const override { return false; }

  const std::vector<VisualLandmark>& landmarks() const { return landmarks_; }
  int updates() const { return updates_; }
  int queries() const { return queries_; }

 private:
  std::vector<VisualLandmark> landmarks_;
  std::int64_t next_id_ = 1;
  int updates_ = 0;
  mutable int queries_ = 0;
};

}  // namespace mozard::visual::testing
