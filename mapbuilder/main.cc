// mapbuilder: aerial images or video -> COLMAP SfM -> geo-referenced copter-generated map package.
#include <cstdio>
#include <iostream>
#include <sstream>
#include <string>

#include "base/cli.h"
#include "base/logging.h"
#include "mapbuilder/pipeline.h"

#ifdef HELIMAP_HAVE_ORBITAL_CHECK
#include "geomatch/check_orbital_command.h"
#endif

namespace helimap::mapbuilder {
namespace {

constexpr char kProgram[] = "mapbuilder";

std::string FormatFraction(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.2f", v);
  return buf;
}

// The mapper's models and what the merge and rescue passes made of them.
void PrintModels(const BuildReport& r) {
  const CompletionResult& c = r.completion;
  if (r.num_models > 1) {
    std::printf("models:       %d from the mapper (images:", r.num_models);
    for (long long n : r.model_sizes) std::printf(" %lld", n);
    std::printf(")%s\n", c.merged ? "" : ", not merged");
    for (const auto& p : c.placements) {
      if (p.model == 0) continue;
      if (p.placed && p.placed_by == "bridges") {
        std::printf("  model %d (%lld images) placed by %d landmarks shared with the map, merged\n",
                    p.model, p.num_images, p.num_bridges);
      } else if (p.placed) {
        std::printf("  model %d (%lld images) placed by GPS (RMS %.2f m) and merged\n", p.model,
                    p.num_images, p.gps_rms_m);
      } else {
        std::printf("  model %d (%lld images) %s\n", p.model, p.num_images, p.reason.c_str());
      }
    }
  }
  if (c.merged) {
    std::printf("merge:        %d -> %d images in one model\n", c.registered_mapper,
                c.registered_merged);
  }
  if (c.rescue_ran) {
    std::printf("rescue:       %lld new pairs, %lld verified; %d -> %d images registered\n",
                c.rescue_pairs, c.rescue_verified, c.registered_merged, c.registered_final);
    if (!c.rescue_failure.empty()) {
      std::printf("  rescue mapper failed, map kept without it: %s\n", c.rescue_failure.c_str());
    }
  }
}

// Every offered image that is not in the map, with the reason.
void PrintNotInMap(const BuildReport& r) {
  int n = 0;
  for (const auto& io : r.images) n += io.registered ? 0 : 1;
  n += static_cast<int>(r.skipped.size());
  if (n == 0) return;
  std::printf("not in the map: %d of %d offered images\n", n, r.num_input_images);
  for (const auto& s : r.skipped)
    std::printf("  %s: skipped: %s\n", s.name.c_str(), s.reason.c_str());
  for (const auto& io : r.images) {
    if (!io.registered) std::printf("  %s: %s\n", io.name.c_str(), io.reason.c_str());
  }
}

void PrintSummary(const BuildReport& r) {
  std::printf("package:      %s\n", r.package_path.c_str());
  std::printf("images:       %d offered, %d used, %zu skipped, %d registered\n", r.num_input_images,
              r.num_used_images, r.skipped.size(), r.num_registered);
  std::printf("landmarks:    %lld (mean track %.2f, mean reprojection error %.3f px)\n",
              r.num_landmarks, r.mean_track_length, r.mean_reprojection_error_px);
  std::printf("pairs:        %lld selected (%s), %lld verified\n", r.num_pairs,
              r.pair_strategy.c_str(), r.num_verified_pairs);
  PrintModels(r);
  if (r.geo_registered) {
    std::printf(
        "georef:       GPS similarity, %d inliers, RMS %.2f m (all %.2f m: horizontal %.2f m, "
        "vertical %.2f m)\n",
        r.gps_inliers, r.gps_rms_m, r.gps_rms_all_m, r.gps_rms_horizontal_m, r.gps_rms_vertical_m);
  } else {
    std::printf("georef:       %s (no geo-reference)\n", r.georef_method.c_str());
  }
  double total = 0;
  for (const auto& t : r.timings) {
    std::printf("  %-9s %8.1f s%s\n", t.stage.c_str(), t.seconds, t.resumed ? " (resumed)" : "");
    total += t.seconds;
  }
  std::printf("  %-9s %8.1f s\n", "total", total);
  std::printf("report:       %s, %s\n", r.report_json_path.c_str(), r.report_png_path.c_str());
  PrintNotInMap(r);
}

// Every option of `mapbuilder build`, with the defaults of `d`.
void DeclareBuildOptions(const BuildOptions& d, ArgParser* parser) {
  ArgParser& args = *parser;
  args.AddOption("images", "folder of stills (JPEG, PNG, TIFF incl. 16-bit; EXIF GPS/focal used)");
  args.AddOption("video", "video file (mp4, avi, ...); keyframes chosen by overlap and sharpness");
  args.AddOption("telemetry",
                 "GPS side file: simulator CSV (frame|name,time_s,lat_deg,lon_deg,alt_m) or DJI "
                 ".SRT; default: <video>.srt, video_telemetry.csv or gps.csv next to the input");
  args.AddOption("out", "package file to write (.hmap)", "", true);
  args.AddOption("work", "work folder with every stage's output (default: <out>.work)");
  args.AddOption("camera",
                 "intrinsics file {model,width,height,params} (default: cameras.json "
                 "next to the input, else EXIF priors scaled to the decoded size)");
  args.AddOption("camera-model", "COLMAP model for EXIF priors (SIMPLE_RADIAL, RADIAL, OPENCV...)",
                 d.camera_model);
  args.AddOption("refine-intrinsics",
                 "auto|yes|no: refine focal/distortion in bundle adjustment (auto: only for "
                 "EXIF priors)",
                 "auto");
  args.AddOption("features", "extractor: surf|sift|rootsift|orb|akaze", "surf");
  args.AddOption("equalization", "contrast step: none|global_luma|clahe", "global_luma");
  args.AddOption("max-features", "features kept per image",
                 std::to_string(d.features.max_features));
  args.AddOption("min-features",
                 "re-detect at a lower threshold while an image gives fewer (0 = off; stored in "
                 "the package, the rover does the same)",
                 std::to_string(d.features.min_features));
  args.AddOption("upsample-below",
                 "enlarge images whose longer side is under this many pixels 2x before detection "
                 "(0 = off; stored in the package)",
                 std::to_string(d.features.upsample_below_px));
  args.AddOption("hessian-threshold", "SURF det(H) threshold (lower: more features)",
                 std::to_string(static_cast<int>(d.features.surf.hessian_threshold)));
  args.AddOption("pairs", "pair selection: auto|exhaustive|sequential|spatial|retrieval", "auto");
  args.AddOption("spatial-neighbors", "spatial: nearest neighbours by GPS per image",
                 std::to_string(d.pairs.spatial_num_neighbors));
  args.AddOption("sequential-overlap", "sequential: each frame with the next N",
                 std::to_string(d.pairs.sequential_overlap));
  args.AddOption("retrieval-neighbors", "retrieval: most similar N per image",
                 std::to_string(d.pairs.retrieval_num_neighbors));
  args.AddOption("ratio", "Lowe ratio test threshold", "0.8");
  args.AddOption("max-error", "RANSAC verification error, pixels",
                 std::to_string(d.verification.max_error_px));
  args.AddOption("init-min-tri-angle", "mapper initial pair min triangulation angle, degrees",
                 std::to_string(d.mapper.init_min_tri_angle_deg));
  args.AddOption("mapper-timeout", "time limit of colmap mapper, seconds (0 = none)",
                 std::to_string(static_cast<int>(d.mapper.timeout_s)));
  args.AddOption("colmap", "COLMAP executable", d.mapper.colmap_executable);
  args.AddOption("threads", "worker threads", std::to_string(d.num_threads));
  args.AddOption("ellipsoid", "GPS ellipsoid: wgs84|mars|A,F (semi-major axis m, flattening)",
                 "wgs84");
  args.AddOption("enu-origin", "ENU origin lat,lon,alt (default: first GPS fix)");
  args.AddOption("gps-inlier-m", "GPS similarity RANSAC inlier threshold, metres",
                 std::to_string(d.georef.inlier_threshold_m));
  args.AddOption("gps-vertical-weight",
                 "weight of GPS altitude vs. horizontal position in the fit, (0, 1]; below 1 "
                 "the model is levelled by its own ground plane first",
                 std::to_string(d.georef.vertical_weight));
  args.AddFlag("no-gps", "ignore GPS (map stays in its own, gravity-aligned frame)");
  args.AddOption("flying-height",
                 "without GPS: median camera height above ground, metres "
                 "(fixes the metric scale)");
  args.AddOption("baseline", "without GPS: first-to-last camera distance, metres (metric scale)");
  args.AddOption("min-images", "fewer usable images is an error", std::to_string(d.min_images));
  args.AddOption("max-images", "use only the first N images (0 = all)", "0");
  args.AddOption("target-overlap", "video: keyframe when overlap with the last drops below",
                 std::to_string(d.keyframes.target_overlap));
  args.AddOption("dataset-name", "name stored in the package (default: input folder name)");
  args.AddOption("min-registered",
                 "fail (exit 3) when fewer than this fraction of the offered images are in the "
                 "map; the package is then written as <out>.incomplete.hmap for inspection",
                 FormatFraction(d.min_registered));
  args.AddFlag("no-merge", "do not merge the mapper's models by their GPS");
  args.AddFlag("no-rescue", "no second pass for images the map does not hold");
  args.AddOption("rescue-neighbors", "rescue: nearest images by GPS paired with a left-out image",
                 std::to_string(d.completion.rescue_neighbors));
  args.AddFlag("force", "ignore completed stages and run everything again");
}

int Build(int argc, const char* const* argv) {
  const BuildOptions d = DefaultBuildOptions();
  ArgParser args("mapbuilder build",
                 "Builds a copter-generated map package from aerial stills (--images) or a video "
                 "(--video):\nfeatures -> pairs -> matching + verification -> colmap mapper -> "
                 "geo-registration -> package + report.\nStage outputs stay in --work; re-running "
                 "the same command resumes after the last completed stage.");
  DeclareBuildOptions(d, &args);
  if (Status s = args.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  BuildOptions o = d;
  o.images_dir = args.Get("images");
  o.video_path = args.Get("video");
  o.telemetry_path = args.Get("telemetry");
  o.out_package = args.Get("out");
  o.work_dir = args.Get("work");
  o.camera_json = args.Get("camera");
  o.camera_model = args.Get("camera-model");
  o.dataset_name = args.Get("dataset-name");
  o.force = args.Flag("force");
  o.use_gps = !args.Flag("no-gps");
  o.mapper.colmap_executable = args.Get("colmap");
  const std::string refine = args.Get("refine-intrinsics");
  if (refine == "auto") {
    o.refine_intrinsics = RefineIntrinsics::kAuto;
  } else if (refine == "yes") {
    o.refine_intrinsics = RefineIntrinsics::kYes;
  } else if (refine == "no") {
    o.refine_intrinsics = RefineIntrinsics::kNo;
  } else {
    return ExitWithError(kProgram, Status::InvalidArgument("--refine-intrinsics: auto|yes|no"));
  }
  auto type = features::FeatureTypeFromName(args.Get("features"));
  if (!type.ok()) return ExitWithError(kProgram, type.status());
  o.features.type = *type;
  auto eq = features::EqualizationFromName(args.Get("equalization"));
  if (!eq.ok()) return ExitWithError(kProgram, eq.status());
  o.features.equalization = *eq;
  if (*type == features::FeatureType::kOrb || *type == features::FeatureType::kAkaze) {
    o.matcher.algorithm = features::MatchAlgorithm::kFlannHierarchical;
  }
  auto strategy = PairStrategyFromName(args.Get("pairs"));
  if (!strategy.ok()) return ExitWithError(kProgram, strategy.status());
  o.pairs.strategy = *strategy;
  auto get_int = [&](const char* name, int* out) -> Status {
    HELIMAP_ASSIGN_OR_RETURN(long long v, args.GetInt(name));
    *out = static_cast<int>(v);
    return Status::Ok();
  };
  auto get_double = [&](const char* name, double* out) -> Status {
    HELIMAP_ASSIGN_OR_RETURN(double v, args.GetDouble(name));
    *out = v;
    return Status::Ok();
  };
  for (Status s :
       {get_int("max-features", &o.features.max_features),
        get_int("min-features", &o.features.min_features),
        get_int("upsample-below", &o.features.upsample_below_px),
        get_double("hessian-threshold", &o.features.surf.hessian_threshold),
        get_int("spatial-neighbors", &o.pairs.spatial_num_neighbors),
        get_int("sequential-overlap", &o.pairs.sequential_overlap),
        get_int("retrieval-neighbors", &o.pairs.retrieval_num_neighbors),
        get_double("ratio", &o.matcher.ratio),
        get_double("max-error", &o.verification.max_error_px),
        get_double("init-min-tri-angle", &o.mapper.init_min_tri_angle_deg),
        get_double("mapper-timeout", &o.mapper.timeout_s), get_int("threads", &o.num_threads),
        get_int("min-images", &o.min_images), get_int("max-images", &o.scan.max_images),
        get_double("gps-inlier-m", &o.georef.inlier_threshold_m),
        get_double("gps-vertical-weight", &o.georef.vertical_weight),
        get_double("target-overlap", &o.keyframes.target_overlap)}) {
    if (!s.ok()) return ExitWithError(kProgram, s);
  }
  o.mapper.num_threads = o.num_threads;
  o.keyframes.min_overlap = std::min(o.keyframes.min_overlap, o.keyframes.target_overlap);
  const std::string ell = args.Get("ellipsoid");
  if (ell.find(',') != std::string::npos) {
    auto v = args.GetDoubles("ellipsoid");
    if (!v.ok() || v->size() != 2) {
      return ExitWithError(kProgram, Status::InvalidArgument("--ellipsoid A,F needs two numbers"));
    }
    o.ellipsoid.name = "custom";
    o.ellipsoid.a_m = (*v)[0];
    o.ellipsoid.f = (*v)[1];
  } else {
    auto e = geo::Ellipsoid::FromName(ell);
    if (!e.ok()) return ExitWithError(kProgram, e.status());
    o.ellipsoid = *e;
  }
  if (args.Has("enu-origin")) {
    auto v = args.GetDoubles("enu-origin");
    if (!v.ok() || v->size() != 3) {
      return ExitWithError(kProgram,
                           Status::InvalidArgument("--enu-origin needs lat,lon,alt (3 numbers)"));
    }
    o.enu_origin = geo::Geodetic{(*v)[0], (*v)[1], (*v)[2]};
  }
  if (args.Has("flying-height") && args.Has("baseline")) {
    return ExitWithError(
        kProgram, Status::InvalidArgument("give at most one of --flying-height, --baseline"));
  }
  if (args.Has("flying-height")) {
    o.scale_hint.kind = geo::MetricScaleHint::Kind::kFlyingHeight;
    if (Status s = get_double("flying-height", &o.scale_hint.value_m); !s.ok()) {
      return ExitWithError(kProgram, s);
    }
  } else if (args.Has("baseline")) {
    o.scale_hint.kind = geo::MetricScaleHint::Kind::kBaseline;
    if (Status s = get_double("baseline", &o.scale_hint.value_m); !s.ok()) {
      return ExitWithError(kProgram, s);
    }
  }
  if (Status s = get_double("min-registered", &o.min_registered); !s.ok()) {
    return ExitWithError(kProgram, s);
  }
  if (Status s = get_int("rescue-neighbors", &o.completion.rescue_neighbors); !s.ok()) {
    return ExitWithError(kProgram, s);
  }
  o.completion.merge = !args.Flag("no-merge");
  o.completion.rescue = !args.Flag("no-rescue");
  auto report = BuildMap(o);
  if (!report.ok()) return ExitWithError(kProgram, report.status());
  PrintSummary(*report);
  if (!report->complete) {
    std::fprintf(stderr,
                 "mapbuilder: the map is incomplete: %s; written for inspection only as %s "
                 "(see 'not in the map' above; lower --min-registered to accept it)\n",
                 report->failure.c_str(), report->package_path.c_str());
    return 3;
  }
  return 0;
}

int Main(int argc, const char* const* argv) {
  std::string usage =
      "usage: mapbuilder build --images DIR | --video FILE [--telemetry FILE] --out PKG "
      "[--work DIR] [options]\n       mapbuilder build --help   (every option)\n";
#ifdef HELIMAP_HAVE_ORBITAL_CHECK
  usage +=
      "       mapbuilder check-orbital PKG --orbital IMAGE [--georef JSON] [--out PKG2] "
      "[options]   (package vs orbital image; --help for every option)\n";
#endif
  if (argc < 2 || std::string(argv[1]) == "--help" || std::string(argv[1]) == "-h") {
    std::cout << usage;
    return argc < 2 ? 2 : 0;
  }
  const std::string cmd = argv[1];
  if (cmd == "build") return Build(argc, argv);
#ifdef HELIMAP_HAVE_ORBITAL_CHECK
  // geomatch's command expects its own name in argv[0].
  if (cmd == "check-orbital") return geomatch::RunCheckOrbitalCommand(argc - 1, argv + 1);
#endif
  std::fprintf(stderr, "mapbuilder: unknown command '%s'\n%s", cmd.c_str(), usage.c_str());
  return 2;
}

}  // namespace
}  // namespace helimap::mapbuilder

int main(int argc, char** argv) {
  return helimap::RunCli("mapbuilder", [&] { return helimap::mapbuilder::Main(argc, argv); });
}
