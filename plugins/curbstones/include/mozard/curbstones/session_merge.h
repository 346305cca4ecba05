#pragma once
/// \file Multi-session curb maps without repeats: when a session is added to a map, the curb
/// elements it built that lie along curbs the map already holds (of earlier sessions) are not
/// stored again. Not in the paper (its map keeps every session's curbs); off by default
/// (`map.merge.enabled`). Why and what it saves: docs/curbstones.md, "Merging sessions".
///
///   CurbLayers layers = ...;                       // this session's splines and raw points
///   CurbMergeSummary merged;
///   MergeWithExisting(*input.existing, options.merge, &layers, &merged);   // drops repeats
///
/// An element is a repeat when at least `min_coverage` of its samples (spline samples every
/// `sample_spacing`, or its raw points) lie within `distance` of the existing curbs (their splines
/// sampled densely, and their raw points). A curb that moved (construction) or one the map does
/// not have is kept whole; so is an element only partly along existing curbs.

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

struct CurbLayers;  // parameterization.h

struct CurbMergeOptions {
  bool enabled = false;
  /// A sample is along an existing curb when it is within this distance of it [m]: the new
  /// session is localized against the map (a few cm), and two fits of one curb differ by their
  /// noise (splines' RMS ~0.07 m on the simulator).
  double distance_m = 0.20;
  /// Fraction of an element's samples that must be along existing curbs to drop it.
  double min_coverage = 0.90;
  /// Spacing of the checked samples of a new spline [m].
  double sample_spacing_m = 0.30;

  bool IsValid(std::string* error) const;
};

/// Reads the `merge:` block: enabled, distance, min_coverage, sample_spacing.
void ReadOptions(config::Section& section, CurbMergeOptions* options);

struct CurbMergeSummary {
  int splines_checked = 0, splines_merged = 0;
  int point_sets_checked = 0, point_sets_merged = 0;
  std::int64_t bytes_merged = 0;  ///< payload bytes not stored (mapdb::EncodedSize)
  std::string BriefReport() const;
};

/// Fraction of `samples` within `distance_m` of the existing curbs (splines and raw points of
/// `existing` around the samples). 0 for no samples.
double CoverageByExisting(const std::vector<Eigen::Vector3f>& samples,
                          const plugin::MapAccess& existing, double distance_m);

/// Removes from `layers` the elements that repeat existing curbs (see the file comment). Does
/// nothing when !options.enabled.
void MergeWithExisting(const plugin::MapAccess& existing, const CurbMergeOptions& options,
                       CurbLayers* layers, CurbMergeSummary* summary);

}  // namespace curbstones
}  // namespace mozard
