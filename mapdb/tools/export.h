#pragma once
// Export of a map to GeoJSON (curbs and landmarks) and PLY (point clouds), for mozard-map.
#include <string>
#include <vector>

#include "mozard/mapdb/map_store.h"

namespace mozard::mapdb {

struct ExportOptions {
  std::vector<std::string> sessions;  ///< names; empty: all
  std::vector<std::string> layers;    ///< empty: all
  double spline_step_m = 0.5;         ///< sampling of the curb splines [m], > 0
  bool with_vertices = true;          ///< the trajectories (GeoJSON LineString, PLY points)
};

struct ExportSummary {
  std::int64_t features = 0;  ///< GeoJSON features, or PLY points
  std::string BriefReport() const;
};

/// Points of a clamped B-spline (de Boor), about every `step` metres along the control polygon.
std::vector<Eigen::Vector3d> SampleSpline(const CurbSpline& spline, double step);

/// GeoJSON (RFC 7946): WGS84 longitude/latitude when the map has a geo-reference, else local M
/// coordinates (marked by a top-level "mozard:crs": "local-enu").
bool ExportGeoJson(const MapStore& store, const ExportOptions& options, const std::string& path,
                   ExportSummary* summary, std::string* error);
/// ASCII PLY: x y z (double) and red green blue per point, colored by layer.
bool ExportPly(const MapStore& store, const ExportOptions& options, const std::string& path,
               ExportSummary* summary, std::string* error);

}  // namespace mozard::mapdb
