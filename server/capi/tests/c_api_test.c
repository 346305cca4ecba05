/* The C ABI from C: create, push, get pose, free, and every refusal with its status code.
 *   c_api_test WORLD_DIR LOCALIZER_YAML
 * WORLD_DIR holds map.mzmap and the session s2/ (made by the daemon_world test fixture). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mozard/c_api.h"

static int failures = 0;

#define CHECK(cond)                                                   \
  do {                                                                \
    if (!(cond)) {                                                    \
      fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
      ++failures;                                                     \
    }                                                                 \
  } while (0)

#define CHECK_STATUS(expr, expected)                                        \
  do {                                                                      \
    mozard_status s_ = (expr);                                              \
    if (s_ != (expected)) {                                                 \
      fprintf(stderr, "%s:%d: %s gave %s, want %s\n", __FILE__, __LINE__, #expr, \
              mozard_status_string(s_), mozard_status_string(expected));    \
      ++failures;                                                           \
    }                                                                       \
  } while (0)

int main(int argc, char** argv) {
  char path[4096], map[4096], rig[4096], error[1024];
  mozard_config config;
  mozard_localizer* loc = NULL;
  FILE* odo;
  FILE* gnss;
  long long next_gnss_stamp = -1;
  double g[5];
  int odometry_lines = 0, pose_ok = 0;
  mozard_pose pose;

  if (argc != 3) {
    fprintf(stderr, "usage: c_api_test WORLD_DIR LOCALIZER_YAML\n");
    return 2;
  }
  CHECK(mozard_c_api_version() == MOZARD_C_API_VERSION);
  snprintf(map, sizeof map, "%s/map.mzmap", argv[1]);
  snprintf(rig, sizeof rig, "%s/s2/session.yaml", argv[1]);

  /* Refusals at creation: no map, a missing map file, a broken config. */
  memset(&config, 0, sizeof config);
  CHECK_STATUS(mozard_localizer_create(&config, &loc, error, sizeof error), MOZARD_INVALID_ARGUMENT);
  CHECK(loc == NULL && strstr(error, "map") != NULL);
  config.map = "/nonexistent/map.mzmap";
  config.localizer_config = argv[2];
  config.plugins = "curbstones";
  CHECK_STATUS(mozard_localizer_create(&config, &loc, error, sizeof error), MOZARD_MAP_ERROR);
  CHECK(loc == NULL && error[0] != '\0');
  config.map = map;
  config.localizer_config = "/nonexistent/localizer.yaml";
  CHECK_STATUS(mozard_localizer_create(&config, &loc, error, sizeof error), MOZARD_BAD_CONFIG);
  config.localizer_config = argv[2];
  config.plugins = "no_such_plugin";
  CHECK_STATUS(mozard_localizer_create(&config, &loc, error, sizeof error), MOZARD_BAD_CONFIG);
  CHECK(strstr(error, "no_such_plugin") != NULL);

  /* A real localizer. */
  config.plugins = "curbstones";
  config.rig = rig;
  if (mozard_localizer_create(&config, &loc, error, sizeof error) != MOZARD_OK) {
    fprintf(stderr, "create failed: %s\n", error);
    return 1;
  }
  CHECK_STATUS(mozard_get_pose(loc, &pose), MOZARD_NO_POSE);
  CHECK(pose.state == MOZARD_STATE_INITIALIZING);

  /* Odometry and GNSS of s2, merged in stamp order (the first 60 s). */
  snprintf(path, sizeof path, "%s/s2/odometry.csv", argv[1]);
  odo = fopen(path, "r");
  snprintf(path, sizeof path, "%s/s2/gnss.csv", argv[1]);
  gnss = fopen(path, "r");
  if (!odo || !gnss) {
    fprintf(stderr, "cannot open the session files of %s/s2\n", argv[1]);
    return 1;
  }
  {
    char line[512];
    long long t0 = -1;
    if (fgets(line, sizeof line, gnss) && line[0] >= '0' && line[0] <= '9') rewind(gnss);
    if (fscanf(gnss, "%lld,%lf,%lf,%lf,%lf,%lf", &next_gnss_stamp, &g[0], &g[1], &g[2], &g[3], &g[4]) != 6) {
      next_gnss_stamp = -1;
    }
    while (fgets(line, sizeof line, odo)) {
      long long t;
      double v[3], w[3];
      if (sscanf(line, "%lld,%lf,%lf,%lf,%lf,%lf,%lf", &t, &v[0], &v[1], &v[2], &w[0], &w[1], &w[2]) != 7) {
        continue; /* the header */
      }
      if (t0 < 0) t0 = t;
      if (t - t0 > 60000000000LL) break;
      while (next_gnss_stamp >= 0 && next_gnss_stamp < t) {
        CHECK_STATUS(mozard_push_gnss(loc, next_gnss_stamp, g[0], g[1], g[2], g[3], g[4]), MOZARD_OK);
        if (fscanf(gnss, "%lld,%lf,%lf,%lf,%lf,%lf", &next_gnss_stamp, &g[0], &g[1], &g[2], &g[3], &g[4]) != 6) {
          next_gnss_stamp = -1;
        }
      }
      CHECK_STATUS(mozard_push_odometry(loc, t, v, w), MOZARD_OK);
      ++odometry_lines;
    }
  }
  fclose(odo);
  fclose(gnss);
  CHECK(odometry_lines > 1000);
  CHECK_STATUS(mozard_flush(loc), MOZARD_OK);
  pose_ok = mozard_get_pose(loc, &pose) == MOZARD_OK;
  CHECK(pose_ok);
  if (pose_ok) {
    double qn = 0;
    int i;
    for (i = 0; i < 4; ++i) qn += pose.orientation_xyzw[i] * pose.orientation_xyzw[i];
    CHECK(fabs(qn - 1.0) < 1e-6);
    CHECK(pose.state != MOZARD_STATE_INITIALIZING);
    CHECK(pose.stamp_ns > 0);
    CHECK(pose.frames > 0);
    CHECK(pose.covariance[0] > 0 && pose.covariance[35] > 0);
    printf("pose at %lld: %.2f %.2f %.2f, state %s, %lld frames\n", (long long)pose.stamp_ns,
           pose.position[0], pose.position[1], pose.position[2], mozard_state_string(pose.state),
           (long long)pose.frames);
  }

  /* Bad measurements are refused and leave the pose alone. */
  {
    double v[3] = {1, 0, 0}, w[3] = {0, 0, 0};
    float pts[6] = {1, 2, 3, 4, 5, 6};
    mozard_pose after;
    v[0] = NAN;
    CHECK_STATUS(mozard_push_odometry(loc, pose.stamp_ns + 1000000000LL, v, w), MOZARD_INVALID_ARGUMENT);
    CHECK(strstr(mozard_last_error(loc), "finite") != NULL);
    v[0] = 1;
    CHECK_STATUS(mozard_push_odometry(loc, 5, v, w), MOZARD_OUT_OF_ORDER);
    CHECK_STATUS(mozard_push_odometry(loc, -5, v, w), MOZARD_INVALID_ARGUMENT);
    CHECK_STATUS(mozard_push_odometry(loc, 1, NULL, w), MOZARD_INVALID_ARGUMENT);
    CHECK_STATUS(mozard_push_gnss(loc, 1, 95.0, 0, 0, 1, 1), MOZARD_INVALID_ARGUMENT);
    CHECK_STATUS(mozard_push_gnss(loc, 1, 45.0, 0, 0, 0, 1), MOZARD_INVALID_ARGUMENT);
    pts[4] = INFINITY;
    CHECK_STATUS(mozard_push_curbs(loc, pose.stamp_ns + 1, pts, 2), MOZARD_INVALID_ARGUMENT);
    CHECK_STATUS(mozard_push_curbs(loc, pose.stamp_ns + 1, NULL, 2), MOZARD_INVALID_ARGUMENT);
    CHECK_STATUS(mozard_get_pose(loc, NULL), MOZARD_INVALID_ARGUMENT);
    CHECK_STATUS(mozard_get_pose(loc, &after), MOZARD_OK);
    CHECK(after.stamp_ns == pose.stamp_ns && after.position[0] == pose.position[0]);
  }
  CHECK_STATUS(mozard_push_odometry(NULL, 1, NULL, NULL), MOZARD_INVALID_ARGUMENT);
  CHECK_STATUS(mozard_get_pose(NULL, &pose), MOZARD_INVALID_ARGUMENT);
  CHECK(strcmp(mozard_status_string(MOZARD_OUT_OF_ORDER), "out_of_order") == 0);
  mozard_localizer_free(loc);
  mozard_localizer_free(NULL);
  if (failures) fprintf(stderr, "%d checks failed\n", failures);
  else printf("c_api_test: all checks passed\n");
  return failures ? 1 : 0;
}
