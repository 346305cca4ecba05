#pragma once
// The LiDAR ray caster: the world of one session as vertical prisms, indexed for the rays of one
// scan (docs/simulation.md, "LiDAR scans").
//
// Everything in the city above the terrain is a vertical prism: a convex polygon or a disc
// between a bottom and a top plane (z = c + g . (p - anchor)). Buildings, parked cars, poles and
// tree canopies have flat tops; a pavement is a band of prisms behind its curb whose top follows
// the terrain at the curb's height (its road-side face is the curb face), then ramps down to the
// terrain. A ray is cast first against the terrain (the road surface, with the markings'
// intensity), then against the prisms of its azimuth bin in order of their distance from the
// sensor, stopping when no closer hit is possible.

#include <array>
#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "mozard/measurements.h"
#include "mozard/pose.h"
#include "mozard/sim/lidar.h"
#include "mozard/sim/world.h"

namespace mozard::sim::internal {

class Random;

/// Surface reflectivities (LiDAR intensity 0..1 at normal incidence), set so that the road and
/// the pavement match the intensity statistics of KITTI's HDL-64E (ground median ~0.29) and
/// retro-reflective paint stands out the way it does there (>= 0.7).
inline constexpr float kAsphalt = 0.27f, kPavement = 0.33f, kVerge = 0.30f, kFacade = 0.35f,
                       kCarPaint = 0.25f, kFoliage = 0.30f, kBark = 0.22f, kMetal = 0.40f,
                       kPaint = 0.85f;
/// Mean free path of a ray in a tree canopy or hedge [m] (foliage is porous).
inline constexpr double kFoliageFreePath = 1.2;
/// Pavement band behind a curb: flat at the curb's height for kBandFlat, then down to the terrain
/// over kBandRamp (so it never ends in a step that looks like a curb) [m].
inline constexpr double kBandFlat = 12.0, kBandRamp = 8.0;
/// A driveway (a gap of up to 5 m between two curbs of the trunk): the curb lowered to this
/// height [m], the pavement reached over kDrivewayRamp behind it.
inline constexpr double kDrivewayLip = 0.02, kDrivewayRamp = 1.0;

/// A vertical prism: a convex counter-clockwise polygon of 3-4 vertices, or a disc
/// (vertex_count == 0), between z = bottom(p) and z = top(p), each a plane through `anchor`.
struct Prism {
  int vertex_count = 0;
  std::array<Eigen::Vector2d, 4> v;
  Eigen::Vector2d center = Eigen::Vector2d::Zero();  ///< disc
  double radius = 0;
  Eigen::Vector2d anchor = Eigen::Vector2d::Zero();
  double bottom = 0, top = 0;  ///< at anchor
  Eigen::Vector2d bottom_gradient = Eigen::Vector2d::Zero(), top_gradient = Eigen::Vector2d::Zero();
  float reflectivity = 0.3f;
  bool porous = false;  ///< foliage: the ray goes kFoliageFreePath deep on average
  Eigen::Vector2d lo = Eigen::Vector2d::Zero(), hi = Eigen::Vector2d::Zero();  ///< bounding box

  static Prism Polygon(const std::vector<Eigen::Vector2d>& ccw, double bottom, double top);
  static Prism Disc(const Eigen::Vector2d& center, double radius, double bottom, double top);
};

/// A ray from `origin` with horizontal unit direction `d` and slope `k` = dz / (horizontal
/// distance); points on it are origin + r (d, k), r >= 0 the horizontal distance.
struct Ray {
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  Eigen::Vector2d d = Eigen::Vector2d::UnitX();
  double k = 0;
};

/// Where a ray is inside a prism: [r_in, r_out] (horizontal distances) within [0, r_max], and
/// the outward normal where it enters. False when it does not meet the prism before r_max.
bool IntersectPrism(const Prism& prism, const Ray& ray, double r_max, double* r_in, double* r_out,
                    Eigen::Vector3d* normal);

/// The prisms of one session (its curbs, its parked cars) and the terrain, for casting scans.
/// Thread-safe: Scan() is const and keeps its state on the stack.
class LidarScene {
 public:
  LidarScene(const World& world, const std::vector<ParkedCar>& cars, int session,
             const LidarOptions& options);
  /// A scene of the given prisms on the world's terrain (tests).
  LidarScene(const World& world, std::vector<Prism> prisms, const LidarOptions& options);

  /// One scan from the LiDAR pose T_ML: points in L, ring by ring from the highest beam down,
  /// each ring counter-clockwise from straight ahead (the KITTI order). `rng` draws the noise.
  std::vector<LidarPoint> Scan(const Pose& T_ML, Random* rng) const;

  /// The first hit of one ray (no noise): horizontal distance, or false when nothing is hit
  /// within range. `intensity` (optional) receives the noise-free intensity.
  bool Cast(const Ray& ray, Random* rng, double* r, float* intensity) const;

  const std::vector<Prism>& prisms() const { return prisms_; }

 private:
  struct Candidates;
  void Index();
  void Gather(const Eigen::Vector3d& origin, Candidates* out) const;
  bool CastWith(const Candidates& c, const Ray& ray, Random* rng, double* r, float* intensity) const;
  float MarkingIntensity(const Eigen::Vector2d& p) const;
  void AddMarking(const RoadMarking& m);
  void AddPavement(const Curb& curb, int pavement_side);
  void AddDriveways(int session);
  void AddBand(const std::vector<Eigen::Vector2d>& polygon, const Eigen::Vector2d& anchor, double top,
               const Eigen::Vector2d& gradient, float reflectivity);

  const World& world_;
  LidarOptions options_;
  std::vector<Prism> prisms_;
  // Static grid of prisms (cells of kCell metres), and of marking pieces.
  std::vector<std::vector<int>> grid_;
  Eigen::Vector2d grid_origin_ = Eigen::Vector2d::Zero();
  int grid_nx_ = 0, grid_ny_ = 0;
  struct MarkingPiece {
    std::vector<Eigen::Vector2d> polygon;  // closed, any shape (even-odd rule)
    Eigen::Vector2d lo, hi;
  };
  std::vector<MarkingPiece> markings_;
  std::vector<std::vector<int>> marking_grid_;
};

}  // namespace mozard::sim::internal
