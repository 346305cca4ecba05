// The C ABI of proto-free-api/include/mozard/c_api.h over the host's Localizer.
// Every entry point catches everything: no exception crosses into C.

#include "mozard/c_api.h"

#include <cmath>
#include <cstring>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>

#include "mozard/core/session.h"
#include "mozard/mapdb/tile_cache.h"
#include "mozard/server/localizer.h"

struct mozard_localizer {
  mozard::mapdb::TileCache map;
  std::unique_ptr<mozard::server::Localizer> localizer;
  std::mutex mutex;
  std::map<int, std::int64_t> last_stamp;  ///< per MeasurementType
  std::int64_t frames = 0;
  std::int64_t pose_stamp = -1;  ///< stamp of the newest frame with a pose
  std::string error;

  void Take(const std::vector<mozard::server::FrameReport>& reports) {
    frames += static_cast<std::int64_t>(reports.size());
    for (const auto& r : reports) {
      if (r.has_pose) pose_stamp = r.stamp.ns;
    }
  }
};

namespace {

using mozard::server::SensorData;

void CopyError(const std::string& message, char* error, size_t size) {
  if (!error || size == 0) return;
  const size_t n = std::min(message.size(), size - 1);
  std::memcpy(error, message.data(), n);
  error[n] = '\0';
}

mozard_status Fail(mozard_localizer* l, mozard_status status, std::string message) {
  l->error = std::move(message);
  return status;
}

bool Finite(const double* v, int n) {
  for (int i = 0; i < n; ++i) {
    if (!std::isfinite(v[i])) return false;
  }
  return true;
}

/// Stamp checks and the hand-over to the Localizer, under the handle's mutex.
mozard_status Push(mozard_localizer* l, SensorData data) {
  const int stream = static_cast<int>(data.type);
  auto it = l->last_stamp.find(stream);
  if (it != l->last_stamp.end() && data.stamp.ns <= it->second) {
    return Fail(l, MOZARD_OUT_OF_ORDER,
                std::string(data.stamp.ns == it->second ? "duplicate" : "out-of-order") +
                    " stamp " + std::to_string(data.stamp.ns) + " on stream '" +
                    mozard::plugin::ToString(data.type) + "' (last " +
                    std::to_string(it->second) + ")");
  }
  l->last_stamp[stream] = data.stamp.ns;
  l->Take(l->localizer->Add(std::move(data)));
  l->error.clear();
  return MOZARD_OK;
}

template <typename F>
mozard_status Guarded(mozard_localizer* l, F&& f) {
  if (!l) return MOZARD_INVALID_ARGUMENT;
  try {
    std::lock_guard<std::mutex> lock(l->mutex);
    return f();
  } catch (const std::exception& e) {
    l->error = std::string("internal error: ") + e.what();
  } catch (...) {
    l->error = "internal error";
  }
  return MOZARD_INTERNAL;
}

}  // namespace

extern "C" {

int mozard_c_api_version(void) { return MOZARD_C_API_VERSION; }

const char* mozard_status_string(mozard_status status) {
  switch (status) {
    case MOZARD_OK: return "ok";
    case MOZARD_INVALID_ARGUMENT: return "invalid_argument";
    case MOZARD_BAD_CONFIG: return "bad_config";
    case MOZARD_MAP_ERROR: return "map_error";
    case MOZARD_OUT_OF_ORDER: return "out_of_order";
    case MOZARD_NO_POSE: return "no_pose";
    case MOZARD_INTERNAL: return "internal";
  }
  return "unknown";
}

const char* mozard_state_string(mozard_state state) {
  switch (state) {
    case MOZARD_STATE_INITIALIZING: return "initializing";
    case MOZARD_STATE_TRACKING: return "tracking";
    case MOZARD_STATE_DEAD_RECKONING: return "dead_reckoning";
    case MOZARD_STATE_LOST: return "lost";
  }
  return "unknown";
}

mozard_status mozard_localizer_create(const mozard_config* config, mozard_localizer** out,
                                      char* error, size_t error_size) {
  if (!out) return CopyError("out: null", error, error_size), MOZARD_INVALID_ARGUMENT;
  *out = nullptr;
  if (!config || !config->map) {
    CopyError("config.map: the map file is required", error, error_size);
    return MOZARD_INVALID_ARGUMENT;
  }
  try {
    auto l = std::make_unique<mozard_localizer>();
    std::string why;
    std::vector<std::string> plugins;
    if (config->plugins) {
      std::stringstream list(config->plugins);
      for (std::string name; std::getline(list, name, ',');) {
        if (!name.empty()) plugins.push_back(name);
      }
    }
    mozard::server::LocalizerConfig lc;
    const bool loaded =
        config->localizer_config
            ? mozard::server::LoadLocalizerConfig(config->localizer_config, plugins, &lc, &why)
            : mozard::server::ParseLocalizerConfig("{}", "<defaults>", plugins, &lc, &why);
    if (!loaded) return CopyError(why, error, error_size), MOZARD_BAD_CONFIG;
    mozard::mapdb::TileCacheOptions cache;
    if (!l->map.Open(config->map, cache, &why)) return CopyError(why, error, error_size), MOZARD_MAP_ERROR;
    l->localizer = mozard::server::Localizer::Create(lc, l->map, &why);
    if (!l->localizer) return CopyError(why, error, error_size), MOZARD_BAD_CONFIG;
    if (config->rig) {
      mozard::session::SessionInfo info;
      if (!mozard::session::ReadSessionInfo(config->rig, &info, &why) ||
          !l->localizer->SetRig(info.rig, &why)) {
        return CopyError(why, error, error_size), MOZARD_BAD_CONFIG;
      }
    }
    *out = l.release();
    CopyError("", error, error_size);
    return MOZARD_OK;
  } catch (const std::exception& e) {
    CopyError(std::string("internal error: ") + e.what(), error, error_size);
  } catch (...) {
    CopyError("internal error", error, error_size);
  }
  return MOZARD_INTERNAL;
}

void mozard_localizer_free(mozard_localizer* localizer) {
  try {
    delete localizer;
  } catch (...) {
  }
}

const char* mozard_last_error(const mozard_localizer* localizer) {
  return localizer ? localizer->error.c_str() : "null handle";
}

mozard_status mozard_push_odometry(mozard_localizer* l, int64_t stamp_ns, const double v[3],
                                   const double w[3]) {
  return Guarded(l, [&] {
    if (stamp_ns < 0 || !v || !w || !Finite(v, 3) || !Finite(w, 3)) {
      return Fail(l, MOZARD_INVALID_ARGUMENT, "odometry: negative stamp, null or non-finite twist");
    }
    mozard::WheelOdometry m;
    m.stamp = mozard::Stamp(stamp_ns);
    m.linear_velocity_B = Eigen::Vector3d(v[0], v[1], v[2]);
    m.angular_velocity_B = Eigen::Vector3d(w[0], w[1], w[2]);
    return Push(l, SensorData::From(m));
  });
}

mozard_status mozard_push_gnss(mozard_localizer* l, int64_t stamp_ns, double lat, double lon,
                               double alt, double sigma_h, double sigma_v) {
  return Guarded(l, [&] {
    const double v[5] = {lat, lon, alt, sigma_h, sigma_v};
    if (stamp_ns < 0 || !Finite(v, 5) || std::abs(lat) > 90 || std::abs(lon) > 180 ||
        !(sigma_h > 0) || !(sigma_v > 0)) {
      return Fail(l, MOZARD_INVALID_ARGUMENT,
                  "gnss: negative stamp, non-finite value, latitude/longitude out of range or "
                  "sigma <= 0");
    }
    mozard::GnssFix m;
    m.stamp = mozard::Stamp(stamp_ns);
    m.latitude_deg = lat, m.longitude_deg = lon, m.altitude_m = alt;
    m.horizontal_sigma_m = sigma_h, m.vertical_sigma_m = sigma_v;
    return Push(l, SensorData::From(m));
  });
}

mozard_status mozard_push_curbs(mozard_localizer* l, int64_t stamp_ns, const float* xyz,
                                size_t count) {
  return Guarded(l, [&] {
    if (stamp_ns < 0 || (count > 0 && !xyz)) {
      return Fail(l, MOZARD_INVALID_ARGUMENT, "curbs: negative stamp or null points");
    }
    mozard::CurbObservation m;
    m.stamp = mozard::Stamp(stamp_ns);
    m.points_B.reserve(count);
    for (size_t i = 0; i < count; ++i) {
      const Eigen::Vector3f p(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
      if (!p.allFinite()) {
        return Fail(l, MOZARD_INVALID_ARGUMENT, "curbs: point " + std::to_string(i) + " is not finite");
      }
      m.points_B.push_back(p);
    }
    return Push(l, SensorData::From(std::move(m)));
  });
}

mozard_status mozard_push_lidar(mozard_localizer* l, int64_t stamp_ns, const float* xyzi,
                                size_t count) {
  return Guarded(l, [&] {
    if (stamp_ns < 0 || (count > 0 && !xyzi)) {
      return Fail(l, MOZARD_INVALID_ARGUMENT, "lidar: negative stamp or null points");
    }
    mozard::LidarScan m;
    m.stamp = mozard::Stamp(stamp_ns);
    m.points_L.reserve(count);
    for (size_t i = 0; i < count; ++i) {
      const float* p = xyzi + 4 * i;
      if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || !std::isfinite(p[2]) || !std::isfinite(p[3])) {
        return Fail(l, MOZARD_INVALID_ARGUMENT, "lidar: point " + std::to_string(i) + " is not finite");
      }
      m.points_L.push_back({p[0], p[1], p[2], p[3]});
    }
    return Push(l, SensorData::From(std::move(m)));
  });
}

mozard_status mozard_flush(mozard_localizer* l) {
  return Guarded(l, [&] {
    l->Take(l->localizer->Flush());
    l->error.clear();
    return MOZARD_OK;
  });
}

mozard_status mozard_get_pose(mozard_localizer* l, mozard_pose* pose) {
  return Guarded(l, [&] {
    if (!pose) return Fail(l, MOZARD_INVALID_ARGUMENT, "pose: null");
    std::memset(pose, 0, sizeof(*pose));
    pose->state = static_cast<mozard_state>(l->localizer->state());
    pose->frames = l->frames;
    mozard::PoseWithCovariance T;
    if (!l->localizer->CurrentPose(&T)) return Fail(l, MOZARD_NO_POSE, "no pose yet (initializing)");
    const auto& t = T.pose.translation();
    const auto& q = T.pose.rotation();
    pose->position[0] = t.x(), pose->position[1] = t.y(), pose->position[2] = t.z();
    pose->orientation_xyzw[0] = q.x(), pose->orientation_xyzw[1] = q.y();
    pose->orientation_xyzw[2] = q.z(), pose->orientation_xyzw[3] = q.w();
    for (int r = 0; r < 6; ++r) {
      for (int c = 0; c < 6; ++c) pose->covariance[6 * r + c] = T.covariance(r, c);
    }
    pose->stamp_ns = l->pose_stamp;
    l->error.clear();
    return MOZARD_OK;
  });
}

}  // extern "C"
