#include "geomatch/orbital_check.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "base/logging.h"
#include "features/matcher.h"
#include "geomatch/graph_match.h"

namespace helimap::geomatch {
namespace {

Eigen::Vector3d CameraCentre(const featuredb::MapImage& im) {
  const Eigen::Quaterniond q(im.cam_from_map_q[0], im.cam_from_map_q[1], im.cam_from_map_q[2],
                             im.cam_from_map_q[3]);
  const Eigen::Vector3d t(im.cam_from_map_t[0], im.cam_from_map_t[1], im.cam_from_map_t[2]);
  return -(q.conjugate() * t);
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
  if (!(ransac_threshold_px > 0.0)) return bad("ransac_threshold_px", "> 0");
  if (min_ransac_inliers < 3) return bad("min_ransac_inliers", ">= 3");
  if (!(max_correction_m > 0.0)) return bad("max_correction_m", "> 0");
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
        const double depth = CameraCentre(im).z() - ground_z;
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
    const Eigen::Vector3d c = CameraCentre(package.images[i]);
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

void ApplyCorrection(const Similarity2d& c, double z_ref_m, const std::vector<int>& image_indices,
                     const std::vector<int>& landmark_indices, featuredb::MapPackage* package) {
  for (int i : landmark_indices) {
    auto& p = package->landmarks[i].position;
    const Eigen::Vector2d xy = c.Apply(Eigen::Vector2d(p[0], p[1]));
    p = {xy.x(), xy.y(), z_ref_m + c.scale * (p[2] - z_ref_m)};
  }
  const Eigen::Quaterniond rz(Eigen::AngleAxisd(c.angle_rad, Eigen::Vector3d::UnitZ()));
  for (int i : image_indices) {
    featuredb::MapImage& im = package->images[i];
    const Eigen::Vector3d centre = CameraCentre(im);
    const Eigen::Vector2d xy = c.Apply(centre.head<2>());
    const Eigen::Vector3d moved(xy.x(), xy.y(), z_ref_m + c.scale * (centre.z() - z_ref_m));
    // x_cam = R (x - c) = R Rz^T (x' - c') for x' = Rz x (+ scale and shift).
    Eigen::Quaterniond q(im.cam_from_map_q[0], im.cam_from_map_q[1], im.cam_from_map_q[2],
                         im.cam_from_map_q[3]);
    q = (q * rz.conjugate()).normalized();
    const Eigen::Vector3d t = -(q * moved);
    im.cam_from_map_q = {q.w(), q.x(), q.y(), q.z()};
    im.cam_from_map_t = {t.x(), t.y(), t.z()};
  }
}

cv::Mat RenderLandmarksTopDown(const featuredb::MapPackage& package,
                               const std::vector<int>& landmark_indices, const MapGeoref& georef,
                               const cv::Rect& window, cv::Mat* coverage) {
  cv::Mat sum(window.size(), CV_32FC3, cv::Scalar::all(0));
  cv::Mat count(window.size(), CV_32F, cv::Scalar(0));
  for (int i : landmark_indices) {
    const featuredb::Landmark& l = package.landmarks[i];
    cv::Point2d px;
    if (!georef.PixelFromWorld({l.position[0], l.position[1]}, &px)) continue;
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

Expected<OrbitalCheckReport> CheckOrbital(featuredb::MapPackage* package, const cv::Mat& orbital,
                                          const MapGeoref& georef,
                                          const OrbitalCheckOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  HELIMAP_RETURN_IF_ERROR(features::CheckSupportedImage(orbital).WithContext("orbital image"));
  HELIMAP_ASSIGN_OR_RETURN(RegionPlan plan, PlanRegions(*package, options));
  OrbitalCheckReport report;
  report.roi_width_m = plan.roi_width_m;
  report.roi_height_m = plan.roi_height_m;
  const cv::Rect orbital_rect(0, 0, orbital.cols, orbital.rows);
  const double gsd = georef.GsdM();
  const cv::Matx33d g = GeorefMatrix(georef);
  const cv::Matx33d g_inv = g.inv();

  // The orbital window (pixels) of cell k: its box plus the margin.
  auto window_of = [&](int k) {
    const int c = k % plan.cols, r = k / plan.cols;
    const double bx0 = plan.origin_x_m + c * plan.roi_width_m - options.margin_m;
    const double by0 = plan.origin_y_m + r * plan.roi_height_m - options.margin_m;
    const double bx1 = bx0 + plan.roi_width_m + 2 * options.margin_m;
    const double by1 = by0 + plan.roi_height_m + 2 * options.margin_m;
    double u0 = 1e300, v0 = 1e300, u1 = -1e300, v1 = -1e300;
    for (double x : {bx0, bx1}) {
      for (double y : {by0, by1}) {
        cv::Point2d p;
        georef.PixelFromWorld({x, y}, &p);
        u0 = std::min(u0, p.x);
        v0 = std::min(v0, p.y);
        u1 = std::max(u1, p.x);
        v1 = std::max(v1, p.y);
      }
    }
    cv::Rect w(static_cast<int>(std::floor(u0)), static_cast<int>(std::floor(v0)),
               static_cast<int>(std::ceil(u1 - u0)), static_cast<int>(std::ceil(v1 - v0)));
    return w & orbital_rect;
  };

  auto score_cell = [&](int k) -> Expected<Scored> {
    Scored s;
    const cv::Rect win = window_of(k);
    if (win.width < 16 || win.height < 16) {
      s.note = "region outside the orbital image";
      return s;
    }
    cv::Mat coverage;
    const cv::Mat render =
        RenderLandmarksTopDown(*package, plan.landmarks[k], georef, win, &coverage);
    cv::Mat mask;
    cv::erode(coverage, mask, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(7, 7)));
    if (cv::countNonZero(mask) < 64) {
      s.note = "landmarks cover too little of the orbital image";
      return s;
    }
    HELIMAP_ASSIGN_OR_RETURN(s.map, Detect(render, mask, win.tl(), options));
    HELIMAP_ASSIGN_OR_RETURN(s.orbital, Detect(orbital(win), mask, win.tl(), options));
    if (static_cast<int>(s.map.points.size()) < options.min_features ||
        static_cast<int>(s.orbital.points.size()) < options.min_features) {
      s.note = "too few features (map " + std::to_string(s.map.points.size()) + ", orbital " +
               std::to_string(s.orbital.points.size()) + ")";
      return s;
    }
    s.scored = true;
    s.score = MstSimilarity(s.map.points, s.map.strength, s.orbital.points, s.orbital.strength,
                            options.edge_tolerance_px);
    return s;
  };

  int last_passed = -1;  // Position in plan.order.
  for (size_t pos = 0; pos < plan.order.size(); ++pos) {
    const int k = plan.order[pos];
    RegionReport rr;
    rr.order = static_cast<int>(pos);
    rr.col = k % plan.cols;
    rr.row = k / plan.cols;
    rr.box_m = {plan.origin_x_m + rr.col * plan.roi_width_m,
                plan.origin_y_m + rr.row * plan.roi_height_m,
                plan.origin_x_m + (rr.col + 1) * plan.roi_width_m,
                plan.origin_y_m + (rr.row + 1) * plan.roi_height_m};
    rr.num_landmarks = static_cast<int>(plan.landmarks[k].size());
    rr.num_images = static_cast<int>(plan.images[k].size());
    if (rr.num_landmarks < options.min_landmarks) {
      rr.note = "too few landmarks";
      report.regions.push_back(rr);
      continue;
    }
    HELIMAP_ASSIGN_OR_RETURN(Scored s, score_cell(k));
    rr.orbital_features = static_cast<int>(s.orbital.points.size());
    rr.map_features = static_cast<int>(s.map.points.size());
    if (!s.scored) {
      rr.note = s.note;
      report.regions.push_back(rr);
      continue;
    }
    rr.scored = true;
    ++report.num_scored;
    rr.score_before = rr.score_after = s.score;
    rr.passed = s.score >= options.pass_threshold;
    if (!rr.passed && options.refine) {
      // Initial alignment from descriptor matches, then robust ICP on the feature positions.
      Similarity2d initial;
      features::MatcherOptions mo;
      mo.algorithm = features::MatchAlgorithm::kBruteForce;
      mo.ratio_test = true;
      mo.ratio = 0.85;
      auto matcher = features::Matcher::Build(s.orbital.descriptors,
                                              s.orbital.descriptors.type() == CV_32F
                                                  ? features::DescriptorType::kFloat32
                                                  : features::DescriptorType::kUint8,
                                              mo);
      if (matcher.ok()) {
        auto matches = matcher->Match(s.map.descriptors);
        if (matches.ok() && static_cast<int>(matches->size()) >= options.min_ransac_inliers) {
          std::vector<cv::Point2f> src, dst;
          for (const cv::DMatch& m : *matches) {
            src.emplace_back(s.map.points[m.queryIdx].x(), s.map.points[m.queryIdx].y());
            dst.emplace_back(s.orbital.points[m.trainIdx].x(), s.orbital.points[m.trainIdx].y());
          }
          cv::Mat inliers;
          const cv::Mat a = cv::estimateAffinePartial2D(src, dst, inliers, cv::RANSAC,
                                                        options.ransac_threshold_px, 5000, 0.999);
          if (!a.empty() && cv::countNonZero(inliers) >= options.min_ransac_inliers) {
            cv::Matx33d m3(a.at<double>(0, 0), a.at<double>(0, 1), a.at<double>(0, 2),
                           a.at<double>(1, 0), a.at<double>(1, 1), a.at<double>(1, 2), 0, 0, 1);
            initial = SimilarityFromMatrix(m3);
          }
        }
      }
      auto icp = RobustIcp2d(s.map.points, s.orbital.points, initial, options.icp);
      if (!icp.ok()) {
        rr.note = "ICP failed: " + icp.status().message();
      } else {
        // Pixel-space correction to the map frame: C_map = G * T_px * G^-1.
        const cv::Matx33d c_map = g * MatrixFromSimilarity(icp->transform) * g_inv;
        const Similarity2d corr = SimilarityFromMatrix(c_map);
        const Eigen::Vector2d centre(0.5 * (rr.box_m[0] + rr.box_m[2]),
                                     0.5 * (rr.box_m[1] + rr.box_m[3]));
        if ((corr.Apply(centre) - centre).norm() > options.max_correction_m ||
            std::abs(std::log(corr.scale)) > 0.2) {
          rr.note = "refinement rejected: implausible correction";
        } else {
          std::vector<int> imgs, lms;
          for (size_t p = static_cast<size_t>(last_passed + 1); p <= pos; ++p) {
            const int kk = plan.order[p];
            imgs.insert(imgs.end(), plan.images[kk].begin(), plan.images[kk].end());
            lms.insert(lms.end(), plan.landmarks[kk].begin(), plan.landmarks[kk].end());
            ++rr.regions_corrected;
          }
          double z_ref = 0.0;
          for (int i : plan.landmarks[k]) z_ref += package->landmarks[i].position[2];
          z_ref /= plan.landmarks[k].size();
          ApplyCorrection(corr, z_ref, imgs, lms, package);
          rr.refined = true;
          rr.correction = corr;
          ++report.num_refined;
          HELIMAP_ASSIGN_OR_RETURN(Scored again, score_cell(k));
          rr.score_after = again.scored ? again.score : 0.0;
          rr.passed = again.scored && again.score >= options.pass_threshold;
          HLOG(DEBUG) << "region " << pos << ": ICP " << icp->iterations << " iterations, rms "
                      << icp->rms << " px, " << icp->pairs_used << " pairs, gsd " << gsd;
        }
      }
    }
    if (rr.passed) {
      ++report.num_passed;
      last_passed = static_cast<int>(pos);
    }
    report.regions.push_back(rr);
  }
  return report;
}

std::string FormatReport(const OrbitalCheckReport& report) {
  std::string out;
  char buf[400];
  std::snprintf(buf, sizeof(buf),
                "regions of %.2f x %.2f m; scored %d, passed %d, refined %d\n"
                "order cell   landmarks feat(map/orb) before  after refined passed  correction "
                "(dx_m, dy_m, rot_deg, scale)\n",
                report.roi_width_m, report.roi_height_m, report.num_scored, report.num_passed,
                report.num_refined);
  out += buf;
  for (const RegionReport& r : report.regions) {
    std::snprintf(buf, sizeof(buf), "%5d %2d,%-2d %9d %6d/%-6d %6.3f %6.3f %7s %6s  ", r.order,
                  r.col, r.row, r.num_landmarks, r.map_features, r.orbital_features, r.score_before,
                  r.score_after, r.refined ? "yes" : "no", r.passed ? "yes" : "no");
    out += buf;
    if (r.refined) {
      std::snprintf(buf, sizeof(buf), "(%.3f, %.3f, %.3f, %.4f) over %d region(s)",
                    r.correction.t.x(), r.correction.t.y(), r.correction.angle_rad * 180.0 / M_PI,
                    r.correction.scale, r.regions_corrected);
      out += buf;
    }
    if (!r.note.empty()) out += (r.refined ? "; " : "") + r.note;
    out += "\n";
  }
  return out;
}

}  // namespace helimap::geomatch
