// Benchmarks of the rover localizer on simulated scenes (run by hand; prints tables).
//   bench_localizer oracle --scene DIR --out MAP.hmap [--stride N]
//   bench_localizer run --scene DIR --map MAP.hmap [knobs]       one traverse, per-step lines
//   bench_localizer accuracy [--work DIR] [--seeds N] [--terrains rich,poor,repetitive]
//                            [--rover-steps N] [--map-source oracle|mapbuilder --bin DIR] [knobs]
//   bench_localizer latency --scene DIR --map MAP.hmap            per-query time, peak memory
//   bench_localizer heading --scene DIR --map MAP.hmap [--verbose]  candidate heading errors, match
//                            correctness, metric poses, per frame (no filter)
//   bench_localizer sun [--work DIR] [--suns "AZ,EL;..."] [--seeds N] [--eqs none,luma,clahe]
//                       [--hessian H --max-features N]           the sun-change table
//   bench_localizer pnp --scene DIR --map MAP.hmap [--solvers ...] [--refinements ...]  PnP
//                       solvers on the same matches (accuracy, time)
//   bench_localizer throughput --scene DIR --map MAP.hmap [--threads 1,2]   queries per second of
//                       one localizer shared by N threads
// Knobs: --perspective, --sigma M, --heading-sigma RAD, --min-inliers N, --no-pnp, --no-hypotheses,
// --particles N, --filter-seed N, --query-contrast none|clahe|lcn, --query-hessian H,
// --query-max-features N, --max-candidates N, --ransac-px PX, --ratio R, --no-ground-ransac,
// --ground-inliers N.
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iomanip>
#include <iostream>
#include <opencv2/core.hpp>
#include <optional>
#include <sstream>
#include <thread>

#include "base/cli.h"
#include "base/file_util.h"
#include "base/logging.h"
#include "featuredb/package_reader.h"
#include "localizer/io.h"
#include "localizer/localizer.h"
#include "localizer/tracker.h"
#include "sim/evaluate.h"
#include "sim/scene.h"
#include "tests/localizer/oracle_map.h"

namespace helimap {
namespace localizer {
namespace {

constexpr char kProgram[] = "bench_localizer";
constexpr double kPi = 3.14159265358979323846;

void AddKnobs(ArgParser* a) {
  a->AddFlag("perspective", "match rover frames as they are (no bird's-eye warp)");
  a->AddOption("sigma", "observation kernel between look points, metres", "0.5");
  a->AddOption("heading-sigma", "heading kernel of candidate terms, radians (0 = off)", "0.1");
  a->AddOption("min-inliers", "weak-match threshold (inliers per map image)", "20");
  a->AddFlag("no-pnp", "no PnP pose term / hypothesis");
  a->AddFlag("no-hypotheses", "no sensor-resetting hypotheses");
  a->AddOption("particles", "particles", "2000");
  a->AddOption("filter-seed", "filter seed", "1");
  a->AddOption("kidnap-step", "teleport at this step: skip --kidnap-skip frames unannounced", "-1");
  a->AddOption("kidnap-skip", "frames skipped by the teleport", "12");
  a->AddOption("query-contrast", "extra contrast step on the query: none|clahe|lcn", "none");
  a->AddOption("query-hessian", "SURF Hessian threshold of the query (0 = the package's)", "0");
  a->AddOption("query-max-features", "query feature cap (-1 = the package's, 0 = all)", "-1");
  a->AddOption("max-candidates", "strong map images reported", "20");
  a->AddOption("ransac-px", "per-image RANSAC threshold, query pixels", "6");
  a->AddOption("ratio", "ratio-test threshold", "0.8");
  a->AddFlag("no-ground-ransac", "no ratio-free ground-plane pose fallback when PnP has none");
  a->AddOption("ground-inliers", "its minimum inliers", "10");
  a->AddOption("similarity-score", "map image score: hausdorff (1 / (1 + h)) | inliers",
               "hausdorff");
  a->AddOption("pnp-solver", "PnP solver of the localizer: epnp|sqpnp|ippe|ap3p|usac", "epnp");
}

struct Knobs {
  LocalizerOptions loc;
  RoverTracker::Options track;
};

Expected<Knobs> KnobsFrom(const ArgParser& a, const std::string& scene) {
  Knobs k;
  HELIMAP_ASSIGN_OR_RETURN(k.loc.mount, ReadMountJson(scene + "/rover/mount.json"));
  k.loc.birds_eye = !a.Flag("perspective");
  HELIMAP_ASSIGN_OR_RETURN(k.track.observation.sigma_m, a.GetDouble("sigma"));
  HELIMAP_ASSIGN_OR_RETURN(k.track.observation.heading_sigma_rad, a.GetDouble("heading-sigma"));
  HELIMAP_ASSIGN_OR_RETURN(long long mi, a.GetInt("min-inliers"));
  k.loc.similarity.min_inliers = static_cast<int>(mi);
  k.loc.estimate_pose = !a.Flag("no-pnp");
  const std::string qc = a.Get("query-contrast");
  if (qc == "clahe") {
    k.loc.query.contrast = QueryContrast::kClahe;
  } else if (qc == "lcn") {
    k.loc.query.contrast = QueryContrast::kLocalContrast;
  } else if (qc != "none") {
    return Status::InvalidArgument("--query-contrast: none, clahe or lcn, not '" + qc + "'");
  }
  HELIMAP_ASSIGN_OR_RETURN(k.loc.query.hessian_threshold, a.GetDouble("query-hessian"));
  HELIMAP_ASSIGN_OR_RETURN(long long qmf, a.GetInt("query-max-features"));
  k.loc.query.max_features = static_cast<int>(qmf);
  HELIMAP_ASSIGN_OR_RETURN(long long mc, a.GetInt("max-candidates"));
  k.loc.max_candidates = static_cast<int>(mc);
  HELIMAP_ASSIGN_OR_RETURN(k.loc.similarity.ransac_threshold_px, a.GetDouble("ransac-px"));
  HELIMAP_ASSIGN_OR_RETURN(k.loc.matcher.ratio, a.GetDouble("ratio"));
  k.loc.ground_ransac.enabled = !a.Flag("no-ground-ransac");
  HELIMAP_ASSIGN_OR_RETURN(long long gi, a.GetInt("ground-inliers"));
  k.loc.ground_ransac.min_inliers = static_cast<int>(gi);
  const std::string score = a.Get("similarity-score");
  if (score == "inliers") {
    k.loc.similarity.score = ImageSimilarityScorer::Score::kInliers;
  } else if (score != "hausdorff") {
    return Status::InvalidArgument("--similarity-score: hausdorff or inliers, not '" + score + "'");
  }
  HELIMAP_ASSIGN_OR_RETURN(k.loc.pnp.solver, PnpSolverFromName(a.Get("pnp-solver")));
  k.track.use_hypotheses = !a.Flag("no-hypotheses");
  HELIMAP_ASSIGN_OR_RETURN(long long np, a.GetInt("particles"));
  HELIMAP_ASSIGN_OR_RETURN(long long fs, a.GetInt("filter-seed"));
  k.track.filter.num_particles = static_cast<int>(np);
  k.track.filter.seed = static_cast<uint64_t>(fs);
  // The small scenes are 8 m across: modes and convergence on a finer grid than the 22 m yard's.
  k.track.filter.mode_cell_m = 0.5;
  k.track.filter.mode_radius_m = 1.0;
  HELIMAP_RETURN_IF_ERROR(k.loc.Check());
  HELIMAP_RETURN_IF_ERROR(k.track.Check());
  return k;
}

struct RunFigures {
  int steps = 0;
  int converge_step = -1;      // 1-based update of the first converged step; -1 never.
  int after = 0, within = 0;   // Steps after convergence; of them within 0.5 m / 5 deg.
  int wrong_converged = 0;     // Converged steps more than 2 m from the truth.
  int localized = 0, pnp = 0;  // Frames with a strong candidate / a PnP pose.
  double median_err_m = NAN;   // Over steps after convergence.
  double ms_per_frame = 0, extract_ms = 0;
  double query_features = 0;        // Mean features per query.
  int reconverge_updates = -1;      // After the kidnap step: updates until converged near truth.
  bool confidence_dropped = false;  // Confidence fell below half within 2 updates of the kidnap.
  double teleport_m = 0;            // Distance of the teleport.
  int post_kidnap_updates = 0;      // Updates after it.
};

// world_from_map for a package: Umeyama on its aerial camera centres against the scene's true
// stills (identity, up to numerics, for an oracle map; a map builder's package is registered to
// noisy GPS and its frame must be aligned before errors mean anything), as `evaluate --map` does.
Expected<sim::MapAlignment> AlignPackage(const std::string& scene, const std::string& map) {
  HELIMAP_ASSIGN_OR_RETURN(sim::GroundTruth gt, sim::ReadGroundTruth(scene));
  HELIMAP_ASSIGN_OR_RETURN(featuredb::PackageReader reader, featuredb::PackageReader::Open(map));
  std::vector<std::pair<std::string, Eigen::Vector3d>> centres;
  for (size_t i = 0; i < reader.num_images(); ++i) {
    HELIMAP_ASSIGN_OR_RETURN(featuredb::ImageView v, reader.Image(i));
    const Eigen::Quaterniond q(v.record->cam_from_map_q[0], v.record->cam_from_map_q[1],
                               v.record->cam_from_map_q[2], v.record->cam_from_map_q[3]);
    const Eigen::Vector3d t(v.record->cam_from_map_t[0], v.record->cam_from_map_t[1],
                            v.record->cam_from_map_t[2]);
    centres.emplace_back(std::string(v.name), -(q.normalized().toRotationMatrix().transpose() * t));
  }
  return sim::AlignMapToTruth(gt, centres);
}

Expected<RunFigures> RunTraverse(const std::string& scene, const std::string& map,
                                 const Knobs& knobs, long long kidnap_step, long long kidnap_skip,
                                 bool verbose) {
  HELIMAP_ASSIGN_OR_RETURN(CameraIntrinsics camera, ReadCameraJson(scene + "/rover/cameras.json"));
  HELIMAP_ASSIGN_OR_RETURN(auto odo, ReadOdometryCsv(scene + "/rover/odometry.csv"));
  HELIMAP_ASSIGN_OR_RETURN(auto truth, ReadPathCsv(scene + "/rover/path.csv"));
  HELIMAP_ASSIGN_OR_RETURN(auto frames, ListImages(scene + "/rover/images"));
  HELIMAP_ASSIGN_OR_RETURN(Localizer loc, Localizer::Open(map, knobs.loc));
  RoverTracker tracker(&loc, camera, knobs.track);
  HELIMAP_ASSIGN_OR_RETURN(const sim::MapAlignment align, AlignPackage(scene, map));
  RunFigures f;
  const size_t n = std::min({odo.size(), truth.size(), frames.size()});
  // A kidnapped rover: frames 0..K-1, then K+D, K+D+1, ... with the odometry of step K reported
  // for the jump, so the filter is not told.
  std::vector<size_t> order;
  for (size_t k = 0; k < n; ++k) {
    if (kidnap_step >= 0 && static_cast<long long>(k) >= kidnap_step) {
      const size_t j = k + static_cast<size_t>(kidnap_skip);
      if (j >= n) break;
      order.push_back(j);
    } else {
      order.push_back(k);
    }
  }
  if (kidnap_step >= 0 && static_cast<long long>(order.size()) > kidnap_step) {
    const Pose2& a = truth[kidnap_step].pose;
    const Pose2& b = truth[order[kidnap_step]].pose;
    f.teleport_m = std::hypot(a.x_m - b.x_m, a.y_m - b.y_m);
    f.post_kidnap_updates = static_cast<int>(order.size() - kidnap_step);
  }
  std::vector<double> errs;
  double conf_before = 0;
  for (size_t s = 0; s < order.size(); ++s) {
    const size_t k = order[s];
    HELIMAP_ASSIGN_OR_RETURN(cv::Mat image, ReadImage(frames[k]));
    const bool teleport = kidnap_step >= 0 && static_cast<long long>(s) == kidnap_step;
    const OdometryIncrement* u = s == 0 ? nullptr : teleport ? &odo[s].u : &odo[k].u;
    const bool after_kidnap = kidnap_step >= 0 && static_cast<long long>(s) >= kidnap_step;
    HELIMAP_ASSIGN_OR_RETURN(TrackStep st, tracker.Step(u, image));
    BeliefSummary b = st.belief;
    {  // The belief in the world frame.
      const Eigen::Vector3d w =
          align.scale * align.R *
              Eigen::Vector3d(b.mean.x_m, b.mean.y_m, loc.GroundHeight(b.mean.x_m, b.mean.y_m)) +
          align.t;
      b.mean.x_m = w.x();
      b.mean.y_m = w.y();
      b.mean.heading_rad = WrapAngle(b.mean.heading_rad + align.yaw_rad);
    }
    const Pose2& t = truth[k].pose;
    const double e = std::hypot(b.mean.x_m - t.x_m, b.mean.y_m - t.y_m);
    const double eh = std::abs(WrapAngle(b.mean.heading_rad - t.heading_rad)) * 180 / kPi;
    ++f.steps;
    f.localized += st.localized ? 1 : 0;
    f.pnp += st.pnp_pose ? 1 : 0;
    f.ms_per_frame += st.timings.total_ms;
    f.extract_ms += st.timings.extract_ms;
    f.query_features += st.num_query_features;
    if (kidnap_step >= 0 && static_cast<long long>(s) == kidnap_step - 1)
      conf_before = b.confidence;
    if (after_kidnap) {
      if (static_cast<long long>(s) <= kidnap_step + 1 && b.confidence < 0.5 * conf_before)
        f.confidence_dropped = true;
      if (f.reconverge_updates < 0 && b.converged && e < 0.5 && eh < 5)
        f.reconverge_updates = static_cast<int>(s - kidnap_step) + 1;
    } else {
      if (f.converge_step < 0 && b.converged) f.converge_step = static_cast<int>(s) + 1;
      if (f.converge_step > 0) {
        ++f.after;
        f.within += (e < 0.5 && eh < 5.0) ? 1 : 0;
        errs.push_back(e);
      }
    }
    if (b.converged && e > 2.0) ++f.wrong_converged;
    if (verbose) {
      std::printf(
          "%3zu frame %3zu loc %d cand %2d match %4d pnp %3d | est %6.2f %6.2f %7.1f | true %6.2f "
          "%6.2f %7.1f | err %5.2f m %6.1f deg modes %d conv %d conf %.2f inj %.2f | %.0f ms\n",
          s, k, st.localized, st.num_candidates, st.num_matches, st.pnp_inliers, b.mean.x_m,
          b.mean.y_m, b.mean.heading_rad * 180 / kPi, t.x_m, t.y_m, t.heading_rad * 180 / kPi, e,
          eh, b.num_modes, b.converged, b.confidence, b.injection_fraction, st.timings.total_ms);
    }
  }
  if (!errs.empty()) {
    std::nth_element(errs.begin(), errs.begin() + errs.size() / 2, errs.end());
    f.median_err_m = errs[errs.size() / 2];
  }
  f.ms_per_frame /= std::max(1, f.steps);
  f.extract_ms /= std::max(1, f.steps);
  f.query_features /= std::max(1, f.steps);
  return f;
}

int RunOracle(int argc, const char* const* argv) {
  ArgParser a("bench_localizer oracle", "Builds the oracle map package of a simulated scene.");
  a.AddOption("scene", "scene folder (simulate scene --out DIR)", "", true);
  a.AddOption("out", "package to write", "", true);
  a.AddOption("stride", "use every Nth aerial still", "1");
  if (Status s = a.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  testing::OracleMapOptions o;
  auto stride = a.GetInt("stride");
  if (!stride.ok()) return ExitWithError(kProgram, stride.status());
  o.image_stride = static_cast<int>(*stride);
  auto r = testing::BuildOracleMap(a.Get("scene"), a.Get("out"), o);
  if (!r.ok()) return ExitWithError(kProgram, r.status());
  std::printf("%s: %d images, %d keypoints, %d landmarks, mean track %.2f, %.1f s\n",
              a.Get("out").c_str(), r->images, r->keypoints, r->landmarks, r->mean_track_length,
              r->seconds);
  return 0;
}

int RunOne(int argc, const char* const* argv) {
  ArgParser a("bench_localizer run", "Tracks one traverse and prints every step.");
  a.AddOption("scene", "scene folder", "", true);
  a.AddOption("map", "map package", "", true);
  AddKnobs(&a);
  if (Status s = a.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  auto knobs = KnobsFrom(a, a.Get("scene"));
  if (!knobs.ok()) return ExitWithError(kProgram, knobs.status());
  auto kidnap = a.GetInt("kidnap-step");
  if (!kidnap.ok()) return ExitWithError(kProgram, kidnap.status());
  auto skip = a.GetInt("kidnap-skip");
  if (!skip.ok()) return ExitWithError(kProgram, skip.status());
  auto f = RunTraverse(a.Get("scene"), a.Get("map"), *knobs, *kidnap, *skip, true);
  if (!f.ok()) return ExitWithError(kProgram, f.status());
  std::printf(
      "converged at update %d; after: %d/%d within 0.5 m/5 deg, median %.3f m; wrong-converged "
      "%d; localized %d/%d, pnp %d; %.1f ms/frame (extract %.1f)",
      f->converge_step, f->within, f->after, f->median_err_m, f->wrong_converged, f->localized,
      f->steps, f->pnp, f->ms_per_frame, f->extract_ms);
  if (*kidnap >= 0) {
    std::printf("; kidnap (%.2f m): confidence dropped %d, re-converged after %d of %d updates",
                f->teleport_m, f->confidence_dropped, f->reconverge_updates,
                f->post_kidnap_updates);
  }
  std::printf("\n");
  return 0;
}

// A scene of the accuracy table, generated on first use under `work`.
// `rover_sun` "AZ,EL" in degrees (empty: the aerial sun).
Expected<std::string> EnsureScene(const std::string& work, const std::string& terrain, int seed,
                                  const std::vector<double>& rover_sun, int rover_steps = 0) {
  std::string name = "small_" + terrain + "_" + std::to_string(seed);
  if (rover_steps > 0) name += "_steps" + std::to_string(rover_steps);
  if (rover_sun.size() == 2) {
    name += "_sun" + std::to_string(static_cast<int>(rover_sun[0])) + "_" +
            std::to_string(static_cast<int>(rover_sun[1]));
  }
  const std::string dir = work + "/" + name;
  if (PathExists(dir + "/scene.json")) return dir;
  sim::TerrainType type = sim::TerrainType::kRich;
  if (terrain == "poor")
    type = sim::TerrainType::kPoor;
  else if (terrain == "repetitive")
    type = sim::TerrainType::kRepetitive;
  else if (terrain != "rich")
    return Status::InvalidArgument("unknown terrain '" + terrain + "'");
  HELIMAP_ASSIGN_OR_RETURN(sim::SceneOptions o, sim::SceneOptions::FromPreset(
                                                    "small", type, static_cast<uint64_t>(seed)));
  o.survey.video_fps = 0;
  if (rover_steps > 0) o.rover.steps = rover_steps;
  if (rover_sun.size() == 2) o.rover_sun = sim::SunAngles{rover_sun[0], rover_sun[1]};
  HLOG(INFO) << "generating " << dir;
  HELIMAP_RETURN_IF_ERROR(sim::WriteScene(o, dir).status());
  return dir;
}

// eq: "luma" (the default global luma equalization), "none" or "clahe". `hessian` > 0 and
// `max_features` >= 0 replace the map builder's defaults (1000, 6000); the package carries them to
// the rover. `keypoints_per_image`, when not null, receives the map's mean features per still
// (only when the map is built here; else left alone).
Expected<std::string> EnsureMap(const std::string& scene, const std::string& eq,
                                double hessian = 0.0, int max_features = -1,
                                double* keypoints_per_image = nullptr) {
  std::string path = scene + (eq == "luma" ? "/oracle" : "/oracle_" + eq);
  if (hessian > 0.0) path += "_h" + std::to_string(static_cast<int>(hessian));
  if (max_features >= 0) path += "_n" + std::to_string(max_features);
  path += ".hmap";
  testing::OracleMapOptions o;
  if (eq == "none") o.features.equalization = features::Equalization::kNone;
  if (eq == "clahe") o.features.equalization = features::Equalization::kClahe;
  if (hessian > 0.0) o.features.surf.hessian_threshold = hessian;
  if (max_features >= 0) o.features.max_features = max_features;
  if (PathExists(path)) {
    if (keypoints_per_image != nullptr) {
      HELIMAP_ASSIGN_OR_RETURN(featuredb::PackageReader r, featuredb::PackageReader::Open(path));
      size_t kp = 0;
      for (size_t i = 0; i < r.num_images(); ++i) {
        HELIMAP_ASSIGN_OR_RETURN(featuredb::ImageView v, r.Image(i));
        kp += v.keypoints.size();
      }
      *keypoints_per_image = static_cast<double>(kp) / std::max<size_t>(1, r.num_images());
    }
    return path;
  }
  HELIMAP_ASSIGN_OR_RETURN(testing::OracleMapSummary m, testing::BuildOracleMap(scene, path, o));
  if (keypoints_per_image != nullptr) {
    *keypoints_per_image = static_cast<double>(m.keypoints) / std::max(1, m.images);
  }
  return path;
}

// The real chain's map of a scene: `mapbuilder build` on the aerial stills, then `tiler build`
// (default tiling), both run once and kept in the scene folder.
Expected<std::string> EnsureBuiltMap(const std::string& scene, const std::string& bin) {
  const std::string built = scene + "/mapbuilder.hmap", tiled = scene + "/mapbuilder_tiled.hmap";
  if (PathExists(tiled)) return tiled;
  const std::string mb = bin + "/mapbuilder build --images " + scene + "/aerial/images --out " +
                         built + " > " + scene + "/mapbuilder.log 2>&1";
  HLOG(INFO) << "building " << built;
  if (std::system(mb.c_str()) != 0) {
    return Status::ExternalError("mapbuilder failed on " + scene + " (see " + scene +
                                 "/mapbuilder.log)");
  }
  const std::string tl =
      bin + "/tiler build " + built + " --out " + tiled + " > " + scene + "/tiler.log 2>&1";
  if (std::system(tl.c_str()) != 0) {
    return Status::ExternalError("tiler failed on " + built + " (see " + scene + "/tiler.log)");
  }
  return tiled;
}

std::vector<std::string> SplitComma(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) out.push_back(item);
  return out;
}

int RunAccuracy(int argc, const char* const* argv) {
  ArgParser a(
      "bench_localizer accuracy",
      "The accuracy table of issue 7 on simulated `small` scenes (generated on first use).");
  a.AddOption("work", "folder of scenes and oracle maps", "/tmp/helimap_bench_localizer");
  a.AddOption("terrains", "terrain types", "rich,poor,repetitive");
  a.AddOption("seeds", "seeds per terrain (1..N)", "3");
  a.AddOption("sun-seeds", "seeds of the sun-change rows (rich terrain), 0 = none", "3");
  a.AddFlag("no-kidnap", "skip the kidnapped-rover runs");
  a.AddOption("rover-steps", "rover frames per traverse (0 = the preset's 30)", "0");
  a.AddOption(
      "map-source",
      "oracle (from the ground truth) | mapbuilder (mapbuilder build + tiler build, the CLIs "
      "in --bin)",
      "oracle");
  a.AddOption("bin", "directory of the mapbuilder and tiler executables", "build/bin");
  a.AddOption("first-seed", "first seed per terrain", "1");
  AddKnobs(&a);
  if (Status s = a.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  const std::string work = a.Get("work");
  auto rover_steps = a.GetInt("rover-steps");
  auto first_seed = a.GetInt("first-seed");
  auto kidnap_at = a.GetInt("kidnap-step");
  auto kidnap_skip = a.GetInt("kidnap-skip");
  if (!rover_steps.ok() || !first_seed.ok() || !kidnap_at.ok() || !kidnap_skip.ok()) {
    return ExitWithError(
        kProgram, Status::InvalidArgument("--rover-steps/--first-seed/--kidnap-* need integers"));
  }
  // The accuracy table's kidnap: after step 8 by default (--kidnap-step), skipping --kidnap-skip.
  const long long kidnap_step = *kidnap_at >= 0 ? *kidnap_at : 8;
  int runs = 0, wrong_runs = 0, converged_runs = 0, kidnaps = 0, reconverged = 0;
  if (Status s = CreateDirectories(work); !s.ok()) return ExitWithError(kProgram, s);
  auto seeds = a.GetInt("seeds");
  auto sun_seeds = a.GetInt("sun-seeds");
  if (!seeds.ok() || !sun_seeds.ok()) {
    return ExitWithError(kProgram, Status::InvalidArgument("--seeds/--sun-seeds need integers"));
  }
  std::printf("%-22s %-5s %5s %9s %9s %7s %6s %5s | %8s %7s %9s %9s\n", "scene", "eq", "conv",
              "in0.5m5d", "median_m", "wrong", "loc", "pnp", "teleport", "conf_dn", "reconv",
              "ms/frame");
  auto row = [&](const std::string& scene, const std::string& eq, bool kidnap) -> Status {
    HELIMAP_ASSIGN_OR_RETURN(std::string map, a.Get("map-source") == "mapbuilder"
                                                  ? EnsureBuiltMap(scene, a.Get("bin"))
                                                  : EnsureMap(scene, eq));
    HELIMAP_ASSIGN_OR_RETURN(Knobs knobs, KnobsFrom(a, scene));
    HELIMAP_ASSIGN_OR_RETURN(RunFigures f, RunTraverse(scene, map, knobs, -1, 0, false));
    ++runs;
    wrong_runs += f.wrong_converged > 0 ? 1 : 0;
    converged_runs += f.converge_step > 0 ? 1 : 0;
    std::string name = scene.substr(scene.find_last_of('/') + 1);
    char in[32];
    std::snprintf(in, sizeof(in), "%d/%d", f.within, f.after);
    std::printf("%-22s %-5s %5d %9s %9.3f %7d %3d/%-2d %5d |", name.c_str(), eq.c_str(),
                f.converge_step, in, f.median_err_m, f.wrong_converged, f.localized, f.steps,
                f.pnp);
    if (kidnap) {
      HELIMAP_ASSIGN_OR_RETURN(RunFigures k,
                               RunTraverse(scene, map, knobs, kidnap_step, *kidnap_skip, false));
      ++kidnaps;
      reconverged += k.reconverge_updates > 0 ? 1 : 0;
      char rc[32];
      std::snprintf(rc, sizeof(rc), "%d/%d", k.reconverge_updates, k.post_kidnap_updates);
      std::printf(" %7.2fm %7s %9s", k.teleport_m, k.confidence_dropped ? "yes" : "no", rc);
    } else {
      std::printf(" %8s %7s %9s", "-", "-", "-");
    }
    std::printf(" %9.1f\n", f.ms_per_frame);
    std::fflush(stdout);
    return Status::Ok();
  };
  for (const std::string& terrain : SplitComma(a.Get("terrains"))) {
    for (int seed = static_cast<int>(*first_seed); seed < *first_seed + *seeds; ++seed) {
      auto scene = EnsureScene(work, terrain, seed, {}, static_cast<int>(*rover_steps));
      if (!scene.ok()) return ExitWithError(kProgram, scene.status());
      if (Status s = row(*scene, "luma", !a.Flag("no-kidnap")); !s.ok())
        return ExitWithError(kProgram, s);
    }
  }
  for (int seed = 1; seed <= *sun_seeds; ++seed) {
    for (const std::vector<double>& sun : {std::vector<double>{160, 50}, {250, 25}}) {
      auto scene = EnsureScene(work, "rich", seed, sun);
      if (!scene.ok()) return ExitWithError(kProgram, scene.status());
      for (const char* eq : {"luma", "none", "clahe"}) {
        if (Status s = row(*scene, eq, false); !s.ok()) return ExitWithError(kProgram, s);
      }
    }
  }
  std::printf(
      "runs %d: converged %d, with a wrong convergence %d; kidnaps %d: "
      "re-converged %d\n",
      runs, converged_runs, wrong_runs, kidnaps, reconverged);
  std::printf(
      "conv = 1-based update of the first converged belief (-1 never); in0.5m5d = steps after it "
      "within 0.5 m and 5 deg; wrong = converged steps > 2 m off; kidnap: teleport after step "
      "--kidnap-step (8) skipping --kidnap-skip (12) frames, conf_dn = confidence halved within 2 "
      "updates, reconv = updates until "
      "converged within 0.5 m/5 deg again / updates available. Sun rows (_sunAZ_EL): rover sun "
      "vs the aerial sun az 135 el 40; eq = equalization of the map and rover features.\n");
  return 0;
}

// Heading of the per-candidate 2-D transforms against the truth, frame by frame (no filter):
// the signed error of every strong candidate's observed heading and of its look point, so that a
// systematic bias (a convention error in the warp, the mount or the map images) shows as a mean
// far from 0.
int RunHeading(int argc, const char* const* argv) {
  ArgParser a("bench_localizer heading",
              "Signed heading error of each strong candidate's transform, per frame.");
  a.AddOption("scene", "scene folder", "", true);
  a.AddOption("map", "map package", "", true);
  a.AddFlag("verbose", "one line per frame");
  AddKnobs(&a);
  if (Status s = a.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  auto knobs = KnobsFrom(a, a.Get("scene"));
  if (!knobs.ok()) return ExitWithError(kProgram, knobs.status());
  auto camera = ReadCameraJson(a.Get("scene") + "/rover/cameras.json");
  auto frames = ListImages(a.Get("scene") + "/rover/images");
  auto truth = ReadPathCsv(a.Get("scene") + "/rover/path.csv");
  auto align = AlignPackage(a.Get("scene"), a.Get("map"));
  if (!camera.ok() || !frames.ok() || !truth.ok() || !align.ok()) {
    return ExitWithError(kProgram, Status::InvalidArgument("bad scene or map"));
  }
  auto loc = Localizer::Open(a.Get("map"), knobs->loc);
  if (!loc.ok()) return ExitWithError(kProgram, loc.status());
  const Eigen::Vector2d look =
      LookPointInBody(*camera, knobs->loc.mount, knobs->loc.look_max_range_m);
  std::vector<double> all_deg, top_deg, look_err_m;
  int localized = 0, best_correct = 0, features = 0, matches = 0, correct = 0;
  int poses = 0, poses_good = 0;
  const std::vector<Eigen::Vector3d> landmarks = loc->LandmarkPositions();
  std::optional<BirdsEyeView> bev;
  if (knobs->loc.birds_eye) {
    auto v = loc->BirdsEyeFor(*camera);
    if (!v.ok()) return ExitWithError(kProgram, v.status());
    bev = *v;
  }
  const size_t n = std::min(frames->size(), truth->size());
  for (size_t k = 0; k < n; ++k) {
    auto image = ReadImage((*frames)[k]);
    if (!image.ok()) return ExitWithError(kProgram, image.status());
    auto r = loc->LocalizeImage(*image, *camera, nullptr);
    if (!r.ok()) return ExitWithError(kProgram, r.status());
    localized += r->localized ? 1 : 0;
    features += r->num_query_features;
    if (r->rover_pose) {
      ++poses;
      const Eigen::Vector3d w =
          align->scale * align->R *
              Eigen::Vector3d(r->rover_pose->x_m, r->rover_pose->y_m,
                              loc->GroundHeight(r->rover_pose->x_m, r->rover_pose->y_m)) +
          align->t;
      const Pose2& tp = (*truth)[k].pose;
      const double eh =
          std::abs(WrapAngle(r->rover_pose->heading_rad + align->yaw_rad - tp.heading_rad));
      poses_good +=
          (std::hypot(w.x() - tp.x_m, w.y() - tp.y_m) < 0.5 && eh < 5 * kPi / 180) ? 1 : 0;
    }
    if (knobs->loc.birds_eye) {
      // Matches whose landmark lies within 0.25 m of the ground point the query feature sees.
      const Pose2& tp = (*truth)[k].pose;
      const double ct = std::cos(tp.heading_rad), st = std::sin(tp.heading_rad);
      for (const QueryMatch& qm : r->matches) {
        const Eigen::Vector2d g = bev->GroundOfPixel(qm.query_px.x, qm.query_px.y);
        const Eigen::Vector3d& lp = landmarks[qm.landmark_index];
        const Eigen::Vector3d lw = align->scale * align->R * lp + align->t;
        const double gx = tp.x_m + ct * g.x() - st * g.y(), gy = tp.y_m + st * g.x() + ct * g.y();
        correct += std::hypot(lw.x() - gx, lw.y() - gy) < 0.25 ? 1 : 0;
      }
    }
    matches += r->num_matches;
    const Pose2& t = (*truth)[k].pose;
    const double lx =
        t.x_m + std::cos(t.heading_rad) * look.x() - std::sin(t.heading_rad) * look.y();
    const double ly =
        t.y_m + std::sin(t.heading_rad) * look.x() + std::cos(t.heading_rad) * look.y();
    double first = NAN;
    bool first_look = true;
    for (const CandidateLocation& c : r->candidates) {
      if (!c.has_heading) continue;
      const double e =
          WrapAngle(c.observed_heading_rad + align->yaw_rad - t.heading_rad) * 180.0 / kPi;
      all_deg.push_back(e);
      if (std::isnan(first)) first = e;
      const Eigen::Vector3d w =
          align->scale * align->R *
              Eigen::Vector3d(
                  c.observed_look_point_m.x(), c.observed_look_point_m.y(),
                  loc->GroundHeight(c.observed_look_point_m.x(), c.observed_look_point_m.y())) +
          align->t;
      look_err_m.push_back(std::hypot(w.x() - lx, w.y() - ly));
      if (first_look) best_correct += look_err_m.back() < 0.5 ? 1 : 0;
      first_look = false;
    }
    if (!std::isnan(first)) top_deg.push_back(first);
    if (a.Flag("verbose")) {
      std::printf("frame %3zu cand %2zu true heading %7.1f  best-candidate error %6.2f deg\n", k,
                  r->candidates.size(), t.heading_rad * 180 / kPi, first);
    }
  }
  auto stats = [](std::vector<double> v, const char* name) {
    if (v.empty()) {
      std::printf("%-34s %5s\n", name, "none");
      return;
    }
    double mean = 0, abs_sum = 0;
    for (double x : v) mean += x, abs_sum += std::abs(x);
    mean /= v.size();
    std::vector<double> absv;
    for (double x : v) absv.push_back(std::abs(x));
    std::sort(v.begin(), v.end());
    std::sort(absv.begin(), absv.end());
    std::printf("%-34s %5zu %9.2f %9.2f %9.2f %9.2f\n", name, v.size(), mean, v[v.size() / 2],
                absv[absv.size() / 2], absv[std::min(absv.size() - 1, absv.size() * 95 / 100)]);
  };
  std::printf(
      "localized %d/%zu frames, best candidate's look point within 0.5 m in %d; mean %.0f query "
      "features, %.0f matches (%.1f correct: landmark within 0.25 m of the feature's true ground "
      "point)\n",
      localized, n, best_correct, features / std::max<double>(1, n),
      matches / std::max<double>(1, n), correct / std::max<double>(1, n));
  std::printf("metric pose (PnP or ground RANSAC) in %d frames, %d of them within 0.5 m / 5 deg\n",
              poses, poses_good);
  std::printf("%-34s %5s %9s %9s %9s %9s\n", "", "n", "mean", "median", "|med|", "|p95|");
  stats(top_deg, "heading error, best candidate (deg)");
  stats(all_deg, "heading error, all candidates (deg)");
  stats(look_err_m, "look point error, all (m)");
  return 0;
}

// The sun-change table: traverses rendered under other suns than the map flight (az 135, el 40)
// against oracle maps of the same aerial stills, per equalization, with the same feature budget
// for every equalization (a low Hessian threshold and a cap, so that "none" is not starved of
// features by a threshold tuned for equalized images).
int RunSun(int argc, const char* const* argv) {
  ArgParser a(
      "bench_localizer sun",
      "Sun angle of the traverse vs the flight, per equalization, at equal feature counts.");
  a.AddOption("work", "folder of scenes and oracle maps", "/tmp/helimap_bench_localizer");
  a.AddOption("suns", "rover suns az,el separated by ';' (135,40 = the flight's)",
              "135,40;160,50;200,35;250,25");
  a.AddOption("seeds", "rich-terrain seeds (1..N)", "2");
  a.AddOption("eqs", "equalizations of map and rover: none,luma,clahe", "none,luma,clahe");
  a.AddOption("hessian", "SURF Hessian threshold of the maps (and queries)", "100");
  a.AddOption("max-features", "feature cap per image of the maps (and queries)", "6000");
  AddKnobs(&a);
  if (Status s = a.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  auto seeds = a.GetInt("seeds");
  auto hessian = a.GetDouble("hessian");
  auto max_features = a.GetInt("max-features");
  if (!seeds.ok() || !hessian.ok() || !max_features.ok()) {
    return ExitWithError(kProgram,
                         Status::InvalidArgument("--seeds/--hessian/--max-features: numbers"));
  }
  const std::string work = a.Get("work");
  if (Status s = CreateDirectories(work); !s.ok()) return ExitWithError(kProgram, s);
  std::printf("%-8s %4s %-6s %9s %9s %6s %11s %6s %9s %7s\n", "sun", "seed", "eq", "map_kp/im",
              "query_kp", "conv", "in0.5m5d", "%", "median_m", "loc");
  std::vector<std::vector<double>> suns;
  {
    std::stringstream ss(a.Get("suns"));
    std::string item;
    while (std::getline(ss, item, ';')) {
      const auto parts = SplitComma(item);
      if (parts.size() != 2) {
        return ExitWithError(kProgram, Status::InvalidArgument("--suns: az,el;az,el..."));
      }
      suns.push_back({std::stod(parts[0]), std::stod(parts[1])});
    }
  }
  for (const auto& sun : suns) {
    for (int seed = 1; seed <= *seeds; ++seed) {
      // The flight (and so the map) is the same in every scene of a seed: build maps once, in the
      // scene whose traverse has the flight's sun.
      auto base = EnsureScene(work, "rich", seed, {});
      if (!base.ok()) return ExitWithError(kProgram, base.status());
      const bool same_sun = sun[0] == 135.0 && sun[1] == 40.0;
      auto scene = same_sun ? base : EnsureScene(work, "rich", seed, sun);
      if (!scene.ok()) return ExitWithError(kProgram, scene.status());
      for (const std::string& eq : SplitComma(a.Get("eqs"))) {
        double map_kp = 0;
        auto map = EnsureMap(*base, eq, *hessian, static_cast<int>(*max_features), &map_kp);
        if (!map.ok()) return ExitWithError(kProgram, map.status());
        auto knobs = KnobsFrom(a, *scene);
        if (!knobs.ok()) return ExitWithError(kProgram, knobs.status());
        auto f = RunTraverse(*scene, *map, *knobs, -1, 0, false);
        if (!f.ok()) return ExitWithError(kProgram, f.status());
        char sun_name[32], in[32];
        std::snprintf(sun_name, sizeof(sun_name), "%.0f/%.0f", sun[0], sun[1]);
        std::snprintf(in, sizeof(in), "%d/%d", f->within, f->after);
        std::printf("%-8s %4d %-6s %9.0f %9.0f %6d %11s %6.0f %9.3f %3d/%-3d\n", sun_name, seed,
                    eq.c_str(), map_kp, f->query_features, f->converge_step, in,
                    f->after > 0 ? 100.0 * f->within / f->after : 0.0, f->median_err_m,
                    f->localized, f->steps);
        std::fflush(stdout);
      }
    }
  }
  std::printf(
      "sun = rover sun az/el (flight: 135/40); eq = equalization of map and rover; map_kp/im, "
      "query_kp = mean features per aerial still / per query; conv = 1-based update of the first "
      "converged belief (-1 never); in0.5m5d = steps after it within 0.5 m and 5 deg; median over "
      "them; loc = frames with a strong map image.\n");
  return 0;
}

// Issue 14 item 3: PnP solvers on the same 2D-3D matches. Each frame is localized once with the
// defaults (its PnP input kept); every solver / refinement pair then runs on that input, and its
// rover pose is scored against the truth (map frame aligned as `evaluate --map`).
int RunPnp(int argc, const char* const* argv) {
  ArgParser a("bench_localizer pnp", "PnP solvers and refinements on the same matches, per frame.");
  a.AddOption("scene", "scene folder", "", true);
  a.AddOption("map", "map package", "", true);
  a.AddOption("solvers", "PnpSolver names", "epnp,sqpnp,ippe,ap3p,usac");
  a.AddOption("refinements", "PnpRefinement names", "lm,vvs,none");
  a.AddOption("repeat", "runs per frame and method, for the timing", "3");
  AddKnobs(&a);
  if (Status s = a.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  auto knobs = KnobsFrom(a, a.Get("scene"));
  if (!knobs.ok()) return ExitWithError(kProgram, knobs.status());
  auto camera = ReadCameraJson(a.Get("scene") + "/rover/cameras.json");
  auto frames = ListImages(a.Get("scene") + "/rover/images");
  auto truth = ReadPathCsv(a.Get("scene") + "/rover/path.csv");
  auto align = AlignPackage(a.Get("scene"), a.Get("map"));
  auto repeat = a.GetInt("repeat");
  if (!camera.ok() || !frames.ok() || !truth.ok() || !align.ok() || !repeat.ok()) {
    return ExitWithError(kProgram, Status::InvalidArgument("bad scene, map or --repeat"));
  }
  auto loc = Localizer::Open(a.Get("map"), knobs->loc);
  if (!loc.ok()) return ExitWithError(kProgram, loc.status());
  CameraIntrinsics pnp_camera = *camera;
  if (knobs->loc.birds_eye) pnp_camera.distortion = {0, 0, 0, 0};
  struct Method {
    PnpOptions options;
    std::string name;
    std::vector<double> pos_m, head_deg, signed_deg, z_head, ms;
    int poses = 0;
  };
  std::vector<Method> methods;
  for (const std::string& sn : SplitComma(a.Get("solvers"))) {
    for (const std::string& rn : SplitComma(a.Get("refinements"))) {
      auto solver = PnpSolverFromName(sn);
      auto refinement = PnpRefinementFromName(rn);
      if (!solver.ok()) return ExitWithError(kProgram, solver.status());
      if (!refinement.ok()) return ExitWithError(kProgram, refinement.status());
      Method m;
      m.options = knobs->loc.pnp;
      m.options.solver = *solver;
      m.options.refinement = *refinement;
      m.name = sn + "+" + rn;
      methods.push_back(std::move(m));
    }
  }
  int frames_with_input = 0;
  const size_t n = std::min(frames->size(), truth->size());
  for (size_t k = 0; k < n; ++k) {
    auto image = ReadImage((*frames)[k]);
    if (!image.ok()) return ExitWithError(kProgram, image.status());
    auto r = loc->LocalizeImage(*image, *camera, nullptr);
    if (!r.ok()) return ExitWithError(kProgram, r.status());
    if (r->pnp_points_m.empty()) continue;
    ++frames_with_input;
    const Pose2& tp = (*truth)[k].pose;
    for (Method& m : methods) {
      Expected<PnpResult> p = Status::Ok();
      double ms = 1e30;
      for (long long i = 0; i < std::max<long long>(1, *repeat); ++i) {
        const auto t0 = std::chrono::steady_clock::now();
        p = EstimatePosePnp(r->pnp_points_m, r->pnp_pixels, pnp_camera, m.options);
        ms = std::min(
            ms, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0)
                    .count());
      }
      if (!p.ok()) return ExitWithError(kProgram, p.status());
      m.ms.push_back(ms);
      if (!p->success) continue;
      ++m.poses;
      Pose2 pose;
      Eigen::Matrix3d cov;
      RoverPoseWithCovariance(p->cam_from_world, p->covariance, knobs->loc.mount, &pose, &cov);
      const Eigen::Vector3d w =
          align->scale * align->R *
              Eigen::Vector3d(pose.x_m, pose.y_m, loc->GroundHeight(pose.x_m, pose.y_m)) +
          align->t;
      const double eh = WrapAngle(pose.heading_rad + align->yaw_rad - tp.heading_rad);
      m.pos_m.push_back(std::hypot(w.x() - tp.x_m, w.y() - tp.y_m));
      m.signed_deg.push_back(eh * 180.0 / kPi);
      m.head_deg.push_back(std::abs(eh) * 180.0 / kPi);
      m.z_head.push_back(std::abs(eh) / std::sqrt(std::max(cov(2, 2), 1e-12)));
    }
  }
  auto pct = [](std::vector<double> v, double p) -> double {
    if (v.empty()) return NAN;
    std::sort(v.begin(), v.end());
    return v[std::min(v.size() - 1, static_cast<size_t>(p / 100.0 * (v.size() - 1) + 0.5))];
  };
  std::printf("frames %zu, with a PnP input %d\n", n, frames_with_input);
  std::printf("%-12s %6s %9s %9s %9s %9s %9s %8s %7s\n", "method", "poses", "pos_med", "pos_p95",
              "hd_med", "hd_p95", "hd_mean", "|e|/sig", "ms_med");
  for (const Method& m : methods) {
    double mean = 0;
    for (double x : m.signed_deg) mean += x;
    mean /= std::max<size_t>(1, m.signed_deg.size());
    std::printf("%-12s %6d %8.1fcm %8.1fcm %8.2fd %8.2fd %8.2fd %8.2f %7.2f\n", m.name.c_str(),
                m.poses, 100 * pct(m.pos_m, 50), 100 * pct(m.pos_m, 95), pct(m.head_deg, 50),
                pct(m.head_deg, 95), mean, pct(m.z_head, 50), pct(m.ms, 50));
  }
  std::printf(
      "pos/hd = rover position / heading error against the truth; hd_mean = signed mean; |e|/sig = "
      "median of |heading error| / the covariance's heading sigma (0.67 if the covariance is "
      "right); ms = EstimatePosePnp alone (best of --repeat).\n");
  return 0;
}

// Issue 14 item 5: queries per second of one Localizer shared by 1, 2, ... threads (the frames
// dealt round-robin; OpenCV's own threads off, so that the figure is the localizer's scaling).
// Each thread count opens a fresh localizer and the first query (index build) is timed apart.
int RunThroughput(int argc, const char* const* argv) {
  ArgParser a("bench_localizer throughput", "Queries per second of one localizer at N threads.");
  a.AddOption("scene", "scene folder", "", true);
  a.AddOption("map", "map package", "", true);
  a.AddOption("threads", "thread counts", "1,2");
  a.AddOption("frames", "rover frames queried per run", "30");
  a.AddOption("rounds", "times the frames are queried per run", "2");
  AddKnobs(&a);
  if (Status s = a.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  auto knobs = KnobsFrom(a, a.Get("scene"));
  if (!knobs.ok()) return ExitWithError(kProgram, knobs.status());
  auto camera = ReadCameraJson(a.Get("scene") + "/rover/cameras.json");
  auto frames = ListImages(a.Get("scene") + "/rover/images");
  auto nf = a.GetInt("frames");
  auto rounds = a.GetInt("rounds");
  if (!camera.ok() || !frames.ok() || !nf.ok() || !rounds.ok()) {
    return ExitWithError(kProgram, Status::InvalidArgument("bad scene, --frames or --rounds"));
  }
  std::vector<cv::Mat> images;
  for (size_t k = 0; k < frames->size() && static_cast<long long>(k) < *nf; ++k) {
    auto image = ReadImage((*frames)[k]);
    if (!image.ok()) return ExitWithError(kProgram, image.status());
    images.push_back(*image);
  }
  if (images.empty()) return ExitWithError(kProgram, Status::InvalidArgument("no frames"));
  cv::setNumThreads(1);
  std::printf("%-8s %8s %10s %10s %12s %10s\n", "threads", "queries", "wall_s", "q/s", "first_ms",
              "localized");
  double qps_1 = 0.0;
  for (const std::string& tn : SplitComma(a.Get("threads"))) {
    const int threads = std::max(1, std::atoi(tn.c_str()));
    auto loc = Localizer::Open(a.Get("map"), knobs->loc);
    if (!loc.ok()) return ExitWithError(kProgram, loc.status());
    const auto t_first = std::chrono::steady_clock::now();
    auto first = loc->LocalizeImage(images[0], *camera, nullptr);
    if (!first.ok()) return ExitWithError(kProgram, first.status());
    const double first_ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_first)
            .count();
    const size_t total = images.size() * static_cast<size_t>(std::max<long long>(1, *rounds));
    std::vector<int> localized(threads, 0);
    std::vector<Status> errors(threads, Status::Ok());
    const auto t0 = std::chrono::steady_clock::now();
    std::vector<std::thread> pool;
    for (int t = 0; t < threads; ++t) {
      pool.emplace_back([&, t] {
        for (size_t q = t; q < total; q += threads) {
          auto r = loc->LocalizeImage(images[q % images.size()], *camera, nullptr);
          if (!r.ok()) {
            errors[t] = r.status();
            return;
          }
          localized[t] += r->localized ? 1 : 0;
        }
      });
    }
    for (std::thread& t : pool) t.join();
    const double wall_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    for (const Status& e : errors) {
      if (!e.ok()) return ExitWithError(kProgram, e);
    }
    int loc_total = 0;
    for (int l : localized) loc_total += l;
    const double qps = static_cast<double>(total) / wall_s;
    if (threads == 1) qps_1 = qps;
    std::printf("%-8d %8zu %10.2f %10.2f %12.1f %6d/%zu", threads, total, wall_s, qps, first_ms,
                loc_total, total);
    if (threads > 1 && qps_1 > 0.0) std::printf("  (%.2fx the 1-thread rate)", qps / qps_1);
    std::printf("\n");
    std::fflush(stdout);
  }
  std::printf(
      "q/s = queries / wall time after the first (index-building) query; OpenCV threads off; the "
      "machine's other load counts against every row.\n");
  return 0;
}

long PeakRssKb() {
  struct rusage u;
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss;
}

int RunLatency(int argc, const char* const* argv) {
  ArgParser a("bench_localizer latency",
              "Per-query latency and peak memory of `localizer image` on a scene's rover frames.");
  a.AddOption("scene", "scene folder", "", true);
  a.AddOption("map", "map package", "", true);
  a.AddOption("frames", "frames to query", "30");
  AddKnobs(&a);
  if (Status s = a.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  auto knobs = KnobsFrom(a, a.Get("scene"));
  if (!knobs.ok()) return ExitWithError(kProgram, knobs.status());
  auto camera = ReadCameraJson(a.Get("scene") + "/rover/cameras.json");
  auto frames = ListImages(a.Get("scene") + "/rover/images");
  auto nf = a.GetInt("frames");
  if (!camera.ok() || !frames.ok() || !nf.ok()) {
    return ExitWithError(kProgram, Status::InvalidArgument("bad scene or --frames"));
  }
  const long rss0 = PeakRssKb();
  auto t_open = std::chrono::steady_clock::now();
  auto loc = Localizer::Open(a.Get("map"), knobs->loc);
  if (!loc.ok()) return ExitWithError(kProgram, loc.status());
  const double open_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_open).count();
  // Feature extraction alone, on the same (bird's-eye) input, as the reference cost.
  features::FeatureExtractor::Options eo = testing::OracleMapOptions::DefaultFeatures();
  const features::FeatureExtractor extractor(eo);
  std::vector<double> total, extract, match, score, pnp, alone;
  int localized = 0;
  const size_t n = std::min<size_t>(frames->size(), static_cast<size_t>(*nf));
  for (size_t k = 0; k < n; ++k) {
    auto image = ReadImage((*frames)[k]);
    if (!image.ok()) return ExitWithError(kProgram, image.status());
    auto r = loc->LocalizeImage(*image, *camera, nullptr);
    if (!r.ok()) return ExitWithError(kProgram, r.status());
    localized += r->localized ? 1 : 0;
    total.push_back(r->timings.total_ms);
    extract.push_back(r->timings.extract_ms);
    match.push_back(r->timings.match_ms);
    score.push_back(r->timings.score_ms);
    pnp.push_back(r->timings.pnp_ms);
    cv::Mat input = *image;
    if (knobs->loc.birds_eye) {
      auto v = loc->BirdsEyeFor(*camera);
      if (!v.ok()) return ExitWithError(kProgram, v.status());
      auto w = WarpToBirdsEye(*image, *camera, *v);
      if (!w.ok()) return ExitWithError(kProgram, w.status());
      input = *w;
    }
    const auto t0 = std::chrono::steady_clock::now();
    auto f = extractor.Extract(input);
    if (!f.ok()) return ExitWithError(kProgram, f.status());
    alone.push_back(
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  auto median = [](std::vector<double> v) {
    if (v.empty()) return 0.0;
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  std::printf("map %s: open %.1f ms, map GSD %.4f m/px\n", a.Get("map").c_str(), open_ms,
              loc->map_gsd_m_per_px());
  std::printf("%-28s %10s\n", "median per query (ms)", "");
  std::printf("%-28s %10.1f\n", "total (localizer image)", median(total));
  std::printf("%-28s %10.1f\n", "  warp + extract", median(extract));
  std::printf("%-28s %10.1f\n", "  match", median(match));
  std::printf("%-28s %10.1f\n", "  score (RANSAC, Hausdorff)", median(score));
  std::printf("%-28s %10.1f\n", "  PnP", median(pnp));
  std::printf("%-28s %10.1f\n", "feature extraction alone", median(alone));
  std::printf("%-28s %10.2f\n", "ratio total / extraction", median(total) / median(alone));
  std::printf("%-28s %10d/%zu\n", "localized", localized, n);
  std::printf("%-28s %10ld (before open %ld)\n", "peak RSS (kB)", PeakRssKb(), rss0);
  return 0;
}

int Main(int argc, const char* const* argv) {
  if (argc < 2) {
    std::cerr << "usage: bench_localizer oracle|run|accuracy|latency|heading|sun|pnp|throughput "
                 "[options]\n";
    return 2;
  }
  const std::string cmd = argv[1];
  if (cmd == "oracle") return RunOracle(argc, argv);
  if (cmd == "run") return RunOne(argc, argv);
  if (cmd == "accuracy") return RunAccuracy(argc, argv);
  if (cmd == "latency") return RunLatency(argc, argv);
  if (cmd == "heading") return RunHeading(argc, argv);
  if (cmd == "sun") return RunSun(argc, argv);
  if (cmd == "pnp") return RunPnp(argc, argv);
  if (cmd == "throughput") return RunThroughput(argc, argv);
  return ExitWithError(kProgram, Status::InvalidArgument("unknown command '" + cmd + "'"));
}

}  // namespace
}  // namespace localizer
}  // namespace helimap

int main(int argc, char** argv) {
  return helimap::RunCli("bench_localizer", [&] { return helimap::localizer::Main(argc, argv); });
}
