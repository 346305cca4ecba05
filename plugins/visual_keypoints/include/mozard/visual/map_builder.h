#pragma once
/// \file Landmark map building from frames with known poses: keypoints are tracked across
/// consecutive frames of each camera and across the cameras of one frame (stereo), all matches
/// constrained by the epipolar geometry of the known poses; each track is triangulated and kept
/// when its reprojection error, parallax, depth and length pass. Multi-session: new landmarks
/// that re-observe existing ones (close in space, similar descriptor) are merged into them.

#include <string>
#include <vector>

#include "mozard/core/session.h"
#include "mozard/map_elements.h"
#include "mozard/measurements.h"
#include "mozard/pose.h"
#include "mozard/visual/camera.h"

namespace mozard::config {
class Section;
}

namespace mozard::visual {

struct MapBuilderOptions {
  int max_hamming = 50;              ///< largest descriptor distance of a track link [bits]
  double ratio = 0.8;                ///< best / second best distance of a link
  double epipolar_threshold_px = 3.0;  ///< distance of a keypoint to the epipolar line [px]
  int temporal_window = 2;           ///< link each frame to this many previous frames (>= 1)
  bool stereo = true;                ///< link the cameras of one frame to each other
  double max_reprojection_px = 2.0;  ///< per observation after triangulation [px]
  double min_parallax_deg = 1.0;     ///< largest angle between two rays of a track [deg]
  int min_track_length = 3;          ///< observations of a landmark (after outlier removal)
  double min_depth_m = 1.0;          ///< depth range in every observing camera [m]
  double max_depth_m = 60.0;
  double merge_distance_m = 0.5;     ///< multi-session merge: existing landmark this close ...
  int merge_max_hamming = 40;        ///< ... and this similar is the same landmark

  bool IsValid(std::string* error) const;
};
void ReadOptions(config::Section& section, MapBuilderOptions* options);

/// One frame of the rig with its known pose; frames hold keypoints with descriptors.
struct MapBuildFrame {
  Stamp stamp;
  Pose T_MB;
  std::vector<CameraFrame> frames;
  std::vector<int> camera_of_frame;  ///< index into the builder's cameras per frame
};

struct MapBuildSummary {
  int frames = 0;
  int observations = 0;   ///< keypoints seen
  int links = 0;          ///< accepted keypoint matches (temporal + stereo)
  int tracks = 0;         ///< connected tracks with >= 2 observations
  int landmarks = 0;      ///< triangulated and accepted
  int rejected_length = 0, rejected_parallax = 0, rejected_reprojection = 0, rejected_depth = 0;
  int merged = 0;         ///< re-observations of existing landmarks (multi-session)
  std::string BriefReport() const;
};

/// A triangulated landmark and where it came from.
struct BuiltLandmark {
  VisualLandmark landmark;  ///< id invalid (the map assigns it); session/source_vertex unset
  int frame = 0;            ///< index of the frame of its first observation
  double rms_px = 0;
};

class LandmarkMapBuilder {
 public:
  LandmarkMapBuilder(const MapBuilderOptions& options, std::vector<Camera> cameras);

  std::vector<BuiltLandmark> Build(const std::vector<MapBuildFrame>& frames,
                                   MapBuildSummary* summary) const;

  /// Multi-session merge: for each new landmark, the index of the existing landmark it
  /// re-observes, or -1 when it is new.
  std::vector<int> FindReobservations(const std::vector<BuiltLandmark>& built,
                                      const std::vector<VisualLandmark>& existing) const;

 private:
  MapBuilderOptions options_;
  std::vector<Camera> cameras_;
};

/// The pose at `stamp` from a trajectory sorted by stamp: linear in position, slerp in rotation
/// between the two neighbours; false when the stamp is outside the trajectory or the neighbours
/// are more than `max_gap_s` away from it.
bool InterpolatePose(const std::vector<session::StampedPose>& poses, Stamp stamp, double max_gap_s,
                     Pose* pose);

}  // namespace mozard::visual
