// A complete simulated scene: terrain, lighting, helicopter survey, rover traverse, orbital image
// and ground truth, built in memory (BuildScene) and/or written as a self-contained folder
// (WriteScene; layout in docs/simulator.md). `simulate scene` is a thin CLI over WriteScene, and
// tests of other components call these functions to make tiny scenes in-process:
//
//   auto options = sim::SceneOptions::FromPreset("small", sim::TerrainType::kRich, /*seed=*/7);
//   options->survey.video_fps = 0;               // e.g. skip the video
//   auto summary = sim::WriteScene(*options, dir);
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "base/status.h"
#include "sim/camera.h"
#include "sim/geodesy.h"
#include "sim/render.h"
#include "sim/scenario.h"
#include "sim/terrain.h"

namespace helimap {
namespace sim {

struct SceneOptions {
  std::string preset = "small";  // Name recorded in scene.json.
  uint64_t seed = 1;             // Master seed; every part derives its own from it.
  Terrain::Options terrain;      // Terrain type, extent, resolution.
  CameraModel aerial_camera;     // Helicopter still camera.
  double video_scale = 0.5;      // Video frames are the still camera scaled by this factor.
  // H.264 quality of the video: x264's constant rate factor, 0 (lossless) .. 51 (worst); 18 gives
  // a survey camera's bits per pixel (docs/simulator.md). Needs video_ffmpeg.
  int video_crf = 18;
  // The ffmpeg command-line tool (found in PATH, or a path) that encodes the video with libx264;
  // "" or not found: OpenCV's VideoWriter (H.264 at its fixed CRF 23, then mp4v, then MJPG).
  std::string video_ffmpeg = "ffmpeg";
  CameraModel rover_camera;  // Rover mast camera.
  SurveyOptions survey;      // Lawnmower flight (video_fps = 0 disables the video).
  // Auto-exposure jitter of the survey stills and video frames, [0, 0.9]: every frame's gain is
  // drawn in [1 - F, 1 + F] and its gamma power in [1 - F/10, 1 + F/10] (DrawExposureChange),
  // deterministic from the seed; 0 = every frame exposed alike.
  double aerial_exposure_jitter = 0.0;
  RoverOptions rover;            // Traverse and odometry noise.
  SunAngles aerial_sun;          // Sun during the flight (and for the truth orthophoto).
  SunAngles rover_sun;           // Sun during the traverse.
  SunAngles orbital_sun;         // Sun of the orbital image.
  RenderOptions render;          // Shading, supersampling, sensor noise.
  double ortho_gsd_m = 0.01;     // Truth orthophoto ground sample distance, metres/pixel.
  double orbital_gsd_m = 0.1;    // Orbital image ground sample distance, metres/pixel.
  double orbital_blur_px = 0.6;  // Gaussian PSF sigma of the orbital image, orbital pixels.
  bool geo_tag = true;           // Write gps.csv / video_telemetry.csv (noisy geodetic tags).
  GeoOrigin geo_origin;          // Geodetic position of world (0, 0, 0).
  double gps_sigma_horizontal_m = 0.5;  // GPS noise per axis, east/north, metres.
  double gps_sigma_vertical_m = 1.0;    // GPS noise, up, metres.
  bool write_aerial = true;             // Render and write the survey stills.
  bool write_rover_images = true;       // Render and write the rover frames.
  bool write_truth_images = true;       // Orthophoto, DEM, orbital image.

  // Rejects inconsistent options with a message naming the field.
  Status Check() const;

  // The presets: "small" (8 m patch, ~28 stills of 512x384, 30 rover frames, a short video; for
  // CI), "yard" (22 m x 22 m JPL Mars Yard at 1 cm, ~230 stills of 640x480, 200 rover frames),
  // "large" (200 m x 200 m at 5 cm, orbital 0.25 m/pixel, survey of a 60 m square at 10 m).
  static Expected<SceneOptions> FromPreset(const std::string& preset, TerrainType type,
                                           uint64_t seed);
};

// Everything BuildScene computes, in memory.
struct Scene {
  SceneOptions options;
  std::unique_ptr<Terrain> terrain;
  std::unique_ptr<ShadowMap> aerial_shadow, rover_shadow;
  Survey survey;
  std::vector<RoverStep> traverse;
};

// Generates terrain, shadow maps and trajectories (no image is rendered).
Expected<Scene> BuildScene(const SceneOptions& options);

// Which sequence of the survey a frame belongs to: it selects the camera (the still camera, or
// the still camera scaled by video_scale) and the frame's noise and exposure streams.
enum class AerialSequence { kStills, kVideo };

// Renders one survey frame exactly as WriteScene writes it (before any video encoding): the
// sequence's camera at `frame`'s pose under the aerial sun, with the frame's motion blur
// (frame.exposure), exposure change (FrameExposure) and sensor noise. Uses all cores; the result
// does not depend on the thread count.
RenderResult RenderSurveyFrame(const Scene& scene, const TimedPose& frame, AerialSequence sequence);

// The exposure change of survey frame `index` of `sequence` (none when aerial_exposure_jitter is
// 0).
ExposureChange FrameExposure(const SceneOptions& options, AerialSequence sequence, int index);

// Figures of a written scene.
struct SceneSummary {
  std::string dir;
  int aerial_images = 0;
  int video_frames = 0;
  std::string video_path;             // Empty when no video was written.
  std::string video_codec;            // "h264", or the fallbacks "mpeg4" / "mjpeg".
  std::string video_encoder_options;  // Encoder and its settings, as scene.json records them.
  uint64_t video_bytes = 0;           // Size of the video file.
  double video_bits_per_pixel = 0.0;  // 8 * bytes / (width * height * frames).
  int rover_frames = 0;
  int rocks = 0;
  int craters = 0;
  double seconds_total = 0;
  double seconds_per_aerial_image = 0;
  double seconds_per_rover_image = 0;
  uint64_t bytes_written = 0;
};

// Builds the scene and writes it under `dir` (created if needed; existing files are replaced
// atomically one by one). Uses all cores for rendering; the survey video is encoded by a child
// ffmpeg process fed through a pipe (video_ffmpeg). Deterministic: the same options give
// byte-identical files on one machine (x264 runs with one thread; its output does not depend on
// the core count).
Expected<SceneSummary> WriteScene(const SceneOptions& options, const std::string& dir);

}  // namespace sim
}  // namespace helimap
