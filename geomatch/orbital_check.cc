#include "geomatch/orbital_check.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <tuple>

#include "base/logging.h"
#include "features/matcher.h"
#include "geomatch/graph_match.h"

namespace helimap::geomatch {
namespace {

Eigen::Vector3d CentreOf(const featuredb::MapImage& im) {
  const std::array<double, 3> c = featuredb::CameraCentre(im);
  return {c[0], c[1], c[2]};
}

struct RegionFeatures {
  std::vector<Eigen::Vector2d> points;  // Orbital pixels (COLMAP).
  std::vector<double> strength;
  std::vector<cv::KeyPoint> keypoints;  // Window pixels (OpenCV).
  cv::Mat descriptors;
};

// Features of `image` whose centre lies where `mask` is set, in orbital COLMAP pixels.
Expected<RegionFeatures> Detect(const cv::Mat& image, const cv::Mat& mask, const cv::Point& offset,
                                const OrbitalCheckOptions& o) {
  features::FeatureExtractor::Options eo;
  eo.type = o.detector;
  eo.surf.hessian_threshold = o.hessian_threshold;
  eo.max_features = 0;
  eo.equalization = features::Equalization::kGlobalLuma;
  const features::FeatureExtractor extractor(eo);
  HELIMAP_ASSIGN_OR_RETURN(features::ImageFeatures f, extractor.Extract(image));
  RegionFeatures out;
  std::vector<int> rows;
  for (size_t i = 0; i < f.keypoints.size(); ++i) {
    const cv::KeyPoint& k = f.keypoints[i];
    const int c = static_cast<int>(std::lround(k.pt.x)), r = static_cast<int>(std::lround(k.pt.y));
    if (c < 0 || r < 0 || c >= mask.cols || r >= mask.rows || mask.at<uint8_t>(r, c) == 0) continue;
    out.points.emplace_back(k.pt.x + 0.5 + offset.x, k.pt.y + 0.5 + offset.y);
    out.strength.push_back(k.response);
    out.keypoints.push_back(k);
    rows.push_back(static_cast<int>(i));
    if (static_cast<int>(rows.size()) >= o.max_features) break;  // Sorted by response.
  }
  out.descriptors =
      cv::Mat(static_cast<int>(rows.size()), f.descriptors.cols, f.descriptors.type());
  for (size_t i = 0; i < rows.size(); ++i)
    f.descriptors.row(rows[i]).copyTo(out.descriptors.row(i));
  return out;
}

// 3x3 affine of world_from_pixel.
cv::Matx33d GeorefMatrix(const MapGeoref& g) {
  const auto& a = g.world_from_pixel;
  return cv::Matx33d(a[0], a[1], a[2], a[3], a[4], a[5], 0, 0, 1);
}

Similarity2d SimilarityFromMatrix(const cv::Matx33d& m) {
  Similarity2d s;
  s.scale = std::sqrt(std::abs(m(0, 0) * m(1, 1) - m(0, 1) * m(1, 0)));
  s.angle_rad = std::atan2(m(1, 0), m(0, 0));
  s.t = Eigen::Vector2d(m(0, 2), m(1, 2));
  return s;
}

cv::Matx33d MatrixFromSimilarity(const Similarity2d& s) {
  const Eigen::Matrix2d r = s.scale * s.Rotation();
  return cv::Matx33d(r(0, 0), r(0, 1), s.t.x(), r(1, 0), r(1, 1), s.t.y(), 0, 0, 1);
}

struct Scored {
  bool scored = false;
  double score = 0.0;
  RegionFeatures orbital, map;
  std::string note;
};

// Exact nearest neighbour among `points` by a uniform bucket grid (about 4 points a bucket) over
// the bounding box of the points and of every query (`extent_a`, `extent_b`); rings of buckets are
// searched outwards until no unsearched bucket can hold a closer point.
class NearestPointGrid {
 public:
  NearestPointGrid(const std::vector<Eigen::Vector2d>& points,
                   const std::vector<Eigen::Vector2d>& extent_a,
                   const std::vector<Eigen::Vector2d>& extent_b)
      : points_(points) {
    Eigen::Vector2d lo(1e300, 1e300), hi(-1e300, -1e300);
    for (const auto* set : {&points, &extent_a, &extent_b}) {
      for (const Eigen::Vector2d& p : *set) {
        lo = lo.cwiseMin(p);
        hi = hi.cwiseMax(p);
      }
    }
    lo_ = lo;
    const Eigen::Vector2d size = (hi - lo).cwiseMax(1e-6);
    cell_ =
        std::max(1e-6, 2.0 * std::sqrt(size.x() * size.y() / std::max<size_t>(1, points.size())));
    cols_ = std::clamp(static_cast<int>(size.x() / cell_) + 1, 1, 4096);
    rows_ = std::clamp(static_cast<int>(size.y() / cell_) + 1, 1, 4096);
    cell_ = std::max(cell_, std::max(size.x() / (cols_ - 0.5), size.y() / (rows_ - 0.5)));
    buckets_.resize(static_cast<size_t>(cols_) * rows_);
    for (size_t i = 0; i < points.size(); ++i) {
      buckets_[Bucket(points[i])].push_back(static_cast<int>(i));
    }
  }

  // Index of the point nearest to `q` (q inside the extent given at construction); -1 if none.
  int Nearest(const Eigen::Vector2d& q) const {
    const int qc = Col(q), qr = Row(q);
    int best = -1;
    double best_d2 = std::numeric_limits<double>::infinity();
    for (int ring = 0; ring <= std::max(cols_, rows_); ++ring) {
      for (int r = qr - ring; r <= qr + ring; ++r) {
        if (r < 0 || r >= rows_) continue;
        const bool edge_row = r == qr - ring || r == qr + ring;
        for (int c = qc - ring; c <= qc + ring; c += (edge_row || ring == 0) ? 1 : 2 * ring) {
          if (c < 0 || c >= cols_) continue;
          for (int i : buckets_[static_cast<size_t>(r) * cols_ + c]) {
            const double d2 = (points_[i] - q).squaredNorm();
            if (d2 < best_d2 || (d2 == best_d2 && i < best)) {
              best_d2 = d2;
              best = i;
            }
          }
        }
      }
      // Every bucket outside the searched rings is at least ring * cell_ away from q.
      if (best >= 0 && std::sqrt(best_d2) <= ring * cell_) break;
    }
    return best;
  }

 private:
  int Col(const Eigen::Vector2d& p) const {
    return std::clamp(static_cast<int>((p.x() - lo_.x()) / cell_), 0, cols_ - 1);
  }
  int Row(const Eigen::Vector2d& p) const {
    return std::clamp(static_cast<int>((p.y() - lo_.y()) / cell_), 0, rows_ - 1);
  }
  size_t Bucket(const Eigen::Vector2d& p) const {
    return static_cast<size_t>(Row(p)) * cols_ + Col(p);
  }

  const std::vector<Eigen::Vector2d>& points_;
  Eigen::Vector2d lo_;
  double cell_ = 1.0;
  int cols_ = 1, rows_ = 1;
  std::vector<std::vector<int>> buckets_;
};

}  // namespace

Status OrbitalCheckOptions::Check() const {
  auto bad = [](const std::string& f, const std::string& want) {
    return Status::InvalidArgument("OrbitalCheckOptions." + f + " must be " + want);
  };
  if (!(roi_width_m >= 0.0)) return bad("roi_width_m", ">= 0");
  if (!(roi_height_m >= 0.0)) return bad("roi_height_m", ">= 0");
  if (detector != features::FeatureType::kSift && detector != features::FeatureType::kSurf) {
    return bad("detector", "sift or surf");
  }
  if (!(hessian_threshold >= 0.0)) return bad("hessian_threshold", ">= 0");
  if (max_features < 8) return bad("max_features", ">= 8");
  if (!(edge_tolerance_px > 0.0)) return bad("edge_tolerance_px", "> 0");
  if (!(pass_threshold >= 0.0 && pass_threshold <= 1.0)) return bad("pass_threshold", "in [0, 1]");
  if (min_features < 3) return bad("min_features", ">= 3");
  if (min_landmarks < 1) return bad("min_landmarks", ">= 1");
  if (!(margin_m >= 0.0)) return bad("margin_m", ">= 0");
  if (!(feature_margin_m >= 0.0)) return bad("feature_margin_m", ">= 0");
  if (!(orbital_psf_px >= 0.0)) return bad("orbital_psf_px", ">= 0");
  if (score_features < 3) return bad("score_features", ">= 3");
  if (score_draws < 1) return bad("score_draws", ">= 1");
  if (!(score_spread >= 0.0 && score_spread <= 0.9)) return bad("score_spread", "in [0, 0.9]");
  if (!(landmark_reach_m > 0.0)) return bad("landmark_reach_m", "> 0");
  if (!(min_coverage >= 0.0 && min_coverage <= 1.0)) return bad("min_coverage", "in [0, 1]");
  if (!(ransac_threshold_px > 0.0)) return bad("ransac_threshold_px", "> 0");
  if (min_ransac_inliers < 3) return bad("min_ransac_inliers", ">= 3");
  if (!(max_correction_m > 0.0)) return bad("max_correction_m", "> 0");
  if (!(agree_tolerance_px > 0.0)) return bad("agree_tolerance_px", "> 0");
  return icp.Check();
}

Expected<RegionPlan> PlanRegions(const featuredb::MapPackage& package,
                                 const OrbitalCheckOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  if (package.landmarks.empty()) {
    return Status::FailedPrecondition("map package has no landmarks to compare");
  }
  RegionPlan plan;
  double x0 = std::numeric_limits<double>::infinity(), y0 = x0, x1 = -x0, y1 = -x0;
  std::vector<double> zs;
  for (const featuredb::Landmark& l : package.landmarks) {
    x0 = std::min(x0, l.position[0]);
    y0 = std::min(y0, l.position[1]);
    x1 = std::max(x1, l.position[0]);
    y1 = std::max(y1, l.position[1]);
    zs.push_back(l.position[2]);
  }
  std::nth_element(zs.begin(), zs.begin() + zs.size() / 2, zs.end());
  const double ground_z = zs[zs.size() / 2];
  double w = options.roi_width_m;
  if (w <= 0.0) {
    std::vector<double> footprints;
    for (const featuredb::MapImage& im : package.images) {
      for (const featuredb::Camera& c : package.cameras) {
        if (c.camera_id != im.camera_id || c.params.empty()) continue;
        const double depth = CentreOf(im).z() - ground_z;
        if (depth > 0) footprints.push_back(c.width * depth / c.params[0]);
      }
    }
    if (footprints.empty()) {
      return Status::InvalidArgument("cannot derive the region size from the images; give --roi");
    }
    std::nth_element(footprints.begin(), footprints.begin() + footprints.size() / 2,
                     footprints.end());
    w = footprints[footprints.size() / 2];
  }
  const double h = options.roi_height_m > 0.0 ? options.roi_height_m : w;
  plan.roi_width_m = w;
  plan.roi_height_m = h;
  plan.origin_x_m = x0;
  plan.origin_y_m = y0;
  plan.cols = std::max(1, static_cast<int>(std::ceil((x1 - x0) / w - 1e-9)));
  plan.rows = std::max(1, static_cast<int>(std::ceil((y1 - y0) / h - 1e-9)));
  if (static_cast<long long>(plan.cols) * plan.rows > 1000000) {
    return Status::InvalidArgument("region size too small for the map extent (over 1e6 regions)");
  }
  const int n = plan.cols * plan.rows;
  plan.landmarks.resize(n);
  plan.images.resize(n);
  auto cell = [&](double x, double y) {
    const int c = std::clamp(static_cast<int>(std::floor((x - x0) / w)), 0, plan.cols - 1);
    const int r = std::clamp(static_cast<int>(std::floor((y - y0) / h)), 0, plan.rows - 1);
    return r * plan.cols + c;
  };
  for (size_t i = 0; i < package.landmarks.size(); ++i) {
    const auto& p = package.landmarks[i].position;
    plan.landmarks[cell(p[0], p[1])].push_back(static_cast<int>(i));
  }
  // Visiting order: the capture order of the images (time, then id) reaching each cell first.
  std::vector<int> by_time(package.images.size());
  for (size_t i = 0; i < by_time.size(); ++i) by_time[i] = static_cast<int>(i);
  std::stable_sort(by_time.begin(), by_time.end(), [&](int a, int b) {
    const auto& ia = package.images[a];
    const auto& ib = package.images[b];
    const double ta = ia.capture_time_s.value_or(0.0), tb = ib.capture_time_s.value_or(0.0);
    return ta != tb ? ta < tb : ia.image_id < ib.image_id;
  });
  std::vector<char> seen(n, 0);
  for (int i : by_time) {
    const Eigen::Vector3d c = CentreOf(package.images[i]);
    const int k = cell(c.x(), c.y());
    plan.images[k].push_back(i);
    if (!seen[k]) {
      seen[k] = 1;
      plan.order.push_back(k);
    }
  }
  for (int k = 0; k < n; ++k) {
    if (!seen[k] && !plan.landmarks[k].empty()) plan.order.push_back(k);
  }
  return plan;
}

namespace {

// x/y' = c(x/y), z' = z_scale * z + z_offset_m for the landmarks; the same for the camera centres
// of the images, whose headings turn by c.angle_rad.
void ApplyCorrectionXyz(const Similarity2d& c, double z_scale, double z_offset_m,
                        const std::vector<int>& image_indices,
                        const std::vector<int>& landmark_indices, featuredb::MapPackage* package) {
  for (int i : landmark_indices) {
    auto& p = package->landmarks[i].position;
    const Eigen::Vector2d xy = c.Apply(Eigen::Vector2d(p[0], p[1]));
    p = {xy.x(), xy.y(), z_scale * p[2] + z_offset_m};
  }
  const Eigen::Quaterniond rz(Eigen::AngleAxisd(c.angle_rad, Eigen::Vector3d::UnitZ()));
  for (int i : image_indices) {
    featuredb::MapImage& im = package->images[i];
    const Eigen::Vector3d centre = CentreOf(im);
    const Eigen::Vector2d xy = c.Apply(centre.head<2>());
    const Eigen::Vector3d moved(xy.x(), xy.y(), z_scale * centre.z() + z_offset_m);
    // x_cam = R (x - c) = R Rz^T (x' - c') for x' = Rz x (+ scale and shift).
    Eigen::Quaterniond q(im.cam_from_map_q[0], im.cam_from_map_q[1], im.cam_from_map_q[2],
                         im.cam_from_map_q[3]);
    q = (q * rz.conjugate()).normalized();
    const Eigen::Vector3d t = -(q * moved);
    im.cam_from_map_q = {q.w(), q.x(), q.y(), q.z()};
    im.cam_from_map_t = {t.x(), t.y(), t.z()};
  }
}

}  // namespace

void ApplyCorrection(const Similarity2d& c, double z_ref_m, const std::vector<int>& image_indices,
                     const std::vector<int>& landmark_indices, featuredb::MapPackage* package) {
  ApplyCorrectionXyz(c, c.scale, (1.0 - c.scale) * z_ref_m, image_indices, landmark_indices,
                     package);
}

namespace {

// RenderLandmarksTopDown() of the landmarks `landmark_indices` of `package` placed at `xy` (map
// metres, one per index) instead of their stored positions.
cv::Mat RenderPointsTopDown(const featuredb::MapPackage& package,
                            const std::vector<int>& landmark_indices,
                            const std::vector<Eigen::Vector2d>& xy, const MapGeoref& georef,
                            const cv::Rect& window, cv::Mat* coverage) {
  cv::Mat sum(window.size(), CV_32FC3, cv::Scalar::all(0));
  cv::Mat count(window.size(), CV_32F, cv::Scalar(0));
  for (size_t j = 0; j < landmark_indices.size(); ++j) {
    const featuredb::Landmark& l = package.landmarks[landmark_indices[j]];
    cv::Point2d px;
    if (!georef.PixelFromWorld({xy[j].x(), xy[j].y()}, &px)) continue;
    const int c = static_cast<int>(std::floor(px.x)) - window.x;
    const int r = static_cast<int>(std::floor(px.y)) - window.y;
    if (c < 0 || r < 0 || c >= window.width || r >= window.height) continue;
    // Stored RGB; OpenCV images are BGR.
    sum.at<cv::Vec3f>(r, c) += cv::Vec3f(l.color[2], l.color[1], l.color[0]);
    count.at<float>(r, c) += 1.0f;
  }
  cv::Mat covered = count > 0;
  cv::Mat image(window.size(), CV_8UC3, cv::Scalar::all(0));
  cv::Scalar mean_colour = cv::Scalar::all(0);
  int n = 0;
  for (int r = 0; r < window.height; ++r) {
    for (int c = 0; c < window.width; ++c) {
      const float k = count.at<float>(r, c);
      if (k <= 0) continue;
      const cv::Vec3f v = sum.at<cv::Vec3f>(r, c) / k;
      image.at<cv::Vec3b>(r, c) =
          cv::Vec3b(cv::saturate_cast<uint8_t>(v[0]), cv::saturate_cast<uint8_t>(v[1]),
                    cv::saturate_cast<uint8_t>(v[2]));
      mean_colour += cv::Scalar(v[0], v[1], v[2]);
      ++n;
    }
  }
  if (n > 0) {
    // Small holes between landmarks are closed by normalized convolution (a Gaussian-weighted
    // mean of the landmark colours nearby); outside the data, a flat mean colour (features there
    // are masked out anyway).
    cv::Mat closed;
    cv::morphologyEx(covered, closed, cv::MORPH_CLOSE,
                     cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(5, 5)));
    cv::Mat blur_sum, blur_count;
    cv::GaussianBlur(sum, blur_sum, cv::Size(0, 0), 1.0);
    cv::GaussianBlur(count, blur_count, cv::Size(0, 0), 1.0);
    const cv::Scalar mean = mean_colour / n;
    for (int r = 0; r < window.height; ++r) {
      for (int c = 0; c < window.width; ++c) {
        if (count.at<float>(r, c) > 0) continue;
        cv::Vec3b& px = image.at<cv::Vec3b>(r, c);
        const float k = blur_count.at<float>(r, c);
        if (closed.at<uint8_t>(r, c) != 0 && k > 1e-3f) {
          const cv::Vec3f v = blur_sum.at<cv::Vec3f>(r, c) / k;
          px = cv::Vec3b(cv::saturate_cast<uint8_t>(v[0]), cv::saturate_cast<uint8_t>(v[1]),
                         cv::saturate_cast<uint8_t>(v[2]));
        } else {
          px = cv::Vec3b(cv::saturate_cast<uint8_t>(mean[0]), cv::saturate_cast<uint8_t>(mean[1]),
                         cv::saturate_cast<uint8_t>(mean[2]));
        }
      }
    }
    covered = closed;
  }
  if (coverage != nullptr) *coverage = covered;
  return image;
}

}  // namespace

cv::Mat RenderLandmarksTopDown(const featuredb::MapPackage& package,
                               const std::vector<int>& landmark_indices, const MapGeoref& georef,
                               const cv::Rect& window, cv::Mat* coverage) {
  std::vector<Eigen::Vector2d> xy;
  xy.reserve(landmark_indices.size());
  for (int i : landmark_indices) {
    xy.emplace_back(package.landmarks[i].position[0], package.landmarks[i].position[1]);
  }
  return RenderPointsTopDown(package, landmark_indices, xy, georef, window, coverage);
}

Expected<MapOrthophoto> OrthophotoFromTilePatches(const featuredb::MapPackage& package) {
  struct Patch {
    cv::Mat bgr, alpha;
    double u0 = 0, v0 = 0;  // Patch origin on the grid of the first patch, pixels.
  };
  std::vector<Patch> patches;
  std::array<double, 6> ref = {1, 0, 0, 0, 1, 0};
  cv::Matx33d ref_inv;
  double u_min = 1e300, v_min = 1e300, u_max = -1e300, v_max = -1e300;
  for (size_t t = 0; t < package.tiles.size(); ++t) {
    const featuredb::Tile& tile = package.tiles[t];
    if (tile.ortho_patch.empty()) continue;
    const std::string name = "tile " + std::to_string(tile.col) + "," + std::to_string(tile.row);
    const cv::Mat raw = cv::imdecode(tile.ortho_patch, cv::IMREAD_UNCHANGED);
    if (raw.empty() || raw.depth() != CV_8U || (raw.channels() != 3 && raw.channels() != 4)) {
      return Status::InvalidArgument(name + ": ortho patch (" + tile.ortho_format +
                                     ") does not decode to an 8-bit BGR(A) image");
    }
    const auto& a = tile.map_from_pixel;
    if (patches.empty()) {
      ref = a;
      ref_inv = cv::Matx33d(a[0], a[1], a[2], a[3], a[4], a[5], 0, 0, 1).inv();
    }
    if (std::abs(a[0] - ref[0]) > 1e-9 * std::abs(ref[0]) + 1e-12 || a[1] != ref[1] ||
        a[3] != ref[3] || std::abs(a[4] - ref[4]) > 1e-9 * std::abs(ref[4]) + 1e-12) {
      return Status::InvalidArgument(name + ": ortho patch has a different pixel size or axes");
    }
    // Pixel (0, 0) of this patch (COLMAP) on the reference grid; must be a whole-pixel offset.
    const cv::Vec3d o = ref_inv * cv::Vec3d(a[2], a[5], 1.0);
    Patch p;
    p.u0 = std::round(o[0]);
    p.v0 = std::round(o[1]);
    if (std::abs(p.u0 - o[0]) > 0.05 || std::abs(p.v0 - o[1]) > 0.05) {
      return Status::InvalidArgument(name + ": ortho patch is not on the grid of the others");
    }
    if (raw.channels() == 4) {
      std::vector<cv::Mat> ch;
      cv::split(raw, ch);
      p.alpha = ch[3];
      cv::merge(std::vector<cv::Mat>{ch[0], ch[1], ch[2]}, p.bgr);
    } else {
      p.bgr = raw;
      p.alpha = cv::Mat(raw.size(), CV_8U, cv::Scalar(255));
    }
    u_min = std::min(u_min, p.u0);
    v_min = std::min(v_min, p.v0);
    u_max = std::max(u_max, p.u0 + p.bgr.cols);
    v_max = std::max(v_max, p.v0 + p.bgr.rows);
    patches.push_back(std::move(p));
  }
  if (patches.empty()) return Status::NotFound("the package has no ortho patches");
  const double cols = u_max - u_min, rows = v_max - v_min;
  if (cols * rows > 400.0 * (1 << 20)) {
    return Status::InvalidArgument("ortho patches span over 400 Mpixel");
  }
  MapOrthophoto out;
  out.bgr = cv::Mat(static_cast<int>(rows), static_cast<int>(cols), CV_8UC3, cv::Scalar::all(0));
  out.alpha = cv::Mat(out.bgr.size(), CV_8U, cv::Scalar(0));
  for (const Patch& p : patches) {
    const cv::Rect r(static_cast<int>(p.u0 - u_min), static_cast<int>(p.v0 - v_min), p.bgr.cols,
                     p.bgr.rows);
    // Patches overlap by the tiler's margin; a covered pixel is kept, never blended twice.
    cv::Mat free_px = out.alpha(r) == 0;
    cv::Mat take = free_px & (p.alpha > 0);
    p.bgr.copyTo(out.bgr(r), take);
    p.alpha.copyTo(out.alpha(r), take);
  }
  out.map_from_pixel = ref;
  out.map_from_pixel[2] = ref[0] * u_min + ref[1] * v_min + ref[2];
  out.map_from_pixel[5] = ref[3] * u_min + ref[4] * v_min + ref[5];
  return out;
}

Expected<MapToOrbitalFrame> OrbitalWorldFromMap(const featuredb::MapPackage& package,
                                                const MapGeoref& orbital) {
  MapToOrbitalFrame out;
  const featuredb::GeoFrame& gf = package.geo_frame;
  if (!gf.has_geo || !orbital.geo_origin) return out;
  HELIMAP_RETURN_IF_ERROR(gf.Check().WithContext("package geo frame"));
  HELIMAP_RETURN_IF_ERROR(orbital.geo_origin->Check().WithContext("orbital geo origin"));
  const GeoOrigin& to = *orbital.geo_origin;
  if (std::abs(gf.ellipsoid.a_m - to.a_m) > 1e-3 || std::abs(gf.ellipsoid.f - to.f) > 1e-12) {
    return Status::InvalidArgument("the package's geo frame (ellipsoid " + gf.ellipsoid.name +
                                   ") and the orbital image's geo origin (ellipsoid " +
                                   to.ellipsoid + ") are on different ellipsoids");
  }
  GeoOrigin from;
  from.ellipsoid = gf.ellipsoid.name;
  from.a_m = gf.ellipsoid.a_m;
  from.f = gf.ellipsoid.f;
  from.lat_deg = gf.origin_lat_deg;
  from.lon_deg = gf.origin_lon_deg;
  from.alt_m = gf.origin_alt_m;
  const Eigen::Quaterniond q(gf.enu_from_map_q[0], gf.enu_from_map_q[1], gf.enu_from_map_q[2],
                             gf.enu_from_map_q[3]);
  const Eigen::Vector3d t(gf.enu_from_map_t[0], gf.enu_from_map_t[1], gf.enu_from_map_t[2]);
  auto world_of = [&](const Eigen::Vector3d& x_map) {
    const Eigen::Vector3d enu = gf.enu_from_map_scale * (q.normalized() * x_map) + t;
    double lat = 0, lon = 0, h = 0, e = 0, n = 0, u = 0;
    GeodeticFromEnu(from, enu.x(), enu.y(), enu.z(), &lat, &lon, &h);
    EnuFromGeodetic(to, lat, lon, h, &e, &n, &u);
    return Eigen::Vector2d(e, n);
  };
  // Sample points: the landmarks (evenly strided), or a 100 m grid about the origin without them.
  std::vector<Eigen::Vector3d> samples;
  const size_t nl = package.landmarks.size();
  if (nl >= 3) {
    const size_t stride = std::max<size_t>(1, nl / 4096);
    for (size_t i = 0; i < nl; i += stride) {
      const auto& p = package.landmarks[i].position;
      samples.emplace_back(p[0], p[1], p[2]);
    }
  } else {
    for (double x : {-50.0, 0.0, 50.0}) {
      for (double y : {-50.0, 0.0, 50.0}) samples.emplace_back(x, y, 0.0);
    }
  }
  // Least squares of world = A [x y 1]^T, centred for conditioning.
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const auto& p : samples) mean += p.head<2>();
  mean /= static_cast<double>(samples.size());
  Eigen::MatrixXd a(samples.size(), 3);
  Eigen::MatrixXd b(samples.size(), 2);
  for (size_t i = 0; i < samples.size(); ++i) {
    a.row(i) << samples[i].x() - mean.x(), samples[i].y() - mean.y(), 1.0;
    b.row(i) = world_of(samples[i]).transpose();
  }
  const Eigen::MatrixXd sol = a.colPivHouseholderQr().solve(b);  // 3 x 2.
  if (!sol.allFinite()) {
    return Status::InvalidArgument("the package's landmarks do not span the x/y plane");
  }
  const Eigen::MatrixXd residual = a * sol - b;
  out.fit_rms_m = std::sqrt(residual.squaredNorm() / static_cast<double>(samples.size()));
  // Undo the centring: world = L (x - mean) + c = L x + (c - L mean).
  const Eigen::Matrix2d lin = sol.topRows<2>().transpose();
  const Eigen::Vector2d off = sol.row(2).transpose() - lin * mean;
  if (!(std::abs(lin.determinant()) > 1e-12)) {
    return Status::InvalidArgument("the package's geo frame maps the map plane onto a line");
  }
  out.world_from_map = {lin(0, 0), lin(0, 1), off.x(), lin(1, 0), lin(1, 1), off.y()};
  out.geodetic = true;
  return out;
}

namespace {

// A correction of the map: x/y' = xy * (x, y, 1), z' = z_scale * z + z_offset_m (map-after from
// map-before).
struct Correction {
  cv::Matx33d xy = cv::Matx33d::eye();
  double z_scale = 1.0, z_offset_m = 0.0;
  bool IsIdentity() const {
    return xy == cv::Matx33d::eye() && z_scale == 1.0 && z_offset_m == 0.0;
  }
  Eigen::Vector2d Apply(const Eigen::Vector2d& p) const {
    return {xy(0, 0) * p.x() + xy(0, 1) * p.y() + xy(0, 2),
            xy(1, 0) * p.x() + xy(1, 1) * p.y() + xy(1, 2)};
  }
};

// The 2-D similarity correction `c` with heights scaled about z_ref_m (ApplyCorrection()).
Correction CorrectionOf(const Similarity2d& c, double z_ref_m) {
  Correction out;
  out.xy = MatrixFromSimilarity(c);
  out.z_scale = c.scale;
  out.z_offset_m = (1.0 - c.scale) * z_ref_m;
  return out;
}

// What the passes know of one region (cell of the plan).
struct RegionState {
  int report = -1;        // Index in OrbitalCheckReport::regions; -1 = not visited.
  bool verified = false;  // Passed as it was, or after its own correction.
  Correction correction;  // The correction it was verified with (identity: passed as is).
  double z_ref_m = 0.0;   // Mean landmark height, map frame.
  int cluster = -1;       // Index into the clusters of agreeing corrections.
  Scored scored;          // The first-pass score and features.
};

// The check's state and its passes (CheckOrbital() runs them in order): scoring of every region
// as it is, refinement of the failing ones, clustering of the verified corrections into one
// similarity per group of agreeing regions, application to the package (with propagation to the
// regions without evidence), and the report's verdict.
class OrbitalChecker {
 public:
  OrbitalChecker(featuredb::MapPackage* package, const cv::Mat& orbital, const MapGeoref& georef,
                 const OrbitalCheckOptions& options, const MapOrthophoto* ortho, RegionPlan plan)
      : package_(package),
        orbital_(orbital),
        georef_(georef),
        options_(options),
        ortho_(ortho),
        plan_(std::move(plan)),
        orbital_rect_(0, 0, orbital.cols, orbital.rows),
        gsd_(georef.GsdM()),
        g_(GeorefMatrix(georef)),
        g_inv_(g_.inv()),
        cells_(plan_.landmarks.size()) {
    for (const featuredb::Landmark& l : package->landmarks) {
      landmark_xy0_.emplace_back(l.position[0], l.position[1]);
    }
    for (const featuredb::MapImage& im : package->images) {
      image_xy0_.push_back(CentreOf(im).head<2>());
    }
  }

  Status Init();
  Status ScoreRegions(OrbitalCheckReport* report);
  Status RefineRegions(OrbitalCheckReport* report);
  Status ClusterCorrections(OrbitalCheckReport* report);
  Status ApplyCorrections(OrbitalCheckReport* report);
  void Summarize(OrbitalCheckReport* report) const;

 private:
  cv::Rect PixelRect(const std::array<double, 4>& b) const;
  std::array<double, 4> GridBox(int k, double grow) const;
  cv::Mat MakeView(int k, const Correction& c, const std::vector<Eigen::Vector2d>& xy,
                   const cv::Rect& win, cv::Mat* coverage) const;
  Expected<Scored> Score(int k, const Correction& c, const std::vector<Eigen::Vector2d>& xy,
                         const std::array<double, 4>* box_m = nullptr) const;
  // Cell k's landmarks at their positions before the check, moved by c.
  std::vector<Eigen::Vector2d> MovedLandmarks(int k, const Correction& c) const;
  std::vector<Eigen::Vector2d> CurrentLandmarks(int k) const;
  Similarity2d InitialAlignment(const Scored& s, int* inliers_out) const;
  Status FitCluster(const std::vector<int>& members, Correction* out, double* worst_px) const;
  Status Propagate(OrbitalCheckReport* report);
  Status ApplyRigid(int main, OrbitalCheckReport* report);
  void Apply(const Correction& c, const std::vector<int>& images,
             const std::vector<int>& landmarks) {
    ApplyCorrectionXyz(SimilarityFromMatrix(c.xy), c.z_scale, c.z_offset_m, images, landmarks,
                       package_);
  }

  featuredb::MapPackage* package_;
  const cv::Mat& orbital_;
  const MapGeoref& georef_;  // Orbital pixels -> map frame.
  const OrbitalCheckOptions& options_;
  const MapOrthophoto* ortho_;
  const RegionPlan plan_;
  const cv::Rect orbital_rect_;
  const double gsd_;
  const cv::Matx33d g_, g_inv_;
  std::vector<RegionState> cells_;
  std::vector<Correction> clusters_;           // One correction per group of agreeing regions.
  std::vector<std::vector<int>> members_;      // Per cluster: its verified cells.
  std::vector<Eigen::Vector2d> landmark_xy0_;  // The map before the check.
  std::vector<Eigen::Vector2d> image_xy0_;
  // The orthophoto's grid: each view is sampled from it on a grid `supersample_` times finer
  // than the orbital one, then area-averaged to the orbital pixels (the low-pass of a sensor with
  // larger pixels) and blurred by the orbital PSF: the orbital image's own chain, identical for
  // corrected and uncorrected regions (no second resampling at the coarse grid).
  cv::Mat view_alpha_;
  cv::Matx33d view_from_map_;  // Ortho COLMAP pixel of a map point (before any correction).
  int supersample_ = 1;
};

Status OrbitalChecker::Init() {
  if (ortho_ == nullptr) return Status::Ok();
  if (ortho_->bgr.empty() || ortho_->bgr.type() != CV_8UC3 ||
      (!ortho_->alpha.empty() &&
       (ortho_->alpha.type() != CV_8U || ortho_->alpha.size() != ortho_->bgr.size()))) {
    return Status::InvalidArgument("orthophoto must be 8-bit BGR with an optional 8-bit alpha");
  }
  MapGeoref og;
  og.world_from_pixel = ortho_->map_from_pixel;
  const double ogsd = og.GsdM();
  if (!(ogsd > 0)) return Status::InvalidArgument("orthophoto map_from_pixel is singular");
  view_from_map_ = GeorefMatrix(og).inv();
  view_alpha_ =
      ortho_->alpha.empty() ? cv::Mat(ortho_->bgr.size(), CV_8U, cv::Scalar(255)) : ortho_->alpha;
  supersample_ = std::clamp(static_cast<int>(std::lround(gsd_ / ogsd)), 1, 8);
  return Status::Ok();
}

cv::Rect OrbitalChecker::PixelRect(const std::array<double, 4>& b) const {
  double u0 = 1e300, v0 = 1e300, u1 = -1e300, v1 = -1e300;
  for (double x : {b[0], b[2]}) {
    for (double y : {b[1], b[3]}) {
      cv::Point2d p;
      georef_.PixelFromWorld({x, y}, &p);
      u0 = std::min(u0, p.x);
      v0 = std::min(v0, p.y);
      u1 = std::max(u1, p.x);
      v1 = std::max(v1, p.y);
    }
  }
  return cv::Rect(static_cast<int>(std::floor(u0)), static_cast<int>(std::floor(v0)),
                  static_cast<int>(std::ceil(u1 - u0)), static_cast<int>(std::ceil(v1 - v0)));
}

std::array<double, 4> OrbitalChecker::GridBox(int k, double grow) const {
  const int c = k % plan_.cols, r = k / plan_.cols;
  const double x0 = plan_.origin_x_m + c * plan_.roi_width_m - grow;
  const double y0 = plan_.origin_y_m + r * plan_.roi_height_m - grow;
  return {x0, y0, x0 + plan_.roi_width_m + 2 * grow, y0 + plan_.roi_height_m + 2 * grow};
}

std::vector<Eigen::Vector2d> OrbitalChecker::MovedLandmarks(int k, const Correction& c) const {
  std::vector<Eigen::Vector2d> out;
  out.reserve(plan_.landmarks[k].size());
  for (int i : plan_.landmarks[k]) out.push_back(c.Apply(landmark_xy0_[i]));
  return out;
}

std::vector<Eigen::Vector2d> OrbitalChecker::CurrentLandmarks(int k) const {
  std::vector<Eigen::Vector2d> out;
  out.reserve(plan_.landmarks[k].size());
  for (int i : plan_.landmarks[k]) {
    out.emplace_back(package_->landmarks[i].position[0], package_->landmarks[i].position[1]);
  }
  return out;
}

// The map's top-down view of orbital window `win` for cell k as corrected by c (its landmarks at
// `xy`), and where it has data.
cv::Mat OrbitalChecker::MakeView(int k, const Correction& c, const std::vector<Eigen::Vector2d>& xy,
                                 const cv::Rect& win, cv::Mat* coverage) const {
  if (ortho_ == nullptr) {
    return RenderPointsTopDown(*package_, plan_.landmarks[k], xy, georef_, win, coverage);
  }
  // Fine window memory pixel -> orbital COLMAP -> map (after) -> map (before) -> ortho memory.
  const double f = supersample_;
  const cv::Matx33d fine_to_orbital(1 / f, 0, win.x + 0.5 / f, 0, 1 / f, win.y + 0.5 / f, 0, 0, 1);
  const cv::Matx33d to_memory(1, 0, -0.5, 0, 1, -0.5, 0, 0, 1);
  const cv::Matx33d m = to_memory * view_from_map_ * c.xy.inv() * g_ * fine_to_orbital;
  const cv::Matx23d m23(m(0, 0), m(0, 1), m(0, 2), m(1, 0), m(1, 1), m(1, 2));
  const cv::Size fine_size(win.width * supersample_, win.height * supersample_);
  cv::Mat fine, fine_alpha, view, cov;
  cv::warpAffine(ortho_->bgr, fine, cv::Mat(m23), fine_size,
                 cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REPLICATE);
  cv::warpAffine(view_alpha_, fine_alpha, cv::Mat(m23), fine_size,
                 cv::INTER_NEAREST | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT, cv::Scalar(0));
  cv::resize(fine, view, win.size(), 0, 0, cv::INTER_AREA);
  cv::resize(fine_alpha, cov, win.size(), 0, 0, cv::INTER_AREA);
  if (options_.orbital_psf_px > 0) {
    cv::GaussianBlur(view, view, cv::Size(0, 0), options_.orbital_psf_px);
  }
  *coverage = cov >= 250;  // Only orbital pixels fully covered by the mosaic.
  // The orthophoto reaches beyond the map's structure; keep the part near its landmarks.
  cv::Mat near_landmarks;
  RenderPointsTopDown(*package_, plan_.landmarks[k], xy, georef_, win, &near_landmarks);
  const int r = std::max(1, static_cast<int>(std::lround(options_.landmark_reach_m / gsd_)));
  cv::dilate(near_landmarks, near_landmarks,
             cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * r + 1, 2 * r + 1)));
  *coverage &= near_landmarks;
  return view;
}

// Scores cell k as corrected by c (its landmarks at xy) on its grid box, or on map box `box_m`
// (x0, y0, x1, y1) when given.
Expected<Scored> OrbitalChecker::Score(int k, const Correction& c,
                                       const std::vector<Eigen::Vector2d>& xy,
                                       const std::array<double, 4>* box_m) const {
  auto box = [&](double grow) {
    if (box_m == nullptr) return PixelRect(GridBox(k, grow));
    const auto& b = *box_m;
    return PixelRect({b[0] - grow, b[1] - grow, b[2] + grow, b[3] + grow});
  };
  Scored s;
  const cv::Rect win = box(options_.margin_m) & orbital_rect_;
  if (win.width < 16 || win.height < 16) {
    s.note = "region outside the orbital image";
    return s;
  }
  cv::Mat coverage;
  const cv::Mat view = MakeView(k, c, xy, win, &coverage);
  cv::Mat mask;
  cv::erode(coverage, mask, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(7, 7)));
  // Only the region itself (grown by the feature margin) counts.
  cv::Mat inside(win.size(), CV_8U, cv::Scalar(0));
  const cv::Rect own = ((box(options_.feature_margin_m) & orbital_rect_) - win.tl()) &
                       cv::Rect(0, 0, win.width, win.height);
  inside(own).setTo(255);
  mask &= inside;
  const int covered = cv::countNonZero(mask);
  if (covered < 64 || covered < options_.min_coverage * own.area()) {
    s.note = "the map covers too little of the region (" +
             std::to_string(100 * covered / std::max(1, own.area())) + "%)";
    return s;
  }
  HELIMAP_ASSIGN_OR_RETURN(s.map, Detect(view, mask, win.tl(), options_));
  HELIMAP_ASSIGN_OR_RETURN(s.orbital, Detect(orbital_(win), mask, win.tl(), options_));
  if (static_cast<int>(s.map.points.size()) < options_.min_features ||
      static_cast<int>(s.orbital.points.size()) < options_.min_features) {
    s.note = "too few features (map " + std::to_string(s.map.points.size()) + ", orbital " +
             std::to_string(s.orbital.points.size()) + ")";
    return s;
  }
  s.scored = true;
  // The strongest features of each set that the draws can use (Detect keeps them sorted).
  const size_t max_draw = static_cast<size_t>(options_.score_features);
  auto head = [&](const RegionFeatures& f, std::vector<Eigen::Vector2d>* p,
                  std::vector<double>* w) {
    const size_t n = std::min(f.points.size(), max_draw);
    p->assign(f.points.begin(), f.points.begin() + n);
    w->assign(f.strength.begin(), f.strength.begin() + n);
  };
  std::vector<Eigen::Vector2d> pm, po;
  std::vector<double> wm, wo;
  head(s.map, &pm, &wm);
  head(s.orbital, &po, &wo);
  s.score = MedianMstSimilarity(pm, wm, po, wo, options_.edge_tolerance_px, options_.score_features,
                                options_.score_draws, options_.score_spread);
  return s;
}

// Initial alignment (map-view pixels -> orbital pixels) from descriptor matches.
Similarity2d OrbitalChecker::InitialAlignment(const Scored& s, int* inliers_out) const {
  Similarity2d initial;
  *inliers_out = 0;
  features::MatcherOptions mo;
  mo.algorithm = features::MatchAlgorithm::kBruteForce;
  mo.ratio_test = true;
  mo.ratio = 0.85;
  auto matcher = features::Matcher::Build(s.orbital.descriptors,
                                          s.orbital.descriptors.type() == CV_32F
                                              ? features::DescriptorType::kFloat32
                                              : features::DescriptorType::kUint8,
                                          mo);
  if (!matcher.ok()) return initial;
  auto matches = matcher->Match(s.map.descriptors);
  if (!matches.ok() || static_cast<int>(matches->size()) < options_.min_ransac_inliers) {
    return initial;
  }
  std::vector<cv::Point2f> src, dst;
  for (const cv::DMatch& m : *matches) {
    src.emplace_back(s.map.points[m.queryIdx].x(), s.map.points[m.queryIdx].y());
    dst.emplace_back(s.orbital.points[m.trainIdx].x(), s.orbital.points[m.trainIdx].y());
  }
  cv::Mat inliers;
  const cv::Mat a = cv::estimateAffinePartial2D(src, dst, inliers, cv::RANSAC,
                                                options_.ransac_threshold_px, 5000, 0.999, 20);
  if (a.empty()) return initial;
  const int n = cv::countNonZero(inliers);
  if (n < options_.min_ransac_inliers) return initial;
  *inliers_out = n;
  const cv::Matx33d m3(a.at<double>(0, 0), a.at<double>(0, 1), a.at<double>(0, 2),
                       a.at<double>(1, 0), a.at<double>(1, 1), a.at<double>(1, 2), 0, 0, 1);
  return SimilarityFromMatrix(m3);
}

// Pass 1: every region as it is.
Status OrbitalChecker::ScoreRegions(OrbitalCheckReport* report) {
  for (size_t pos = 0; pos < plan_.order.size(); ++pos) {
    const int k = plan_.order[pos];
    RegionState& cell = cells_[k];
    RegionReport rr;
    rr.order = static_cast<int>(pos);
    cell.report = static_cast<int>(report->regions.size());
    rr.col = k % plan_.cols;
    rr.row = k / plan_.cols;
    rr.box_m = GridBox(k, 0.0);
    rr.num_landmarks = static_cast<int>(plan_.landmarks[k].size());
    rr.num_images = static_cast<int>(plan_.images[k].size());
    for (int i : plan_.landmarks[k]) cell.z_ref_m += package_->landmarks[i].position[2];
    cell.z_ref_m /= std::max<size_t>(1, plan_.landmarks[k].size());
    if (rr.num_landmarks < options_.min_landmarks) {
      rr.note = "too few landmarks";
      report->regions.push_back(rr);
      continue;
    }
    HELIMAP_ASSIGN_OR_RETURN(cell.scored, Score(k, Correction(), MovedLandmarks(k, Correction())));
    const Scored& s = cell.scored;
    rr.orbital_features = static_cast<int>(s.orbital.points.size());
    rr.map_features = static_cast<int>(s.map.points.size());
    if (!s.scored) {
      rr.note = s.note;
    } else {
      rr.scored = true;
      rr.score_before = rr.score_icp = rr.score_after = s.score;
      rr.passed = s.score >= options_.pass_threshold;
      rr.status = rr.passed ? RegionStatus::kPassed : RegionStatus::kUnverified;
      cell.verified = rr.passed;
    }
    report->regions.push_back(rr);
  }
  return Status::Ok();
}

// Pass 2: each failing region is refined by ICP, started from the descriptor alignment and from
// the last verified correction (drift persists along a segment: a region with too few
// distinctive features for RANSAC often shares its predecessor's error); without either, from the
// identity. The candidate scoring highest is kept only when the corrected region passes; the
// region is not changed otherwise (unverified). Nothing is applied to the package here.
Status OrbitalChecker::RefineRegions(OrbitalCheckReport* report) {
  std::optional<Similarity2d> last_verified_px;
  for (int k : plan_.order) {
    RegionState& cell = cells_[k];
    RegionReport& rr = report->regions[cell.report];
    if (!rr.scored || rr.passed) continue;
    const Scored& s = cell.scored;
    std::vector<Similarity2d> starts;
    const Similarity2d ransac = InitialAlignment(s, &rr.ransac_inliers);
    if (rr.ransac_inliers > 0) starts.push_back(ransac);
    if (last_verified_px) starts.push_back(*last_verified_px);
    if (starts.empty()) starts.push_back(Similarity2d());
    const Eigen::Vector2d centre(0.5 * (rr.box_m[0] + rr.box_m[2]),
                                 0.5 * (rr.box_m[1] + rr.box_m[3]));
    double best_score = -1.0;
    std::optional<Similarity2d> best_px;
    std::string why = "ICP found no correction";
    for (const Similarity2d& start : starts) {
      auto icp = RobustIcp2d(s.map.points, s.orbital.points, start, options_.icp);
      if (!icp.ok()) {
        why = "ICP failed: " + icp.status().message();
        continue;
      }
      // Pixel-space correction to the map frame: C_map = G * T_px * G^-1.
      const Similarity2d corr =
          SimilarityFromMatrix(g_ * MatrixFromSimilarity(icp->transform) * g_inv_);
      if ((corr.Apply(centre) - centre).norm() > options_.max_correction_m ||
          std::abs(std::log(corr.scale)) > 0.2) {
        why = "implausible ICP correction";
        continue;
      }
      const Correction c = CorrectionOf(corr, cell.z_ref_m);
      HELIMAP_ASSIGN_OR_RETURN(Scored again, Score(k, c, MovedLandmarks(k, c)));
      HLOG(DEBUG) << "region " << rr.order << ": " << rr.ransac_inliers << " RANSAC inliers, ICP "
                  << icp->iterations << " iterations, rms " << icp->rms << " px, "
                  << icp->pairs_used << " pairs, score " << s.score << " -> "
                  << (again.scored ? again.score : -1.0);
      if (again.scored && again.score > best_score) {
        best_score = again.score;
        best_px = icp->transform;
      }
    }
    if (!best_px) {
      rr.note = why;
      continue;
    }
    rr.score_icp = best_score;
    if (best_score < options_.pass_threshold) {
      char buf[160];
      std::snprintf(buf, sizeof(buf),
                    "unverified: the best ICP correction scores %.3f < %.3f, not applied",
                    best_score, options_.pass_threshold);
      rr.note = buf;
      continue;
    }
    const Similarity2d corr = SimilarityFromMatrix(g_ * MatrixFromSimilarity(*best_px) * g_inv_);
    last_verified_px = *best_px;
    cell.verified = true;
    cell.correction = CorrectionOf(corr, cell.z_ref_m);
    rr.refined = true;
    rr.passed = true;
    rr.score_after = best_score;
    rr.correction = corr;
    rr.regions_corrected = 1;
    ++report->num_refined;
  }
  return Status::Ok();
}

// The similarity fitted to the corrections of `members` (each region weighted equally, up to 256
// of its landmarks), and the largest RMS distance, orbital pixels, between where it and a
// member's own correction put that member's landmarks.
Status OrbitalChecker::FitCluster(const std::vector<int>& members, Correction* out,
                                  double* worst_px) const {
  *worst_px = 0.0;
  bool all_identity = true;
  for (int k : members) all_identity = all_identity && cells_[k].correction.IsIdentity();
  if (all_identity) {
    *out = Correction();
    return Status::Ok();
  }
  std::vector<Eigen::Vector2d> src, dst;
  std::vector<double> w;
  double z_ref = 0.0;
  for (int k : members) {
    const std::vector<int>& lms = plan_.landmarks[k];
    const size_t stride = std::max<size_t>(1, lms.size() / 256);
    const size_t n = (lms.size() + stride - 1) / stride;
    for (size_t j = 0; j < lms.size(); j += stride) {
      src.push_back(landmark_xy0_[lms[j]]);
      dst.push_back(cells_[k].correction.Apply(landmark_xy0_[lms[j]]));
      w.push_back(1.0 / static_cast<double>(n));
    }
    z_ref += cells_[k].z_ref_m / static_cast<double>(members.size());
  }
  HELIMAP_ASSIGN_OR_RETURN(Similarity2d s, UmeyamaSimilarity2d(src, dst, w, true));
  *out = CorrectionOf(s, z_ref);
  for (int k : members) {
    double sum = 0.0;
    int n = 0;
    for (int i : plan_.landmarks[k]) {
      sum += (out->Apply(landmark_xy0_[i]) - cells_[k].correction.Apply(landmark_xy0_[i]))
                 .squaredNorm();
      ++n;
    }
    *worst_px = std::max(*worst_px, std::sqrt(sum / std::max(1, n)) / gsd_);
  }
  return Status::Ok();
}

// Pass 3: verified regions (identity for those that passed as they were) are grouped, in visiting
// order, with the first group whose one similarity reproduces every member's correction within
// agree_tolerance_px; each group's similarity is re-verified on its members (a member that no
// longer passes under it leaves the group with its own correction). The map is then corrected by
// one similarity per group: a single group moves the whole map rigidly.
Status OrbitalChecker::ClusterCorrections(OrbitalCheckReport* report) {
  for (int k : plan_.order) {
    if (!cells_[k].verified) continue;
    bool joined = false;
    for (size_t c = 0; c < clusters_.size() && !joined; ++c) {
      std::vector<int> trial = members_[c];
      trial.push_back(k);
      Correction fit;
      double worst_px = 0.0;
      HELIMAP_RETURN_IF_ERROR(FitCluster(trial, &fit, &worst_px));
      if (worst_px > options_.agree_tolerance_px) continue;
      members_[c] = trial;
      clusters_[c] = fit;
      joined = true;
    }
    if (!joined) {
      clusters_.push_back(cells_[k].correction);
      members_.push_back({k});
    }
  }
  // Re-verification under the group's similarity. A region that passed as it was and fails
  // under it keeps the identity (a group of its own); a refined region whose own correction
  // passed but fails under its group's becomes unverified (its evidence is marginal).
  const size_t formed = clusters_.size();
  for (size_t c = 0; c < formed; ++c) {
    if (clusters_[c].IsIdentity()) continue;
    for (int round = 0; round < 3 && members_[c].size() > 1; ++round) {
      std::vector<int> keep;
      const Correction fit = clusters_[c];
      for (int k : members_[c]) {
        RegionState& cell = cells_[k];
        RegionReport& rr = report->regions[cell.report];
        HELIMAP_ASSIGN_OR_RETURN(Scored s, Score(k, fit, MovedLandmarks(k, fit)));
        rr.score_after = s.scored ? s.score : 0.0;
        if (s.scored && s.score >= options_.pass_threshold) {
          keep.push_back(k);
          continue;
        }
        if (!rr.refined) {
          clusters_.push_back(Correction());
          members_.push_back({k});
          rr.score_after = rr.score_before;
          continue;
        }
        char buf[200];
        std::snprintf(buf, sizeof(buf),
                      "unverified: its ICP correction scores %.3f but the similarity of the "
                      "corrections agreeing with it %.3f < %.3f; not applied",
                      rr.score_icp, rr.score_after, options_.pass_threshold);
        rr.note = buf;
        rr.refined = false;
        rr.passed = false;
        --report->num_refined;
        rr.correction = Similarity2d();
        rr.score_after = rr.score_before;
        cell.verified = false;
        cell.correction = Correction();
      }
      if (keep.size() == members_[c].size()) break;
      members_[c] = keep;
      double worst_px = 0.0;
      if (!keep.empty()) HELIMAP_RETURN_IF_ERROR(FitCluster(keep, &clusters_[c], &worst_px));
    }
  }
  // Drop emptied groups; number the rest.
  std::vector<Correction> corrections;
  std::vector<std::vector<int>> members;
  for (size_t c = 0; c < clusters_.size(); ++c) {
    if (members_[c].empty()) continue;
    corrections.push_back(clusters_[c]);
    members.push_back(members_[c]);
  }
  clusters_ = std::move(corrections);
  members_ = std::move(members);
  for (size_t c = 0; c < clusters_.size(); ++c) {
    for (int k : members_[c]) {
      cells_[k].cluster = static_cast<int>(c);
      RegionReport& rr = report->regions[cells_[k].report];
      rr.group = static_cast<int>(c);
      if (members_[c].size() == 1) rr.score_after = rr.refined ? rr.score_icp : rr.score_before;
      rr.correction = SimilarityFromMatrix(clusters_[c].xy);
    }
    OrbitalCheckReport::Group group;
    group.correction = SimilarityFromMatrix(clusters_[c].xy);
    group.num_regions = static_cast<int>(members_[c].size());
    report->groups.push_back(group);
  }
  return Status::Ok();
}

// Pass 4: applies the groups' similarities to the package. Measured (tests/geomatch/
// orbital_noharm, docs/geomatch.md): non-rigid changes made on partial evidence (some scored
// regions left unverified, or several groups within a rigid map) moved the cameras away from the
// truth on 9 of 20 oracle cases, and even with every scored region passing afterwards, 1 of 10
// segment drifts (a region that passed as it was held part of the drifted segment); a rigid
// motion of the whole map never does. So by default the main group's similarity (most regions;
// ties: the identity, then most landmarks) moves the whole map rigidly, the other groups'
// corrections dropped. With options.piecewise, several groups are applied region by region
// (Propagate()) when afterwards the regions that do not pass hold at most 10 % of the scored
// landmarks; otherwise that is undone.
Status OrbitalChecker::ApplyCorrections(OrbitalCheckReport* report) {
  bool any = false;
  for (const Correction& c : clusters_) any = any || !c.IsIdentity();
  if (!any) return Status::Ok();
  if (options_.piecewise && (clusters_.size() > 1 || !options_.propagate)) {
    const std::vector<featuredb::Landmark> saved_landmarks = package_->landmarks;
    const std::vector<featuredb::MapImage> saved_images = package_->images;
    const OrbitalCheckReport saved_report = *report;
    report->correction_mode = "per_group";
    HELIMAP_RETURN_IF_ERROR(Propagate(report));
    // Regions left unverified may hold at most kMaxUnverifiedShare of the scored regions'
    // landmarks (a strip past a grid line with 20 features scores noise: 1674 of 21700 landmarks
    // in orbital_e2e at 8 cm/px).
    constexpr double kMaxUnverifiedShare = 0.1;
    size_t scored = 0, unverified = 0;
    for (const RegionReport& r : report->regions) {
      if (!r.scored) continue;
      scored += r.num_landmarks;
      if (!r.passed) unverified += r.num_landmarks;
    }
    if (unverified <= kMaxUnverifiedShare * scored || !options_.propagate) return Status::Ok();
    HLOG(INFO) << "orbital check: per-group corrections leave regions unverified; applying the "
                  "main group's similarity to the whole map instead";
    package_->landmarks = saved_landmarks;
    package_->images = saved_images;
    *report = saved_report;
  }
  int main = 0;
  auto landmarks_of = [&](int c) {
    size_t n = 0;
    for (int k : members_[c]) n += plan_.landmarks[k].size();
    return n;
  };
  for (int c = 1; c < static_cast<int>(clusters_.size()); ++c) {
    const auto key = [&](int g) {
      return std::make_tuple(members_[g].size(), clusters_[g].IsIdentity(), landmarks_of(g));
    };
    if (key(c) > key(main)) main = c;
  }
  return ApplyRigid(main, report);
}

// The whole map moved by group `main`'s similarity; every region outside the group is re-scored.
Status OrbitalChecker::ApplyRigid(int main, OrbitalCheckReport* report) {
  const Correction& g = clusters_[main];
  if (!g.IsIdentity()) {
    std::vector<int> images(package_->images.size()), landmarks(package_->landmarks.size());
    for (size_t i = 0; i < images.size(); ++i) images[i] = static_cast<int>(i);
    for (size_t i = 0; i < landmarks.size(); ++i) landmarks[i] = static_cast<int>(i);
    Apply(g, images, landmarks);
    report->corrected = true;
    report->correction_mode = "rigid";
  }
  for (int k : plan_.order) {
    RegionState& cell = cells_[k];
    if (cell.report < 0) continue;
    RegionReport& rr = report->regions[cell.report];
    if (cell.verified && cell.cluster == main) {
      rr.status = rr.refined ? RegionStatus::kCorrected : RegionStatus::kPassed;
      continue;
    }
    if (cell.verified) {  // Another group's: its correction is not applied.
      cell.verified = false;
      rr.group = -1;
      if (rr.refined) {
        rr.refined = false;
        --report->num_refined;
        char buf[160];
        std::snprintf(buf, sizeof(buf),
                      "its ICP correction scores %.3f but disagrees with the main group's; not "
                      "applied",
                      rr.score_icp);
        rr.note = buf;
      }
    }
    rr.correction = SimilarityFromMatrix(g.xy);
    if (!g.IsIdentity()) {
      rr.propagated = true;
      rr.propagated_landmarks = static_cast<int>(plan_.landmarks[k].size());
      rr.propagated_images = static_cast<int>(plan_.images[k].size());
      ++report->num_propagated;
      rr.note += std::string(rr.note.empty() ? "" : "; ") + "moved with the whole map";
    }
    if (!rr.scored) continue;
    rr.score_after = rr.score_before;
    if (!g.IsIdentity()) {
      HELIMAP_ASSIGN_OR_RETURN(Scored s, Score(k, g, CurrentLandmarks(k)));
      rr.score_after = s.scored ? s.score : 0.0;
    }
    rr.passed = rr.score_after >= options_.pass_threshold;
    rr.status = !rr.passed       ? RegionStatus::kUnverified
                : g.IsIdentity() ? RegionStatus::kPassed
                                 : RegionStatus::kCorrected;
  }
  return Status::Ok();
}

// Several groups: each verified region takes its group's similarity; then (options.propagate)
// every landmark and camera of a region without evidence of its own takes the similarity of the
// group of the nearest verified landmark, nearest in the map before the check (a Voronoi
// partition by verified landmarks: drift is spatially coherent, so a strip that the drift pushed
// past a grid line belongs with the region it was pushed out of, and a step stays a step). Such a
// region keeps the moved geometry only when it then passes, or cannot be scored at all (judged
// on the extent of its own landmarks, which no longer lie in its grid box once moved back), or
// when its score there does not fall (then it counts as unverified); otherwise it is restored.
Status OrbitalChecker::Propagate(OrbitalCheckReport* report) {
  std::vector<Eigen::Vector2d> sources;
  std::vector<int> source_group;
  for (int k : plan_.order) {
    const RegionState& cell = cells_[k];
    if (!cell.verified) continue;
    const Correction& c = clusters_[cell.cluster];
    if (!c.IsIdentity()) {
      Apply(c, plan_.images[k], plan_.landmarks[k]);
      report->corrected = true;
    }
    RegionReport& rr = report->regions[cell.report];
    rr.status = rr.refined ? RegionStatus::kCorrected : RegionStatus::kPassed;
    for (int i : plan_.landmarks[k]) {
      sources.push_back(landmark_xy0_[i]);
      source_group.push_back(cell.cluster);
    }
  }
  if (!options_.propagate || sources.empty()) return Status::Ok();
  const NearestPointGrid grid(sources, landmark_xy0_, image_xy0_);
  auto extent = [&](int k) {
    std::array<double, 4> b = {1e300, 1e300, -1e300, -1e300};
    for (int i : plan_.landmarks[k]) {
      const auto& p = package_->landmarks[i].position;
      b = {std::min(b[0], p[0]), std::min(b[1], p[1]), std::max(b[2], p[0]), std::max(b[3], p[1])};
    }
    return b;
  };
  for (int k : plan_.order) {
    const RegionState& cell = cells_[k];
    if (cell.verified || cell.report < 0) continue;
    RegionReport& rr = report->regions[cell.report];
    std::map<int, std::pair<std::vector<int>, std::vector<int>>> by_group;  // imgs, lms.
    for (int i : plan_.landmarks[k]) {
      const int c = source_group[grid.Nearest(landmark_xy0_[i])];
      if (!clusters_[c].IsIdentity()) by_group[c].second.push_back(i);
    }
    for (int i : plan_.images[k]) {
      const int c = source_group[grid.Nearest(image_xy0_[i])];
      if (!clusters_[c].IsIdentity()) by_group[c].first.push_back(i);
    }
    if (by_group.empty()) continue;
    const std::array<double, 4> extent_before = extent(k);
    std::optional<Scored> before;
    if (!plan_.landmarks[k].empty()) {
      HELIMAP_ASSIGN_OR_RETURN(before, Score(k, Correction(), CurrentLandmarks(k), &extent_before));
    }
    std::vector<std::array<double, 3>> saved_positions;
    std::vector<featuredb::MapImage> saved_images;
    for (int i : plan_.landmarks[k]) saved_positions.push_back(package_->landmarks[i].position);
    for (int i : plan_.images[k]) saved_images.push_back(package_->images[i]);
    int dominant = -1, moved_landmarks = 0, moved_images = 0;
    size_t most = 0;
    for (const auto& [c, ps] : by_group) {
      Apply(clusters_[c], ps.first, ps.second);
      moved_images += static_cast<int>(ps.first.size());
      moved_landmarks += static_cast<int>(ps.second.size());
      if (dominant < 0 || ps.second.size() > most) {
        dominant = c;
        most = ps.second.size();
      }
    }
    const std::array<double, 4> extent_after = extent(k);
    HELIMAP_ASSIGN_OR_RETURN(Scored again,
                             Score(k, clusters_[dominant], CurrentLandmarks(k), &extent_after));
    HLOG(DEBUG) << "region " << rr.order << ": propagated correction scores "
                << (again.scored ? again.score : -1.0);
    const bool passes = again.scored && again.score >= options_.pass_threshold;
    // Propagated from verified regions: kept unless the region's own score falls (a strip of
    // few features scores noise; it is then counted unverified, ApplyCorrections() weighs it).
    const bool fell = before && before->scored && (!again.scored || again.score < before->score);
    if (again.scored && !passes && fell) {
      for (size_t j = 0; j < plan_.landmarks[k].size(); ++j) {
        package_->landmarks[plan_.landmarks[k][j]].position = saved_positions[j];
      }
      for (size_t j = 0; j < plan_.images[k].size(); ++j) {
        package_->images[plan_.images[k][j]] = saved_images[j];
      }
      rr.note += std::string(rr.note.empty() ? "" : "; ") +
                 "nearest verified correction not kept: the region does not pass with it";
      if (!rr.scored && before && before->scored) {
        rr.scored = true;
        rr.score_before = rr.score_icp = rr.score_after = before->score;
        rr.passed = before->score >= options_.pass_threshold;
        rr.status = rr.passed ? RegionStatus::kPassed : RegionStatus::kUnverified;
        rr.note += "; scored on its landmarks' extent";
      }
      continue;
    }
    report->corrected = true;
    if (passes) {
      // Reported on the landmarks' extent, before and after.
      rr.score_before = before && before->scored ? before->score : 0.0;
      if (!rr.scored) rr.score_icp = rr.score_before;
      rr.note += std::string(rr.note.empty() ? "" : "; ") + "scored on its landmarks' extent";
      rr.scored = true;
      rr.score_after = again.score;
      rr.passed = true;
    }
    if (again.scored && !passes) {
      rr.scored = true;
      rr.score_before = before && before->scored ? before->score : 0.0;
      rr.score_after = again.score;
      rr.passed = false;
    }
    rr.status = passes                    ? RegionStatus::kCorrected
                : again.scored && !passes ? RegionStatus::kUnverified
                                          : RegionStatus::kPropagated;
    rr.propagated = true;
    rr.propagated_landmarks = moved_landmarks;
    rr.propagated_images = moved_images;
    rr.correction = SimilarityFromMatrix(clusters_[dominant].xy);
    ++report->num_propagated;
  }
  return Status::Ok();
}

// Pass 5: the counts and the map's verdict.
void OrbitalChecker::Summarize(OrbitalCheckReport* report) const {
  report->num_scored = report->num_passed = report->num_unverified = 0;
  bool lost = false;  // A region that passed before the check fails after it.
  for (const RegionReport& r : report->regions) {
    if (!r.scored) continue;
    ++report->num_scored;
    if (r.passed) ++report->num_passed;
    if (!r.passed) ++report->num_unverified;
    if (r.score_before >= options_.pass_threshold && !r.passed) lost = true;
  }
  report->verdict = report->num_scored > 0 && report->num_unverified == 0 ? MapVerdict::kPassed
                                                                          : MapVerdict::kUnverified;
  report->improved = report->corrected && report->num_passed > report->num_passed_before && !lost;
}

}  // namespace

Expected<OrbitalCheckReport> CheckOrbital(featuredb::MapPackage* package, const cv::Mat& orbital,
                                          const MapGeoref& orbital_georef,
                                          const OrbitalCheckOptions& options,
                                          const MapOrthophoto* ortho) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  HELIMAP_RETURN_IF_ERROR(features::CheckSupportedImage(orbital).WithContext("orbital image"));
  HELIMAP_ASSIGN_OR_RETURN(RegionPlan plan, PlanRegions(*package, options));
  OrbitalCheckReport report;
  report.pass_threshold = options.pass_threshold;
  report.roi_width_m = plan.roi_width_m;
  report.roi_height_m = plan.roi_height_m;
  HELIMAP_ASSIGN_OR_RETURN(report.frame, OrbitalWorldFromMap(*package, orbital_georef));
  if (report.frame.geodetic) {
    HLOG(INFO) << "map frame -> orbital frame through geodetic coordinates (affine fit rms "
               << report.frame.fit_rms_m << " m)";
  } else if (package->geo_frame.has_geo != orbital_georef.geo_origin.has_value()) {
    HLOG(WARNING) << "only one of the package and the orbital image is geo-referenced; taking the "
                     "map frame to be the orbital image's world frame";
  }
  // From here on the orbital image is described in the map frame: map_from_pixel =
  // map_from_world * world_from_pixel, so that everything below works in map metres.
  MapGeoref georef = orbital_georef;
  {
    const auto& m = report.frame.world_from_map;
    const cv::Matx33d map_from_world =
        cv::Matx33d(m[0], m[1], m[2], m[3], m[4], m[5], 0, 0, 1).inv();
    const cv::Matx33d c = map_from_world * GeorefMatrix(orbital_georef);
    georef.world_from_pixel = {c(0, 0), c(0, 1), c(0, 2), c(1, 0), c(1, 1), c(1, 2)};
  }
  OrbitalChecker checker(package, orbital, georef, options, ortho, std::move(plan));
  HELIMAP_RETURN_IF_ERROR(checker.Init());
  HELIMAP_RETURN_IF_ERROR(checker.ScoreRegions(&report));
  for (const RegionReport& r : report.regions) report.num_passed_before += r.passed ? 1 : 0;
  if (options.refine) {
    HELIMAP_RETURN_IF_ERROR(checker.RefineRegions(&report));
    HELIMAP_RETURN_IF_ERROR(checker.ClusterCorrections(&report));
    HELIMAP_RETURN_IF_ERROR(checker.ApplyCorrections(&report));
  }
  checker.Summarize(&report);
  return report;
}

}  // namespace helimap::geomatch
