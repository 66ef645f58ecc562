// Package size and the matching / localization recall each tiler compression setting keeps, on a
// simulated scene with a map built by the map builder (issue 6's benchmark). Run by hand:
//   build/bin/tiler_recall_bench [--scene DIR] [--map PKG] [--work DIR] [--out DIR]
//                                [--pose-tolerance 0.5]
// Without --map it simulates `simulate scene --preset small --seed 1` into OUT/scene (default
// OUT=/tmp/tiler_recall_bench) and builds OUT/map.hmap with `mapbuilder build` (about a minute),
// reusing both when present. The COLMAP database.db + sparse model of the same map are read from
// the map builder's work folder (default PKG.work, else --work).
//
// Queries: every rover frame, warped to the bird's-eye view the localizer uses (auto grid at the
// map's GSD) and described by the extractor rebuilt from the package's feature configuration.
// Reference: exact (brute-force) nearest landmarks in the raw tiles, Lowe ratio 0.8. Per setting,
// each query descriptor is searched the way a rover would search that tile (the tile's prebuilt
// kd-tree over encoded rows, checks = 128, or ADC over PQ codes), the neighbours of all tiles
// merged by landmark id:
//   nn recall    = reference matches whose nearest landmark is still the same landmark;
//   match recall = ... that also still pass the ratio test (what the localizer keeps);
//   loc. recall  = queries whose PnP pose (RANSAC over the setting's ratio-test matches, pixels
//                  carried back through the bird's-eye homography) has its camera centre within
//                  --pose-tolerance metres of the truth (map aligned to the world by a similarity
//                  fitted to the aerial camera centres).
#include <Eigen/Geometry>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <unordered_map>

#include "base/cli.h"
#include "base/logging.h"
#include "featuredb/package_reader.h"
#include "featuredb/package_writer.h"
#include "features/feature_config.h"
#include "features/matcher.h"
#include "features/pq_search.h"
#include "localizer/geometry.h"
#include "localizer/io.h"
#include "localizer/localizer.h"
#include "localizer/pnp.h"
#include "tiler/tiler.h"

using namespace helimap;
namespace fs = std::filesystem;

namespace {

// A true camera pose: x_cam = R x_world + t.
struct TruePose {
  Eigen::Matrix3d rotation;
  Eigen::Vector3d translation;
  Eigen::Vector3d centre;
};

// name -> pose from a `name,time_s,qw,qx,qy,qz,tx,ty,tz` CSV.
std::map<std::string, TruePose> ReadPoses(const std::string& path) {
  std::map<std::string, TruePose> out;
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  while (std::getline(in, line)) {
    std::stringstream ss(line);
    std::string name, cell;
    std::getline(ss, name, ',');
    double v[8];
    for (double& x : v) {
      std::getline(ss, cell, ',');
      x = std::atof(cell.c_str());
    }
    TruePose p;
    p.rotation = Eigen::Quaterniond(v[1], v[2], v[3], v[4]).normalized().toRotationMatrix();
    p.translation = Eigen::Vector3d(v[5], v[6], v[7]);
    p.centre = -(p.rotation.transpose() * p.translation);
    out[name] = p;
  }
  return out;
}

uint64_t PathBytes(const fs::path& p) {
  std::error_code ec;
  if (fs::is_regular_file(p, ec)) return fs::file_size(p, ec);
  uint64_t total = 0;
  if (fs::is_directory(p, ec)) {
    for (const auto& e : fs::recursive_directory_iterator(p, ec)) {
      if (e.is_regular_file()) total += e.file_size();
    }
  }
  return total;
}

bool Run(const std::string& command) {
  std::fprintf(stderr, "+ %s\n", command.c_str());
  return std::system(command.c_str()) == 0;
}

// One tile prepared for search in a setting.
struct TileSearcher {
  std::vector<uint64_t> landmark_ids;
  std::vector<uint32_t> landmark_indices;
  std::optional<features::DescriptorCodec> codec;
  std::optional<features::Matcher> matcher;
  std::optional<features::PqSearcher> pq;
};

struct Candidate {
  float distance;
  uint64_t landmark_id;
  uint32_t landmark_index;
};

Expected<std::vector<TileSearcher>> PrepareTiles(const featuredb::MapPackage& p, bool exact,
                                                 bool ratio_correction) {
  std::vector<TileSearcher> out;
  for (const featuredb::Tile& tile : p.tiles) {
    TileSearcher ts;
    ts.landmark_indices = tile.landmark_indices;
    for (uint32_t i : tile.landmark_indices) ts.landmark_ids.push_back(p.landmarks[i].landmark_id);
    const featuredb::Tile* book = tiler::CodebookTile(p, tile);
    if (book == nullptr) return Status::Corruption("tile without a codebook");
    HELIMAP_ASSIGN_OR_RETURN(
        features::DescriptorCodec codec,
        features::DescriptorCodec::Load(tile.descriptor_encoding, book->codebook.data(),
                                        book->codebook.size()));
    if (codec.product_quantized()) {
      features::PqSearchOptions po;
      po.ratio_test_correction = ratio_correction;
      HELIMAP_ASSIGN_OR_RETURN(ts.pq,
                               features::PqSearcher::Create(codec, tile.search_descriptors.data(),
                                                            tile.search_descriptors.size(), po));
    } else {
      HELIMAP_ASSIGN_OR_RETURN(cv::Mat train, tiler::TileSearchMatrix(p.feature_config, tile));
      const auto type = tiler::TileSearchType(p.feature_config, tile.descriptor_encoding);
      features::MatcherOptions mo;
      mo.checks = 128;
      if (exact || tile.index_blob.empty()) {
        mo.algorithm = features::MatchAlgorithm::kBruteForce;
        HELIMAP_ASSIGN_OR_RETURN(ts.matcher, features::Matcher::Build(train, type, mo));
      } else {
        HELIMAP_ASSIGN_OR_RETURN(ts.matcher,
                                 features::Matcher::Load(tile.index_blob, train, type, mo));
      }
    }
    ts.codec = codec;
    out.push_back(std::move(ts));
  }
  return out;
}

// The two nearest distinct landmarks of every query over all tiles.
Expected<std::vector<std::vector<Candidate>>> Search(const std::vector<TileSearcher>& tiles,
                                                     const cv::Mat& queries) {
  std::vector<std::vector<Candidate>> out(queries.rows);
  for (const TileSearcher& ts : tiles) {
    std::vector<std::vector<features::Neighbor>> knn;
    if (ts.pq) {
      HELIMAP_ASSIGN_OR_RETURN(knn, ts.pq->KnnSearch(queries, 2));
    } else {
      cv::Mat q = queries;
      if (ts.codec->encoding() != "raw") {
        HELIMAP_ASSIGN_OR_RETURN(q, ts.codec->Encode(queries));
      }
      HELIMAP_ASSIGN_OR_RETURN(knn, ts.matcher->KnnSearch(q, 2));
    }
    for (int r = 0; r < queries.rows; ++r) {
      for (const auto& n : knn[r]) {
        out[r].push_back(
            {n.distance, ts.landmark_ids[n.train_index], ts.landmark_indices[n.train_index]});
      }
    }
  }
  for (auto& c : out) {
    std::sort(c.begin(), c.end(), [](const Candidate& a, const Candidate& b) {
      return a.distance < b.distance || (a.distance == b.distance && a.landmark_id < b.landmark_id);
    });
    std::vector<Candidate> distinct;
    for (const Candidate& x : c) {
      if (distinct.size() == 2) break;
      if (distinct.empty() || distinct[0].landmark_id != x.landmark_id) distinct.push_back(x);
    }
    c = std::move(distinct);
  }
  return out;
}

// Lowe's test on merged candidates; PQ tiles (which share one codec) use the searcher's test.
bool PassesRatio(const std::vector<TileSearcher>& tiles, const std::vector<Candidate>& c,
                 double ratio) {
  if (c.empty()) return false;
  if (c.size() < 2) return true;
  if (!tiles.empty() && tiles[0].pq) {
    return tiles[0].pq->PassesRatioTest(c[0].distance, c[1].distance, ratio);
  }
  return c[0].distance < ratio * c[1].distance;
}

// Packages written by the map builder (mapbuilder/pipeline.cc at 6be5a17) name the extractor
// parameters without the family prefix ("hessian_threshold", not "surf.hessian_threshold") and
// without "config_version", which features::FromFeatureConfig() rejects, so neither the localizer
// nor this bench can rebuild the extractor. Until the map builder writes
// features::ToFeatureConfig(), rewrite such a configuration into the features library's form
// (same values, prefixed names); a configuration that already parses is left alone.
Status NormalizeFeatureConfig(featuredb::FeatureConfig* config) {
  if (features::FromFeatureConfig(*config).ok()) return Status::Ok();
  std::string family = config->extractor;
  for (char& c : family) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  features::FeatureExtractor::Options o;
  HELIMAP_ASSIGN_OR_RETURN(o.type, features::FeatureTypeFromName(family));
  HELIMAP_ASSIGN_OR_RETURN(o.equalization, features::EqualizationFromName(config->equalization));
  featuredb::FeatureConfig fixed = features::ToFeatureConfig(o);
  if (family == "rootsift") family = "sift";
  for (const auto& [key, raw_value] : config->parameters) {
    const std::string* current = fixed.FindParameter(key);
    if (current == nullptr) current = fixed.FindParameter(family + "." + key);
    std::string value = raw_value;
    if (current != nullptr && (*current == "true" || *current == "false")) {
      value = value == "1" ? "true" : value == "0" ? "false" : value;
    }
    if (fixed.FindParameter(key) != nullptr) {
      fixed.SetParameter(key, value);
    } else if (fixed.FindParameter(family + "." + key) != nullptr) {
      fixed.SetParameter(family + "." + key, value);
    } else {
      return Status::InvalidArgument("feature config parameter '" + key + "' is not known");
    }
  }
  HELIMAP_RETURN_IF_ERROR(features::FromFeatureConfig(fixed).status());
  HLOG(WARNING) << "feature configuration rewritten into the features library's parameter names";
  *config = fixed;
  return Status::Ok();
}

struct Query {
  std::string name;
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
  TruePose truth;
};

}  // namespace

int main(int argc, char** argv) {
  SetMinLogLevel(LogLevel::kWarning);
  ArgParser args("tiler_recall_bench", "size and recall of tiler compression settings");
  args.AddOption("scene", "simulated scene folder (default OUT/scene, simulated if missing)", "");
  args.AddOption("map", "map package built from the scene's aerial images", "");
  args.AddOption("work", "map builder work folder (default PKG.work)", "");
  args.AddOption("out", "scratch folder", "/tmp/tiler_recall_bench");
  args.AddOption("pose-tolerance", "camera centre error that counts as localized, m", "0.5");
  if (Status s = args.Parse(argc, argv); !s.ok()) return ExitWithError("tiler_recall_bench", s);
  if (args.help_requested()) {
    std::printf("%s", args.Help().c_str());
    return 0;
  }
  const std::string bin = fs::absolute(fs::path(argv[0])).parent_path().string();
  const fs::path out = args.Get("out");
  fs::create_directories(out);
  std::string scene = args.Get("scene"), map = args.Get("map"), work = args.Get("work");
  if (scene.empty()) scene = (out / "scene").string();
  if (!fs::exists(fs::path(scene) / "scene.json") &&
      !Run(bin + "/simulate scene --preset small --seed 1 --out " + scene + " >&2")) {
    return ExitWithError("tiler_recall_bench", Status::ExternalError("simulate failed"));
  }
  if (map.empty()) {
    map = (out / "map.hmap").string();
    if (!fs::exists(map) && !Run(bin + "/mapbuilder build --images " + scene +
                                 "/aerial/images --out " + map + " --work " + map + ".work >&2")) {
      return ExitWithError("tiler_recall_bench", Status::ExternalError("mapbuilder failed"));
    }
  }
  if (work.empty()) work = map + ".work";
  auto tolerance = args.GetDouble("pose-tolerance");
  if (!tolerance.ok()) return ExitWithError("tiler_recall_bench", tolerance.status());
  const double tolerance_m = *tolerance;

  auto reader = featuredb::PackageReader::Open(map);
  if (!reader.ok()) return ExitWithError("tiler_recall_bench", reader.status());
  auto input = reader->ReadAll();
  if (!input.ok()) return ExitWithError("tiler_recall_bench", input.status());
  if (!features::FromFeatureConfig(input->feature_config).ok()) {
    if (Status s = NormalizeFeatureConfig(&input->feature_config); !s.ok()) {
      return ExitWithError("tiler_recall_bench", s.WithContext(map));
    }
    const std::string fixed = (out / "map_normalized_config.hmap").string();
    if (auto w = featuredb::WritePackage(*input, fixed); !w.ok()) {
      return ExitWithError("tiler_recall_bench", w.status());
    }
    map = fixed;  // The localizer below opens this copy.
  }

  // Map -> world similarity from the aerial camera centres (Umeyama).
  const auto aerial_truth = ReadPoses(scene + "/aerial/poses.csv");
  Eigen::Matrix3Xd src(3, 0), dst(3, 0);
  for (const auto& im : input->images) {
    auto it = aerial_truth.find(im.name);
    if (it == aerial_truth.end()) continue;
    const Eigen::Quaterniond q(im.cam_from_map_q[0], im.cam_from_map_q[1], im.cam_from_map_q[2],
                               im.cam_from_map_q[3]);
    const Eigen::Vector3d t(im.cam_from_map_t[0], im.cam_from_map_t[1], im.cam_from_map_t[2]);
    src.conservativeResize(3, src.cols() + 1);
    dst.conservativeResize(3, dst.cols() + 1);
    src.col(src.cols() - 1) = -(q.normalized().toRotationMatrix().transpose() * t);
    dst.col(dst.cols() - 1) = it->second.centre;
  }
  if (src.cols() < 3) {
    return ExitWithError("tiler_recall_bench",
                         Status::FailedPrecondition("fewer than 3 map images have a truth pose"));
  }
  const Eigen::Matrix4d world_from_map = Eigen::umeyama(src, dst, true);
  double align_rms = 0;
  for (int i = 0; i < src.cols(); ++i) {
    align_rms += ((world_from_map * src.col(i).homogeneous()).head<3>() - dst.col(i)).squaredNorm();
  }
  align_rms = std::sqrt(align_rms / src.cols());

  // Queries on the bird's-eye view, as the localizer computes them.
  auto camera = localizer::ReadCameraJson(scene + "/rover/cameras.json");
  auto mount = localizer::ReadMountJson(scene + "/rover/mount.json");
  if (!camera.ok() || !mount.ok()) {
    return ExitWithError("tiler_recall_bench", camera.ok() ? mount.status() : camera.status());
  }
  localizer::LocalizerOptions lo;
  lo.mount = *mount;
  auto loc = localizer::Localizer::Open(map, lo);
  if (!loc.ok()) return ExitWithError("tiler_recall_bench", loc.status());
  auto bev = loc->BirdsEyeFor(*camera);
  if (!bev.ok()) return ExitWithError("tiler_recall_bench", bev.status());
  auto extractor = features::MakeExtractorFromConfig(input->feature_config);
  if (!extractor.ok()) return ExitWithError("tiler_recall_bench", extractor.status());
  const auto rover_truth = ReadPoses(scene + "/rover/poses.csv");
  auto names = localizer::ListImages(scene + "/rover/images");
  if (!names.ok()) return ExitWithError("tiler_recall_bench", names.status());
  std::vector<Query> queries;
  size_t num_features = 0;
  for (const std::string& path : *names) {
    Query q;
    q.name = fs::path(path).filename().string();
    auto it = rover_truth.find(q.name);
    if (it == rover_truth.end()) continue;
    q.truth = it->second;
    auto image = localizer::ReadImage(path);
    if (!image.ok()) return ExitWithError("tiler_recall_bench", image.status());
    auto warped = localizer::WarpToBirdsEye(*image, *camera, *bev);
    if (!warped.ok()) return ExitWithError("tiler_recall_bench", warped.status());
    auto f = extractor->Extract(*warped);
    if (!f.ok()) return ExitWithError("tiler_recall_bench", f.status());
    q.keypoints = f->keypoints;
    q.descriptors = f->descriptors;
    if (q.descriptors.type() != CV_32F) q.descriptors.convertTo(q.descriptors, CV_32F);
    num_features += q.keypoints.size();
    queries.push_back(std::move(q));
  }
  localizer::CameraIntrinsics pnp_camera = *camera;
  pnp_camera.distortion = {0, 0, 0, 0};

  const uint64_t db_bytes = PathBytes(fs::path(work) / "database.db");
  const uint64_t model_bytes = PathBytes(fs::path(work) / "sparse");
  double area = 0;
  {
    double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
    for (const auto& l : input->landmarks) {
      const Eigen::Vector3d w =
          (world_from_map *
           Eigen::Vector3d(l.position[0], l.position[1], l.position[2]).homogeneous())
              .head<3>();
      x0 = std::min(x0, w.x()), y0 = std::min(y0, w.y());
      x1 = std::max(x1, w.x()), y1 = std::max(y1, w.y());
    }
    area = (x1 - x0) * (y1 - y0);
  }
  auto input_bytes = featuredb::SerializePackage(*input);
  std::printf(
      "map %s: %zu landmarks, %zu images, %.1f m^2 (world, landmark bbox), %zu bytes "
      "(%.0f B/landmark); map->world alignment rms %.3f m\n",
      map.c_str(), input->landmarks.size(), input->images.size(), area, input_bytes->size(),
      double(input_bytes->size()) / input->landmarks.size(), align_rms);
  std::printf("COLMAP database.db %llu B + sparse model %llu B = %.0f B/landmark, %.0f B/m^2\n",
              (unsigned long long)db_bytes, (unsigned long long)model_bytes,
              double(db_bytes + model_bytes) / input->landmarks.size(),
              double(db_bytes + model_bytes) / area);
  std::printf("queries: %zu rover frames, %zu bird's-eye SURF features\n\n", queries.size(),
              num_features);

  using KP = tiler::KeypointPolicy;
  constexpr bool kCorr = true, kPlain = false;
  struct Setting {
    const char* compress;
    KP keypoints;
    int trees;              // kd-trees of the tile index; 0 for PQ (ADC, no index).
    bool ratio_correction;  // PQ: distortion-corrected ratio test (features/pq_search.h).
    double tile_m;          // Tile size, m.
    bool shared = false;    // One codebook for all tiles.
  };
  const Setting settings[] = {
      {"none", KP::kLandmarks, 4, kCorr, 10},
      {"u8", KP::kLandmarks, 4, kCorr, 10},
      {"pca32", KP::kLandmarks, 4, kCorr, 10},
      {"pca32-u8", KP::kLandmarks, 4, kCorr, 10},
      {"pca24-u8", KP::kLandmarks, 1, kCorr, 10},
      {"pca16-u8", KP::kLandmarks, 1, kCorr, 10},
      {"pq32", KP::kLandmarks, 0, kCorr, 10},
      {"pq32", KP::kLandmarks, 0, kPlain, 10},
      {"pq16", KP::kLandmarks, 0, kCorr, 10},
      {"pq16", KP::kLandmarks, 0, kPlain, 10},
      {"pca32-pq32", KP::kLandmarks, 0, kCorr, 10},
      {"pca32-pq16", KP::kLandmarks, 0, kCorr, 10},
      {"pca32-pq16", KP::kLandmarks, 0, kPlain, 10},
      {"pca24-pq12", KP::kLandmarks, 0, kCorr, 10},
      {"pca32-pq8", KP::kLandmarks, 0, kCorr, 10},
      {"pca32-pq8", KP::kLandmarks, 0, kPlain, 10},
      {"pca16-pq8", KP::kLandmarks, 0, kCorr, 10},
      {"pca32-pq16", KP::kNone, 0, kCorr, 10},
      {"pca32-pq16", KP::kLandmarks, 0, kCorr, 4},
      {"pca32-pq16", KP::kLandmarks, 0, kCorr, 4, true},
      {"pca32-pq16", KP::kNone, 0, kCorr, 4, true},
  };
  constexpr double kCorrectPx = 8.0;  // Reprojection error of a correct match, rover pixels.
  std::vector<std::vector<std::vector<Candidate>>> reference;
  std::vector<TileSearcher> reference_tiles;
  int raw_localized = 0;
  size_t raw_correct = 0;
  for (const Setting& s : settings) {
    tiler::TilerOptions o;
    o.codec = *tiler::ParseCompression(s.compress);
    o.keypoints = s.keypoints;
    if (s.trees > 0) o.index.num_trees = s.trees;
    o.tile_size_x_m = o.tile_size_y_m = s.tile_m;
    o.shared_codebook = s.shared;
    tiler::TilerSummary sum;
    auto tiled = tiler::BuildTiledPackage(*input, o, &sum);
    if (!tiled.ok()) return ExitWithError("tiler_recall_bench", tiled.status());
    auto bytes = featuredb::SerializePackage(*tiled);
    if (!bytes.ok()) return ExitWithError("tiler_recall_bench", bytes.status());
    const bool is_reference = reference.empty();
    auto tiles = PrepareTiles(*tiled, is_reference, s.ratio_correction);
    if (!tiles.ok()) return ExitWithError("tiler_recall_bench", tiles.status());
    size_t ref_matches = 0, nn_hits = 0, ratio_hits = 0, matches = 0, correct = 0;
    int localized = 0;
    for (size_t qi = 0; qi < queries.size(); ++qi) {
      const Query& q = queries[qi];
      auto cand = Search(*tiles, q.descriptors);
      if (!cand.ok()) return ExitWithError("tiler_recall_bench", cand.status());
      if (is_reference) reference.push_back(*cand);
      const auto& ref = reference[qi];
      std::vector<Eigen::Vector3d> pts;
      std::vector<cv::Point2f> px;
      for (size_t f = 0; f < cand->size(); ++f) {
        const bool ok_ratio = PassesRatio(*tiles, (*cand)[f], 0.8);
        if (PassesRatio(reference_tiles, ref[f], 0.8)) {
          ++ref_matches;
          const bool same =
              !(*cand)[f].empty() && (*cand)[f][0].landmark_id == ref[f][0].landmark_id;
          nn_hits += same;
          ratio_hits += same && ok_ratio;
        }
        if (!ok_ratio) continue;
        const auto& l = tiled->landmarks[(*cand)[f][0].landmark_index];
        pts.emplace_back(l.position[0], l.position[1], l.position[2]);
        const cv::Point2f p = q.keypoints[f].pt;
        const cv::Vec3d ip = bev->image_from_bev * cv::Vec3d(p.x, p.y, 1.0);
        px.emplace_back(static_cast<float>(ip[0] / ip[2]), static_cast<float>(ip[1] / ip[2]));
        // Correct when the landmark, seen from the true rover camera, lands on the keypoint.
        const Eigen::Vector3d xc =
            q.truth.rotation * (world_from_map * pts.back().homogeneous()).head<3>() +
            q.truth.translation;
        ++matches;
        if (xc.z() > 0) {
          const double u = pnp_camera.fx * xc.x() / xc.z() + pnp_camera.cx;
          const double v = pnp_camera.fy * xc.y() / xc.z() + pnp_camera.cy;
          correct += std::hypot(u - px.back().x, v - px.back().y) <= kCorrectPx;
        }
      }
      if (pts.size() >= 6) {
        auto pnp = localizer::EstimatePosePnp(pts, px, pnp_camera, localizer::PnpOptions());
        if (pnp.ok() && pnp->success) {
          const Eigen::Vector3d w = (world_from_map * pnp->camera_center_m.homogeneous()).head<3>();
          localized += (w - q.truth.centre).norm() <= tolerance_m;
        }
      }
    }
    if (is_reference) {
      raw_localized = localized;
      raw_correct = correct;
      reference_tiles = *tiles;
    }
    const double refs = double(sum.landmark_references);
    const double search =
        double(sum.search_descriptor_bytes + sum.codebook_bytes + sum.index_bytes);
    const double codes = double(sum.search_descriptor_bytes + sum.index_bytes);
    std::string name =
        std::string(s.compress) +
        (s.trees > 0 ? ", " + std::to_string(s.trees) + " tree"
                     : (s.ratio_correction ? ", adc" : ", adc, plain ratio")) +
        (s.keypoints == KP::kNone ? ", no kpts" : "") +
        (s.tile_m != 10 ? ", " + std::to_string(static_cast<int>(s.tile_m)) + " m tiles" : "") +
        (s.shared ? ", shared cb" : "");
    char loc_text[32];
    std::snprintf(loc_text, sizeof(loc_text), "%d/%zu", localized, queries.size());
    std::printf("%-30s %6zu %9.0f %9.1f %9.1f %10.0f %9.0f %7.3f %7.3f %6zu %7.3f %7.3f %6s\n",
                name.c_str(), sum.output_landmarks, double(bytes->size()) / sum.output_landmarks,
                search / refs, codes / refs, double(bytes->size()) / area, search / area,
                ref_matches ? double(nn_hits) / ref_matches : 0.0,
                ref_matches ? double(ratio_hits) / ref_matches : 0.0, matches,
                matches ? double(correct) / matches : 0.0,
                raw_correct ? double(correct) / raw_correct : 0.0, loc_text);
    if (is_reference) {
      std::printf(
          "%-30s reference: %zu ratio-test matches (exact search), %d/%zu frames localized "
          "within %.2f m\n",
          "", ref_matches, raw_localized, queries.size(), tolerance_m);
    }
  }
  std::printf(
      "\nsearch B/lm = (search descriptors + codebooks + index blobs) / landmark references; "
      "codes+idx leaves the per-tile codebook out.\nfile B/lm counts the whole package "
      "(landmark records and full descriptors included).\n");
  return 0;
}
