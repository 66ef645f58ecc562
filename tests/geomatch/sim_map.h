// A simulated map package for the orbital-check tests: landmarks on a regular grid over the
// survey area of a simulated scene, at the true terrain height, coloured by a true orthophoto
// under the flight's sun; the survey stills as images; the map's orthophoto (the truth
// orthophoto under the flight's sun, standing in for the tiler's orthomosaic); and the scene's
// orbital image (under the orbital sun). InjectSegmentDrift() drifts a segment of the map.
#pragma once

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "featuredb/map_data.h"
#include "geomatch/orbital_check.h"
#include "tests/geomatch/sim_flight.h"

namespace helimap::geomatch::testing {

struct SimMap {
  SimFlight flight;               // Scene and orbital image (no video frames).
  featuredb::MapPackage package;  // Undrifted map (map frame = world frame).
  MapOrthophoto ortho;            // The map's orthophoto, whole terrain, flight sun.
};

// The map of the scene of `fo` (preset, terrain, seed, orbital GSD; no video is rendered):
// landmarks every spacing_m over [x0, x1] x [y0, y1], the map orthophoto at ortho_gsd_m.
inline Expected<SimMap> MakeSimMap(SimFlightOptions fo, double spacing_m, double x0, double y0,
                                   double x1, double y1, double ortho_gsd_m = 0.01) {
  fo.video_fps = 0.0;
  SimMap m;
  HELIMAP_ASSIGN_OR_RETURN(m.flight, MakeSimFlight(fo));
  const sim::Terrain& terrain = *m.flight.scene.terrain;
  const sim::SceneOptions& so = m.flight.scene.options;
  const double gsd = ortho_gsd_m;
  const int cols = static_cast<int>(std::lround(terrain.width_m() / gsd));
  const int rows = static_cast<int>(std::lround(terrain.height_m() / gsd));
  sim::RenderOptions ro = so.render;
  const cv::Mat ortho = sim::RenderOrthophoto(terrain, *m.flight.scene.aerial_shadow, 0.0,
                                              terrain.height_m(), gsd, cols, rows, ro, 5);
  m.ortho.bgr = ortho;
  m.ortho.map_from_pixel = {gsd, 0, 0, 0, -gsd, terrain.height_m()};
  featuredb::MapPackage& p = m.package;
  p.feature_config.extractor = "SURF";
  p.feature_config.descriptor_type = featuredb::DescriptorType::kFloat32;
  p.feature_config.descriptor_dim = 4;
  featuredb::Camera cam;
  cam.camera_id = 1;
  cam.model = featuredb::CameraModel::kOpenCV;
  cam.width = so.aerial_camera.width;
  cam.height = so.aerial_camera.height;
  cam.params = {so.aerial_camera.fx,
                so.aerial_camera.fy,
                so.aerial_camera.cx,
                so.aerial_camera.cy,
                0,
                0,
                0,
                0};
  p.cameras.push_back(cam);
  uint32_t id = 1;
  for (const sim::TimedPose& tp : m.flight.scene.survey.stills) {
    featuredb::MapImage im;
    im.image_id = id++;
    im.name = tp.name;
    im.camera_id = 1;
    const auto& q = tp.cam_from_world.q;
    im.cam_from_map_q = {q.w(), q.x(), q.y(), q.z()};
    im.cam_from_map_t = {tp.cam_from_world.t.x(), tp.cam_from_world.t.y(), tp.cam_from_world.t.z()};
    im.capture_time_s = tp.time_s;
    p.images.push_back(im);
  }
  uint64_t lid = 1;
  for (double y = y0 + spacing_m / 2; y < y1; y += spacing_m) {
    for (double x = x0 + spacing_m / 2; x < x1; x += spacing_m) {
      featuredb::Landmark l;
      l.landmark_id = lid++;
      l.position = {x, y, terrain.HeightAt(x, y)};
      const int c = std::clamp(static_cast<int>(x / gsd), 0, cols - 1);
      const int r = std::clamp(static_cast<int>((terrain.height_m() - y) / gsd), 0, rows - 1);
      const cv::Vec3b bgr = ortho.at<cv::Vec3b>(r, c);
      l.color = {bgr[2], bgr[1], bgr[0]};
      l.descriptor.assign(16, 0);
      p.landmarks.push_back(l);
    }
  }
  featuredb::MakeSingleTile(&p);
  return m;
}

// The small rich scene of `seed` at orbital_gsd_m (the tests' usual map).
inline Expected<SimMap> MakeSimMap(uint64_t seed, double orbital_gsd_m, double spacing_m, double x0,
                                   double y0, double x1, double y1) {
  SimFlightOptions fo;
  fo.seed = seed;
  fo.orbital_gsd_m = orbital_gsd_m;
  return MakeSimMap(fo, spacing_m, x0, y0, x1, y1);
}

// Horizontal camera centre of a package image, map frame.
inline Eigen::Vector2d ImageCentreXy(const featuredb::MapImage& im) {
  const std::array<double, 3> c = featuredb::CameraCentre(im);
  return {c[0], c[1]};
}

// Indices of the images whose camera centre lies at y >= y_m.
inline std::vector<int> ImagesNorthOf(const featuredb::MapPackage& p, double y_m) {
  std::vector<int> out;
  for (size_t i = 0; i < p.images.size(); ++i) {
    if (ImageCentreXy(p.images[i]).y() >= y_m) out.push_back(static_cast<int>(i));
  }
  return out;
}

// The share of the drift removed over landmarks `lms` and camera centres `imgs` of a segment:
// 1 - sum |corrected - truth| / sum |drifted - truth| (x/y), and the mean landmark drift.
struct DriftRemoval {
  double landmarks = 0.0, cameras = 0.0, mean_drift_m = 0.0;
};
inline DriftRemoval MeasureDriftRemoval(const featuredb::MapPackage& truth,
                                        const featuredb::MapPackage& drifted,
                                        const featuredb::MapPackage& corrected,
                                        const std::vector<int>& lms, const std::vector<int>& imgs) {
  double lb = 0, la = 0, cb = 0, ca = 0;
  for (int i : lms) {
    auto err = [&](const featuredb::MapPackage& q) {
      return std::hypot(q.landmarks[i].position[0] - truth.landmarks[i].position[0],
                        q.landmarks[i].position[1] - truth.landmarks[i].position[1]);
    };
    lb += err(drifted);
    la += err(corrected);
  }
  for (int i : imgs) {
    cb += (ImageCentreXy(drifted.images[i]) - ImageCentreXy(truth.images[i])).norm();
    ca += (ImageCentreXy(corrected.images[i]) - ImageCentreXy(truth.images[i])).norm();
  }
  return {1 - la / lb, 1 - ca / cb, lb / static_cast<double>(std::max<size_t>(1, lms.size()))};
}

// A drift of the map segment north of y_split_m: the similarity `drift` (map-after from truth)
// applied to the landmarks and images (camera centres) there, as accumulated odometry drift
// would leave it.
struct SegmentDrift {
  double y_split_m = 0.0;
  Similarity2d drift;
};

// The drift of `rot_deg` degrees and scale `scale` about the point (x_pivot_m, y_split_m),
// followed by the shift (dx_m, dy_m).
inline SegmentDrift MakeSegmentDrift(double x_pivot_m, double y_split_m, double rot_deg,
                                     double scale, double dx_m, double dy_m) {
  SegmentDrift s;
  s.y_split_m = y_split_m;
  s.drift.scale = scale;
  s.drift.angle_rad = rot_deg * M_PI / 180.0;
  const Eigen::Vector2d pivot(x_pivot_m, y_split_m);
  s.drift.t = pivot - scale * (s.drift.Rotation() * pivot) + Eigen::Vector2d(dx_m, dy_m);
  return s;
}

// Drifts `m` in place: package landmarks and images of the segment, and the orthophoto (pixels
// north of the split show the truth at drift^-1 of their position, as a mosaic of the drifted
// images would). Returns the indices of the drifted landmarks.
inline std::vector<int> InjectSegmentDrift(const SegmentDrift& s, SimMap* m) {
  featuredb::MapPackage& p = m->package;
  std::vector<int> lms, imgs;
  for (size_t i = 0; i < p.landmarks.size(); ++i) {
    if (p.landmarks[i].position[1] >= s.y_split_m) lms.push_back(static_cast<int>(i));
  }
  for (size_t i = 0; i < p.images.size(); ++i) {
    if (ImageCentreXy(p.images[i]).y() >= s.y_split_m) imgs.push_back(static_cast<int>(i));
  }
  ApplyCorrection(s.drift, 0.0, imgs, lms, &p);
  const cv::Mat& src = m->ortho.bgr;
  const auto& a = m->ortho.map_from_pixel;  // North-up: x = a0 u + a2, y = a4 v + a5.
  const Similarity2d inv = s.drift.Inverse();
  cv::Mat map_x(src.size(), CV_32F), map_y(src.size(), CV_32F);
  for (int r = 0; r < src.rows; ++r) {
    for (int c = 0; c < src.cols; ++c) {
      const Eigen::Vector2d x(a[0] * (c + 0.5) + a[2], a[4] * (r + 0.5) + a[5]);
      const Eigen::Vector2d from = x.y() >= s.y_split_m ? inv.Apply(x) : x;
      map_x.at<float>(r, c) = static_cast<float>((from.x() - a[2]) / a[0] - 0.5);
      map_y.at<float>(r, c) = static_cast<float>((from.y() - a[5]) / a[4] - 0.5);
    }
  }
  cv::Mat drifted, alpha;
  cv::remap(src, drifted, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar::all(0));
  const cv::Mat ones(src.size(), CV_8U, cv::Scalar(255));
  cv::remap(ones, alpha, map_x, map_y, cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar(0));
  m->ortho.bgr = drifted;
  m->ortho.alpha = alpha;
  return lms;
}

}  // namespace helimap::geomatch::testing
