#pragma once
/// \file WGS84 geodetic <-> local ENU (east-north-up) tangent-plane conversion, exact via ECEF.

#include <Eigen/Core>

namespace mozard {

/// A geodetic origin that defines the map's ENU frame.
struct GeoReference {
  double latitude_deg = 0.0;
  double longitude_deg = 0.0;
  double altitude_m = 0.0;
};

Eigen::Vector3d GeodeticToEcef(double lat_deg, double lon_deg, double alt_m);
/// Point in ENU of `origin` (metres).
Eigen::Vector3d GeodeticToEnu(const GeoReference& origin, double lat_deg, double lon_deg, double alt_m);
/// The inverse of GeodeticToEnu; writes latitude, longitude (degrees) and altitude (metres).
void EnuToGeodetic(const GeoReference& origin, const Eigen::Vector3d& enu, double* lat_deg,
                   double* lon_deg, double* alt_m);

}  // namespace mozard
