#pragma once
// Internal entry points shared by the simulator's translation units.

#include <cstdint>
#include <utility>
#include <vector>

#include "mozard/sim/simulator.h"
#include "mozard/sim/world.h"

namespace mozard::sim::internal {

inline constexpr double kTrunkHalfWidth = 5.5;    // curb to centreline
inline constexpr double kLaneOffset = 1.75;       // driven line right of the centreline
inline constexpr double kSideHalfWidth = 4.5;
inline constexpr double kCornerRadius = 5.0;
inline constexpr double kRowSpacing = 120.0;

/// Builds the static world (everything but per-session parked cars).
World BuildWorld(std::uint64_t seed, double km, int sessions);

/// Every NoiseOptions field by its key (sensor files, world.json, docs/simulation.md).
std::vector<std::pair<const char*, double*>> NoiseFields(NoiseOptions* options);

/// The LidarOptions fields that are numbers, by their key (all but `preset` and `beams`).
std::vector<std::pair<const char*, double*>> LidarFields(LidarOptions* options);

/// True when the trunk curb on `side` exists over [s0, s1] in `session` (no gap).
bool TrunkCurbCovers(const World& world, int side, double s0, double s1, int session);

}  // namespace mozard::sim::internal
