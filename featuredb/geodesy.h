// Geodesy without GeographicLib: geodetic <-> Earth/planet-centred-fixed (ECEF) <-> local
// East-North-Up (ENU) conversions on an ellipsoid (featuredb::Ellipsoid: WGS84, IAU 2000 Mars or
// any a, f), and map frame <-> geodetic through a package's featuredb::GeoFrame.
//
// This is the one implementation of these conversions in the project (the simulator's geo tags,
// geomatch's geo-referenced tracks and the tiler's GeoJSON corridors / GeoTIFF corners all call
// it); it lives in featuredb so that a rover, which links featuredb but not GeographicLib, can turn
// a map-frame pose into latitude / longitude. The map builder keeps GeographicLib
// (mapbuilder/geo_registration.h); tests/mapbuilder/geodesy_agreement_test.cc checks that both
// agree to < 0.1 mm.
//
// Forward (geodetic -> ECEF) is the closed form with the prime-vertical radius
//   N = a / sqrt(1 - e^2 sin^2(lat)),  e^2 = f (2 - f),
//   x = (N + h) cos(lat) cos(lon),  y = (N + h) cos(lat) sin(lon),  z = (N (1 - e^2) + h) sin(lat).
// The inverse iterates Bowring's formula on the parametric latitude beta (B. R. Bowring, "Transfor-
// mation from spatial to geographical coordinates", Survey Review 23(181), 1976, eq. 7):
//   tan(lat) = (z + e'^2 b sin^3 beta) / (p - e^2 a cos^3 beta),  tan(beta) = (1 - f) tan(lat),
// with p = hypot(x, y), b = a (1 - f), e'^2 = e^2 / (1 - e^2); it converges cubically (two steps
// give < 1e-9 m for heights from -10 km to +100 km). Sines and cosines are carried as normalized
// vectors, not angles, and the height is h = p cos(lat) + z sin(lat) - a sqrt(1 - e^2 sin^2(lat)),
// so that nothing divides by cos(lat): the poles are regular points. ENU axes at (lat0, lon0) are
// east = (-sin lon0, cos lon0, 0), north = (-sin lat0 cos lon0, -sin lat0 sin lon0, cos lat0),
// up = (cos lat0 cos lon0, cos lat0 sin lon0, sin lat0), GeographicLib::LocalCartesian's
// convention.
//
// Plain std::array / double API (featuredb does not use Eigen). All functions are pure and
// thread-safe; the classes are immutable values after Create().
#pragma once

#include <array>

#include "base/status.h"
#include "featuredb/map_data.h"

namespace helimap {
namespace featuredb {

// A 3-vector in metres (ECEF, ENU or map frame, as the name of the variable says).
using Vec3 = std::array<double, 3>;

// A geodetic position on an ellipsoid.
struct Geodetic {
  double lat_deg = 0.0;  // Geodetic latitude, degrees, in [-90, 90].
  double lon_deg = 0.0;  // Longitude, degrees east (any finite value; not wrapped on input).
  double alt_m = 0.0;    // Height above the ellipsoid, metres.
};

// Ok when a_m is finite and > 0 and f is in [0, 1); otherwise InvalidArgument naming the field
// ("ellipsoid <name>: a_m ...").
Status CheckEllipsoid(const Ellipsoid& ellipsoid);
// Ok when |lat_deg| <= 90 and lon_deg, alt_m are finite; otherwise InvalidArgument naming the
// field.
Status CheckGeodetic(const Geodetic& point);

// ECEF coordinates (metres) of a geodetic point (closed form). The inputs are not checked: a
// latitude outside [-90, 90] gives the point of the mirrored latitude, NaN gives NaN.
Vec3 EcefFromGeodetic(const Ellipsoid& ellipsoid, const Geodetic& point);
// Geodetic coordinates of an ECEF point (iterated Bowring, see the top of this header); longitude
// in (-180, 180], latitude exactly +-90 on the axis. Accurate to < 1e-6 m for any latitude and
// heights from well below -10 km to far above +100 km; the result is not unique (and not
// meaningful) for points deeper than about a e^2 from the centre (42.7 km for WGS84). Returns
// NaN fields for the centre or a non-finite input.
Geodetic GeodeticFromEcef(const Ellipsoid& ellipsoid, const Vec3& ecef_m);

// A local East-North-Up frame (x east, y north, z up, metres) whose origin is a geodetic point.
class EnuFrame {
 public:
  // InvalidArgument for a bad ellipsoid (CheckEllipsoid) or origin (CheckGeodetic).
  static Expected<EnuFrame> Create(const Ellipsoid& ellipsoid, const Geodetic& origin);

  // ENU coordinates of a geodetic point.
  Vec3 ToEnu(const Geodetic& point) const;
  // Geodetic coordinates of an ENU point (NaN fields where GeodeticFromEcef() gives them).
  Geodetic FromEnu(const Vec3& enu_m) const;
  // enu = R (ecef - origin_ecef), R's rows the east, north, up unit vectors.
  Vec3 EnuFromEcef(const Vec3& ecef_m) const;
  // ecef = origin_ecef + R^T enu.
  Vec3 EcefFromEnu(const Vec3& enu_m) const;

  const Ellipsoid& ellipsoid() const { return ellipsoid_; }
  const Geodetic& origin() const { return origin_; }
  // ECEF of the origin, metres.
  const Vec3& origin_ecef() const { return origin_ecef_; }

 private:
  EnuFrame() = default;
  Ellipsoid ellipsoid_;
  Geodetic origin_;
  Vec3 origin_ecef_{};
  std::array<Vec3, 3> enu_from_ecef_{};  // Rows: east, north, up in ECEF.
};

// Map frame <-> ENU <-> geodetic for a geo-registered package:
//   x_enu = scale * R(q) * x_map + t      (GeoFrame::enu_from_map; q is normalized here).
class GeoFrameConverter {
 public:
  // FailedPrecondition when `geo.has_geo` is false (a local map has no geodetic frame);
  // InvalidArgument when geo.Check() fails.
  static Expected<GeoFrameConverter> Create(const GeoFrame& geo);

  // x_enu = scale R x_map + t.
  Vec3 EnuFromMap(const Vec3& map_m) const;
  // x_map = R^T (x_enu - t) / scale.
  Vec3 MapFromEnu(const Vec3& enu_m) const;
  // Geodetic coordinates of a map-frame point.
  Geodetic GeodeticFromMap(const Vec3& map_m) const;
  // Map-frame coordinates of a geodetic point.
  Vec3 MapFromGeodetic(const Geodetic& point) const;

  const EnuFrame& enu_frame() const { return enu_; }

 private:
  explicit GeoFrameConverter(const EnuFrame& enu) : enu_(enu) {}
  EnuFrame enu_;
  double scale_ = 1.0;
  std::array<Vec3, 3> enu_from_map_r_{};  // Row-major rotation R(q).
  Vec3 enu_from_map_t_{};
};

}  // namespace featuredb
}  // namespace helimap
