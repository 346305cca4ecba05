#pragma once
/// \file Adding a localized session directory to a map, in-process (the `mozard-map add-session`
/// command, the demo and the replay runner call this).
///
/// Vertices: one per pose. Layers: when `builders` is empty, raw curb points (each curb observation
/// moved into M with the pose nearest in time, voxelized, one CurbPoints element per observation
/// tied to that vertex); otherwise each builder's `BuildMapLayers` writes its layers. All of it is
/// one transaction.

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "mozard/core/session.h"
#include "mozard/mapdb/map_store.h"
#include "mozard/plugin.h"

namespace mozard::mapdb {

struct AddSessionOptions {
  std::string name;            ///< name in the map; empty: the session's own name
  double voxel_size_m = 0.10;  ///< raw curb points: voxel edge [m], > 0
  double max_pose_gap_s =
      0.2;  ///< raw curb points: drop observations farther than this from a pose
  double min_vertex_spacing_m =
      0;  ///< keep a pose only when it is this far from the last kept one (0: all)
  /// Told the name of each step as it starts ("raw curb points", a builder's plugin name,
  /// "commit"): the console progress of `mozard-map add-session`.
  std::function<void(const std::string& step)> on_step;

  bool IsValid(std::string* error) const;
};

struct AddSessionSummary {
  SessionId session;
  std::int64_t vertices = 0;
  std::int64_t elements = 0;
  std::int64_t curb_observations_used = 0;
  std::int64_t curb_observations_skipped = 0;  ///< no pose near in time
  std::int64_t curb_points_stored = 0;         ///< after voxelization
  std::vector<std::string> builders;           ///< plugin names that built layers
  std::vector<std::string> builder_reports;    ///< their MapBuildReport(), in the same order
  /// The map had no geo-reference and no session: it took this session's (its poses are in that
  /// ENU frame, and GNSS fixes can be placed in the map).
  bool adopted_geo_reference = false;
  /// Something the user should know ("the map has no geo-reference: ..."), or empty.
  std::string note;
  double seconds = 0;
  std::string BriefReport() const;
};

/// Adds `session` with `poses` (T_MB, any order; stamps unique) to `store` in one transaction.
/// False with a message when anything fails; the map is then unchanged.
bool AddSessionToMap(MapStore& store, const session::SessionReader& session,
                     const std::vector<session::StampedPose>& poses,
                     const std::vector<plugin::ModalityPlugin*>& builders,
                     const AddSessionOptions& options, AddSessionSummary* summary,
                     std::string* error);

/// Voxel-grid filter: one point (the centroid) per occupied cube of edge `voxel_size`.
std::vector<Eigen::Vector3f> VoxelizePoints(const std::vector<Eigen::Vector3f>& points,
                                            double voxel_size);

}  // namespace mozard::mapdb
