#pragma once
/// \file The occupancy plugin's map-building step (docs/occupancy.md, "The layer"): a session's
/// LiDAR scans, each with its pose interpolated between the map vertices around its stamp, fed
/// to the layer's builder (mapdb/occupancy) every `min_scan_spacing_m`.

#include <string>

#include "mozard/occupancy/occupancy_layer.h"
#include "mozard/plugin.h"
#include "mozard/rig.h"

namespace mozard::occupancy {

/// Integrates the scans of `input.session` into one OcTree per tile and writes each tile's
/// pruned binary tree as a blob of the session to `sink`.
bool BuildOccupancyLayer(const plugin::MapBuildInput& input, const SensorRig& rig,
                         const OccupancyOptions& options, plugin::MapLayerSink* sink,
                         OccupancyBuildSummary* summary, std::string* error);

}  // namespace mozard::occupancy
