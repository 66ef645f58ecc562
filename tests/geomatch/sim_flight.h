// A simulated flight over a simulated orbital image, built in process with the simulator's API
// (sim/scene.h), for the tracking test and the parameter-sweep benchmark.
//
// The orbital image is made as WriteScene() makes it (a fine nadir render under the orbital sun,
// area-averaged to the orbital GSD, blurred by the PSF, with sensor noise); the video frames are
// rendered at the survey's video poses with the video camera (the still camera scaled by
// video_scale). The true position of a frame on the orbital image is the ground point hit by the
// ray through the frame centre, converted to orbital pixels (COLMAP convention).
#pragma once

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "base/status.h"
#include "geomatch/georef.h"
#include "sim/noise.h"
#include "sim/render.h"
#include "sim/scene.h"

namespace helimap::geomatch::testing {

struct SimFlightOptions {
  std::string preset = "small";  // Simulator preset.
  sim::TerrainType terrain = sim::TerrainType::kRich;
  uint64_t seed = 7;            // Scene seed.
  double orbital_gsd_m = 0.04;  // Orbital ground sample distance, metres/pixel.
  double video_scale = 0.5;     // Video frames = still camera scaled by this.
  double video_fps = 1.0;       // Frames per second of flight.
  int max_frames = 0;           // Keep at most this many frames (evenly spaced); 0 = all.
};

struct SimFlight {
  sim::Scene scene;
  cv::Mat orbital;                    // 8-bit BGR.
  MapGeoref georef;                   // world_from_pixel of the orbital image.
  std::vector<cv::Mat> frames;        // 8-bit BGR video frames.
  std::vector<cv::Point2d> truth_px;  // True frame-centre position on the orbital, COLMAP px.
};

inline Expected<SimFlight> MakeSimFlight(const SimFlightOptions& fo) {
  HELIMAP_ASSIGN_OR_RETURN(sim::SceneOptions o,
                           sim::SceneOptions::FromPreset(fo.preset, fo.terrain, fo.seed));
  o.orbital_gsd_m = fo.orbital_gsd_m;
  o.video_scale = fo.video_scale;
  o.survey.video_fps = fo.video_fps;
  SimFlight f;
  HELIMAP_ASSIGN_OR_RETURN(f.scene, sim::BuildScene(o));
  const sim::Terrain& terrain = *f.scene.terrain;
  const double w = terrain.width_m(), h = terrain.height_m();

  // Orbital image, as sim::WriteScene() renders it.
  const sim::ShadowMap orbital_shadow = sim::ShadowMap::Compute(terrain, o.orbital_sun);
  const double fine_gsd = std::max(o.ortho_gsd_m, o.orbital_gsd_m / 4.0);
  const int ocols = std::max(1, static_cast<int>(std::lround(w / o.orbital_gsd_m)));
  const int orows = std::max(1, static_cast<int>(std::lround(h / o.orbital_gsd_m)));
  const int fcols = static_cast<int>(std::lround(ocols * o.orbital_gsd_m / fine_gsd));
  const int frows = static_cast<int>(std::lround(orows * o.orbital_gsd_m / fine_gsd));
  sim::RenderOptions fine = o.render;
  fine.noise_sigma_dn = 0.0;
  const cv::Mat fine_img = sim::RenderOrthophoto(
      terrain, orbital_shadow, 0.0, h, o.orbital_gsd_m * ocols / fcols, fcols, frows, fine, 0);
  cv::resize(fine_img, f.orbital, cv::Size(ocols, orows), 0, 0, cv::INTER_AREA);
  if (o.orbital_blur_px > 0.0) {
    cv::GaussianBlur(f.orbital, f.orbital, cv::Size(0, 0), o.orbital_blur_px);
  }
  for (int r = 0; r < f.orbital.rows; ++r) {
    cv::Vec3b* row = f.orbital.ptr<cv::Vec3b>(r);
    for (int c = 0; c < f.orbital.cols; ++c) {
      for (int k = 0; k < 3; ++k) {
        sim::Rng px(sim::Hash3(o.seed, 0x0B1, static_cast<uint64_t>(r) * 100000 + c), k);
        const double v = row[c][k] + 2.0 * px.Normal();
        row[c][k] = static_cast<uint8_t>(std::clamp(std::lround(v), 0L, 255L));
      }
    }
  }
  f.georef.world_from_pixel = {o.orbital_gsd_m, 0, 0, 0, -o.orbital_gsd_m, h};

  // Video frames and their true centre positions.
  const sim::CameraModel vcam = o.aerial_camera.Scaled(o.video_scale);
  std::vector<sim::TimedPose> poses = f.scene.survey.video;
  if (fo.max_frames > 0 && static_cast<int>(poses.size()) > fo.max_frames) {
    std::vector<sim::TimedPose> kept;
    for (int i = 0; i < fo.max_frames; ++i) {
      kept.push_back(poses[static_cast<size_t>(i) * poses.size() / fo.max_frames]);
    }
    poses = kept;
  }
  for (const sim::TimedPose& tp : poses) {
    const sim::RenderResult rr =
        sim::RenderPerspective(terrain, *f.scene.aerial_shadow, vcam, tp.cam_from_world, o.render,
                               sim::Hash3(o.seed, 0x71D, tp.index));
    const Eigen::Vector3d c = tp.cam_from_world.Centre();
    const Eigen::Vector3d dir =
        tp.cam_from_world.q.conjugate() *
        vcam.UnprojectToRay(Eigen::Vector2d(vcam.width / 2.0, vcam.height / 2.0));
    double t_hit = 0;
    if (!terrain.Intersect(c, dir, 0.0, 1e4, &t_hit)) continue;
    const Eigen::Vector3d g = c + t_hit * dir;
    cv::Point2d px;
    f.georef.PixelFromWorld({g.x(), g.y()}, &px);
    f.frames.push_back(rr.image);
    f.truth_px.push_back(px);
  }
  return f;
}

}  // namespace helimap::geomatch::testing
