// What a rover integrator copies: open the map once, then per frame hand the odometry increment
// and the image to a RoverTracker (predict, localize the image, update the particle filter with
// the observation model) and read the belief.
//   rover_localization MAP.hmap ROVER_DIR   (ROVER_DIR as written by `simulate scene`: images/,
//                                            cameras.json, mount.json, odometry.csv)
#include <iostream>

#include "base/cli.h"
#include "localizer/io.h"
#include "localizer/localizer.h"
#include "localizer/tracker.h"

using namespace helimap;
using namespace helimap::localizer;

int main(int argc, char** argv) {
  return RunCli("rover_localization", [&]() -> int {
    if (argc != 3) {
      std::cerr << "usage: rover_localization MAP.hmap ROVER_DIR\n";
      return 2;
    }
    const std::string dir = argv[2];
    auto camera = ReadCameraJson(dir + "/cameras.json");
    if (!camera.ok()) return ExitWithError("rover_localization", camera.status());
    LocalizerOptions options;
    auto mount = ReadMountJson(dir + "/mount.json");
    if (!mount.ok()) return ExitWithError("rover_localization", mount.status());
    options.mount = *mount;
    auto localizer = Localizer::Open(argv[1], options);  // Lazy: maps the file, reads metadata.
    if (!localizer.ok()) return ExitWithError("rover_localization", localizer.status());
    auto odometry = ReadOdometryCsv(dir + "/odometry.csv");
    auto frames = ListImages(dir + "/images");
    if (!odometry.ok()) return ExitWithError("rover_localization", odometry.status());
    if (!frames.ok()) return ExitWithError("rover_localization", frames.status());

    // Uniform initial belief over the map; the filter's length scales follow the map's extent.
    RoverTracker tracker(&*localizer, *camera,
                         RoverTracker::ScaledToMap(localizer->bounds(), RoverTracker::Options()));
    for (size_t k = 0; k < std::min(frames->size(), odometry->size()); ++k) {
      auto image = ReadImage((*frames)[k]);
      if (!image.ok()) return ExitWithError("rover_localization", image.status());
      // "Not localized" frames only predict.
      auto step = tracker.Step(k == 0 ? nullptr : &(*odometry)[k].u, *image);
      if (!step.ok()) return ExitWithError("rover_localization", step.status());
      const BeliefSummary& b = step->belief;
      std::cout << k << ": x " << b.mean.x_m << " y " << b.mean.y_m << " heading "
                << b.mean.heading_rad << " modes " << b.num_modes
                << (b.converged ? " converged" : "") << " confidence " << b.confidence << "\n";
    }
    return 0;
  });
}
