// registrator_prepare: the C++ side of bench/localizer/registrator_bench.sh, issue 7's benchmark of
// the localizer against COLMAP 3.8's `image_registrator` on one ~1400-image aerial map
// (docs/localizer.md, "Benchmark against COLMAP image_registrator"). Subcommands:
//
//   scene        --out DIR [--survey-side M] [--queries N] [--seed S]
//                a `large`-preset Mars-yard scene whose lawnmower survey covers an M x M square
//                (96 m: ~1400 stills of 640x480 at 10 m), no video, no rover frames; plus N query
//                views under DIR/queries (images/qNNN.png, poses.csv): nadir aerial frames at
//                random positions inside the survey, 9-11 m up, any heading, tilted up to 3 deg,
//                none of them in the map.
//   oracle       --scene DIR --out MAP.hmap        the oracle package of all the survey stills
//   colmap-model --scene DIR --database DB --out MODEL_DIR --pairs FILE [--neighbors K]
//                COLMAP's map with the TRUE poses: cameras.bin/images.bin (no points yet, for
//                `colmap point_triangulator`) for the stills the database holds, and the pair list
//                of each still's K spatially nearest stills (for `colmap matches_importer`)
//   query-pairs  --scene DIR --database DB --out FILE [--nearest N]
//                each query with its N nearest map stills by the TRUE position (COLMAP has no
//                retrieval here: a generous lower bound on its cost)
//   localize     --scene DIR --map MAP.hmap --out CSV      our localizer on the queries, one thread
//   score        --scene DIR --model MODEL_DIR --out CSV   COLMAP's registered queries vs truth
//   table        --ours CSV --colmap CSV --times DIR       the side-by-side table
#include <sys/resource.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <iostream>
#include <map>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "base/cli.h"
#include "base/file_util.h"
#include "base/logging.h"
#include "colmap_io/database.h"
#include "colmap_io/model.h"
#include "features/feature_extractor.h"
#include "localizer/io.h"
#include "localizer/localizer.h"
#include "sim/noise.h"
#include "sim/render.h"
#include "sim/scene.h"
#include "tests/localizer/oracle_map.h"

namespace helimap {
namespace localizer {
namespace {

constexpr char kProgram[] = "registrator_prepare";
constexpr double kPi = 3.14159265358979323846;

// The recall thresholds of issue 7: (position m, rotation deg).
constexpr double kThresholds[3][2] = {{0.25, 2.0}, {0.5, 5.0}, {5.0, 10.0}};

// One row of a poses.csv (`name,time_s,qw,qx,qy,qz,tx,ty,tz`, true cam_from_world).
struct NamedPose {
  std::string name;
  Eigen::Quaterniond q;
  Eigen::Vector3d t;
  Eigen::Vector3d Centre() const { return -(q.conjugate() * t); }
};

Expected<std::vector<NamedPose>> ReadPosesCsv(const std::string& path) {
  std::ifstream in(path);
  if (!in) return Status::NotFound(path + ": cannot open");
  std::string line;
  if (!std::getline(in, line) || line.rfind("name,time_s,qw,qx,qy,qz,tx,ty,tz", 0) != 0) {
    return Status::InvalidArgument(path + ": expected header name,time_s,qw,qx,qy,qz,tx,ty,tz");
  }
  std::vector<NamedPose> out;
  for (int line_no = 2; std::getline(in, line); ++line_no) {
    if (line.empty()) continue;
    std::stringstream ls(line);
    std::vector<std::string> cells;
    for (std::string c; std::getline(ls, c, ',');) cells.push_back(c);
    double v[8];
    bool ok = cells.size() == 9;
    for (int k = 0; ok && k < 8; ++k) {
      char* end = nullptr;
      v[k] = std::strtod(cells[k + 1].c_str(), &end);
      ok = end != cells[k + 1].c_str() && std::isfinite(v[k]);
    }
    if (!ok) {
      return Status::InvalidArgument(path + ":" + std::to_string(line_no) +
                                     ": expected a name and 8 numbers");
    }
    out.push_back({cells[0], Eigen::Quaterniond(v[1], v[2], v[3], v[4]).normalized(),
                   Eigen::Vector3d(v[5], v[6], v[7])});
  }
  if (out.empty()) return Status::InvalidArgument(path + ": no poses");
  return out;
}

std::string PoseRow(const std::string& name, const sim::Pose& p) {
  char buf[320];
  std::snprintf(buf, sizeof(buf), "%s,0,%.10g,%.10g,%.10g,%.10g,%.10g,%.10g,%.10g\n", name.c_str(),
                p.q.w(), p.q.x(), p.q.y(), p.q.z(), p.t.x(), p.t.y(), p.t.z());
  return buf;
}

// Position (camera centre, m) and rotation (deg) error of an estimated cam_from_world.
void PoseError(const Eigen::Matrix3d& r_est, const Eigen::Vector3d& centre_est,
               const NamedPose& truth, double* err_m, double* err_deg) {
  *err_m = (centre_est - truth.Centre()).norm();
  const Eigen::AngleAxisd d(r_est * truth.q.toRotationMatrix().transpose());
  *err_deg = std::abs(d.angle()) * 180.0 / kPi;
}

double CpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

double WallSeconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

long PeakRssKb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss;
}

// --- scene -------------------------------------------------------------------------------------

int RunScene(int argc, const char* const* argv) {
  ArgParser a("registrator_prepare scene",
              "A large-preset scene with a survey of an M x M square and held-out query views.");
  a.AddOption("out", "scene folder", "", true);
  a.AddOption("survey-side", "side of the square the survey's camera centres cover, metres", "96");
  a.AddOption("queries", "held-out query views", "24");
  a.AddOption("seed", "scene seed", "1");
  if (Status s = a.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  auto side = a.GetDouble("survey-side");
  auto nq = a.GetInt("queries");
  auto seed = a.GetInt("seed");
  if (!side.ok() || !nq.ok() || !seed.ok() || !(*side >= 4.0) || *nq < 1 || *seed < 0) {
    return ExitWithError(kProgram, Status::InvalidArgument(
                                       "--survey-side >= 4, --queries >= 1, --seed >= 0 needed"));
  }
  auto o =
      sim::SceneOptions::FromPreset("large", sim::TerrainType::kRich, static_cast<uint64_t>(*seed));
  if (!o.ok()) return ExitWithError(kProgram, o.status());
  // The terrain spans the survey plus a footprint's margin (a 10 m camera sees +-6.4 m), so the
  // stills never look past the heightfield; the preset's 200 m would only cost generation time.
  const double margin = 12.0;
  o->terrain.width_m = o->terrain.height_m = *side + 2 * margin;
  o->survey.x0_m = o->survey.y0_m = margin;
  o->survey.x1_m = o->survey.y1_m = margin + *side;
  o->survey.video_fps = 0.0;
  o->rover.steps = 2;
  o->rover.x0_m = o->rover.y0_m = margin;
  o->rover.x1_m = o->rover.y1_m = margin + *side;
  o->write_rover_images = false;
  if (Status c = o->Check(); !c.ok()) return ExitWithError(kProgram, c);
  const std::string dir = a.Get("out");
  auto summary = sim::WriteScene(*o, dir);
  if (!summary.ok()) return ExitWithError(kProgram, summary.status());
  std::printf("scene %s: %d aerial stills (%.2f s each), %.1f s\n", dir.c_str(),
              summary->aerial_images, summary->seconds_per_aerial_image, summary->seconds_total);

  // Query views: the same terrain and sun, rendered here (WriteScene keeps its terrain private).
  auto terrain = sim::Terrain::Generate(o->terrain);
  if (!terrain.ok()) return ExitWithError(kProgram, terrain.status());
  const sim::ShadowMap shadow = sim::ShadowMap::Compute(*terrain, o->aerial_sun);
  if (Status s = CreateDirectories(dir + "/queries/images"); !s.ok())
    return ExitWithError(kProgram, s);
  sim::Rng rng(static_cast<uint64_t>(*seed), 0x9E5);
  std::string poses = "name,time_s,qw,qx,qy,qz,tx,ty,tz\n";
  for (long long i = 0; i < *nq; ++i) {
    const double x = o->survey.x0_m + 2.0 + rng.Uniform() * (*side - 4.0);
    const double y = o->survey.y0_m + 2.0 + rng.Uniform() * (*side - 4.0);
    const double z = o->survey.altitude_m + (2.0 * rng.Uniform() - 1.0);
    const double yaw = 2.0 * kPi * rng.Uniform();
    // Nadir camera whose image "up" points along `yaw` (from +x, CCW): x right, y down, z down.
    const Eigen::Vector3d up(std::cos(yaw), std::sin(yaw), 0.0);
    Eigen::Matrix3d world_from_cam;
    world_from_cam.col(1) = -up;
    world_from_cam.col(2) = Eigen::Vector3d(0, 0, -1);
    world_from_cam.col(0) = world_from_cam.col(1).cross(world_from_cam.col(2));
    const double tilt = 3.0 * kPi / 180.0 * rng.Uniform(), tilt_dir = 2.0 * kPi * rng.Uniform();
    const Eigen::Matrix3d tilt_r =
        Eigen::AngleAxisd(tilt, Eigen::Vector3d(std::cos(tilt_dir), std::sin(tilt_dir), 0.0))
            .toRotationMatrix();
    const sim::Pose pose =
        sim::Pose::FromCentreAndRotation(Eigen::Vector3d(x, y, z), tilt_r * world_from_cam);
    const sim::RenderResult r = sim::RenderPerspective(*terrain, shadow, o->aerial_camera, pose,
                                                       o->render, sim::Hash3(*seed, 0x9E5, i));
    char name[32];
    std::snprintf(name, sizeof(name), "q%03lld.png", i);
    std::vector<uchar> png;
    if (!cv::imencode(".png", r.image, png)) {
      return ExitWithError(kProgram, Status::Internal(std::string("cannot encode ") + name));
    }
    if (Status s = WriteFileAtomically(dir + "/queries/images/" + name, png.data(), png.size());
        !s.ok()) {
      return ExitWithError(kProgram, s);
    }
    poses += PoseRow(name, pose);
  }
  if (Status s = WriteFileAtomically(dir + "/queries/poses.csv", poses); !s.ok())
    return ExitWithError(kProgram, s);
  std::printf("%lld query views in %s/queries\n", *nq, dir.c_str());
  return 0;
}

// --- oracle ------------------------------------------------------------------------------------

int RunOracle(int argc, const char* const* argv) {
  ArgParser a("registrator_prepare oracle", "The oracle map package of all survey stills.");
  a.AddOption("scene", "scene folder", "", true);
  a.AddOption("out", "package to write", "", true);
  if (Status s = a.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  auto r = testing::BuildOracleMap(a.Get("scene"), a.Get("out"), testing::OracleMapOptions());
  if (!r.ok()) return ExitWithError(kProgram, r.status());
  std::printf("%s: %d images, %d keypoints, %d landmarks, mean track %.2f, %.1f s\n",
              a.Get("out").c_str(), r->images, r->keypoints, r->landmarks, r->mean_track_length,
              r->seconds);
  return 0;
}

// --- COLMAP inputs -----------------------------------------------------------------------------

// The `k` nearest of `centres` to `p` (horizontal distance), skipping index `self`.
std::vector<size_t> Nearest(const std::vector<Eigen::Vector3d>& centres, const Eigen::Vector3d& p,
                            size_t k, size_t self) {
  std::vector<std::pair<double, size_t>> d;
  d.reserve(centres.size());
  for (size_t i = 0; i < centres.size(); ++i) {
    if (i != self) d.emplace_back((centres[i] - p).head<2>().squaredNorm(), i);
  }
  k = std::min(k, d.size());
  std::partial_sort(d.begin(), d.begin() + static_cast<long>(k), d.end());
  std::vector<size_t> out;
  for (size_t i = 0; i < k; ++i) out.push_back(d[i].second);
  return out;
}

int RunColmapModel(int argc, const char* const* argv) {
  ArgParser a("registrator_prepare colmap-model",
              "COLMAP's map model with the true poses, and the pair list for its matching.");
  a.AddOption("scene", "scene folder", "", true);
  a.AddOption("database", "database.db after `colmap feature_extractor` of aerial/images", "",
              true);
  a.AddOption("out", "model folder to write (cameras.bin, images.bin, points3D.bin)", "", true);
  a.AddOption("pairs", "pair list to write", "", true);
  a.AddOption("neighbors", "spatial neighbours paired with each still", "8");
  if (Status s = a.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  auto k = a.GetInt("neighbors");
  if (!k.ok() || *k < 1) {
    return ExitWithError(kProgram, Status::InvalidArgument("--neighbors must be >= 1"));
  }
  auto poses = ReadPosesCsv(a.Get("scene") + "/aerial/poses.csv");
  if (!poses.ok()) return ExitWithError(kProgram, poses.status());
  auto db = colmap::Database::Open(a.Get("database"), /*read_only=*/true);
  if (!db.ok()) return ExitWithError(kProgram, db.status());
  auto images = db->ReadImages();
  auto cameras = db->ReadCameras();
  if (!images.ok()) return ExitWithError(kProgram, images.status());
  if (!cameras.ok()) return ExitWithError(kProgram, cameras.status());
  std::map<std::string, const NamedPose*> by_name;
  for (const NamedPose& p : *poses) by_name[p.name] = &p;
  colmap::Reconstruction rec;
  std::vector<std::string> names;
  std::vector<Eigen::Vector3d> centres;
  for (const colmap::DatabaseImage& im : *images) {
    const auto it = by_name.find(im.name);
    if (it == by_name.end()) {
      return ExitWithError(
          kProgram, Status::InvalidArgument(a.Get("database") + ": image '" + im.name +
                                            "' is not in " + a.Get("scene") + "/aerial/poses.csv"));
    }
    rec.cameras[im.camera_id] = cameras->at(im.camera_id);
    colmap::Image out;
    out.image_id = im.image_id;
    out.camera_id = im.camera_id;
    out.name = im.name;
    const NamedPose& p = *it->second;
    out.qvec = {p.q.w(), p.q.x(), p.q.y(), p.q.z()};
    out.tvec = {p.t.x(), p.t.y(), p.t.z()};
    rec.images[out.image_id] = std::move(out);
    names.push_back(im.name);
    centres.push_back(p.Centre());
  }
  if (Status s = colmap::WriteBinaryModel(rec, a.Get("out")); !s.ok())
    return ExitWithError(kProgram, s);
  std::set<std::pair<size_t, size_t>> pairs;
  for (size_t i = 0; i < centres.size(); ++i) {
    for (size_t j : Nearest(centres, centres[i], static_cast<size_t>(*k), i)) {
      pairs.emplace(std::min(i, j), std::max(i, j));
    }
  }
  std::string text;
  for (const auto& [i, j] : pairs) text += names[i] + " " + names[j] + "\n";
  if (Status s = WriteFileAtomically(a.Get("pairs"), text); !s.ok())
    return ExitWithError(kProgram, s);
  std::printf("%s: %zu images with true poses; %zu map pairs\n", a.Get("out").c_str(),
              rec.images.size(), pairs.size());
  return 0;
}

int RunQueryPairs(int argc, const char* const* argv) {
  ArgParser a("registrator_prepare query-pairs",
              "Each query with its N nearest map stills by the true position.");
  a.AddOption("scene", "scene folder", "", true);
  a.AddOption("database", "database.db holding the map stills and the queries", "", true);
  a.AddOption("out", "pair list to write", "", true);
  a.AddOption("nearest", "map stills per query", "10");
  if (Status s = a.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  auto n = a.GetInt("nearest");
  if (!n.ok() || *n < 1) {
    return ExitWithError(kProgram, Status::InvalidArgument("--nearest must be >= 1"));
  }
  auto map_poses = ReadPosesCsv(a.Get("scene") + "/aerial/poses.csv");
  auto queries = ReadPosesCsv(a.Get("scene") + "/queries/poses.csv");
  if (!map_poses.ok()) return ExitWithError(kProgram, map_poses.status());
  if (!queries.ok()) return ExitWithError(kProgram, queries.status());
  auto db = colmap::Database::Open(a.Get("database"), /*read_only=*/true);
  if (!db.ok()) return ExitWithError(kProgram, db.status());
  for (const NamedPose& q : *queries) {
    if (!db->ReadImageByName(q.name).ok()) {
      return ExitWithError(kProgram, Status::InvalidArgument(a.Get("database") + ": query '" +
                                                             q.name + "' was not extracted"));
    }
  }
  std::vector<Eigen::Vector3d> centres;
  for (const NamedPose& p : *map_poses) centres.push_back(p.Centre());
  std::string text;
  for (const NamedPose& q : *queries) {
    for (size_t j : Nearest(centres, q.Centre(), static_cast<size_t>(*n), centres.size())) {
      text += q.name + " " + (*map_poses)[j].name + "\n";
    }
  }
  if (Status s = WriteFileAtomically(a.Get("out"), text); !s.ok())
    return ExitWithError(kProgram, s);
  std::printf("%s: %zu queries x %lld nearest map stills\n", a.Get("out").c_str(), queries->size(),
              *n);
  return 0;
}

// --- our localizer -----------------------------------------------------------------------------

int RunLocalize(int argc, const char* const* argv) {
  ArgParser a("registrator_prepare localize",
              "Our localizer on the query views: one thread, no prior, PnP pose vs truth.");
  a.AddOption("scene", "scene folder", "", true);
  a.AddOption("map", "oracle package", "", true);
  a.AddOption("out", "per-query CSV to write", "", true);
  a.AddOption("checks", "kd-tree checks per query feature (LocalizerOptions.matcher.checks)", "64");
  a.AddOption("trees", "kd-trees when the index is built here (matcher.num_trees)", "4");
  a.AddOption("max-features", "query features kept (query.max_features; -1 = the package's)", "-1");
  if (Status s = a.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  cv::setNumThreads(1);
  const std::string scene = a.Get("scene");
  auto camera = ReadCameraJson(scene + "/aerial/cameras.json");
  auto queries = ReadPosesCsv(scene + "/queries/poses.csv");
  if (!camera.ok()) return ExitWithError(kProgram, camera.status());
  if (!queries.ok()) return ExitWithError(kProgram, queries.status());
  LocalizerOptions options;
  options.birds_eye = false;  // Nadir aerial queries: matched as they are.
  options.matcher.checks = std::stoi(a.Get("checks"));
  options.matcher.num_trees = std::stoi(a.Get("trees"));
  options.query.max_features = std::stoi(a.Get("max-features"));
  const long rss_before_open = PeakRssKb();
  const double open_t0 = WallSeconds(), open_c0 = CpuSeconds();
  auto loc = Localizer::Open(a.Get("map"), options);
  if (!loc.ok()) return ExitWithError(kProgram, loc.status());
  const double open_s = WallSeconds() - open_t0, open_cpu_s = CpuSeconds() - open_c0;
  // Extraction alone, with the package's configuration (the oracle's), as the reference cost.
  // (With --max-features, the query's own extraction: the same cap.)
  features::FeatureExtractor::Options alone = testing::OracleMapOptions::DefaultFeatures();
  if (options.query.max_features >= 0) alone.max_features = options.query.max_features;
  const features::FeatureExtractor extractor(alone);
  std::string csv =
      "name,localized,pnp,err_m,err_deg,total_ms,total_cpu_ms,extract_ms,alone_ms,alone_cpu_ms,"
      "match_ms,score_ms,pnp_ms,features,matches,pnp_inliers\n";
  for (const NamedPose& q : *queries) {
    auto image = ReadImage(scene + "/queries/images/" + q.name);
    if (!image.ok()) return ExitWithError(kProgram, image.status());
    const double t0 = WallSeconds(), c0 = CpuSeconds();
    auto r = loc->LocalizeImage(*image, *camera, nullptr);
    const double total_ms = 1e3 * (WallSeconds() - t0), total_cpu_ms = 1e3 * (CpuSeconds() - c0);
    if (!r.ok()) return ExitWithError(kProgram, r.status());
    const double t1 = WallSeconds(), c1 = CpuSeconds();
    auto f = extractor.Extract(*image);
    const double alone_ms = 1e3 * (WallSeconds() - t1), alone_cpu_ms = 1e3 * (CpuSeconds() - c1);
    if (!f.ok()) return ExitWithError(kProgram, f.status());
    double err_m = NAN, err_deg = NAN;
    const bool pnp = r->pnp.has_value() && r->pnp->success;
    if (pnp)
      PoseError(r->pnp->cam_from_world.rotation, r->pnp->camera_center_m, q, &err_m, &err_deg);
    char row[512];
    std::snprintf(
        row, sizeof(row), "%s,%d,%d,%.4f,%.4f,%.2f,%.2f,%.2f,%.2f,%.2f,%.2f,%.2f,%.2f,%d,%d,%d\n",
        q.name.c_str(), r->localized ? 1 : 0, pnp ? 1 : 0, err_m, err_deg, total_ms, total_cpu_ms,
        r->timings.extract_ms, alone_ms, alone_cpu_ms, r->timings.match_ms, r->timings.score_ms,
        r->timings.pnp_ms, r->num_query_features, r->num_matches, pnp ? r->pnp->num_inliers : 0);
    csv += row;
    HLOG(INFO) << q.name << ": " << row;
  }
  char tail[256];
  std::snprintf(tail, sizeof(tail),
                "# open_s %.3f open_cpu_s %.3f peak_rss_kb %ld before_open_kb %ld\n", open_s,
                open_cpu_s, PeakRssKb(), rss_before_open);
  csv += tail;
  if (Status s = WriteFileAtomically(a.Get("out"), csv); !s.ok()) return ExitWithError(kProgram, s);
  std::printf("%s: %zu queries; open %.1f s; peak RSS %ld kB\n", a.Get("out").c_str(),
              queries->size(), open_s, PeakRssKb());
  return 0;
}

// --- COLMAP's result ---------------------------------------------------------------------------

int RunScore(int argc, const char* const* argv) {
  ArgParser a("registrator_prepare score",
              "COLMAP's registered query poses (a binary model) against the truth.");
  a.AddOption("scene", "scene folder", "", true);
  a.AddOption("model", "image_registrator's output model folder", "", true);
  a.AddOption("out", "per-query CSV to write", "", true);
  if (Status s = a.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  auto queries = ReadPosesCsv(a.Get("scene") + "/queries/poses.csv");
  if (!queries.ok()) return ExitWithError(kProgram, queries.status());
  auto rec = colmap::ReadBinaryModel(a.Get("model"));
  if (!rec.ok()) return ExitWithError(kProgram, rec.status());
  std::map<std::string, const colmap::Image*> by_name;
  for (const auto& [id, im] : rec->images) by_name[im.name] = &im;
  std::string csv = "name,registered,err_m,err_deg\n";
  int registered = 0;
  for (const NamedPose& q : *queries) {
    const auto it = by_name.find(q.name);
    double err_m = NAN, err_deg = NAN;
    if (it != by_name.end()) {
      const colmap::Image& im = *it->second;
      const Eigen::Quaterniond qe(im.qvec[0], im.qvec[1], im.qvec[2], im.qvec[3]);
      const std::array<double, 3> c = colmap::ImageCentre(im);
      PoseError(qe.normalized().toRotationMatrix(), Eigen::Vector3d(c[0], c[1], c[2]), q, &err_m,
                &err_deg);
      ++registered;
    }
    char row[256];
    std::snprintf(row, sizeof(row), "%s,%d,%.4f,%.4f\n", q.name.c_str(),
                  it != by_name.end() ? 1 : 0, err_m, err_deg);
    csv += row;
  }
  if (Status s = WriteFileAtomically(a.Get("out"), csv); !s.ok()) return ExitWithError(kProgram, s);
  std::printf("%s: %d/%zu queries registered; model has %zu images, %zu points\n",
              a.Get("out").c_str(), registered, queries->size(), rec->images.size(),
              rec->points3d.size());
  return 0;
}

// --- table -------------------------------------------------------------------------------------

// A CSV with a header; '#' lines are returned in `comments`.
struct Csv {
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
  std::vector<std::string> comments;
  int Col(const std::string& name) const {
    for (size_t i = 0; i < header.size(); ++i)
      if (header[i] == name) return static_cast<int>(i);
    return -1;
  }
};

Expected<Csv> ReadCsv(const std::string& path, const std::vector<std::string>& required) {
  std::ifstream in(path);
  if (!in) return Status::NotFound(path + ": cannot open");
  Csv csv;
  std::string line;
  auto split = [](const std::string& s) {
    std::vector<std::string> out;
    std::stringstream ss(s);
    for (std::string c; std::getline(ss, c, ',');) out.push_back(c);
    return out;
  };
  if (!std::getline(in, line)) return Status::InvalidArgument(path + ": empty");
  csv.header = split(line);
  for (int line_no = 2; std::getline(in, line); ++line_no) {
    if (line.empty()) continue;
    if (line[0] == '#') {
      csv.comments.push_back(line);
      continue;
    }
    csv.rows.push_back(split(line));
    if (csv.rows.back().size() != csv.header.size()) {
      return Status::InvalidArgument(path + ":" + std::to_string(line_no) + ": expected " +
                                     std::to_string(csv.header.size()) + " fields");
    }
  }
  for (const std::string& r : required) {
    if (csv.Col(r) < 0) return Status::InvalidArgument(path + ": no column '" + r + "'");
  }
  return csv;
}

// /usr/bin/time -f "%e %U %S %M" output: wall s, user s, sys s, peak RSS kB.
struct ProcessTime {
  double wall_s = 0, user_s = 0, sys_s = 0;
  long peak_kb = 0;
  double cpu_s() const { return user_s + sys_s; }
};

Expected<ProcessTime> ReadTime(const std::string& path) {
  HELIMAP_ASSIGN_OR_RETURN(std::string text, ReadFileToString(path));
  // The last line holds the figures (COLMAP may print before /usr/bin/time writes its -o file
  // only when it crashes; then the file starts with "Command exited ...").
  std::stringstream ss(text);
  std::string line, last;
  while (std::getline(ss, line))
    if (!line.empty()) last = line;
  ProcessTime t;
  std::stringstream ls(last);
  if (!(ls >> t.wall_s >> t.user_s >> t.sys_s >> t.peak_kb)) {
    return Status::InvalidArgument(path + ": expected '%e %U %S %M' of /usr/bin/time, got '" +
                                   last + "'");
  }
  return t;
}

double Mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? NAN : s / v.size();
}

double Median(std::vector<double> v) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Recall (%) of the rows whose (err_m, err_deg) are within each threshold (NaN = not posed).
std::array<double, 3> Recall(const Csv& csv) {
  const int im = csv.Col("err_m"), id = csv.Col("err_deg");
  std::array<double, 3> r = {0, 0, 0};
  for (const auto& row : csv.rows) {
    const double m = std::strtod(row[im].c_str(), nullptr);
    const double d = std::strtod(row[id].c_str(), nullptr);
    for (int k = 0; k < 3; ++k) {
      if (m < kThresholds[k][0] && d < kThresholds[k][1]) r[k] += 1;
    }
  }
  for (double& x : r) x = csv.rows.empty() ? 0 : 100.0 * x / csv.rows.size();
  return r;
}

std::vector<double> Column(const Csv& csv, const std::string& name) {
  const int c = csv.Col(name);
  std::vector<double> v;
  for (const auto& row : csv.rows) v.push_back(std::strtod(row[c].c_str(), nullptr));
  return v;
}

int RunTable(int argc, const char* const* argv) {
  ArgParser a("registrator_prepare table", "The side-by-side table of the benchmark.");
  a.AddOption("ours", "CSV of `localize`", "", true);
  a.AddOption("colmap", "CSV of `score`", "", true);
  a.AddOption("times",
              "folder of /usr/bin/time files (query_extract, query_match, register, "
              "register_empty .time)",
              "", true);
  a.AddOption("map-images", "images in the map (for the caption)", "0");
  if (Status s = a.Parse(argc, argv, 2); !s.ok()) return ExitWithError(kProgram, s);
  auto ours = ReadCsv(a.Get("ours"), {"err_m", "err_deg", "total_ms", "total_cpu_ms", "alone_ms",
                                      "alone_cpu_ms", "localized", "pnp", "extract_ms", "match_ms",
                                      "score_ms", "pnp_ms", "features", "matches"});
  auto col = ReadCsv(a.Get("colmap"), {"err_m", "err_deg", "registered"});
  if (!ours.ok()) return ExitWithError(kProgram, ours.status());
  if (!col.ok()) return ExitWithError(kProgram, col.status());
  const std::string dir = a.Get("times");
  auto t_extract = ReadTime(dir + "/query_extract.time");
  auto t_match = ReadTime(dir + "/query_match.time");
  auto t_reg = ReadTime(dir + "/register.time");
  auto t_empty = ReadTime(dir + "/register_empty.time");
  for (const auto* t : {&t_extract, &t_match, &t_reg, &t_empty}) {
    if (!t->ok()) return ExitWithError(kProgram, t->status());
  }
  long peak_kb = 0, before_kb = 0;
  double open_s = NAN;
  for (const std::string& c : ours->comments) {
    std::stringstream ss(c);
    std::string tok;
    while (ss >> tok) {
      if (tok == "peak_rss_kb") ss >> peak_kb;
      if (tok == "before_open_kb") ss >> before_kb;
      if (tok == "open_s") ss >> open_s;
    }
  }
  const double nq = static_cast<double>(col->rows.size());
  const double nq_ours = static_cast<double>(ours->rows.size());
  // Ours, per query: mean CPU (one thread: CPU time is the one-core time, whatever else runs on
  // the machine) and mean wall.
  const double ours_cpu = Mean(Column(*ours, "total_cpu_ms"));
  const double ours_wall = Mean(Column(*ours, "total_ms"));
  const double ours_ex_cpu = Mean(Column(*ours, "alone_cpu_ms"));
  const double ours_ex_wall = Mean(Column(*ours, "alone_ms"));
  // COLMAP, per query (issue 7's definition): (matching + registration) / queries.
  const double col_cpu = 1e3 * (t_match->cpu_s() + t_reg->cpu_s()) / nq;
  const double col_wall = 1e3 * (t_match->wall_s + t_reg->wall_s) / nq;
  // Without the fixed cost of loading the map database and model (image_registrator run with no
  // new image), the most favourable reading for COLMAP.
  const double col_cpu_noload =
      1e3 * (t_match->cpu_s() + std::max(0.0, t_reg->cpu_s() - t_empty->cpu_s())) / nq;
  const double col_ex_cpu = 1e3 * t_extract->cpu_s() / nq;
  const double col_ex_wall = 1e3 * t_extract->wall_s / nq;
  const auto r_ours = Recall(*ours), r_col = Recall(*col);
  const long col_peak = std::max({t_extract->peak_kb, t_match->peak_kb, t_reg->peak_kb});
  int posed_ours = 0, posed_col = 0;
  for (double v : Column(*ours, "pnp")) posed_ours += v > 0 ? 1 : 0;
  for (double v : Column(*col, "registered")) posed_col += v > 0 ? 1 : 0;

  std::printf(
      "\nQueries: %.0f held-out nadir views 640x480 (any heading); map: %s aerial stills; "
      "one core.\n\n",
      nq, a.Get("map-images").c_str());
  std::printf("| %-52s | %16s | %14s |\n", "", "ours (localizer)", "COLMAP 3.8");
  std::printf("|%s|%s|%s|\n", std::string(54, '-').c_str(), std::string(18, '-').c_str(),
              std::string(16, '-').c_str());
  auto row = [](const char* name, const std::string& x, const std::string& y) {
    std::printf("| %-52s | %16s | %14s |\n", name, x.c_str(), y.c_str());
  };
  auto f = [](const char* fmt, double v) {
    char b[64];
    std::snprintf(b, sizeof(b), fmt, v);
    return std::string(b);
  };
  row("time/query, CPU ms (match + register for COLMAP)", f("%.0f", ours_cpu), f("%.0f", col_cpu));
  row("time/query, wall ms", f("%.0f", ours_wall), f("%.0f", col_wall));
  row("  ours: median CPU ms (first query builds the index)",
      f("%.0f", Median(Column(*ours, "total_cpu_ms"))), "-");
  row("  COLMAP without its map-load overhead, CPU ms", "-", f("%.0f", col_cpu_noload));
  row("  COLMAP end to end (+ its query extraction), CPU ms", "-", f("%.0f", col_cpu + col_ex_cpu));
  row("feature extraction alone/query, CPU ms", f("%.0f", ours_ex_cpu), f("%.0f", col_ex_cpu));
  row("feature extraction alone/query, wall ms", f("%.0f", ours_ex_wall), f("%.0f", col_ex_wall));
  row("time/query / extraction (CPU)", f("%.2f", ours_cpu / ours_ex_cpu),
      f("%.2f", col_cpu / col_ex_cpu));
  row("posed queries", f("%.0f", posed_ours) + "/" + f("%.0f", nq_ours),
      f("%.0f", posed_col) + "/" + f("%.0f", nq));
  for (int k = 0; k < 3; ++k) {
    char name[64];
    std::snprintf(name, sizeof(name), "recall at (%.2g m, %.0f deg), %%", kThresholds[k][0],
                  kThresholds[k][1]);
    row(name, f("%.1f", r_ours[k]), f("%.1f", r_col[k]));
  }
  row("median position error of posed queries, m", f("%.3f", Median([&] {
                                                       std::vector<double> v;
                                                       for (double x : Column(*ours, "err_m"))
                                                         if (std::isfinite(x)) v.push_back(x);
                                                       return v;
                                                     }())),
      f("%.3f", Median([&] {
          std::vector<double> v;
          for (double x : Column(*col, "err_m"))
            if (std::isfinite(x)) v.push_back(x);
          return v;
        }())));
  row("peak memory, MB", f("%.0f", peak_kb / 1024.0), f("%.0f", col_peak / 1024.0));
  row("map open / load, s", f("%.1f", open_s), f("%.1f", t_empty->wall_s));
  std::printf(
      "\nCOLMAP phases (totals over the queries): extract %.1f s CPU, match %.1f s CPU, "
      "register %.1f s CPU (of which %.1f s loading the map, measured with no query).\n",
      t_extract->cpu_s(), t_match->cpu_s(), t_reg->cpu_s(), t_empty->cpu_s());
  std::printf(
      "ours, median wall ms per stage: extract %.0f, match %.0f, score %.0f, PnP %.0f; "
      "%.0f query features, %.0f matches\n",
      Median(Column(*ours, "extract_ms")), Median(Column(*ours, "match_ms")),
      Median(Column(*ours, "score_ms")), Median(Column(*ours, "pnp_ms")),
      Median(Column(*ours, "features")), Median(Column(*ours, "matches")));
  const double speedup = col_cpu / ours_cpu, speedup_noload = col_cpu_noload / ours_cpu;
  const bool recall_ok = r_ours[0] >= r_col[0] && r_ours[1] >= r_col[1] && r_ours[2] >= r_col[2];
  std::printf(
      "speed-up (COLMAP / ours, CPU per query): %.1fx (%.1fx without COLMAP's map load, %.1fx "
      "with COLMAP's query extraction)\n",
      speedup, speedup_noload, (col_cpu + col_ex_cpu) / ours_cpu);
  std::printf("goal >= 20x faster at equal or better recall: %s (%.1fx, recall %s)\n",
              speedup >= 20 && recall_ok ? "MET" : "NOT MET", speedup,
              recall_ok ? "equal or better at all three thresholds" : "lower at some threshold");
  std::printf("goal query <= 2x its feature extraction: %s (%.2fx)\n",
              ours_cpu <= 2.0 * ours_ex_cpu ? "MET" : "NOT MET", ours_cpu / ours_ex_cpu);
  return 0;
}

int Main(int argc, const char* const* argv) {
  const std::string usage =
      "usage: registrator_prepare scene|oracle|colmap-model|query-pairs|localize|score|table "
      "[options] (--help per subcommand)";
  if (argc < 2) {
    return ExitWithError(kProgram, Status::InvalidArgument(usage));
  }
  const std::string cmd = argv[1];
  if (cmd == "--help" || cmd == "-h") {
    std::cout << usage << "\n";
    return 0;
  }
  if (cmd == "scene") return RunScene(argc, argv);
  if (cmd == "oracle") return RunOracle(argc, argv);
  if (cmd == "colmap-model") return RunColmapModel(argc, argv);
  if (cmd == "query-pairs") return RunQueryPairs(argc, argv);
  if (cmd == "localize") return RunLocalize(argc, argv);
  if (cmd == "score") return RunScore(argc, argv);
  if (cmd == "table") return RunTable(argc, argv);
  return ExitWithError(kProgram,
                       Status::InvalidArgument("unknown subcommand '" + cmd + "'; " + usage));
}

}  // namespace
}  // namespace localizer
}  // namespace helimap

int main(int argc, char** argv) {
  return helimap::RunCli("registrator_prepare",
                         [&] { return helimap::localizer::Main(argc, argv); });
}
