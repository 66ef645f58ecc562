#include "geomatch/track_output.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "base/file_util.h"
#include "features/image_preprocessing.h"

namespace helimap::geomatch {
namespace {

std::string Num(double v, int digits = 10) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*g", digits, v);
  return buf;
}

std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) {
    if (c == '"') out += '"';
    out += c;
  }
  return out + "\"";
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace

std::vector<PathPoint> BuildPath(const std::vector<FrameResult>& frames, int smooth_half_window,
                                 const MapGeoref* georef) {
  std::vector<PathPoint> path(frames.size());
  std::vector<size_t> ok;
  for (size_t i = 0; i < frames.size(); ++i) {
    path[i].frame = frames[i];
    path[i].position_px = frames[i].position_px;
    if (frames[i].success) ok.push_back(i);
  }
  if (smooth_half_window > 0) {
    // A running median resists the single wrong homography that a mean would drag the path to.
    for (size_t k = 0; k < ok.size(); ++k) {
      const int idx = frames[ok[k]].frame_index;
      std::vector<double> xs, ys;
      for (size_t m = 0; m < ok.size(); ++m) {
        if (std::abs(frames[ok[m]].frame_index - idx) <= smooth_half_window) {
          xs.push_back(frames[ok[m]].position_px.x);
          ys.push_back(frames[ok[m]].position_px.y);
        }
      }
      path[ok[k]].position_px = {Median(xs), Median(ys)};
    }
  }
  if (georef != nullptr) {
    for (size_t i : ok) {
      PathPoint& p = path[i];
      p.has_world = true;
      p.world_m = georef->WorldFromPixel(p.position_px);
      if (georef->geo_origin) {
        p.has_geodetic = true;
        GeodeticFromEnu(*georef->geo_origin, p.world_m.x, p.world_m.y, 0.0, &p.lat_deg, &p.lon_deg,
                        &p.alt_m);
      }
    }
  }
  return path;
}

std::string PathToCsv(const std::vector<PathPoint>& path) {
  std::string out =
      "frame,name,time_s,success,failure,features,matches,inliers,u_px,v_px,raw_u_px,raw_v_px,x_m,"
      "y_m,lat_deg,lon_deg,alt_m\n";
  for (const PathPoint& p : path) {
    const FrameResult& f = p.frame;
    out += std::to_string(f.frame_index) + "," + CsvField(f.name) + "," +
           (f.time_s >= 0 ? Num(f.time_s) : "") + "," + (f.success ? "1" : "0") + "," +
           TrackFailureName(f.failure) + "," + std::to_string(f.num_frame_features) + "," +
           std::to_string(f.num_matches) + "," + std::to_string(f.num_inliers) + ",";
    if (f.success) {
      out += Num(p.position_px.x) + "," + Num(p.position_px.y) + "," + Num(f.position_px.x) + "," +
             Num(f.position_px.y) + ",";
    } else {
      out += ",,,,";
    }
    out += p.has_world ? Num(p.world_m.x) + "," + Num(p.world_m.y) + "," : ",,";
    out += p.has_geodetic ? Num(p.lat_deg, 12) + "," + Num(p.lon_deg, 12) + "," + Num(p.alt_m, 8)
                          : ",,";
    out += "\n";
  }
  return out;
}

std::string PathToGeoJson(const std::vector<PathPoint>& path) {
  bool geodetic = !path.empty(), world = !path.empty();
  bool any_ok = false;
  for (const PathPoint& p : path) {
    if (!p.frame.success) continue;
    any_ok = true;
    geodetic = geodetic && p.has_geodetic;
    world = world && p.has_world;
  }
  if (!any_ok) geodetic = world = false;
  const char* kind = geodetic ? "geodetic" : world ? "map" : "pixel";
  auto coords = [&](const PathPoint& p) {
    if (geodetic) return nlohmann::json::array({p.lon_deg, p.lat_deg});
    if (world) return nlohmann::json::array({p.world_m.x, p.world_m.y});
    return nlohmann::json::array({p.position_px.x, p.position_px.y});
  };
  nlohmann::json fc;
  fc["type"] = "FeatureCollection";
  fc["helimap_coordinates"] = kind;
  nlohmann::json feats = nlohmann::json::array();
  nlohmann::json line = nlohmann::json::array();
  int num_ok = 0;
  for (const PathPoint& p : path) {
    if (p.frame.success) {
      line.push_back(coords(p));
      ++num_ok;
    }
  }
  feats.push_back(
      {{"type", "Feature"},
       {"geometry", {{"type", "LineString"}, {"coordinates", line}}},
       {"properties",
        {{"kind", "path"}, {"frames", static_cast<int>(path.size())}, {"localized", num_ok}}}});
  for (const PathPoint& p : path) {
    const FrameResult& f = p.frame;
    nlohmann::json props = {{"kind", "frame"},
                            {"frame", f.frame_index},
                            {"name", f.name},
                            {"success", f.success},
                            {"failure", TrackFailureName(f.failure)},
                            {"features", f.num_frame_features},
                            {"matches", f.num_matches},
                            {"inliers", f.num_inliers}};
    if (f.time_s >= 0) props["time_s"] = f.time_s;
    nlohmann::json geometry = nullptr;
    if (f.success) {
      geometry = {{"type", "Point"}, {"coordinates", coords(p)}};
      props["u_px"] = p.position_px.x;
      props["v_px"] = p.position_px.y;
      if (p.has_world) {
        props["x_m"] = p.world_m.x;
        props["y_m"] = p.world_m.y;
      }
    } else {
      props["message"] = f.message;
    }
    feats.push_back({{"type", "Feature"}, {"geometry", geometry}, {"properties", props}});
  }
  fc["features"] = feats;
  return fc.dump(1) + "\n";
}

Expected<cv::Mat> DrawPath(const cv::Mat& map_image, const std::vector<PathPoint>& path) {
  HELIMAP_RETURN_IF_ERROR(features::CheckSupportedImage(map_image).WithContext("map image"));
  cv::Mat canvas;
  HELIMAP_ASSIGN_OR_RETURN(cv::Mat gray, features::ToGray8(map_image));
  if (map_image.channels() >= 3 && map_image.depth() == CV_8U) {
    if (map_image.channels() == 4) {
      cv::cvtColor(map_image, canvas, cv::COLOR_BGRA2BGR);
    } else {
      canvas = map_image.clone();
    }
  } else {
    cv::cvtColor(gray, canvas, cv::COLOR_GRAY2BGR);
  }
  // Small map images (orbital) are enlarged so that the path and the numbers stay legible.
  const double zoom = std::max(1.0, std::min(8.0, 1000.0 / std::max(canvas.cols, canvas.rows)));
  if (zoom > 1.0) cv::resize(canvas, canvas, cv::Size(), zoom, zoom, cv::INTER_NEAREST);
  const int shift = 4;  // Sub-pixel drawing with 4 fractional bits.
  auto pt = [&](const cv::Point2d& p) {
    return cv::Point(static_cast<int>(std::lround(p.x * zoom * (1 << shift))),
                     static_cast<int>(std::lround(p.y * zoom * (1 << shift))));
  };
  std::vector<cv::Point> poly;
  int num_ok = 0;
  for (const PathPoint& p : path) {
    if (p.frame.success) {
      poly.push_back(pt(p.position_px));
      ++num_ok;
    }
  }
  if (poly.size() >= 2) {
    cv::polylines(canvas, poly, false, cv::Scalar(0, 255, 255), 2, cv::LINE_AA, shift);
  }
  const double font = std::max(0.3, 0.35 * canvas.cols / 1000.0);
  for (const PathPoint& p : path) {
    if (!p.frame.success) continue;
    // Colour from red (few inliers) to green (>= 60 inliers).
    const double t = std::min(1.0, p.frame.num_inliers / 60.0);
    const cv::Scalar colour(0, 255 * t, 255 * (1 - t));
    cv::circle(canvas, pt(p.position_px), 4 << shift, colour, cv::FILLED, cv::LINE_AA, shift);
    const cv::Point label(static_cast<int>(p.position_px.x * zoom) + 6,
                          static_cast<int>(p.position_px.y * zoom) - 4);
    cv::putText(canvas, std::to_string(p.frame.num_inliers), label, cv::FONT_HERSHEY_SIMPLEX, font,
                cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
    cv::putText(canvas, std::to_string(p.frame.num_inliers), label, cv::FONT_HERSHEY_SIMPLEX, font,
                cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  }
  const std::string legend = "localized " + std::to_string(num_ok) + "/" +
                             std::to_string(path.size()) + " frames; numbers = RANSAC inliers";
  cv::putText(canvas, legend, cv::Point(8, 22), cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(0, 0, 0),
              3, cv::LINE_AA);
  cv::putText(canvas, legend, cv::Point(8, 22), cv::FONT_HERSHEY_SIMPLEX, 0.55,
              cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  return canvas;
}

Status WritePng(const std::string& path, const cv::Mat& image) {
  std::vector<uchar> buf;
  try {
    if (!cv::imencode(".png", image, buf)) return Status::IoError(path + ": PNG encoding failed");
  } catch (const cv::Exception& e) {
    return Status::IoError(path + ": PNG encoding failed: " + e.what());
  }
  return WriteFileAtomically(path, buf.data(), buf.size());
}

}  // namespace helimap::geomatch
