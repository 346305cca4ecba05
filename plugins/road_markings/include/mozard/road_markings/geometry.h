#pragma once
/// \file Small planar geometry shared by map building and tracking.

#include <vector>

#include <Eigen/Core>

#include "mozard/map_elements.h"
#include "mozard/pose.h"

namespace mozard::road_markings {

struct MarkingElement;

/// Distance from p to the segment a-b (in the plane).
double PointSegmentDistance(const Eigen::Vector2d& p, const Eigen::Vector2d& a, const Eigen::Vector2d& b);

/// Distance from p to the painted strip of a marking (0 inside it).
double DistanceToMarking(const Eigen::Vector2d& p, const MarkingElement& element);

/// T_MB at `stamp` from the vertices (sorted by stamp): interpolated between the two around it
/// when they are at most `max_gap_s` apart, else the nearest one when it is at most
/// `max_offset_s` away. False when neither holds.
bool InterpolateVertexPose(const std::vector<MapVertex>& vertices, Stamp stamp, double max_offset_s,
                           double max_gap_s, Pose* T_MB);

}  // namespace mozard::road_markings
