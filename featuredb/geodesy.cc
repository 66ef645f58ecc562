#include "featuredb/geodesy.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace helimap {
namespace featuredb {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kRadPerDeg = kPi / 180.0;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// sin and cos of an angle in degrees, exact at multiples of 90 degrees so that the poles and the
// meridians 0 / +-90 / 180 give exact zeros (std::cos(M_PI / 2) is 6e-17, not 0).
void SinCosDeg(double deg, double* s, double* c) {
  double r = std::remainder(deg, 360.0);  // In [-180, 180].
  const double q = std::round(r / 90.0);  // Quadrant, -2..2.
  r = (r - 90.0 * q) * kRadPerDeg;        // In [-pi/4, pi/4].
  const double sr = std::sin(r), cr = std::cos(r);
  switch ((static_cast<int>(q) % 4 + 4) % 4) {
    case 0:
      *s = sr, *c = cr;
      break;
    case 1:
      *s = cr, *c = -sr;
      break;
    case 2:
      *s = -sr, *c = -cr;
      break;
    default:
      *s = -cr, *c = sr;
      break;
  }
  *s += 0.0;  // Turns -0 into +0.
  *c += 0.0;
}

// Rows east, north, up of the ENU frame at (lat, lon), in ECEF.
std::array<Vec3, 3> EnuAxes(double lat_deg, double lon_deg) {
  double sl, cl, so, co;
  SinCosDeg(lat_deg, &sl, &cl);
  SinCosDeg(lon_deg, &so, &co);
  return {{{-so, co, 0.0}, {-sl * co, -sl * so, cl}, {cl * co, cl * so, sl}}};
}

double Dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

}  // namespace

Status CheckEllipsoid(const Ellipsoid& e) {
  if (!(e.a_m > 0.0) || !std::isfinite(e.a_m)) {
    return Status::InvalidArgument("ellipsoid " + e.name + ": a_m must be finite and > 0");
  }
  if (!(e.f >= 0.0 && e.f < 1.0)) {
    return Status::InvalidArgument("ellipsoid " + e.name + ": f must be in [0, 1)");
  }
  return Status::Ok();
}

Status CheckGeodetic(const Geodetic& p) {
  if (!(std::abs(p.lat_deg) <= 90.0)) {
    return Status::InvalidArgument("geodetic point: lat_deg must be in [-90, 90], got " +
                                   std::to_string(p.lat_deg));
  }
  if (!std::isfinite(p.lon_deg)) {
    return Status::InvalidArgument("geodetic point: lon_deg must be finite");
  }
  if (!std::isfinite(p.alt_m))
    return Status::InvalidArgument("geodetic point: alt_m must be finite");
  return Status::Ok();
}

Vec3 EcefFromGeodetic(const Ellipsoid& e, const Geodetic& p) {
  const double e2 = e.f * (2.0 - e.f);
  double sl, cl, so, co;
  SinCosDeg(p.lat_deg, &sl, &cl);
  SinCosDeg(p.lon_deg, &so, &co);
  const double n = e.a_m / std::sqrt(1.0 - e2 * sl * sl);
  return {(n + p.alt_m) * cl * co, (n + p.alt_m) * cl * so, (n * (1.0 - e2) + p.alt_m) * sl};
}

Geodetic GeodeticFromEcef(const Ellipsoid& e, const Vec3& x) {
  const double p = std::hypot(x[0], x[1]);
  const double z = x[2];
  if (!std::isfinite(p) || !std::isfinite(z) || (p == 0.0 && z == 0.0)) {
    return {kNaN, kNaN, kNaN};
  }
  const double a = e.a_m, b = e.a_m * (1.0 - e.f);
  const double e2 = e.f * (2.0 - e.f);
  const double ep2_b = e2 / (1.0 - e2) * b;  // e'^2 b
  const double e2_a = e2 * a;
  // Parametric latitude beta as the unit vector (cb, sb); Bowring's start tan(beta) = a z / (b p).
  double cb = b * p, sb = a * z;
  double r = std::hypot(cb, sb);
  cb /= r, sb /= r;
  // Geodetic latitude as the (unnormalized) vector (den, num).
  double num = 0.0, den = 0.0;
  for (int it = 0; it < 8; ++it) {
    num = z + ep2_b * sb * sb * sb;
    den = p - e2_a * cb * cb * cb;
    // tan(beta) = (1 - f) tan(lat) = b num / (a den).
    double cb2 = a * den, sb2 = b * num;
    r = std::hypot(cb2, sb2);
    cb2 /= r, sb2 /= r;
    const double change = std::abs(cb2 - cb) + std::abs(sb2 - sb);
    cb = cb2, sb = sb2;
    if (change < 1e-15) break;
  }
  num = z + ep2_b * sb * sb * sb;
  den = p - e2_a * cb * cb * cb;
  r = std::hypot(num, den);
  const double sl = num / r, cl = den / r;
  Geodetic g;
  // atan2 of +-pi/2 over kRadPerDeg may round past 90; clamp so that CheckGeodetic() accepts it.
  g.lat_deg = std::clamp(std::atan2(sl, cl) / kRadPerDeg, -90.0, 90.0);
  g.lon_deg = std::atan2(x[1], x[0]) / kRadPerDeg;
  g.alt_m = p * cl + z * sl - a * std::sqrt(1.0 - e2 * sl * sl);
  return g;
}

Expected<EnuFrame> EnuFrame::Create(const Ellipsoid& ellipsoid, const Geodetic& origin) {
  HELIMAP_RETURN_IF_ERROR(CheckEllipsoid(ellipsoid));
  HELIMAP_RETURN_IF_ERROR(CheckGeodetic(origin).WithContext("ENU origin"));
  EnuFrame f;
  f.ellipsoid_ = ellipsoid;
  f.origin_ = origin;
  f.origin_ecef_ = EcefFromGeodetic(ellipsoid, origin);
  f.enu_from_ecef_ = EnuAxes(origin.lat_deg, origin.lon_deg);
  return f;
}

Vec3 EnuFrame::EnuFromEcef(const Vec3& ecef) const {
  const Vec3 d = {ecef[0] - origin_ecef_[0], ecef[1] - origin_ecef_[1], ecef[2] - origin_ecef_[2]};
  return {Dot(enu_from_ecef_[0], d), Dot(enu_from_ecef_[1], d), Dot(enu_from_ecef_[2], d)};
}

Vec3 EnuFrame::EcefFromEnu(const Vec3& enu) const {
  const auto& r = enu_from_ecef_;
  Vec3 x = origin_ecef_;
  for (int i = 0; i < 3; ++i) x[i] += r[0][i] * enu[0] + r[1][i] * enu[1] + r[2][i] * enu[2];
  return x;
}

Vec3 EnuFrame::ToEnu(const Geodetic& point) const {
  return EnuFromEcef(EcefFromGeodetic(ellipsoid_, point));
}

Geodetic EnuFrame::FromEnu(const Vec3& enu) const {
  return GeodeticFromEcef(ellipsoid_, EcefFromEnu(enu));
}

Expected<GeoFrameConverter> GeoFrameConverter::Create(const GeoFrame& geo) {
  if (!geo.has_geo) {
    return Status::FailedPrecondition(
        "the map is local (GeoFrame.has_geo is false): no geodetic coordinates");
  }
  HELIMAP_RETURN_IF_ERROR(geo.Check());
  HELIMAP_ASSIGN_OR_RETURN(
      EnuFrame enu,
      EnuFrame::Create(geo.ellipsoid, {geo.origin_lat_deg, geo.origin_lon_deg, geo.origin_alt_m}));
  GeoFrameConverter c(enu);
  c.scale_ = geo.enu_from_map_scale;
  c.enu_from_map_t_ = geo.enu_from_map_t;
  const auto& q = geo.enu_from_map_q;
  const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  const double w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n;
  c.enu_from_map_r_ = {{{1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)},
                        {2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)},
                        {2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)}}};
  return c;
}

Vec3 GeoFrameConverter::EnuFromMap(const Vec3& m) const {
  const auto& r = enu_from_map_r_;
  const auto& t = enu_from_map_t_;
  return {scale_ * Dot(r[0], m) + t[0], scale_ * Dot(r[1], m) + t[1], scale_ * Dot(r[2], m) + t[2]};
}

Vec3 GeoFrameConverter::MapFromEnu(const Vec3& enu) const {
  const auto& r = enu_from_map_r_;
  const Vec3 d = {enu[0] - enu_from_map_t_[0], enu[1] - enu_from_map_t_[1],
                  enu[2] - enu_from_map_t_[2]};
  Vec3 m{};
  for (int i = 0; i < 3; ++i) m[i] = (r[0][i] * d[0] + r[1][i] * d[1] + r[2][i] * d[2]) / scale_;
  return m;
}

Geodetic GeoFrameConverter::GeodeticFromMap(const Vec3& map_m) const {
  return enu_.FromEnu(EnuFromMap(map_m));
}

Vec3 GeoFrameConverter::MapFromGeodetic(const Geodetic& point) const {
  return MapFromEnu(enu_.ToEnu(point));
}

}  // namespace featuredb
}  // namespace helimap
