// A simulated map package for the orbital-check tests: landmarks on a regular grid over the
// survey area of a simulated scene, at the true terrain height, coloured by a true orthophoto
// under the flight's sun; the survey stills as images; and the scene's orbital image.
#pragma once

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "featuredb/map_data.h"
#include "tests/geomatch/sim_flight.h"

namespace helimap::geomatch::testing {

struct SimMap {
  SimFlight flight;               // Scene and orbital image (no video frames).
  featuredb::MapPackage package;  // Undrifted map (map frame = world frame).
};

inline Expected<SimMap> MakeSimMap(uint64_t seed, double orbital_gsd_m, double spacing_m, double x0,
                                   double y0, double x1, double y1) {
  SimFlightOptions fo;
  fo.seed = seed;
  fo.orbital_gsd_m = orbital_gsd_m;
  fo.video_fps = 0.0;
  SimMap m;
  HELIMAP_ASSIGN_OR_RETURN(m.flight, MakeSimFlight(fo));
  const sim::Terrain& terrain = *m.flight.scene.terrain;
  const sim::SceneOptions& so = m.flight.scene.options;
  const double gsd = 0.01;
  const int cols = static_cast<int>(std::lround((x1 - x0) / gsd));
  const int rows = static_cast<int>(std::lround((y1 - y0) / gsd));
  sim::RenderOptions ro = so.render;
  const cv::Mat ortho =
      sim::RenderOrthophoto(terrain, *m.flight.scene.aerial_shadow, x0, y1, gsd, cols, rows, ro, 5);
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
      const int c = std::clamp(static_cast<int>((x - x0) / gsd), 0, cols - 1);
      const int r = std::clamp(static_cast<int>((y1 - y) / gsd), 0, rows - 1);
      const cv::Vec3b bgr = ortho.at<cv::Vec3b>(r, c);
      l.color = {bgr[2], bgr[1], bgr[0]};
      l.descriptor.assign(16, 0);
      p.landmarks.push_back(l);
    }
  }
  featuredb::MakeSingleTile(&p);
  return m;
}

}  // namespace helimap::geomatch::testing
