#pragma once
/// \file The elements of a MOZARD map as plain data, shared by the map store (mapdb), the host and
/// the modality plugins. All positions are in the map frame M.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/ids.h"
#include "mozard/measurements.h"
#include "mozard/pose.h"
#include "mozard/stamp.h"

namespace mozard {

/// Names of the built-in layers. Plugins may register further layers by name (generic layers).
namespace layers {
inline constexpr const char* kCurbSplines = "curb_splines";
inline constexpr const char* kCurbPoints = "curb_points";  ///< raw (voxelized) fallback points
inline constexpr const char* kLandmarks = "landmarks";
}  // namespace layers

/// One pose of a session's trajectory in the map (the paper's base-map vertex).
struct MapVertex {
  VertexId id;
  SessionId session;
  Stamp stamp;
  Pose T_MB;
};

/// An open cubic B-spline of a curb, with a clamped knot vector:
/// knots.size() == control_points.size() + degree + 1.
struct CurbSpline {
  ElementId id;
  SessionId session;
  VertexId source_vertex;  ///< the vertex the observations came from (invalid when merged)
  int degree = 3;
  std::vector<double> knots;
  std::vector<Eigen::Vector3d> control_points;
};

/// Raw curb points kept where no spline could be fitted.
struct CurbPoints {
  ElementId id;
  SessionId session;
  VertexId source_vertex;
  std::vector<Eigen::Vector3f> points;
};

/// A triangulated visual landmark with its binary descriptor(s).
struct VisualLandmark {
  LandmarkId id;
  SessionId session;
  VertexId source_vertex;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  int descriptor_bytes = 32;
  std::vector<std::uint8_t> descriptors;  ///< n * descriptor_bytes (n >= 1)
  /// The extractor of the descriptors (stored in the landmark payload; kUnknown in maps made
  /// before 2026-12-21 and for keypoints given with the frames).
  DescriptorKind descriptor_kind = DescriptorKind::kUnknown;
  int observation_count = 0;
};

/// An element of a plugin-defined layer: an opaque typed blob with its bounding box.
struct GenericElement {
  ElementId id;
  SessionId session;
  VertexId source_vertex;
  std::string layer;
  Eigen::Vector3d box_min = Eigen::Vector3d::Zero();  ///< axis-aligned bounding box in M
  Eigen::Vector3d box_max = Eigen::Vector3d::Zero();
  std::vector<std::uint8_t> data;
};

/// A disc in the map's xy plane: the shape of every radius query.
struct Disc {
  double x = 0, y = 0, radius = 0;
};

}  // namespace mozard
