#pragma once
/// \file Multi-session curb maps without repeats: when a session is added to a map, its curb
/// points that lie along curbs the map already holds (of earlier sessions) are left out before
/// the parameterization, so only curbs the map lacks become new splines. Not in the paper (its
/// map keeps every session's curbs); off by default (`map.merge.enabled`). Why and what it
/// saves: docs/curbstones.md, "Merging sessions".
///
///   const std::vector<bool> covered = CoveredByExisting(points_M, *input.existing, 0.20);
///
/// A point is covered when it lies within `distance` of the existing curbs: their splines
/// sampled densely (every distance / 4) and their raw points. A curb that moved (construction),
/// one the map does not have, and the part of a curb beyond where the map's copy ends stay.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/plugin.h"

namespace mozard {
namespace config {
class Section;
}

namespace curbstones {

struct CurbMergeOptions {
  bool enabled = false;
  /// A point is along an existing curb when it is within this distance of it [m]: the new
  /// session is localized against the map (a few cm), and the map's splines follow the voxel
  /// means of their curb with an RMS of ~0.07 m (the simulator; docs/curbstones.md).
  double distance_m = 0.20;

  bool IsValid(std::string* error) const;
};

/// Reads the `merge:` block: enabled, distance.
void ReadOptions(config::Section& section, CurbMergeOptions* options);

struct CurbMergeSummary {
  int points_checked = 0;
  int points_covered = 0;  ///< left out: along existing curbs
  std::string BriefReport() const;
};

/// For each point (in M): whether it lies within `distance_m` of the existing curbs. The map is
/// read in discs of about `chunk_m` (one query per chunk of the points' extent that holds
/// points).
std::vector<bool> CoveredByExisting(const std::vector<Eigen::Vector3d>& points_M,
                                    const plugin::MapAccess& existing, double distance_m,
                                    double chunk_m = 50.0);

}  // namespace curbstones
}  // namespace mozard
