#include "sim/geodesy.h"

#include <limits>

#include "featuredb/geodesy.h"

namespace helimap {
namespace sim {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

Expected<featuredb::EnuFrame> WorldFrame(const GeoOrigin& o) {
  return featuredb::EnuFrame::Create(o.ellipsoid, {o.lat_deg, o.lon_deg, o.alt_m});
}

}  // namespace

Ellipsoid Ellipsoid::Wgs84() { return Ellipsoid{{"WGS84", 6378137.0, 1.0 / 298.257223563}}; }

Ellipsoid Ellipsoid::Mars2000() {
  return Ellipsoid{{"Mars2000", 3396190.0, (3396190.0 - 3376200.0) / 3396190.0}};
}

Expected<Ellipsoid> Ellipsoid::FromName(const std::string& name) {
  if (name == "wgs84" || name == "WGS84") return Wgs84();
  if (name == "mars" || name == "Mars2000") return Mars2000();
  return Status::InvalidArgument("ellipsoid must be wgs84|mars, got '" + name + "'");
}

Eigen::Vector3d GeodeticToEcef(const Ellipsoid& e, double lat_deg, double lon_deg, double alt_m) {
  const featuredb::Vec3 x = featuredb::EcefFromGeodetic(e, {lat_deg, lon_deg, alt_m});
  return {x[0], x[1], x[2]};
}

void EcefToGeodetic(const Ellipsoid& e, const Eigen::Vector3d& p, double* lat_deg, double* lon_deg,
                    double* alt_m) {
  const featuredb::Geodetic g = featuredb::GeodeticFromEcef(e, {p.x(), p.y(), p.z()});
  *lat_deg = g.lat_deg;
  *lon_deg = g.lon_deg;
  *alt_m = g.alt_m;
}

void WorldToGeodetic(const GeoOrigin& o, const Eigen::Vector3d& world, double* lat_deg,
                     double* lon_deg, double* alt_m) {
  const auto frame = WorldFrame(o);
  const featuredb::Geodetic g = frame.ok() ? frame->FromEnu({world.x(), world.y(), world.z()})
                                           : featuredb::Geodetic{kNaN, kNaN, kNaN};
  *lat_deg = g.lat_deg;
  *lon_deg = g.lon_deg;
  *alt_m = g.alt_m;
}

Eigen::Vector3d GeodeticToWorld(const GeoOrigin& o, double lat_deg, double lon_deg, double alt_m) {
  const auto frame = WorldFrame(o);
  if (!frame.ok()) return Eigen::Vector3d::Constant(kNaN);
  const featuredb::Vec3 enu = frame->ToEnu({lat_deg, lon_deg, alt_m});
  return {enu[0], enu[1], enu[2]};
}

}  // namespace sim
}  // namespace helimap
