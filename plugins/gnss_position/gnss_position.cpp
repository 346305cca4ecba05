// The example modality plugin: GNSS fixes as position constraints in the map frame.
// Written only against the public headers (mozard/plugin.h, mozard/core/config.h), as every
// modality should be; docs/plugins.md walks through it.
#include <chrono>
#include <cmath>
#include <string>

#include "mozard/core/config.h"
#include "mozard/geodesy.h"
#include "mozard/plugin.h"

namespace mozard::gnss_position {

/// Options of the plugin (the `plugins: gnss_position:` block of the localizer config).
struct GnssPositionOptions {
  double min_sigma_m = 0.5;         ///< [m] floor on the receiver's horizontal sigma
  double max_sigma_m = 10.0;        ///< [m] fixes reporting more are rejected
  double sigma_scale = 1.0;         ///< receivers are often optimistic: sigma used = scale * reported
  bool use_altitude = false;        ///< constrain z too (consumer GNSS heights are poor)
  double gate_sigma = 5.0;          ///< reject fixes this many sigmas from the prior (0: no gate)

  bool IsValid(std::string* error) const {
    auto fail = [error](const char* message) {
      if (error) *error = message;
      return false;
    };
    if (!(min_sigma_m > 0)) return fail("min_sigma_m: must be > 0");
    if (!(max_sigma_m >= min_sigma_m)) return fail("max_sigma_m: must be >= min_sigma_m");
    if (!(sigma_scale > 0)) return fail("sigma_scale: must be > 0");
    if (!(gate_sigma >= 0)) return fail("gate_sigma: must be >= 0 (0 turns the gate off)");
    return true;
  }
};

class GnssPositionPlugin : public plugin::ModalityPlugin {
 public:
  std::string name() const override { return "gnss_position"; }
  std::vector<plugin::MeasurementType> consumes() const override {
    return {plugin::MeasurementType::kGnss};
  }
  // No map layers: this plugin does not localize against the map (the host then does not count
  // its accepted fixes as "localized"). It needs the map's geo-reference only.
  std::vector<plugin::LayerRequest> map_layers() const override { return {}; }

  bool Configure(config::Section& section, std::string* error) override {
    GnssPositionOptions o;
    section.Get("min_sigma_m", &o.min_sigma_m);
    section.Get("max_sigma_m", &o.max_sigma_m);
    section.Get("sigma_scale", &o.sigma_scale);
    section.Get("use_altitude", &o.use_altitude);
    section.Get("gate_sigma", &o.gate_sigma);
    section.Validate([&o](std::string* e) { return o.IsValid(e); });
    if (!section.Finish(error)) return false;
    options_ = o;
    return true;
  }

  bool SetRig(const SensorRig&, std::string*) override { return true; }

  plugin::FrameResult Process(const plugin::Measurement& m, const plugin::Prior& prior,
                              const plugin::MapAccess& map) override {
    const auto start = std::chrono::steady_clock::now();
    plugin::FrameResult result = Convert(m, prior, map);
    result.milliseconds = std::chrono::duration<double, std::milli>(
                              std::chrono::steady_clock::now() - start).count();
    return result;
  }

 private:
  plugin::FrameResult Convert(const plugin::Measurement& m, const plugin::Prior& prior,
                              const plugin::MapAccess& map) const {
    plugin::FrameResult r;
    if (!m.gnss) {
      r.reason = "not a GNSS fix";
      return r;
    }
    const GnssFix& fix = *m.gnss;
    if (!std::isfinite(fix.latitude_deg) || !std::isfinite(fix.longitude_deg) ||
        std::abs(fix.latitude_deg) > 90.0 || std::abs(fix.longitude_deg) > 180.0) {
      r.reason = "invalid coordinates";
      return r;
    }
    const double sigma_h = std::max(options_.min_sigma_m, options_.sigma_scale * fix.horizontal_sigma_m);
    const double sigma_v = std::max(options_.min_sigma_m, options_.sigma_scale * fix.vertical_sigma_m);
    r.stats["sigma_m"] = sigma_h;
    if (sigma_h > options_.max_sigma_m) {
      r.reason = "fix too imprecise";
      return r;
    }
    GeoReference origin;
    if (!map.GetGeoReference(&origin)) {
      r.reason = "map has no geo-reference";
      return r;
    }
    const Eigen::Vector3d p_M = GeodeticToEnu(origin, fix.latitude_deg, fix.longitude_deg, fix.altitude_m);
    if (prior.valid && options_.gate_sigma > 0) {
      // Mahalanobis distance of the fix from the prior in the horizontal plane.
      const Eigen::Matrix3d R = prior.T_MB.pose.rotationMatrix();
      const Eigen::Matrix3d cov_M = R * prior.T_MB.covariance.topLeftCorner<3, 3>() * R.transpose();
      const Eigen::Matrix2d S =
          cov_M.topLeftCorner<2, 2>() + sigma_h * sigma_h * Eigen::Matrix2d::Identity();
      const Eigen::Vector2d d = p_M.head<2>() - prior.T_MB.pose.translation().head<2>();
      const double mahalanobis = std::sqrt(d.dot(S.ldlt().solve(d)));
      r.stats["mahalanobis"] = mahalanobis;
      if (mahalanobis > options_.gate_sigma) {
        r.reason = "fix outside the gate";
        return r;
      }
    }
    plugin::PositionConstraint c;
    c.stamp = m.stamp;
    c.position_M = p_M;
    c.information = Eigen::Matrix3d::Zero();
    c.information(0, 0) = c.information(1, 1) = 1.0 / (sigma_h * sigma_h);
    c.information(2, 2) = options_.use_altitude ? 1.0 / (sigma_v * sigma_v) : 0.0;
    r.constraints.positions.push_back(c);
    r.accepted = true;
    r.reason = "position";
    return r;
  }

  GnssPositionOptions options_;
};

}  // namespace mozard::gnss_position

MOZARD_PLUGIN(mozard::gnss_position::GnssPositionPlugin, gnss_position)
