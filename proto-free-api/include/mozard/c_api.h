/* The MOZARD C ABI: the localizer embedded in another process (libmozard_c.so).
 *
 * Plain C99: opaque handles, status codes, no exceptions or C++ types across it. One handle is
 * one Localizer with its map (read-only, through the tile cache), the same code mozardd and
 * `mozard replay` run. A handle may be used from several threads (calls are serialized).
 *
 *   mozard_config config = {"config/localizer.yaml", "city.mzmap", NULL, NULL};
 *   mozard_localizer* loc = NULL;
 *   char error[512];
 *   if (mozard_localizer_create(&config, &loc, error, sizeof error) != MOZARD_OK) ...
 *   mozard_push_odometry(loc, stamp_ns, v, w);
 *   mozard_pose pose;
 *   if (mozard_get_pose(loc, &pose) == MOZARD_OK) use(pose.position);
 *   mozard_localizer_free(loc);
 *
 * Measurements follow the conventions of docs/api.md: integer nanosecond stamps, strictly
 * increasing per stream; the body frame B is x forward, y left, z up; the pose is T_MB (B in the
 * map frame M) and its covariance uses the body-frame [rho; phi] convention of mozard/pose.h.
 */
#ifndef MOZARD_C_API_H
#define MOZARD_C_API_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** Bumped when anything in this header changes incompatibly. */
#define MOZARD_C_API_VERSION 1

typedef enum mozard_status {
  MOZARD_OK = 0,
  MOZARD_INVALID_ARGUMENT = 1, /**< a null pointer, NaN/Inf, a negative stamp or count */
  MOZARD_BAD_CONFIG = 2,       /**< the localizer config or rig file was refused */
  MOZARD_MAP_ERROR = 3,        /**< the map file cannot be opened */
  MOZARD_OUT_OF_ORDER = 4,     /**< a duplicate or older stamp on a stream: dropped */
  MOZARD_NO_POSE = 5,          /**< no pose yet (initializing) */
  MOZARD_INTERNAL = 6          /**< an unexpected failure inside (see mozard_last_error) */
} mozard_status;

/** Estimator states, as in mozard/server/localizer.h. */
typedef enum mozard_state {
  MOZARD_STATE_INITIALIZING = 0,
  MOZARD_STATE_TRACKING = 1,
  MOZARD_STATE_DEAD_RECKONING = 2,
  MOZARD_STATE_LOST = 3
} mozard_state;

/** An opaque localizer. */
typedef struct mozard_localizer mozard_localizer;

typedef struct mozard_config {
  const char* localizer_config; /**< localizer YAML (config/localizer.yaml); NULL: defaults */
  const char* map;              /**< map file, opened read-only; required */
  const char* rig;              /**< a session.yaml whose rig describes the vehicle; NULL: none */
  const char* plugins;          /**< comma-separated plugin selection; NULL: all in the config */
} mozard_config;

typedef struct mozard_pose {
  int64_t stamp_ns;           /**< the stamp of the newest pose */
  double position[3];         /**< x y z of B in M [m] */
  double orientation_xyzw[4]; /**< unit quaternion of T_MB */
  double covariance[36];      /**< 6x6, row-major, [rho; phi] in B */
  mozard_state state;
  int64_t frames;             /**< frames processed so far */
} mozard_pose;

/** MOZARD_C_API_VERSION of the library (compare with the header's). */
int mozard_c_api_version(void);
/** A static English name of a status ("ok", "out_of_order", ...). */
const char* mozard_status_string(mozard_status status);
/** A static name of a state ("initializing", "tracking", "dead_reckoning", "lost"). */
const char* mozard_state_string(mozard_state state);

/** Creates a localizer. On failure *out stays NULL and `error` (may be NULL) gets a message. */
mozard_status mozard_localizer_create(const mozard_config* config, mozard_localizer** out,
                                      char* error, size_t error_size);
/** Frees a localizer (NULL is ignored). */
void mozard_localizer_free(mozard_localizer* localizer);
/** The message of the last failed call on this handle ("" when none); valid until the next call. */
const char* mozard_last_error(const mozard_localizer* localizer);

/** Wheel odometry: body twist [m/s], [rad/s]. */
mozard_status mozard_push_odometry(mozard_localizer* localizer, int64_t stamp_ns,
                                   const double linear_velocity_B[3],
                                   const double angular_velocity_B[3]);
/** A GNSS fix in WGS84 with its 1-sigma uncertainties [m] (> 0). */
mozard_status mozard_push_gnss(mozard_localizer* localizer, int64_t stamp_ns, double latitude_deg,
                               double longitude_deg, double altitude_m, double horizontal_sigma_m,
                               double vertical_sigma_m);
/** Curb points in B: `count` points of 3 floats (x y z). */
mozard_status mozard_push_curbs(mozard_localizer* localizer, int64_t stamp_ns, const float* xyz,
                                size_t count);
/** A LiDAR scan in the LiDAR frame: `count` points of 4 floats (x y z intensity). */
mozard_status mozard_push_lidar(mozard_localizer* localizer, int64_t stamp_ns, const float* xyzi,
                                size_t count);
/** Processes everything the collator holds (end of a stream). */
mozard_status mozard_flush(mozard_localizer* localizer);
/** The newest pose; MOZARD_NO_POSE while initializing (then only state and frames are set). */
mozard_status mozard_get_pose(mozard_localizer* localizer, mozard_pose* pose);

#ifdef __cplusplus
}
#endif

#endif /* MOZARD_C_API_H */
