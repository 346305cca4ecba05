#pragma once
/// \file The synthetic city: a street network with curbs, buildings carrying visual landmarks,
/// parks, fields, trees, poles and road markings, all in the map frame M (ENU metres).
///
/// Everything is generated deterministically from CityOptions::seed (docs/simulation.md). The world
/// is the exact ground truth a map can be checked against; it is written to world.json next to the
/// sessions (WriteWorldJson) and can be regenerated in-process with GenerateCity().

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/geodesy.h"
#include "mozard/ids.h"

namespace mozard::sim {

/// What lines a stretch of the main road (the trunk).
enum class ZoneType {
  kCity,         ///< buildings with landmarks on both sides, curbs, parked cars
  kCityOneSide,  ///< buildings on one side only
  kPark,         ///< trees, curbs, no buildings: visual localization must fail, curbs carry it
  kField,        ///< curbs only, open land
  kBare,         ///< neither buildings nor curbs (odometry only)
};
const char* ToString(ZoneType type);

/// A stretch [s_begin, s_end) of the trunk's arc length.
struct Zone {
  double s_begin = 0, s_end = 0;
  ZoneType type = ZoneType::kCity;
  int building_side = 0;  ///< kCityOneSide: +1 left of the trunk direction, -1 right
};

/// A road centreline. The trunk (id 0) is the road the sessions drive; side streets and the
/// roundabout arms are only seen.
struct Road {
  int id = 0;
  std::string kind;  ///< "trunk", "side_street", "roundabout_ring"
  std::vector<Eigen::Vector2d> centerline;
  double half_width = 5.5;  ///< curb to centreline [m]
};

/// One curb: a polyline of the curb's foot (road side, at road level), 0.5 m spacing, with the
/// curb's height. A curb exists in sessions first_session..last_session (1-based, inclusive;
/// last_session == -1: until the end). Construction changes end one curb and may start another.
struct Curb {
  int id = 0;
  int road = 0;
  std::vector<Eigen::Vector3d> points;
  double height = 0.12;  ///< [m], 0.10..0.15
  int first_session = 1;
  int last_session = -1;
  bool closed = false;  ///< the roundabout island
  int trunk_side = 0;   ///< trunk curbs: +1 left, -1 right of the trunk direction; else 0
  double s_begin = 0, s_end = 0;  ///< trunk curbs: the trunk arc length they span
  bool ExistsIn(int session) const {
    return session >= first_session && (last_session < 0 || session <= last_session);
  }
};

/// A building: a rectangular footprint (counter-clockwise corners) extruded to `height`.
/// Facade 0 (corners 0->1) faces the road and carries the landmarks. A demolished building
/// stands in sessions first_session..last_session (1-based, inclusive; -1: until the end); its
/// landmarks go with it.
struct Building {
  int id = 0;
  std::array<Eigen::Vector2d, 4> footprint;
  double ground_z = 0;
  double height = 10;
  int first_session = 1;
  int last_session = -1;
  bool ExistsIn(int session) const {
    return session >= first_session && (last_session < 0 || session <= last_session);
  }
};

/// A solid put up between sessions: a construction site's hoarding panel (a thin box along the
/// site) or a site cabin (a container), standing from `first_session` on. Seen by the LiDAR,
/// hides landmarks from the cameras (docs/simulation.md, "Construction changes").
struct SiteStructure {
  int id = 0;
  std::string kind;  ///< "hoarding" or "site_cabin"
  std::array<Eigen::Vector2d, 4> footprint;  ///< counter-clockwise
  double ground_z = 0;
  double height = 2.0;
  int first_session = 2;
  int last_session = -1;
  int change = -1;    ///< the construction change it belongs to (index into World::changes), or -1
  int building = -1;  ///< the demolished building whose site it fences, or -1
  bool ExistsIn(int session) const {
    return session >= first_session && (last_session < 0 || session <= last_session);
  }
};

/// What makes a landmark appear or disappear with the conditions (docs/simulation.md).
enum class LandmarkKind {
  kStructural,    ///< corners, window frames: seen in all conditions
  kIllumination,  ///< shadows, reflections: mostly seen in one weather
  kSeasonal,      ///< decorations, plants on the facade: mostly seen in two seasons
};
const char* ToString(LandmarkKind kind);

/// A visual landmark: a 3D point on a facade with a stable identity and a 32-byte binary
/// (ORB-like) descriptor. Observed descriptors differ from `descriptor` by condition-dependent and
/// per-observation bit flips.
struct Landmark {
  LandmarkId id;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal = Eigen::Vector3d::UnitX();  ///< facade normal, pointing to the road
  std::array<std::uint8_t, 32> descriptor{};
  LandmarkKind kind = LandmarkKind::kStructural;
  int preferred_weather = 0;  ///< kIllumination: index into kWeathers
  int preferred_season = 0;   ///< kSeasonal: first of two consecutive seasons (index into kSeasons)
  float angle_deg = 0;        ///< keypoint orientation
  int building = -1;
};

/// A tree: trunk cylinder and a cylindrical canopy; occludes landmarks.
struct Tree {
  Eigen::Vector2d position = Eigen::Vector2d::Zero();
  double ground_z = 0;
  double trunk_radius = 0.2;
  double canopy_radius = 2.5;
  double canopy_bottom = 2.5;  ///< above ground [m]
  double canopy_top = 8;
};

/// A pole-like object for pole-based plugins (a vertical cylinder from `base` up to `height`).
struct Pole {
  int id = 0;
  /// "street_light", "sign", "traffic_light", "bollard" or "tree_trunk" (the trunk of the tree
  /// at the same position, up into its canopy).
  std::string kind;
  Eigen::Vector3d base = Eigen::Vector3d::Zero();
  double height = 6;      ///< [m] above base
  double radius = 0.08;   ///< [m]
};

/// A painted road marking on the road surface, for marking-based plugins: a strip of `width`
/// along `polyline`, or (when `polygon` is not empty) the filled polygon (arrows).
struct RoadMarking {
  int id = 0;
  /// "dash" (centre line), "stop_line", "crosswalk_bar", "edge_line" (lane edge, solid) or
  /// "arrow" (a straight-ahead lane arrow: polygon; polyline = its axis, tail to tip).
  std::string kind;
  std::vector<Eigen::Vector3d> polyline;
  double width = 0.15;
  std::vector<Eigen::Vector3d> polygon;  ///< counter-clockwise; empty for strips
};

/// A parked car: an oriented box standing on the road; occludes curbs and low landmarks.
struct ParkedCar {
  Eigen::Vector2d center = Eigen::Vector2d::Zero();
  double yaw = 0;
  double length = 4.5, width = 1.8, height = 1.5;
  double ground_z = 0;
  bool curb_like_edge = false;  ///< the curb detector produces false positives along its side
};

/// A construction change: from `session` on, curb `removed_curb` is gone and (when moved)
/// curb `added_curb` is there instead.
struct ConstructionChange {
  int session = 2;
  std::string kind;  ///< "removed" or "moved"
  int removed_curb = -1;
  int added_curb = -1;
  Eigen::Vector2d location = Eigen::Vector2d::Zero();
};

/// An intersection of the trunk with a side street (a gap in the trunk's curb on that side).
struct Intersection {
  double s = 0;      ///< trunk arc length
  int side = 1;      ///< +1 left, -1 right of the trunk direction
  int road = -1;     ///< the side street
};

/// The trunk's dense centreline (0.5 m spacing) with its arc length.
struct Trunk {
  std::vector<Eigen::Vector2d> points;
  std::vector<double> s;
  double length() const { return s.empty() ? 0.0 : s.back(); }
  /// Position and unit tangent at arc length `at` (clamped to the ends).
  void At(double at, Eigen::Vector2d* position, Eigen::Vector2d* tangent) const;
};

/// The roundabout on the trunk.
struct Roundabout {
  double s = 0;  ///< trunk arc length of the centre
  Eigen::Vector2d center = Eigen::Vector2d::Zero();
  Eigen::Vector2d axis = Eigen::Vector2d::UnitX();  ///< trunk direction through it
  double island_radius = 8;
  double outer_radius = 17;
  double lane_radius = 12.5;  ///< where the vehicle drives
};

/// Gentle terrain: z(x, y) = a sin(x / lx + px) + b sin(y / ly + py), slopes below ~1.5 %.
struct Terrain {
  double a = 3, lx = 250, px = 0, b = 2, ly = 180, py = 0;
  double Height(double x, double y) const;
  Eigen::Vector2d Gradient(double x, double y) const;
};

/// The whole city.
struct World {
  std::uint64_t seed = 1;
  GeoReference geo_reference;  ///< origin of M
  Terrain terrain;
  Trunk trunk;
  std::vector<Zone> zones;
  Roundabout roundabout;
  std::vector<Intersection> intersections;
  std::vector<Road> roads;
  std::vector<Curb> curbs;
  std::vector<Building> buildings;
  std::vector<Landmark> landmarks;
  std::vector<Tree> trees;
  std::vector<Pole> poles;
  std::vector<RoadMarking> markings;
  std::vector<ConstructionChange> changes;
  std::vector<SiteStructure> structures;  ///< hoardings and site cabins of changes and demolitions

  /// The zone at trunk arc length s.
  ZoneType ZoneAt(double s) const;
};

}  // namespace mozard::sim
