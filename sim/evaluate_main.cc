// evaluate: compares estimated poses with a simulated scene's ground truth.
//
//   evaluate --truth DIR --estimate FILE [--json] [--plot PNG] [--html HTML] [--particles CSV]
#include <Eigen/Geometry>
#include <cmath>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "base/cli.h"
#include "base/file_util.h"
#include "featuredb/package_reader.h"
#include "sim/evaluate.h"

namespace {

using helimap::ExitWithError;
using helimap::Status;
constexpr const char* kProgram = "evaluate";

// world_from_map of a package, from its images' camera centres and the scene's true ones.
helimap::Expected<helimap::sim::MapAlignment> AlignmentFromPackage(
    const helimap::sim::GroundTruth& truth, const std::string& path) {
  auto reader = helimap::featuredb::PackageReader::Open(path);
  if (!reader.ok()) return reader.status();
  std::vector<std::pair<std::string, Eigen::Vector3d>> centres;
  for (size_t i = 0; i < reader->num_images(); ++i) {
    auto image = reader->Image(i);
    if (!image.ok()) return image.status();
    const double* q = image->record->cam_from_map_q;
    const double* t = image->record->cam_from_map_t;
    const Eigen::Quaterniond rotation(q[0], q[1], q[2], q[3]);
    const Eigen::Vector3d centre =
        -(rotation.normalized().toRotationMatrix().transpose() * Eigen::Vector3d(t[0], t[1], t[2]));
    centres.emplace_back(std::string(image->name), centre);
  }
  auto alignment = helimap::sim::AlignMapToTruth(truth, centres);
  if (!alignment.ok()) return alignment.status().WithContext(path);
  return alignment;
}

int Main(int argc, char** argv) {
  helimap::ArgParser args(
      "evaluate",
      "Compares estimated poses (CSV name_or_step,x_m,y_m[,z_m][,heading_rad][,converged]) with "
      "the "
      "ground truth of a `simulate scene` folder: errors, percentiles, recall, convergence.");
  args.AddOption("truth", "scene folder written by `simulate scene`", "", /*required=*/true);
  args.AddOption("estimate", "estimate CSV", "", /*required=*/true);
  args.AddFlag("json", "print JSON instead of a table");
  args.AddOption("plot", "write the trajectory over the orthophoto to this PNG");
  args.AddOption("html", "write an HTML summary (with --plot, it links the PNG)");
  args.AddOption("particles", "particle CSV step,x_m,y_m[,weight] (last step is drawn)");
  args.AddOption("map",
                 "map package (.hmap) the estimates are in: align its frame to the world through "
                 "its aerial camera centres before scoring");
  args.AddOption("wrong-place-m", "a converged estimate farther than this is wrong", "2.0");
  if (Status s = args.Parse(argc, argv); !s.ok()) return ExitWithError(kProgram, s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  auto truth = helimap::sim::ReadGroundTruth(args.Get("truth"));
  if (!truth.ok()) return ExitWithError(kProgram, truth.status());
  auto estimates = helimap::sim::ReadEstimates(args.Get("estimate"));
  if (!estimates.ok()) return ExitWithError(kProgram, estimates.status());
  if (args.Has("map")) {
    auto alignment = AlignmentFromPackage(*truth, args.Get("map"));
    if (!alignment.ok()) return ExitWithError(kProgram, alignment.status());
    helimap::sim::ApplyAlignment(*alignment, &*estimates);
    std::cerr << "evaluate: map frame aligned to the world through " << alignment->num_images
              << " aerial cameras (scale " << alignment->scale << ", yaw "
              << alignment->yaw_rad * 180.0 / M_PI << " deg, RMS " << alignment->rms_m << " m)\n";
  }
  helimap::sim::EvaluationOptions options;
  auto wrong = args.GetDouble("wrong-place-m");
  if (!wrong.ok()) return ExitWithError(kProgram, wrong.status());
  options.wrong_place_m = *wrong;
  auto result = helimap::sim::Evaluate(*truth, *estimates, options);
  if (!result.ok()) return ExitWithError(kProgram, result.status());
  std::vector<helimap::sim::Particle> particles;
  if (args.Has("particles")) {
    auto p = helimap::sim::ReadParticles(args.Get("particles"));
    if (!p.ok()) return ExitWithError(kProgram, p.status());
    particles = std::move(*p);
  }
  std::string plot_rel;
  if (args.Has("plot")) {
    auto image = helimap::sim::DrawTrajectory(*truth, *result, particles);
    if (!image.ok()) return ExitWithError(kProgram, image.status());
    std::vector<uchar> png;
    cv::imencode(".png", *image, png);
    const std::string path = args.Get("plot");
    if (Status s = helimap::WriteFileAtomically(path, png.data(), png.size()); !s.ok()) {
      return ExitWithError(kProgram, s);
    }
    plot_rel = path.substr(path.rfind('/') + 1);
  }
  if (args.Has("html")) {
    const std::string html = helimap::sim::EvaluationToHtml(
        *result, "helimap evaluation: " + args.Get("estimate"), plot_rel);
    if (Status s = helimap::WriteFileAtomically(args.Get("html"), html); !s.ok()) {
      return ExitWithError(kProgram, s);
    }
  }
  std::cout << (args.Flag("json") ? helimap::sim::EvaluationToJson(*result)
                                  : helimap::sim::EvaluationToText(*result));
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return helimap::RunCli(kProgram, [&] { return Main(argc, argv); });
}
