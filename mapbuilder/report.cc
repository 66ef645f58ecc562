#include "mapbuilder/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "base/file_util.h"

namespace helimap {
namespace mapbuilder {

Status WriteTopViewPng(const TopViewInput& in, const std::string& path, int size_px) {
  if (in.camera_centres.empty() && in.points.empty()) {
    return Status::InvalidArgument(path + ": top view has no cameras and no points to draw");
  }
  if (size_px < 64) return Status::InvalidArgument("top view size_px must be >= 64");
  // Bounds from cameras and the central 98% of the points (a few far outliers would shrink all).
  std::vector<double> xs, ys;
  for (const auto& c : in.camera_centres) {
    xs.push_back(c.x());
    ys.push_back(c.y());
  }
  std::vector<double> pxs, pys;
  for (const auto& p : in.points) {
    pxs.push_back(p.x());
    pys.push_back(p.y());
  }
  auto quantile = [](std::vector<double> v, double q) {
    std::sort(v.begin(), v.end());
    return v[static_cast<size_t>(q * static_cast<double>(v.size() - 1))];
  };
  double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
  auto grow = [&](double x, double y) {
    x0 = std::min(x0, x);
    x1 = std::max(x1, x);
    y0 = std::min(y0, y);
    y1 = std::max(y1, y);
  };
  for (size_t i = 0; i < xs.size(); ++i) grow(xs[i], ys[i]);
  if (!pxs.empty()) {
    grow(quantile(pxs, 0.01), quantile(pys, 0.01));
    grow(quantile(pxs, 0.99), quantile(pys, 0.99));
  }
  double w = std::max(x1 - x0, 1e-6), h = std::max(y1 - y0, 1e-6);
  const double margin = 0.05 * std::max(w, h);
  x0 -= margin;
  y0 -= margin;
  w += 2 * margin;
  h += 2 * margin;
  const double px_per_m = size_px / std::max(w, h);
  const int width = std::max(64, static_cast<int>(std::ceil(w * px_per_m)));
  const int height = std::max(64, static_cast<int>(std::ceil(h * px_per_m))) + 30;
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  auto to_px = [&](const Eigen::Vector3d& p) {
    return cv::Point(static_cast<int>(std::lround((p.x() - x0) * px_per_m)),
                     static_cast<int>(std::lround((y0 + h - p.y()) * px_per_m)) + 30);
  };
  for (size_t i = 0; i < in.points.size(); ++i) {
    cv::Scalar color(150, 150, 150);
    if (i < in.colors.size()) color = cv::Scalar(in.colors[i][2], in.colors[i][1], in.colors[i][0]);
    const cv::Point p = to_px(in.points[i]);
    if (p.x >= 0 && p.y >= 30 && p.x < width && p.y < height)
      img.at<cv::Vec3b>(p) = cv::Vec3b(static_cast<uchar>(color[0]), static_cast<uchar>(color[1]),
                                       static_cast<uchar>(color[2]));
  }
  const bool paired = in.gps_positions.size() == in.camera_centres.size();
  for (size_t i = 0; i < in.gps_positions.size(); ++i) {
    const cv::Point g = to_px(in.gps_positions[i]);
    cv::drawMarker(img, g, cv::Scalar(200, 80, 0), cv::MARKER_CROSS, 9, 1);
    if (paired) cv::line(img, g, to_px(in.camera_centres[i]), cv::Scalar(200, 80, 0), 1);
  }
  for (size_t i = 0; i + 1 < in.camera_centres.size(); ++i) {
    cv::line(img, to_px(in.camera_centres[i]), to_px(in.camera_centres[i + 1]),
             cv::Scalar(120, 120, 255), 1, cv::LINE_AA);
  }
  for (const auto& c : in.camera_centres) {
    cv::circle(img, to_px(c), 4, cv::Scalar(0, 0, 220), cv::FILLED, cv::LINE_AA);
  }
  // Scale bar: a round length near a fifth of the width.
  const double target = 0.2 * w;
  const double pow10 = std::pow(10.0, std::floor(std::log10(target)));
  double bar = pow10;
  for (double m : {1.0, 2.0, 5.0}) {
    if (m * pow10 <= target) bar = m * pow10;
  }
  const int bar_px = static_cast<int>(bar * px_per_m);
  cv::line(img, cv::Point(10, height - 12), cv::Point(10 + bar_px, height - 12),
           cv::Scalar(0, 0, 0), 3);
  char label[64];
  std::snprintf(label, sizeof(label), "%g m", bar);
  cv::putText(img, label, cv::Point(14 + bar_px, height - 7), cv::FONT_HERSHEY_SIMPLEX, 0.5,
              cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  cv::putText(img, in.title, cv::Point(8, 20), cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(0, 0, 0),
              1, cv::LINE_AA);
  std::vector<uchar> png;
  if (!cv::imencode(".png", img, png)) return Status::IoError(path + ": PNG encoding failed");
  return WriteFileAtomically(path, png.data(), png.size());
}

}  // namespace mapbuilder
}  // namespace helimap
