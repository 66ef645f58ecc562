#include "tiler/orthomosaic.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <list>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <unordered_map>

#include "base/file_util.h"
#include "base/logging.h"
#include "tiler/camera_projection.h"
#include "tiler/elevation.h"

namespace helimap::tiler {

using featuredb::MapImage;
using featuredb::MapPackage;

Status OrthoOptions::Check() const {
  if (!(gsd_m >= 0)) return Status::InvalidArgument("OrthoOptions.gsd_m must be >= 0");
  if (block_px < 64) return Status::InvalidArgument("OrthoOptions.block_px must be >= 64");
  if (image_cache < 1) return Status::InvalidArgument("OrthoOptions.image_cache must be >= 1");
  if (!(feather_px >= 0)) return Status::InvalidArgument("OrthoOptions.feather_px must be >= 0");
  if (max_pixels <= 0) return Status::InvalidArgument("OrthoOptions.max_pixels must be > 0");
  return Status::Ok();
}

namespace {

Expected<PosedCamera> CameraOf(const MapPackage& package, const MapImage& image) {
  for (const auto& c : package.cameras) {
    if (c.camera_id == image.camera_id) {
      return PosedCamera::Create(c, image.cam_from_map_q, image.cam_from_map_t);
    }
  }
  return Status::NotFound("image '" + image.name + "': camera " + std::to_string(image.camera_id) +
                          " is not in the package");
}

// Intersects the ray through `pixel` with the DEM by fixed-point iteration on the height.
bool RayDem(const PosedCamera& cam, const featuredb::ElevationModel& dem,
            const Eigen::Vector2d& pixel, double z_start, Eigen::Vector3d* hit) {
  const Eigen::Vector3d d = cam.RayDirection(pixel);
  if (d.z() > -1e-6) return false;
  double z = z_start;
  Eigen::Vector3d p;
  for (int it = 0; it < 20; ++it) {
    const double t = (z - cam.centre().z()) / d.z();
    if (!(t > 0)) return false;
    p = cam.centre() + t * d;
    const double nz = ElevationAt(dem, p.x(), p.y());
    if (!std::isfinite(nz)) return false;
    if (std::abs(nz - z) < 1e-4) break;
    z = nz;
  }
  *hit = p;
  return true;
}

void DemRange(const featuredb::ElevationModel& dem, double* lo, double* hi) {
  *lo = std::numeric_limits<double>::infinity();
  *hi = -*lo;
  for (float h : dem.heights_m) {
    if (std::isfinite(h)) *lo = std::min(*lo, double(h)), *hi = std::max(*hi, double(h));
  }
  if (!std::isfinite(*lo)) *lo = *hi = 0;
}

// Footprint of an image on the DEM's height range: the border cast onto the planes at the lowest
// and highest DEM heights.
Box2 DemFootprint(const PosedCamera& cam, double z_lo, double z_hi) {
  Box2 box;
  const double w = cam.width(), h = cam.height();
  for (int k = 0; k <= 32; ++k) {
    const double s = k / 32.0;
    for (const Eigen::Vector2d& px : {Eigen::Vector2d(s * w, 0), Eigen::Vector2d(s * w, h),
                                      Eigen::Vector2d(0, s * h), Eigen::Vector2d(w, s * h)}) {
      const Eigen::Vector3d d = cam.RayDirection(px);
      if (d.z() > -1e-6) continue;
      for (double z : {z_lo, z_hi}) {
        const double t = (z - cam.centre().z()) / d.z();
        if (t > 0) box.Extend(cam.centre().x() + t * d.x(), cam.centre().y() + t * d.y());
      }
    }
  }
  return box;
}

}  // namespace

Expected<double> MedianAerialGsd(const MapPackage& package, const featuredb::ElevationModel& dem) {
  std::vector<double> gsd;
  double lo, hi;
  DemRange(dem, &lo, &hi);
  for (const MapImage& image : package.images) {
    HELIMAP_ASSIGN_OR_RETURN(PosedCamera cam, CameraOf(package, image));
    Eigen::Vector3d hit;
    const Eigen::Vector2d centre(cam.width() / 2.0, cam.height() / 2.0);
    if (!RayDem(cam, dem, centre, 0.5 * (lo + hi), &hit)) continue;
    const Eigen::Vector3d axis = cam.RayDirection(centre);
    gsd.push_back((hit - cam.centre()).dot(axis) / cam.focal_px());
  }
  if (gsd.empty()) {
    return Status::FailedPrecondition("orthomosaic: no image looks down at the elevation model");
  }
  std::nth_element(gsd.begin(), gsd.begin() + gsd.size() / 2, gsd.end());
  return gsd[gsd.size() / 2];
}

Expected<Orthomosaic> BuildOrthomosaic(const MapPackage& package,
                                       const featuredb::ElevationModel& dem,
                                       const std::string& image_dir, const OrthoOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  if (dem.num_cols == 0 || dem.num_rows == 0) {
    return Status::FailedPrecondition("orthomosaic: the elevation model is empty");
  }
  double gsd = options.gsd_m;
  if (gsd == 0) {
    HELIMAP_ASSIGN_OR_RETURN(gsd, MedianAerialGsd(package, dem));
    HLOG(INFO) << "orthomosaic: median aerial GSD " << gsd * 1000 << " mm/px";
  }
  Box2 region = options.region;
  if (region.empty()) {
    region = {dem.origin_x_m, dem.origin_y_m, dem.origin_x_m + (dem.num_cols - 1) * dem.cell_size_m,
              dem.origin_y_m + (dem.num_rows - 1) * dem.cell_size_m};
  }
  const double cols_d = std::ceil((region.max_x - region.min_x) / gsd);
  const double rows_d = std::ceil((region.max_y - region.min_y) / gsd);
  if (cols_d < 1 || rows_d < 1 || cols_d * rows_d > double(options.max_pixels)) {
    return Status::InvalidArgument(
        "orthomosaic: " + std::to_string(cols_d) + " x " + std::to_string(rows_d) +
        " pixels is outside (0, OrthoOptions.max_pixels]; raise the GSD");
  }
  Orthomosaic out;
  out.gsd_m = gsd;
  out.x0_m = region.min_x;
  out.y_top_m = region.max_y;
  const int cols = static_cast<int>(cols_d), rows = static_cast<int>(rows_d);
  out.bgr = cv::Mat(rows, cols, CV_8UC3, cv::Scalar::all(0));
  out.alpha = cv::Mat(rows, cols, CV_8U, cv::Scalar(0));

  double z_lo, z_hi;
  DemRange(dem, &z_lo, &z_hi);
  std::vector<PosedCamera> cams;
  std::vector<Box2> footprints;
  for (const MapImage& image : package.images) {
    HELIMAP_ASSIGN_OR_RETURN(PosedCamera cam, CameraOf(package, image));
    footprints.push_back(DemFootprint(cam, z_lo, z_hi));
    cams.push_back(cam);
  }
  std::list<std::pair<size_t, cv::Mat>> cache;  // Most recent first.
  const auto load = [&](size_t i) -> Expected<cv::Mat> {
    for (auto it = cache.begin(); it != cache.end(); ++it) {
      if (it->first == i) {
        cache.splice(cache.begin(), cache, it);
        return cache.front().second;
      }
    }
    const std::string path = image_dir + "/" + package.images[i].name;
    if (!PathExists(path)) {
      return Status::NotFound(path +
                              ": aerial image not found (give the image folder with --images)");
    }
    cv::Mat im = cv::imread(path, cv::IMREAD_COLOR);
    if (im.empty()) return Status::InvalidArgument(path + ": cannot decode the image");
    if (im.cols != cams[i].width() || im.rows != cams[i].height()) {
      return Status::InvalidArgument(path + ": " + std::to_string(im.cols) + "x" +
                                     std::to_string(im.rows) + " pixels, but its camera is " +
                                     std::to_string(cams[i].width()) + "x" +
                                     std::to_string(cams[i].height()));
    }
    cache.emplace_front(i, im);
    if (cache.size() > static_cast<size_t>(options.image_cache)) cache.pop_back();
    return im;
  };

  std::vector<bool> used(package.images.size(), false);
  const int bs = options.block_px;
  const int bx_count = (cols + bs - 1) / bs, by_count = (rows + bs - 1) / bs;
  Progress progress("orthomosaic: blocks", static_cast<long long>(bx_count) * by_count);
  cv::Mat ground_z;  // Per block DEM heights.
  for (int by = 0; by < by_count; ++by) {
    for (int bx = 0; bx < bx_count; ++bx) {
      const cv::Rect rect(bx * bs, by * bs, std::min(bs, cols - bx * bs),
                          std::min(bs, rows - by * bs));
      const Box2 block_box{out.x0_m + rect.x * gsd, out.y_top_m - (rect.y + rect.height) * gsd,
                           out.x0_m + (rect.x + rect.width) * gsd, out.y_top_m - rect.y * gsd};
      ground_z.create(rect.height, rect.width, CV_32F);
      for (int r = 0; r < rect.height; ++r) {
        float* z = ground_z.ptr<float>(r);
        const double y = out.y_top_m - (rect.y + r + 0.5) * gsd;
        for (int c = 0; c < rect.width; ++c) {
          z[c] = static_cast<float>(ElevationAt(dem, out.x0_m + (rect.x + c + 0.5) * gsd, y));
        }
      }
      cv::Mat sum(rect.height, rect.width, CV_32FC3, cv::Scalar::all(0));
      cv::Mat wsum(rect.height, rect.width, CV_32F, cv::Scalar(0));
      cv::Mat map_x(rect.height, rect.width, CV_32F), map_y(rect.height, rect.width, CV_32F);
      cv::Mat weight(rect.height, rect.width, CV_32F), warped;
      for (size_t i = 0; i < package.images.size(); ++i) {
        if (!footprints[i].Intersects(block_box)) continue;
        const PosedCamera& cam = cams[i];
        const double feather =
            options.feather_px > 0 ? options.feather_px : std::min(cam.width(), cam.height()) / 8.0;
        std::atomic<bool> any{false};
        cv::parallel_for_(cv::Range(0, rect.height), [&](const cv::Range& range) {
          for (int r = range.start; r < range.end; ++r) {
            const double y = out.y_top_m - (rect.y + r + 0.5) * gsd;
            float* mx = map_x.ptr<float>(r);
            float* my = map_y.ptr<float>(r);
            float* w = weight.ptr<float>(r);
            const float* z = ground_z.ptr<float>(r);
            for (int c = 0; c < rect.width; ++c) {
              Eigen::Vector2d px;
              w[c] = 0;
              mx[c] = my[c] = -1e4f;
              if (!std::isfinite(z[c]) ||
                  !cam.Project(Eigen::Vector3d(out.x0_m + (rect.x + c + 0.5) * gsd, y, z[c]),
                               &px)) {
                continue;
              }
              const double d =
                  std::min({px.x(), px.y(), cam.width() - px.x(), cam.height() - px.y()});
              if (d <= 0) continue;
              const double f = std::min(1.0, d / feather);
              w[c] = static_cast<float>(f * f);
              // COLMAP pixel (u, v) is OpenCV sample position (u - 0.5, v - 0.5).
              mx[c] = static_cast<float>(px.x() - 0.5);
              my[c] = static_cast<float>(px.y() - 0.5);
              any = true;
            }
          }
        });
        if (!any) continue;
        HELIMAP_ASSIGN_OR_RETURN(cv::Mat im, load(i));
        used[i] = true;
        cv::remap(im, warped, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
        for (int r = 0; r < rect.height; ++r) {
          const cv::Vec3b* src = warped.ptr<cv::Vec3b>(r);
          const float* w = weight.ptr<float>(r);
          cv::Vec3f* s = sum.ptr<cv::Vec3f>(r);
          float* ws = wsum.ptr<float>(r);
          for (int c = 0; c < rect.width; ++c) {
            if (w[c] <= 0) continue;
            s[c] += cv::Vec3f(src[c][0], src[c][1], src[c][2]) * w[c];
            ws[c] += w[c];
          }
        }
      }
      for (int r = 0; r < rect.height; ++r) {
        const cv::Vec3f* s = sum.ptr<cv::Vec3f>(r);
        const float* ws = wsum.ptr<float>(r);
        cv::Vec3b* o = out.bgr.ptr<cv::Vec3b>(rect.y + r) + rect.x;
        uint8_t* a = out.alpha.ptr<uint8_t>(rect.y + r) + rect.x;
        for (int c = 0; c < rect.width; ++c) {
          if (ws[c] <= 1e-6f) continue;
          const cv::Vec3f v = s[c] / ws[c];
          o[c] = cv::Vec3b(cv::saturate_cast<uint8_t>(v[0]), cv::saturate_cast<uint8_t>(v[1]),
                           cv::saturate_cast<uint8_t>(v[2]));
          a[c] = 255;
        }
      }
      progress.Increment();
    }
  }
  out.images_used = static_cast<size_t>(std::count(used.begin(), used.end(), true));
  if (out.images_used == 0) {
    return Status::FailedPrecondition("orthomosaic: no aerial image covers the region");
  }
  return out;
}

Orthomosaic CropOrthomosaic(const Orthomosaic& m, const Box2& box) {
  Orthomosaic out;
  out.gsd_m = m.gsd_m;
  const int c0 = std::max(0, static_cast<int>(std::floor((box.min_x - m.x0_m) / m.gsd_m)));
  const int c1 = std::min(m.bgr.cols, static_cast<int>(std::ceil((box.max_x - m.x0_m) / m.gsd_m)));
  const int r0 = std::max(0, static_cast<int>(std::floor((m.y_top_m - box.max_y) / m.gsd_m)));
  const int r1 =
      std::min(m.bgr.rows, static_cast<int>(std::ceil((m.y_top_m - box.min_y) / m.gsd_m)));
  if (box.empty() || c1 <= c0 || r1 <= r0) return out;
  const cv::Rect rect(c0, r0, c1 - c0, r1 - r0);
  out.bgr = m.bgr(rect).clone();
  out.alpha = m.alpha(rect).clone();
  out.x0_m = m.x0_m + c0 * m.gsd_m;
  out.y_top_m = m.y_top_m - r0 * m.gsd_m;
  out.images_used = m.images_used;
  return out;
}

Status AttachOrthoPatches(const Orthomosaic& mosaic, const std::string& format, double margin_m,
                          MapPackage* package) {
  if (format != "png" && format != "jpg") {
    return Status::InvalidArgument("ortho patch format '" + format + "': expected png or jpg");
  }
  for (featuredb::Tile& tile : package->tiles) {
    const Box2 box = TileBounds(package->tile_grid, tile.col, tile.row).Expanded(margin_m);
    const Orthomosaic patch = CropOrthomosaic(mosaic, box);
    tile.ortho_format.clear();
    tile.ortho_patch.clear();
    if (patch.bgr.empty() || cv::countNonZero(patch.alpha) == 0) continue;
    cv::Mat encoded_input;
    std::vector<int> params;
    if (format == "png") {
      std::vector<cv::Mat> ch;
      cv::split(patch.bgr, ch);
      ch.push_back(patch.alpha);
      cv::merge(ch, encoded_input);
      params = {cv::IMWRITE_PNG_COMPRESSION, 6};
    } else {
      encoded_input = patch.bgr;
      params = {cv::IMWRITE_JPEG_QUALITY, 90};
    }
    std::vector<uint8_t> bytes;
    if (!cv::imencode("." + format, encoded_input, bytes, params)) {
      return Status::Internal("ortho patch: " + format + " encoding failed");
    }
    tile.ortho_format = format;
    tile.ortho_patch = std::move(bytes);
    tile.map_from_pixel = patch.map_from_pixel();
  }
  return Status::Ok();
}

}  // namespace helimap::tiler
