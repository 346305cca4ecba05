#pragma once
// The drive: the path a session's vehicle follows on one segment and its exact trajectory.

#include <vector>

#include "mozard/pose.h"
#include "mozard/sim/simulator.h"
#include "mozard/stamp.h"

namespace mozard::sim::internal {

/// One exact pose per 10 ms tick.
struct TruthSample {
  Stamp stamp;
  Pose T_MB;
  double trunk_s = 0;  ///< trunk arc length next to the vehicle (zone lookup)
  double speed = 0;    ///< [m/s]
};

/// Duration of a segment's drive (standstill at start and end included) [s].
double SegmentDuration(const World& world, const SessionPlan& plan, const SegmentPlan& segment);

/// The exact trajectory of one segment at 100 Hz, starting at segment.start.
std::vector<TruthSample> SegmentTruth(const World& world, const SessionPlan& plan,
                                      const SegmentPlan& segment);

}  // namespace mozard::sim::internal
