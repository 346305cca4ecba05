#include "mozard/geodesy.h"

#include <cmath>

#include <Eigen/Geometry>

namespace mozard {
namespace {
constexpr double kA = 6378137.0;              // WGS84 semi-major axis
constexpr double kF = 1.0 / 298.257223563;    // flattening
constexpr double kE2 = kF * (2.0 - kF);       // first eccentricity squared
constexpr double kDeg = M_PI / 180.0;

Eigen::Matrix3d EcefToEnuRotation(double lat_deg, double lon_deg) {
  const double lat = lat_deg * kDeg, lon = lon_deg * kDeg;
  Eigen::Matrix3d R;
  R << -std::sin(lon), std::cos(lon), 0,                                            //
      -std::sin(lat) * std::cos(lon), -std::sin(lat) * std::sin(lon), std::cos(lat),  //
      std::cos(lat) * std::cos(lon), std::cos(lat) * std::sin(lon), std::sin(lat);
  return R;
}
}  // namespace

Eigen::Vector3d GeodeticToEcef(double lat_deg, double lon_deg, double alt_m) {
  const double lat = lat_deg * kDeg, lon = lon_deg * kDeg;
  const double n = kA / std::sqrt(1.0 - kE2 * std::sin(lat) * std::sin(lat));
  return {(n + alt_m) * std::cos(lat) * std::cos(lon), (n + alt_m) * std::cos(lat) * std::sin(lon),
          (n * (1.0 - kE2) + alt_m) * std::sin(lat)};
}

Eigen::Vector3d GeodeticToEnu(const GeoReference& o, double lat_deg, double lon_deg, double alt_m) {
  const Eigen::Vector3d d = GeodeticToEcef(lat_deg, lon_deg, alt_m) -
                            GeodeticToEcef(o.latitude_deg, o.longitude_deg, o.altitude_m);
  return EcefToEnuRotation(o.latitude_deg, o.longitude_deg) * d;
}

void EnuToGeodetic(const GeoReference& o, const Eigen::Vector3d& enu, double* lat_deg,
                   double* lon_deg, double* alt_m) {
  const Eigen::Vector3d ecef =
      GeodeticToEcef(o.latitude_deg, o.longitude_deg, o.altitude_m) +
      EcefToEnuRotation(o.latitude_deg, o.longitude_deg).transpose() * enu;
  // Bowring-style fixed-point iteration; converges to < 1e-9 deg in a few steps near the surface.
  const double p = std::hypot(ecef.x(), ecef.y());
  const double lon = std::atan2(ecef.y(), ecef.x());
  double lat = std::atan2(ecef.z(), p * (1.0 - kE2));
  double h = 0.0;
  for (int i = 0; i < 10; ++i) {
    const double n = kA / std::sqrt(1.0 - kE2 * std::sin(lat) * std::sin(lat));
    h = p / std::cos(lat) - n;
    lat = std::atan2(ecef.z(), p * (1.0 - kE2 * n / (n + h)));
  }
  *lat_deg = lat / kDeg;
  *lon_deg = lon / kDeg;
  *alt_m = h;
}

}  // namespace mozard
