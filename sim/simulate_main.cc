// simulate: writes a self-contained simulated Mars-yard scene (docs/simulator.md).
//
//   simulate scene --terrain rich|poor|repetitive --seed N [--preset small|yard|large] --out DIR
//       [--gap-lines K,N] [--gap-stills FIRST,COUNT] [--motion-blur PX] [--exposure-jitter F]
//       [--oblique-leg DEG[,LINE]] ...   (hard surveys; all options: simulate scene --help)
#include <cmath>
#include <cstdio>
#include <iostream>
#include <string>

#include "base/cli.h"
#include "base/logging.h"
#include "sim/scene.h"

namespace {

using helimap::ArgParser;
using helimap::ExitWithError;
using helimap::Status;

constexpr const char* kProgram = "simulate";

int Main(int argc, char** argv) {
  if (argc < 2 || std::string(argv[1]) != "scene") {
    if (argc >= 2 && (std::string(argv[1]) == "--help" || std::string(argv[1]) == "-h")) {
      std::cout << "usage: simulate scene --terrain rich|poor|repetitive --seed N "
                   "[--preset small|yard|large] --out DIR [options]\n"
                   "Run `simulate scene --help` for all options.\n";
      return 0;
    }
    return ExitWithError(
        kProgram, Status::InvalidArgument("expected the subcommand 'scene' (see simulate --help)"));
  }
  ArgParser args(
      "simulate scene",
      "Renders a helicopter survey, a rover traverse, an orbital image and ground truth "
      "over a procedural Mars-yard terrain, into one folder (layout: docs/simulator.md).");
  args.AddOption("terrain", "rich|poor|repetitive", "rich");
  args.AddOption("seed", "master seed (same seed -> identical files)", "1");
  args.AddOption("preset", "small|yard|large", "small");
  args.AddOption("out", "output folder", "", /*required=*/true);
  args.AddOption("aerial-sun", "sun of the flight: azimuth_deg,elevation_deg");
  args.AddOption("rover-sun", "sun of the traverse: azimuth_deg,elevation_deg");
  args.AddOption("orbital-sun", "sun of the orbital image: azimuth_deg,elevation_deg");
  args.AddOption("orbital-gsd", "orbital ground sample distance, m/pixel");
  args.AddOption("altitude", "survey altitude, m");
  args.AddOption("forward-overlap", "survey forward overlap in [0, 0.95]");
  args.AddOption("side-overlap", "survey side overlap in [0, 0.95]");
  args.AddOption("tilt", "constant forward tilt of the aerial camera, degrees");
  args.AddOption("rover-steps", "number of rover frames");
  args.AddOption("pitch", "rover camera pitch below horizontal, degrees");
  args.AddOption("odometry-q", "odometry variances per metre: q_x,q_y,q_heading");
  args.AddOption("slip-probability", "chance per step of a wheel slip");
  args.AddOption("geo", "wgs84|mars|none: ellipsoid of the GPS tags", "wgs84");
  args.AddOption("gps-sigma", "GPS noise: horizontal_m,vertical_m");
  args.AddOption("samples", "supersampling rays per pixel axis (1 = prefiltered texture only)");
  args.AddOption("distortion", "aerial and rover lens distortion k1,k2,p1,p2");
  args.AddOption("gap-lines", "leave out N flight lines from line K (0 = westmost): K,N");
  args.AddOption("gap-stills",
                 "skip COUNT stills of one line from still FIRST (plan order): FIRST,COUNT");
  args.AddOption("motion-blur", "camera motion during each exposure, still pixels");
  args.AddOption("exposure-jitter", "per-frame gain in [1-F, 1+F] (and gamma power +-F/10): F");
  args.AddOption("oblique-leg",
                 "roll of one line, degrees (> 0 looks right), and the line: DEG[,LINE]");
  args.AddFlag("no-video", "do not render the survey video");
  args.AddFlag("no-images", "write trajectories and truth only, no aerial/rover frames");
  if (Status s = args.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  auto type = helimap::sim::ParseTerrainType(args.Get("terrain"));
  if (!type.ok()) return ExitWithError(kProgram, type.status());
  auto seed = args.GetInt("seed");
  if (!seed.ok()) return ExitWithError(kProgram, seed.status());
  if (*seed < 0) return ExitWithError(kProgram, Status::InvalidArgument("--seed must be >= 0"));
  auto options = helimap::sim::SceneOptions::FromPreset(args.Get("preset"), *type,
                                                        static_cast<uint64_t>(*seed));
  if (!options.ok()) return ExitWithError(kProgram, options.status());
  helimap::sim::SceneOptions& o = *options;

  auto pair = [&](const std::string& name, size_t n, std::vector<double>* v) -> Status {
    auto parsed = args.GetDoubles(name);
    if (!parsed.ok()) return parsed.status();
    if (parsed->size() != n) {
      return Status::InvalidArgument("--" + name + " needs " + std::to_string(n) + " numbers");
    }
    *v = *parsed;
    return Status::Ok();
  };
  auto number = [&](const std::string& name, double* v) -> Status {
    auto parsed = args.GetDouble(name);
    if (!parsed.ok()) return parsed.status();
    *v = *parsed;
    return Status::Ok();
  };
  // Non-negative integers, e.g. "--gap-lines 1,2".
  auto counts = [&](const std::string& name, std::vector<int>* out) -> Status {
    std::vector<double> parsed;
    HELIMAP_RETURN_IF_ERROR(pair(name, 2, &parsed));
    out->clear();
    for (double d : parsed) {
      if (!(d >= 0.0) || d > 1e6 || d != std::floor(d)) {
        return Status::InvalidArgument("--" + name + " needs two non-negative integers");
      }
      out->push_back(static_cast<int>(d));
    }
    return Status::Ok();
  };
  std::vector<double> v;
  std::vector<int> n;
  Status s;
  if (args.Has("aerial-sun") && (s = pair("aerial-sun", 2, &v)).ok()) o.aerial_sun = {v[0], v[1]};
  if (s.ok() && args.Has("rover-sun") && (s = pair("rover-sun", 2, &v)).ok())
    o.rover_sun = {v[0], v[1]};
  if (s.ok() && args.Has("orbital-sun") && (s = pair("orbital-sun", 2, &v)).ok()) {
    o.orbital_sun = {v[0], v[1]};
  }
  if (s.ok() && args.Has("orbital-gsd")) s = number("orbital-gsd", &o.orbital_gsd_m);
  if (s.ok() && args.Has("altitude")) s = number("altitude", &o.survey.altitude_m);
  if (s.ok() && args.Has("forward-overlap"))
    s = number("forward-overlap", &o.survey.forward_overlap);
  if (s.ok() && args.Has("side-overlap")) s = number("side-overlap", &o.survey.side_overlap);
  if (s.ok() && args.Has("tilt")) s = number("tilt", &o.survey.forward_tilt_deg);
  if (s.ok() && args.Has("pitch")) s = number("pitch", &o.rover.pitch_down_deg);
  if (s.ok() && args.Has("slip-probability"))
    s = number("slip-probability", &o.rover.slip_probability);
  if (s.ok() && args.Has("rover-steps")) {
    double steps = 0;
    s = number("rover-steps", &steps);
    o.rover.steps = static_cast<int>(steps);
  }
  if (s.ok() && args.Has("samples")) {
    double samples = 0;
    s = number("samples", &samples);
    o.render.samples_per_axis = static_cast<int>(samples);
  }
  if (s.ok() && args.Has("odometry-q") && (s = pair("odometry-q", 3, &v)).ok()) {
    o.rover.q_x = v[0];
    o.rover.q_y = v[1];
    o.rover.q_heading = v[2];
  }
  if (s.ok() && args.Has("gps-sigma") && (s = pair("gps-sigma", 2, &v)).ok()) {
    o.gps_sigma_horizontal_m = v[0];
    o.gps_sigma_vertical_m = v[1];
  }
  if (s.ok() && args.Has("distortion") && (s = pair("distortion", 4, &v)).ok()) {
    for (helimap::sim::CameraModel* c : {&o.aerial_camera, &o.rover_camera}) {
      c->k1 = v[0];
      c->k2 = v[1];
      c->p1 = v[2];
      c->p2 = v[3];
    }
  }
  if (s.ok() && args.Has("gap-lines") && (s = counts("gap-lines", &n)).ok()) {
    o.survey.gap_first_line = n[0];
    o.survey.gap_lines = n[1];
  }
  if (s.ok() && args.Has("gap-stills") && (s = counts("gap-stills", &n)).ok()) {
    o.survey.gap_first_still = n[0];
    o.survey.gap_stills = n[1];
  }
  if (s.ok() && args.Has("motion-blur")) s = number("motion-blur", &o.survey.motion_blur_px);
  if (s.ok() && args.Has("exposure-jitter"))
    s = number("exposure-jitter", &o.aerial_exposure_jitter);
  if (s.ok() && args.Has("oblique-leg")) {
    auto parsed = args.GetDoubles("oblique-leg");
    if (!parsed.ok()) {
      s = parsed.status();
    } else if (parsed->empty() || parsed->size() > 2 ||
               (parsed->size() == 2 &&
                ((*parsed)[1] < 0 || (*parsed)[1] != std::floor((*parsed)[1])))) {
      s = Status::InvalidArgument("--oblique-leg needs DEG or DEG,LINE (LINE a line index >= 0)");
    } else {
      o.survey.oblique_roll_deg = (*parsed)[0];
      if (parsed->size() == 2) o.survey.oblique_line = static_cast<int>((*parsed)[1]);
    }
  }
  if (!s.ok()) return ExitWithError(kProgram, s);
  const std::string geo = args.Get("geo");
  if (geo == "none") {
    o.geo_tag = false;
  } else {
    auto e = helimap::sim::Ellipsoid::FromName(geo);
    if (!e.ok()) return ExitWithError(kProgram, e.status());
    o.geo_origin.ellipsoid = *e;
    if (geo == "mars") {
      // Jezero crater, where Ingenuity flew.
      o.geo_origin.lat_deg = 18.4447;
      o.geo_origin.lon_deg = 77.4508;
      o.geo_origin.alt_m = -2569.0;
    }
  }
  if (args.Flag("no-video")) o.survey.video_fps = 0.0;
  if (args.Flag("no-images")) {
    o.write_aerial = false;
    o.write_rover_images = false;
    o.survey.video_fps = 0.0;
  }
  if (Status c = o.Check(); !c.ok()) return ExitWithError(kProgram, c);

  auto summary = helimap::sim::WriteScene(o, args.Get("out"));
  if (!summary.ok()) return ExitWithError(kProgram, summary.status());
  std::printf(
      "scene %s (%s, %s, seed %lld): %d aerial stills (%.2f s each), %d video frames, %d rover "
      "frames (%.2f s each), %d rocks, %d craters; %.1f MB in %.1f s\n",
      summary->dir.c_str(), args.Get("preset").c_str(), args.Get("terrain").c_str(), *seed,
      summary->aerial_images, summary->seconds_per_aerial_image, summary->video_frames,
      summary->rover_frames, summary->seconds_per_rover_image, summary->rocks, summary->craters,
      summary->bytes_written / 1e6, summary->seconds_total);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return helimap::RunCli(kProgram, [&] { return Main(argc, argv); });
}
