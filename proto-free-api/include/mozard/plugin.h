#pragma once
/// \file The modality plugin contract: what a sensor modality (curbstones, visual keypoints, GNSS,
/// poles, ...) gives the localization host, and what it gets from it. See docs/plugins.md.
///
/// A plugin is a class implementing `ModalityPlugin`, exported with `MOZARD_PLUGIN(Class, "name")`.
/// The host calls, in order: `Configure` (again on reload), `SetRig`, then `Process` for every
/// measurement of a type the plugin `consumes()`, in stamp order, from one thread. `BuildMapLayers`
/// is called by the map admin tool when a localized session is added to the map.
///
/// Rules: nothing throws across this interface; a plugin never sees host internals, only this
/// header; objects a plugin creates are destroyed by the plugin (shared_ptr deleters are set by it).

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/geodesy.h"
#include "mozard/map_elements.h"
#include "mozard/measurements.h"
#include "mozard/pose.h"
#include "mozard/rig.h"
#include "mozard/stamp.h"

namespace ceres {
class CostFunction;
class LossFunction;
}  // namespace ceres

namespace mozard {
namespace config {
class Section;
}
namespace session {
class SessionReader;
}

namespace plugin {

/// Bumped when the layout of anything in this header changes (binary compatibility).
inline constexpr int kAbiVersion = 5;  // 2: ModalityPlugin::MapBuildReport; 3: Prior's hint; 4: MapAccess::Visible; 5: DescriptorKind
/// Bumped when the meaning of the contract changes (source compatibility).
inline constexpr int kApiVersion = 1;

enum class MeasurementType { kWheelOdometry, kGnss, kCurbs, kLidarScan, kCameraFrames };
const char* ToString(MeasurementType type);

/// One measurement handed to a plugin; exactly the pointer of `type` is set. Camera frames come
/// grouped: all cameras of the rig at one stamp.
struct Measurement {
  MeasurementType type = MeasurementType::kWheelOdometry;
  Stamp stamp;
  const WheelOdometry* odometry = nullptr;
  const GnssFix* gnss = nullptr;
  const CurbObservation* curbs = nullptr;
  const LidarScan* scan = nullptr;
  const std::vector<CameraFrame>* camera_frames = nullptr;
};

/// A map layer the plugin reads, and the radius around the vehicle it needs.
struct LayerRequest {
  std::string layer;  ///< layers::kCurbSplines, layers::kLandmarks, or a plugin layer's name
  double radius_m = 50.0;
};

/// Read access to the map, served by the host (through its tile cache).
class MapAccess {
 public:
  virtual ~MapAccess() = default;
  virtual std::vector<MapVertex> Vertices(const Disc& disc) const = 0;
  virtual std::vector<CurbSpline> CurbSplines(const Disc& disc) const = 0;
  virtual std::vector<CurbPoints> CurbPointSets(const Disc& disc) const = 0;
  virtual std::vector<VisualLandmark> Landmarks(const Disc& disc) const = 0;
  virtual std::vector<GenericElement> Generic(const std::string& layer, const Disc& disc) const = 0;
  /// The geo-reference of the map's frame, when it has one (for GNSS).
  virtual bool GetGeoReference(GeoReference* origin) const = 0;
  /// Which of `points_M` the sensor at `sensor_M` can see: `visible` gets one entry per point,
  /// 1 when no occupied cell of the map's occupancy layer lies between them (the cells nearest
  /// the point, its own surface, excepted), else 0. A map without an occupancy layer, or a host
  /// that does not offer the service, says 1 for every point (the default here).
  virtual void Visible(const Eigen::Vector3d& sensor_M, const std::vector<Eigen::Vector3d>& points_M,
                       std::vector<std::uint8_t>* visible) const {
    (void)sensor_M;
    visible->assign(points_M.size(), 1);
  }
};

/// A full 6-DoF pose measurement of T_MB at `stamp` (curbs). `information` is in the body-frame
/// `[rho; phi]` convention of pose.h; it may be rank deficient (a straight curb says nothing
/// along the road): the host uses it as is.
struct PoseConstraint {
  Stamp stamp;
  Pose T_MB;
  Matrix6d information = Matrix6d::Identity();
};

/// A position measurement of B's origin in M (GNSS).
struct PositionConstraint {
  Stamp stamp;
  Eigen::Vector3d position_M = Eigen::Vector3d::Zero();
  Eigen::Matrix3d information = Eigen::Matrix3d::Identity();
};

/// A plugin-made cost on the pose at `stamp` (visual reprojection and anything else). The cost
/// function takes two parameter blocks: p_MB (3: x y z) and q_MB (4: Eigen order x y z w).
struct CostConstraint {
  Stamp stamp;
  std::string kind;                           ///< "reprojection", ... (for reports)
  std::shared_ptr<ceres::CostFunction> cost;  ///< created and deleted by the plugin
  std::shared_ptr<ceres::LossFunction> loss;  ///< may be null (plain least squares)
};

struct Constraints {
  std::vector<PoseConstraint> poses;
  std::vector<PositionConstraint> positions;
  std::vector<CostConstraint> costs;
  bool empty() const { return poses.empty() && positions.empty() && costs.empty(); }
};

/// What a plugin says about one measurement.
struct FrameResult {
  bool accepted = false;   ///< true when the constraints are a successful localization
  std::string reason;      ///< why rejected, or a short note when accepted
  Constraints constraints;
  std::map<std::string, double> stats;  ///< "inliers", "score", "candidates", ... per plugin
  double milliseconds = 0.0;
  std::string BriefReport() const;
};

/// The host's state for the stamp of a measurement.
struct Prior {
  Stamp stamp;
  PoseWithCovariance T_MB;
  bool valid = false;  ///< false while initializing (no pose yet)
  /// While initializing (valid false): where the vehicle roughly is, from the latest GNSS fix in
  /// the map frame M, with the fix's horizontal sigma [m]. A plugin that can localize without a
  /// pose (a global match around it) may return an accepted PoseConstraint with full-rank
  /// information; the host then initializes from it (docs/plugins.md).
  bool has_position_hint = false;
  Eigen::Vector3d position_hint_M = Eigen::Vector3d::Zero();
  double position_hint_sigma_m = 0.0;
};

/// Input of map building: a session and its poses in the map frame (known or localized).
struct MapBuildInput {
  const session::SessionReader* session = nullptr;
  std::vector<MapVertex> vertices;  ///< sorted by stamp; ids as stored in the map
  SessionId session_id;
  const MapAccess* existing = nullptr;  ///< the map before this session (for merging)
};

/// Where map building writes. The host (mapdb) stores everything in one transaction.
class MapLayerSink {
 public:
  virtual ~MapLayerSink() = default;
  virtual void AddCurbSpline(const CurbSpline& spline) = 0;
  virtual void AddCurbPoints(const CurbPoints& points) = 0;
  virtual void AddLandmark(const VisualLandmark& landmark) = 0;
  /// Re-observation of an existing landmark: adds observations and (optionally) a descriptor.
  virtual void UpdateLandmark(LandmarkId id, int added_observations,
                              const std::vector<std::uint8_t>& extra_descriptors) = 0;
  virtual void AddGeneric(const GenericElement& element) = 0;
};

/// A sensor modality.
class ModalityPlugin {
 public:
  virtual ~ModalityPlugin() = default;
  ModalityPlugin() = default;
  ModalityPlugin(const ModalityPlugin&) = delete;
  ModalityPlugin& operator=(const ModalityPlugin&) = delete;

  virtual std::string name() const = 0;
  virtual std::vector<MeasurementType> consumes() const = 0;
  virtual std::vector<LayerRequest> map_layers() const = 0;
  /// Generic layers this plugin owns (registered in the map on first use).
  virtual std::vector<std::string> owned_layers() const { return {}; }

  /// Reads the plugin's YAML block. Unknown keys, wrong types and out-of-range values make it
  /// return false (the Section records where). Called again on reload (SIGHUP).
  virtual bool Configure(config::Section& options, std::string* error) = 0;
  virtual bool SetRig(const SensorRig& rig, std::string* error) = 0;

  /// One measurement: constraints for the shared graph and a report.
  virtual FrameResult Process(const Measurement& measurement, const Prior& prior,
                              const MapAccess& map) = 0;

  /// Builds this modality's map layers from a session with known poses. Default: nothing.
  virtual bool BuildMapLayers(const MapBuildInput& input, MapLayerSink* sink, std::string* error) {
    (void)input, (void)sink, (void)error;
    return true;
  }

  /// One line on the last BuildMapLayers (what was built, merged or dropped, and why), for the
  /// host's log and `mozard-map add-session`. Default: empty (nothing to say).
  virtual std::string MapBuildReport() const { return {}; }
};

/// The exported descriptor of a plugin library.
struct PluginDescriptor {
  int abi_version;
  int api_version;
  const char* name;
  const char* fingerprint;  ///< see BuildFingerprint()
  ModalityPlugin* (*create)();
  void (*destroy)(ModalityPlugin*);
};

}  // namespace plugin
}  // namespace mozard

// ---- build fingerprint -----------------------------------------------------------------------------
// Host and plugin must agree on compiler, Eigen version and alignment, and Ceres version: a mismatch
// breaks the C++ ABI of this header silently, so the loader refuses it.
#include <Eigen/Core>
#if __has_include(<ceres/version.h>)
#include <ceres/version.h>
#define MOZARD_CERES_VERSION_STRING CERES_VERSION_STRING
#else
#define MOZARD_CERES_VERSION_STRING "none"
#endif
#define MOZARD_STR2(x) #x
#define MOZARD_STR(x) MOZARD_STR2(x)
#define MOZARD_BUILD_FINGERPRINT                                                        \
  "compiler=" __VERSION__ ";eigen=" MOZARD_STR(EIGEN_WORLD_VERSION) "." MOZARD_STR(     \
      EIGEN_MAJOR_VERSION) "." MOZARD_STR(EIGEN_MINOR_VERSION) ";eigen_max_align=" MOZARD_STR(EIGEN_MAX_ALIGN_BYTES) \
      ";ceres=" MOZARD_CERES_VERSION_STRING

/// Exports a plugin class. In a shared library (MOZARD_PLUGIN_SHARED defined) this also defines
/// the `mozard_plugin_descriptor` entry point the loader looks up; built-in plugins linked
/// statically are found by `mozard_plugin_descriptor_<ident>`.
#define MOZARD_PLUGIN_DESCRIPTOR_BODY(Class, name_literal)                              \
  static const ::mozard::plugin::PluginDescriptor d = {                                 \
      ::mozard::plugin::kAbiVersion, ::mozard::plugin::kApiVersion, name_literal,       \
      MOZARD_BUILD_FINGERPRINT, []() -> ::mozard::plugin::ModalityPlugin* { return new Class(); }, \
      [](::mozard::plugin::ModalityPlugin* p) { delete p; }};                           \
  return &d;

#ifdef MOZARD_PLUGIN_SHARED
#define MOZARD_PLUGIN(Class, ident)                                                        \
  extern "C" const ::mozard::plugin::PluginDescriptor* mozard_plugin_descriptor_##ident() { \
    MOZARD_PLUGIN_DESCRIPTOR_BODY(Class, #ident)                                           \
  }                                                                                        \
  extern "C" __attribute__((visibility("default"))) const ::mozard::plugin::PluginDescriptor* \
  mozard_plugin_descriptor() {                                                             \
    return mozard_plugin_descriptor_##ident();                                             \
  }
#else
#define MOZARD_PLUGIN(Class, ident)                                                        \
  extern "C" const ::mozard::plugin::PluginDescriptor* mozard_plugin_descriptor_##ident() { \
    MOZARD_PLUGIN_DESCRIPTOR_BODY(Class, #ident)                                           \
  }
#endif
