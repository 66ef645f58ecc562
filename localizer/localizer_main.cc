// `localizer`: rover localization in a copter-generated map.
//   localizer image --map PKG --image Q.png [--camera cameras.json] [--mount mount.json]
//                   [--prior x,y,r] [--perspective] [--json] [query options]
//   localizer sequence --map PKG --images DIR --odometry odo.csv --out track.csv
//                   [--camera cameras.json] [--mount mount.json] [--truth path.csv]
//                   [--plot out.png] [--seed N] [--particles N] [query options]
// query options (both commands): --contrast, --local-contrast-sigma, --query-hessian,
//   --query-max-features, --ratio, --checks, --min-inliers, --ransac-threshold, --max-candidates,
//   --no-pnp, --no-fast-pass, --no-ground-ransac (see --help).
#include <cmath>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <limits>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "base/cli.h"
#include "base/file_util.h"
#include "base/logging.h"
#include "localizer/io.h"
#include "localizer/localizer.h"
#include "localizer/tracker.h"
#ifdef HELIMAP_HAVE_TRACKING
#include "geomatch/track_command.h"
#endif

namespace helimap {
namespace localizer {
namespace {

constexpr char kProgram[] = "localizer";

// A default value for --help: shortest round-trip text of `v`.
std::string Num(double v) {
  std::ostringstream out;
  out << v;
  return out.str();
}

void AddCommon(ArgParser* args) {
  args->AddOption("map", "the map package (.hmap)", "", true);
  args->AddOption("camera", "intrinsics JSON of the query camera (cameras.json)");
  args->AddOption("mount", "camera mount JSON (mount.json: height_m, pitch_down_deg)");
  args->AddFlag("perspective",
                "match the rover image as it is (default: warp it to a bird's-eye view first)");
  // Rover-side query and matching settings (LocalizerOptions; defaults shown are the library's).
  const LocalizerOptions d;
  args->AddOption("contrast",
                  "extra contrast step on the query before the package's own equalization: "
                  "none | clahe | local (local contrast normalization; for a changed sun)",
                  "none");
  args->AddOption("local-contrast-sigma", "Gaussian sigma of --contrast local, query pixels",
                  Num(d.query.local_contrast_sigma_px));
  args->AddOption("query-hessian",
                  "SURF Hessian threshold for the query (SURF packages; 0 = the package's)", "0");
  args->AddOption("query-max-features",
                  "strongest query points kept (-1 = the package's setting, 0 = all)", "-1");
  args->AddOption("ratio", "ratio-test threshold d1/d2 across the searched tiles, in (0, 1]",
                  Num(d.matcher.ratio));
  args->AddOption("checks",
                  "descriptors compared per query point in the nearest-neighbour search "
                  "(more: slower, closer to exact)",
                  std::to_string(d.matcher.checks));
  args->AddOption("min-inliers",
                  "weak-match rejection: a map image with fewer RANSAC inliers scores 0 "
                  "(the rover paper's 20)",
                  std::to_string(d.similarity.min_inliers));
  args->AddOption("ransac-threshold", "per-map-image RANSAC inlier distance, query pixels",
                  Num(d.similarity.ransac_threshold_px));
  args->AddOption("max-candidates", "strong map images reported, best first",
                  std::to_string(d.max_candidates));
  args->AddFlag("no-pnp", "skip the metric 6-DoF pose (PnP): image similarity only");
  args->AddFlag("no-fast-pass",
                "always search with all query points and --checks (default: first the " +
                    std::to_string(d.fast_pass.max_features) + " strongest with " +
                    std::to_string(d.fast_pass.checks) + " checks, kept when PnP has >= " +
                    std::to_string(d.fast_pass.accept_pnp_inliers) + " inliers)");
  args->AddFlag("no-ground-ransac",
                "skip the ratio-free ground-plane pose fallback (bird's-eye mode, used when PnP "
                "finds no pose)");
  args->AddOption("pnp-solver", "PnP minimal solver / RANSAC: epnp | sqpnp | ippe | ap3p | usac",
                  PnpSolverName(d.pnp.solver));
  args->AddOption("pnp-refine", "PnP polish on the inliers: lm | vvs | none",
                  PnpRefinementName(d.pnp.refinement));
  args->AddOption(
      "similarity-score",
      "map image score: hausdorff (the paper's 1 / (1 + h)) | inliers (n / (1 + h))",
      d.similarity.score == ImageSimilarityScorer::Score::kHausdorff ? "hausdorff" : "inliers");
}

// Camera defaults: a JSON next to the images (../cameras.json), else required.
Expected<CameraIntrinsics> CameraFor(const ArgParser& args, const std::string& near) {
  std::string path = args.Get("camera");
  if (path.empty()) path = near + "/../cameras.json";
  if (!PathExists(path)) {
    return Status::InvalidArgument("no intrinsics: pass --camera cameras.json (looked for " + path +
                                   ")");
  }
  return ReadCameraJson(path);
}

Expected<LocalizerOptions> OptionsFor(const ArgParser& args, const std::string& near) {
  LocalizerOptions o;
  std::string mount = args.Get("mount");
  if (mount.empty() && PathExists(near + "/../mount.json")) mount = near + "/../mount.json";
  if (!mount.empty()) {
    HELIMAP_ASSIGN_OR_RETURN(o.mount, ReadMountJson(mount));
  }
  o.birds_eye = !args.Flag("perspective");
  const std::string contrast = args.Get("contrast");
  if (contrast == "none") {
    o.query.contrast = QueryContrast::kNone;
  } else if (contrast == "clahe") {
    o.query.contrast = QueryContrast::kClahe;
  } else if (contrast == "local") {
    o.query.contrast = QueryContrast::kLocalContrast;
  } else {
    return Status::InvalidArgument("--contrast must be none, clahe or local, not '" + contrast +
                                   "'");
  }
  const std::pair<const char*, double*> reals[] = {
      {"local-contrast-sigma", &o.query.local_contrast_sigma_px},
      {"query-hessian", &o.query.hessian_threshold},
      {"ratio", &o.matcher.ratio},
      {"ransac-threshold", &o.similarity.ransac_threshold_px}};
  for (const auto& [name, field] : reals) {
    HELIMAP_ASSIGN_OR_RETURN(*field, args.GetDouble(name));
  }
  const std::pair<const char*, int*> ints[] = {{"query-max-features", &o.query.max_features},
                                               {"checks", &o.matcher.checks},
                                               {"min-inliers", &o.similarity.min_inliers},
                                               {"max-candidates", &o.max_candidates}};
  for (const auto& [name, field] : ints) {
    HELIMAP_ASSIGN_OR_RETURN(const long long v, args.GetInt(name));
    if (v < std::numeric_limits<int>::min() || v > std::numeric_limits<int>::max()) {
      return Status::InvalidArgument(std::string("--") + name + " out of range");
    }
    *field = static_cast<int>(v);
  }
  HELIMAP_ASSIGN_OR_RETURN(o.pnp.solver, PnpSolverFromName(args.Get("pnp-solver")));
  HELIMAP_ASSIGN_OR_RETURN(o.pnp.refinement, PnpRefinementFromName(args.Get("pnp-refine")));
  const std::string score = args.Get("similarity-score");
  if (score == "hausdorff") {
    o.similarity.score = ImageSimilarityScorer::Score::kHausdorff;
  } else if (score == "inliers") {
    o.similarity.score = ImageSimilarityScorer::Score::kInliers;
  } else {
    return Status::InvalidArgument("--similarity-score must be hausdorff or inliers, not '" +
                                   score + "'");
  }
  o.estimate_pose = !args.Flag("no-pnp");
  o.fast_pass.enabled = !args.Flag("no-fast-pass");
  o.ground_ransac.enabled = !args.Flag("no-ground-ransac");
  return o;  // Localizer::Open checks the values (its messages name the option's field).
}

std::string Dirname(const std::string& path) {
  const size_t s = path.find_last_of('/');
  return s == std::string::npos ? "." : path.substr(0, s);
}

int RunImage(int argc, const char* const* argv) {
  ArgParser args("localizer image", "Localizes one query image in a map package.");
  AddCommon(&args);
  args.AddOption("image", "the query image", "", true);
  args.AddOption("prior", "search only near x,y within r metres: x,y,r");
  args.AddFlag("json", "print JSON instead of text");
  if (Status s = args.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  const std::string dir = Dirname(args.Get("image"));
  auto camera = CameraFor(args, dir);
  if (!camera.ok()) return ExitWithError(kProgram, camera.status());
  auto options = OptionsFor(args, dir);
  if (!options.ok()) return ExitWithError(kProgram, options.status());
  std::optional<PriorRegion> prior;
  if (args.Has("prior")) {
    auto v = args.GetDoubles("prior");
    if (!v.ok()) return ExitWithError(kProgram, v.status());
    if (v->size() != 3 || !((*v)[2] > 0)) {
      return ExitWithError(kProgram, Status::InvalidArgument("--prior needs x,y,r with r > 0"));
    }
    prior = PriorRegion{(*v)[0], (*v)[1], (*v)[2]};
  }
  auto loc = Localizer::Open(args.Get("map"), *options);
  if (!loc.ok()) return ExitWithError(kProgram, loc.status());
  auto image = ReadImage(args.Get("image"));
  if (!image.ok()) return ExitWithError(kProgram, image.status());
  CameraIntrinsics cam = *camera;
  if (image->cols != cam.width || image->rows != cam.height)
    cam = cam.Scaled(image->cols, image->rows);
  auto r = loc->LocalizeImage(*image, cam, prior ? &*prior : nullptr);
  if (!r.ok()) return ExitWithError(kProgram, r.status().WithContext(args.Get("image")));
  if (args.Flag("json")) {
    nlohmann::json j;
    j["localized"] = r->localized;
    j["message"] = r->message;
    j["num_query_features"] = r->num_query_features;
    j["num_matches"] = r->num_matches;
    j["fast_pass"] = r->fast_pass;
    j["num_tiles_searched"] = r->num_tiles_searched;
    j["num_tiles_prebuilt_index"] = r->num_tiles_prebuilt_index;
    j["num_tiles_compressed"] = r->num_tiles_compressed;
    j["candidates"] = nlohmann::json::array();
    for (const auto& c : r->candidates) {
      j["candidates"].push_back(
          {{"image_id", c.image_id},
           {"image", c.image_name},
           {"probability", c.probability},
           {"inliers", c.num_inliers},
           {"hausdorff_avg_px", c.hausdorff_avg_px},
           {"camera_center_m",
            {c.camera_center_m.x(), c.camera_center_m.y(), c.camera_center_m.z()}},
           {"look_point_m", {c.observed_look_point_m.x(), c.observed_look_point_m.y()}}});
    }
    if (r->pnp) {
      const auto& p = *r->pnp;
      const Eigen::Quaterniond q(p.cam_from_world.rotation);
      j["pose"] = {
          {"cam_from_world_q", {q.w(), q.x(), q.y(), q.z()}},
          {"cam_from_world_t",
           {p.cam_from_world.translation.x(), p.cam_from_world.translation.y(),
            p.cam_from_world.translation.z()}},
          {"camera_center_m",
           {p.camera_center_m.x(), p.camera_center_m.y(), p.camera_center_m.z()}},
          {"inliers", p.num_inliers},
          {"rms_px", p.rms_reprojection_px},
          {"rover", {r->rover_pose->x_m, r->rover_pose->y_m, r->rover_pose->heading_rad}},
          {"rover_std",
           {std::sqrt(r->rover_pose_covariance(0, 0)), std::sqrt(r->rover_pose_covariance(1, 1)),
            std::sqrt(r->rover_pose_covariance(2, 2))}}};
    } else {
      j["pose"] = nullptr;
    }
    j["timings_ms"] = {{"extract", r->timings.extract_ms},
                       {"match", r->timings.match_ms},
                       {"score", r->timings.score_ms},
                       {"pnp", r->timings.pnp_ms},
                       {"total", r->timings.total_ms}};
    std::cout << j.dump(2) << "\n";
  } else {
    if (!r->localized) {
      std::cout << "not localized: " << r->message << "\n";
    } else {
      std::cout << "localized: " << r->candidates.size() << " candidate locations\n";
      for (const auto& c : r->candidates) {
        std::cout << "  p=" << std::fixed << std::setprecision(3) << c.probability << "  "
                  << c.image_name << "  inliers " << c.num_inliers << "  look point ("
                  << std::setprecision(2) << c.observed_look_point_m.x() << ", "
                  << c.observed_look_point_m.y() << ")\n";
      }
    }
    if (r->rover_pose) {
      std::cout << "pose: x " << r->rover_pose->x_m << " y " << r->rover_pose->y_m << " heading "
                << r->rover_pose->heading_rad << " rad (" << r->pnp->num_inliers
                << " PnP inliers)\n";
    }
    std::cout << "time: " << std::setprecision(1) << r->timings.total_ms << " ms (extract "
              << r->timings.extract_ms << ")\n";
  }
  return r->localized ? 0 : 3;
}

// Draws one belief snapshot: landmarks grey, particles blue, estimate red, truth green.
cv::Mat DrawBelief(const std::vector<Eigen::Vector3d>& landmarks, const MapBounds& b,
                   const std::vector<Particle>& particles, const BeliefSummary& s,
                   const Pose2* truth, int step) {
  const int size = 400;
  const double scale = size / std::max(b.Width(), b.Height());
  cv::Mat img(size, size, CV_8UC3, cv::Scalar(255, 255, 255));
  auto px = [&](double x, double y) {
    return cv::Point(static_cast<int>((x - b.min_x_m) * scale),
                     static_cast<int>(size - 1 - (y - b.min_y_m) * scale));
  };
  for (const auto& l : landmarks)
    cv::circle(img, px(l.x(), l.y()), 0, cv::Scalar(190, 190, 190), 1);
  for (const auto& p : particles)
    cv::circle(img, px(p.pose.x_m, p.pose.y_m), 1, cv::Scalar(200, 80, 0), -1);
  if (truth) cv::circle(img, px(truth->x_m, truth->y_m), 6, cv::Scalar(0, 170, 0), 2);
  cv::drawMarker(img, px(s.mean.x_m, s.mean.y_m), cv::Scalar(0, 0, 230), cv::MARKER_CROSS, 14, 2);
  std::ostringstream t;
  t << "step " << step << " modes " << s.num_modes << (s.converged ? " converged" : "");
  cv::putText(img, t.str(), {6, 18}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1);
  return img;
}

int RunSequence(int argc, const char* const* argv) {
  ArgParser args("localizer sequence",
                 "Tracks a rover through an image sequence with odometry (particle filter).");
  AddCommon(&args);
  args.AddOption("images", "directory of rover frames, one per odometry step", "", true);
  args.AddOption("odometry", "odometry.csv (step,time_s,dx_m,dy_m,dheading_rad)", "", true);
  args.AddOption("out", "track CSV to write", "", true);
  args.AddOption("truth", "path.csv with the true body poses (for the plot and errors)");
  args.AddOption("plot", "PNG with belief snapshots at a few steps");
  args.AddOption("prior", "initial belief within r metres of x,y: x,y,r");
  args.AddOption("seed", "random seed of the filter", "1");
  args.AddOption("particles", "number of particles", "3000");
  args.AddOption("sigma",
                 "observation kernel between look points, metres (default: from the map "
                 "extent D, clamp(D/16, 0.25, 2))");
  args.AddOption("mode-cell", "mode histogram cell, metres (default: clamp(D/16, 0.25, 1))");
  args.AddOption("mode-radius",
                 "particles within this of a mode peak form the mode, metres "
                 "(default: twice the cell)");
  args.AddOption("pose-fusion",
                 "how the metric pose enters the filter: measurement (a gated, robust Gaussian "
                 "factor) | likelihood (the former additive term)",
                 "measurement");
  if (Status s = args.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  if (args.help_requested()) {
    std::cout << args.Help();
    return 0;
  }
  const std::string dir = args.Get("images");
  auto camera = CameraFor(args, dir);
  if (!camera.ok()) return ExitWithError(kProgram, camera.status());
  auto options = OptionsFor(args, dir);
  if (!options.ok()) return ExitWithError(kProgram, options.status());
  auto loc = Localizer::Open(args.Get("map"), *options);
  if (!loc.ok()) return ExitWithError(kProgram, loc.status());
  auto frames = ListImages(dir);
  if (!frames.ok()) return ExitWithError(kProgram, frames.status());
  auto odo = ReadOdometryCsv(args.Get("odometry"));
  if (!odo.ok()) return ExitWithError(kProgram, odo.status());
  std::vector<TruthRow> truth;
  if (args.Has("truth")) {
    auto t = ReadPathCsv(args.Get("truth"));
    if (!t.ok()) return ExitWithError(kProgram, t.status());
    truth = std::move(t).value();
  }
  auto seed = args.GetInt("seed");
  auto particles = args.GetInt("particles");
  if (!seed.ok()) return ExitWithError(kProgram, seed.status());
  if (!particles.ok()) return ExitWithError(kProgram, particles.status());
  RoverTracker::Options to = RoverTracker::ScaledToMap(loc->bounds(), RoverTracker::Options());
  to.filter.seed = static_cast<uint64_t>(*seed);
  to.filter.num_particles = static_cast<int>(*particles);
  const std::pair<const char*, double*> lengths[] = {{"sigma", &to.observation.sigma_m},
                                                     {"mode-cell", &to.filter.mode_cell_m},
                                                     {"mode-radius", &to.filter.mode_radius_m}};
  for (const auto& [name, field] : lengths) {
    if (!args.Has(name)) continue;
    auto v = args.GetDouble(name);
    if (!v.ok()) return ExitWithError(kProgram, v.status());
    *field = *v;
  }
  if (args.Get("pose-fusion") == "likelihood") {
    to.observation.pose_fusion = PoseFusion::kLikelihoodTerm;
  } else if (args.Get("pose-fusion") != "measurement") {
    return ExitWithError(
        kProgram, Status::InvalidArgument("--pose-fusion must be measurement or likelihood, not '" +
                                          args.Get("pose-fusion") + "'"));
  }
  if (args.Has("mode-cell") && !args.Has("mode-radius")) {
    to.filter.mode_radius_m = 2.0 * to.filter.mode_cell_m;
  }
  HLOG(INFO) << "filter: " << to.filter.num_particles << " particles, mode cell "
             << to.filter.mode_cell_m << " m, mode radius " << to.filter.mode_radius_m
             << " m, observation sigma " << to.observation.sigma_m << " m";
  if (Status s = to.Check(); !s.ok()) return ExitWithError(kProgram, s);
  RoverTracker tracker(&*loc, *camera, to);
  if (args.Has("prior")) {
    auto v = args.GetDoubles("prior");
    if (!v.ok() || v->size() != 3) {
      return ExitWithError(kProgram, Status::InvalidArgument("--prior needs x,y,r"));
    }
    if (Status s = tracker.InitializeInRegion({(*v)[0], (*v)[1], (*v)[2]}); !s.ok()) {
      return ExitWithError(kProgram, s);
    }
  }
  const size_t steps = std::min(frames->size(), odo->size());
  std::ostringstream csv;
  csv << "step,x_m,y_m,z_m,heading_rad,var_x,var_y,var_heading,num_modes,converged,confidence,"
         "localized,pnp_inliers,error_m,error_deg,ms\n";
  std::vector<cv::Mat> panels;
  const std::vector<size_t> snap = {0, std::min<size_t>(3, steps - 1),
                                    std::min<size_t>(8, steps - 1), steps - 1};
  const auto landmarks = loc->LandmarkPositions();
  for (size_t k = 0; k < steps; ++k) {
    auto image = ReadImage((*frames)[k]);
    if (!image.ok()) return ExitWithError(kProgram, image.status());
    CameraIntrinsics cam = *camera;
    if (image->cols != cam.width || image->rows != cam.height) {
      return ExitWithError(
          kProgram, Status::InvalidArgument((*frames)[k] + ": size differs from the camera"));
    }
    auto r = tracker.Step(k == 0 ? nullptr : &(*odo)[k].u, *image);
    if (!r.ok()) return ExitWithError(kProgram, r.status().WithContext((*frames)[k]));
    const BeliefSummary& s = r->belief;
    const Pose2* t = k < truth.size() ? &truth[k].pose : nullptr;
    double err_m = NAN, err_deg = NAN;
    if (t) {
      err_m = std::hypot(s.mean.x_m - t->x_m, s.mean.y_m - t->y_m);
      err_deg = std::abs(WrapAngle(s.mean.heading_rad - t->heading_rad)) * 180.0 / 3.14159265358979;
    }
    csv << k << "," << s.mean.x_m << "," << s.mean.y_m << ","
        << loc->GroundHeight(s.mean.x_m, s.mean.y_m) << "," << s.mean.heading_rad << ","
        << s.covariance(0, 0) << "," << s.covariance(1, 1) << "," << s.covariance(2, 2) << ","
        << s.num_modes << "," << (s.converged ? 1 : 0) << "," << s.confidence << ","
        << (r->localized ? 1 : 0) << "," << r->pnp_inliers << "," << err_m << "," << err_deg << ","
        << r->timings.total_ms << "\n";
    HLOG(INFO) << "step " << k << ": " << (r->localized ? "localized" : "not localized")
               << ", modes " << s.num_modes << (s.converged ? ", converged" : "");
    if (args.Has("plot") && std::find(snap.begin(), snap.end(), k) != snap.end() &&
        panels.size() < 4) {
      panels.push_back(DrawBelief(landmarks, loc->bounds(), tracker.filter().particles(), s, t,
                                  static_cast<int>(k)));
    }
  }
  if (Status s = WriteFileAtomically(args.Get("out"), csv.str()); !s.ok()) {
    return ExitWithError(kProgram, s);
  }
  if (args.Has("plot") && !panels.empty()) {
    cv::Mat row;
    cv::hconcat(panels, row);
    std::vector<uchar> png;
    if (!cv::imencode(".png", row, png)) {
      return ExitWithError(kProgram, Status::IoError("cannot encode the plot"));
    }
    if (Status s = WriteFileAtomically(args.Get("plot"), png.data(), png.size()); !s.ok()) {
      return ExitWithError(kProgram, s);
    }
  }
  return 0;
}

int Main(int argc, const char* const* argv) {
  const std::string usage =
      "usage: localizer image|sequence|track [options]  (localizer image --help for details)\n";
  if (argc < 2) {
    std::cerr << usage;
    return 2;
  }
  const std::string cmd = argv[1];
  if (cmd == "image") return RunImage(argc, argv);
  if (cmd == "sequence") return RunSequence(argc, argv);
#ifdef HELIMAP_HAVE_TRACKING
  // argv[0] of the command is "track"; its options follow.
  if (cmd == "track") return geomatch::RunTrackCommand(argc - 1, argv + 1);
#endif
  if (cmd == "--help" || cmd == "-h") {
    std::cout << usage;
    return 0;
  }
  return ExitWithError(kProgram, Status::InvalidArgument("unknown command '" + cmd + "'"));
}

}  // namespace
}  // namespace localizer
}  // namespace helimap

int main(int argc, char** argv) {
  return helimap::RunCli("localizer", [&] { return helimap::localizer::Main(argc, argv); });
}
