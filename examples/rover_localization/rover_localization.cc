// What a rover integrator copies: open the map once, then per frame predict with odometry,
// localize the image, and update the particle filter with the observation model.
//   rover_localization MAP.hmap ROVER_DIR   (ROVER_DIR as written by `simulate scene`: images/,
//                                            cameras.json, mount.json, odometry.csv)
#include <iostream>

#include "base/cli.h"
#include "localizer/io.h"
#include "localizer/localizer.h"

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

    ParticleFilter filter(ParticleFilter::Options(), localizer->bounds());  // Uniform belief.
    const ObservationModelOptions model;
    const Eigen::Vector2d look = LookPointInBody(*camera, *mount, options.look_max_range_m);
    for (size_t k = 0; k < std::min(frames->size(), odometry->size()); ++k) {
      if (k > 0) filter.Predict((*odometry)[k].u);
      auto image = ReadImage((*frames)[k]);
      if (!image.ok()) return ExitWithError("rover_localization", image.status());
      auto result = localizer->LocalizeImage(*image, *camera, nullptr);
      if (!result.ok()) return ExitWithError("rover_localization", result.status());
      if (result->localized) {  // "Not localized" frames only predict.
        Status s =
            filter.Update(MakeLikelihood(*result, look, model), MakeHypotheses(*result, model));
        if (!s.ok()) return ExitWithError("rover_localization", s);
      }
      const BeliefSummary& b = filter.Summary();
      std::cout << k << ": x " << b.mean.x_m << " y " << b.mean.y_m << " heading "
                << b.mean.heading_rad << " modes " << b.num_modes
                << (b.converged ? " converged" : "") << " confidence " << b.confidence << "\n";
    }
    return 0;
  });
}
