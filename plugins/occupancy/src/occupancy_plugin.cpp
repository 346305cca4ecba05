// OccupancyPlugin: the occupancy layer's builder as a mozard::plugin::ModalityPlugin
// (docs/occupancy.md). `mozard-map add-session --plugins occupancy` integrates the session's LiDAR
// scans (the `map:` block of config/occupancy.yaml) into the layer `occupancy`. It localizes
// nothing: it consumes no measurement.
#include <string>

#include "mozard/core/config.h"
#include "mozard/core/session.h"
#include "mozard/occupancy/session_build.h"
#include "mozard/plugin.h"

namespace mozard::occupancy {

class OccupancyPlugin : public plugin::ModalityPlugin {
 public:
  std::string name() const override { return "occupancy"; }
  std::vector<plugin::MeasurementType> consumes() const override { return {}; }
  std::vector<plugin::LayerRequest> map_layers() const override { return {}; }
  std::vector<std::string> owned_layers() const override { return {kOccupancyLayer}; }

  bool Configure(config::Section& options, std::string* error) override {
    OccupancyOptions map_options;
    config::Section map = options.Child("map");
    ReadOptions(map, &map_options);
    if (!options.ok()) {
      std::string problems;
      options.Finish(&problems);
      if (error) *error = problems.empty() ? "invalid occupancy options" : problems;
      return false;
    }
    options_ = map_options;
    return true;
  }

  bool SetRig(const SensorRig& rig, std::string* error) override {
    (void)error;
    rig_ = rig;
    return true;
  }

  plugin::FrameResult Process(const plugin::Measurement& m, const plugin::Prior& prior,
                              const plugin::MapAccess& map) override {
    (void)prior, (void)map;
    plugin::FrameResult r;
    r.reason = std::string("occupancy consumes no measurement, got ") + plugin::ToString(m.type);
    return r;
  }

  bool BuildMapLayers(const plugin::MapBuildInput& input, plugin::MapLayerSink* sink, std::string* error) override {
    OccupancyBuildSummary summary;
    const SensorRig& rig = input.session ? input.session->info().rig : rig_;
    const bool ok = BuildOccupancyLayer(input, rig, options_, sink, &summary, error);
    last_build_ = ok ? summary.BriefReport() : std::string();
    return ok;
  }
  std::string MapBuildReport() const override { return last_build_; }

 private:
  SensorRig rig_;
  OccupancyOptions options_;
  std::string last_build_;
};

}  // namespace mozard::occupancy

MOZARD_PLUGIN(mozard::occupancy::OccupancyPlugin, occupancy)
