// Real-imagery benchmark of `localizer image` (issue 7): a map built from every other caliterra
// frame localizes the frames held out of it, scored against their positions in a reconstruction
// of all frames. Run by bench/localizer/caliterra_heldout.sh, which builds both packages:
//
//   bench_caliterra_heldout --full ALL.hmap --map HALF.hmap --images DIR [--within 2] [--max N]
//
// The two packages have their own (GPS-registered) frames; the map's frame is put into the full
// reconstruction's frame by the similarity (Umeyama) of the camera centres the two share, so the
// score measures the localizer, not the GPS. Per held-out frame: the PnP camera centre (the
// localizer's metric pose) in the full frame against that frame's centre there. Prints one table.
#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "base/cli.h"
#include "featuredb/map_data.h"
#include "featuredb/package_reader.h"
#include "localizer/localizer.h"

namespace helimap {
namespace {

constexpr char kProgram[] = "bench_caliterra_heldout";

Eigen::Vector3d CentreOf(const featuredb::MapImage& im) {
  const std::array<double, 3> c = featuredb::CameraCentre(im);
  return {c[0], c[1], c[2]};
}

Expected<featuredb::MapPackage> Load(const std::string& path) {
  HELIMAP_ASSIGN_OR_RETURN(featuredb::PackageReader r, featuredb::PackageReader::Open(path));
  return r.ReadAll();
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size())));
  return v[k];
}

Status Run(const ArgParser& args) {
  HELIMAP_ASSIGN_OR_RETURN(featuredb::MapPackage full, Load(args.Get("full")));
  HELIMAP_ASSIGN_OR_RETURN(featuredb::MapPackage half, Load(args.Get("map")));
  HELIMAP_ASSIGN_OR_RETURN(double within_m, args.GetDouble("within"));
  HELIMAP_ASSIGN_OR_RETURN(long long max_queries, args.GetInt("max"));
  std::map<std::string, Eigen::Vector3d> full_centre;
  for (const auto& im : full.images) full_centre[im.name] = CentreOf(im);
  std::vector<Eigen::Vector3d> src, dst;
  std::map<std::string, bool> in_map;
  for (const auto& im : half.images) {
    in_map[im.name] = true;
    auto it = full_centre.find(im.name);
    if (it == full_centre.end()) continue;
    src.push_back(CentreOf(im));
    dst.push_back(it->second);
  }
  if (src.size() < 3) {
    return Status::FailedPrecondition(args.Get("map") + " shares fewer than 3 images with " +
                                      args.Get("full"));
  }
  Eigen::Matrix3Xd s(3, static_cast<Eigen::Index>(src.size()));
  Eigen::Matrix3Xd d(3, static_cast<Eigen::Index>(src.size()));
  for (size_t i = 0; i < src.size(); ++i) {
    s.col(static_cast<Eigen::Index>(i)) = src[i];
    d.col(static_cast<Eigen::Index>(i)) = dst[i];
  }
  const Eigen::Matrix4d full_from_map = Eigen::umeyama(s, d, true);
  auto to_full = [&](const Eigen::Vector3d& p) {
    return Eigen::Vector3d((full_from_map * p.homogeneous()).head<3>());
  };
  double align_ss = 0.0;
  for (size_t i = 0; i < src.size(); ++i) align_ss += (to_full(src[i]) - dst[i]).squaredNorm();
  const double align_rms = std::sqrt(align_ss / static_cast<double>(src.size()));

  if (half.cameras.empty()) return Status::FailedPrecondition(args.Get("map") + ": no camera");
  const auto& mc = half.cameras.front();
  HELIMAP_ASSIGN_OR_RETURN(localizer::CameraIntrinsics camera,
                           localizer::CameraIntrinsics::FromColmap(
                               featuredb::CameraModelName(mc.model), static_cast<int>(mc.width),
                               static_cast<int>(mc.height), mc.params));
  localizer::LocalizerOptions lo;
  lo.birds_eye = false;  // Nadir aerial queries against nadir aerial map images.
  if (args.Get("similarity-score") == "inliers") {
    lo.similarity.score = localizer::ImageSimilarityScorer::Score::kInliers;
  } else if (args.Get("similarity-score") != "hausdorff") {
    return Status::InvalidArgument("--similarity-score: hausdorff or inliers");
  }
  HELIMAP_ASSIGN_OR_RETURN(localizer::Localizer loc,
                           localizer::Localizer::Open(args.Get("map"), lo));

  std::vector<double> errors, times_ms, extract_ms;
  int queries = 0, localized = 0, with_pose = 0, within = 0, top1_nearest = 0;
  std::printf("%-14s %8s %8s %10s %10s %9s\n", "held-out", "inliers", "PnP", "error [m]",
              "top-1 [m]", "time [ms]");
  for (const auto& im : full.images) {
    if (in_map.count(im.name)) continue;
    if (max_queries > 0 && queries >= max_queries) break;
    const std::string path = args.Get("images") + "/" + im.name;
    cv::Mat image = cv::imread(path, cv::IMREAD_COLOR);
    if (image.empty()) return Status::NotFound(path + ": cannot read the held-out image");
    localizer::CameraIntrinsics cam = camera;
    if (image.cols != cam.width || image.rows != cam.height)
      cam = cam.Scaled(image.cols, image.rows);
    ++queries;
    HELIMAP_ASSIGN_OR_RETURN(localizer::LocalizationResult r,
                             loc.LocalizeImage(image, cam, nullptr));
    times_ms.push_back(r.timings.total_ms);
    extract_ms.push_back(r.timings.extract_ms);
    const Eigen::Vector3d truth = full_centre[im.name];
    double top1_err = -1.0;
    if (r.localized) {
      ++localized;
      top1_err = (to_full(r.candidates.front().camera_center_m) - truth).head<2>().norm();
      // Is the best candidate the map image nearest to the truth?
      double best = 1e300;
      std::string nearest;
      for (const auto& m : half.images) {
        const double dd = (to_full(CentreOf(m)) - truth).head<2>().norm();
        if (dd < best) best = dd, nearest = m.name;
      }
      if (nearest == r.candidates.front().image_name) ++top1_nearest;
    }
    double err = -1.0;
    if (r.pnp) {
      ++with_pose;
      err = (to_full(r.pnp->camera_center_m) - truth).norm();
      errors.push_back(err);
      if (err <= within_m) ++within;
    }
    std::printf("%-14s %8d %8d %10.2f %10.2f %9.0f\n", im.name.c_str(),
                r.localized ? r.candidates.front().num_inliers : 0, r.pnp ? r.pnp->num_inliers : 0,
                err, top1_err, r.timings.total_ms);
  }
  if (queries == 0) return Status::FailedPrecondition("no held-out image: the map has them all");
  const double scale = std::cbrt(full_from_map.topLeftCorner<3, 3>().determinant());
  std::printf(
      "\nmap %zu images, full %zu images, map->full similarity from %zu shared centres: "
      "scale %.4f, RMS %.3f m\n",
      half.images.size(), full.images.size(), src.size(), scale, align_rms);
  std::printf("%-44s %10s\n", "caliterra held-out frames", "value");
  std::printf("%-44s %10d\n", "queries", queries);
  std::printf("%-44s %9.1f%%\n", "localized (a map image passed)", 100.0 * localized / queries);
  std::printf("%-44s %9.1f%%\n", "best candidate = nearest map image",
              100.0 * top1_nearest / queries);
  std::printf("%-44s %9.1f%%\n", "PnP pose", 100.0 * with_pose / queries);
  char label[64];
  std::snprintf(label, sizeof(label), "within %.1f m (3-D camera centre)", within_m);
  std::printf("%-44s %9.1f%%\n", label, 100.0 * within / queries);
  std::printf("%-44s %10.3f\n", "median error [m] (with pose)", Percentile(errors, 0.5));
  std::printf("%-44s %10.3f\n", "p95 error [m] (with pose)", Percentile(errors, 0.95));
  std::printf("%-44s %10.0f\n", "median time per query [ms]", Percentile(times_ms, 0.5));
  std::printf("%-44s %10.0f\n", "median feature extraction [ms]", Percentile(extract_ms, 0.5));
  return Status::Ok();
}

}  // namespace
}  // namespace helimap

int main(int argc, char** argv) {
  using helimap::ArgParser;
  ArgParser args(helimap::kProgram,
                 "Localizes caliterra frames held out of a map against a full reconstruction.");
  args.AddOption("full", "package of a reconstruction of all frames", "", true);
  args.AddOption("map", "package built from a subset (e.g. every other frame)", "", true);
  args.AddOption("images", "folder of the frames", "", true);
  args.AddOption("within", "success radius, metres", "2");
  args.AddOption("max", "at most N queries (0 = all)", "0");
  args.AddOption("similarity-score", "map image score: hausdorff (1 / (1 + h)) | inliers",
                 "hausdorff");
  if (auto s = args.Parse(argc, argv, 1); !s.ok())
    return helimap::ExitWithError(helimap::kProgram, s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  if (auto s = helimap::Run(args); !s.ok()) return helimap::ExitWithError(helimap::kProgram, s);
  return 0;
}
