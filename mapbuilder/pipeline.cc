#include "mapbuilder/pipeline.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "base/checksum.h"
#include "base/file_util.h"
#include "base/logging.h"
#include "base/parallel.h"
#include "colmap_io/database.h"
#include "colmap_io/model.h"
#include "featuredb/map_data.h"
#include "featuredb/package_writer.h"
#include "features/feature_config.h"
#include "mapbuilder/feature_cache.h"
#include "mapbuilder/model_completion.h"
#include "mapbuilder/pair_matching.h"
#include "mapbuilder/report.h"
#include "mapbuilder/stage_cache.h"
#include "mapbuilder/telemetry.h"

namespace helimap {
namespace mapbuilder {
namespace fs = std::filesystem;
using nlohmann::json;

Status BuildOptions::Check() const {
  if (images_dir.empty() == video_path.empty()) {
    return Status::InvalidArgument("give exactly one of --images DIR and --video FILE");
  }
  if (out_package.empty()) return Status::InvalidArgument("--out PKG is required");
  if (CameraModelNumParams(camera_model) < 0) {
    return Status::InvalidArgument("camera_model: unknown COLMAP model '" + camera_model + "'");
  }
  if (min_images < 2) return Status::InvalidArgument("min_images must be >= 2");
  if (num_threads < 1) return Status::InvalidArgument("num_threads must be >= 1");
  if (min_gps_images < 3) return Status::InvalidArgument("min_gps_images must be >= 3");
  HELIMAP_RETURN_IF_ERROR(scan.Check());
  HELIMAP_RETURN_IF_ERROR(keyframes.Check());
  HELIMAP_RETURN_IF_ERROR(features.Check());
  HELIMAP_RETURN_IF_ERROR(matcher.Check());
  HELIMAP_RETURN_IF_ERROR(pairs.Check());
  HELIMAP_RETURN_IF_ERROR(verification.Check());
  HELIMAP_RETURN_IF_ERROR(mapper.Check());
  HELIMAP_RETURN_IF_ERROR(completion.Check());
  if (!(min_registered >= 0.0 && min_registered <= 1.0)) {
    return Status::InvalidArgument("min_registered (--min-registered) must be in [0, 1]");
  }
  HELIMAP_RETURN_IF_ERROR(ellipsoid.Check());
  HELIMAP_RETURN_IF_ERROR(georef.Check());
  if (scale_hint.kind != geo::MetricScaleHint::Kind::kNone && !(scale_hint.value_m > 0.0)) {
    return Status::InvalidArgument("metric scale hint must be positive");
  }
  return Status::Ok();
}

BuildOptions DefaultBuildOptions() {
  BuildOptions o;
  o.features.type = features::FeatureType::kSurf;
  o.features.equalization = features::Equalization::kGlobalLuma;
  o.features.surf.hessian_threshold = 1000.0;
  o.features.max_features = 6000;
  o.features.selection = features::SpatialSelection::kGrid;
  // Images with few blobs at the threshold (low contrast, small video frames) are re-detected at a
  // lower one (features/feature_extractor.h), and frames under 400 px are enlarged 2x before
  // detection (the simulator's 256x192 video: 3.5 -> 2.1 cm; stills 5.1 -> 4.2 mm;
  // docs/mapbuilder.md).
  o.features.min_features = 1500;
  o.features.upsample_below_px = 400;
  o.matcher.algorithm = features::MatchAlgorithm::kFlannKdTree;
  o.matcher.ratio_test = true;
  o.matcher.ratio = 0.8;
  o.matcher.cross_check = false;  // Done here with both images' indices (mutual_matches).
  o.matcher.checks = 64;
  o.georef.inlier_threshold_m = 10.0;
  o.georef.huber_scale_m = 3.0;
  o.georef.vertical_weight = 0.2;  // Consumer GPS altitude is far noisier than lat/lon.
  return o;
}

namespace {

json GpsToJson(const std::optional<GpsFix>& g) {
  if (!g) return nullptr;
  return json{{"lat_deg", g->lat_deg},
              {"lon_deg", g->lon_deg},
              {"alt_m", g->alt_m},
              {"has_alt", g->has_alt}};
}
std::optional<GpsFix> GpsFromJson(const json& j) {
  if (j.is_null()) return std::nullopt;
  GpsFix g;
  g.lat_deg = j.at("lat_deg");
  g.lon_deg = j.at("lon_deg");
  g.alt_m = j.at("alt_m");
  g.has_alt = j.at("has_alt");
  return g;
}

// The stage-1 output: what every later stage reads.
struct InputSet {
  std::string image_root;
  bool is_video = false;
  bool intrinsics_given = false;
  std::vector<CameraIntrinsics> cameras;
  struct Item {
    std::string name, path;
    int camera = 0;
    std::optional<double> time_s;
    std::optional<GpsFix> gps;
  };
  std::vector<Item> images;
  std::vector<SkippedImage> skipped;
  int num_offered = 0;
};

json InputToJson(const InputSet& in) {
  json j;
  j["image_root"] = in.image_root;
  j["is_video"] = in.is_video;
  j["intrinsics_given"] = in.intrinsics_given;
  j["num_offered"] = in.num_offered;
  for (const auto& c : in.cameras) {
    j["cameras"].push_back({{"model", c.model},
                            {"width", c.width},
                            {"height", c.height},
                            {"params", c.params},
                            {"source", c.source}});
  }
  j["images"] = json::array();
  for (const auto& i : in.images) {
    j["images"].push_back({{"name", i.name},
                           {"path", i.path},
                           {"camera", i.camera},
                           {"time_s", i.time_s ? json(*i.time_s) : json(nullptr)},
                           {"gps", GpsToJson(i.gps)}});
  }
  j["skipped"] = json::array();
  for (const auto& s : in.skipped) j["skipped"].push_back({{"name", s.name}, {"reason", s.reason}});
  return j;
}

InputSet InputFromJson(const json& j) {
  InputSet in;
  in.image_root = j.at("image_root");
  in.is_video = j.at("is_video");
  in.intrinsics_given = j.at("intrinsics_given");
  in.num_offered = j.at("num_offered");
  for (const auto& c : j.at("cameras")) {
    CameraIntrinsics k;
    k.model = c.at("model");
    k.width = c.at("width");
    k.height = c.at("height");
    k.params = c.at("params").get<std::vector<double>>();
    k.source = c.at("source");
    in.cameras.push_back(k);
  }
  for (const auto& i : j.at("images")) {
    InputSet::Item it;
    it.name = i.at("name");
    it.path = i.at("path");
    it.camera = i.at("camera");
    if (!i.at("time_s").is_null()) it.time_s = i.at("time_s").get<double>();
    it.gps = GpsFromJson(i.at("gps"));
    in.images.push_back(it);
  }
  for (const auto& s : j.at("skipped")) in.skipped.push_back({s.at("name"), s.at("reason")});
  return in;
}

std::string ParentDir(const std::string& p) {
  return fs::path(p).lexically_normal().parent_path().string();
}

// Stage 1: list images or select keyframes; GPS; intrinsics priors.
Expected<InputSet> RunInputStage(const BuildOptions& o, const std::string& work) {
  InputSet in;
  std::vector<ImageRecord> records;
  std::string default_dir;
  Telemetry telemetry;
  bool have_telemetry = false;
  std::string telemetry_path = o.telemetry_path;
  if (!o.video_path.empty()) {
    in.is_video = true;
    in.image_root = work + "/keyframes";
    HELIMAP_ASSIGN_OR_RETURN(KeyframeResult kf,
                             SelectKeyframes(o.video_path, in.image_root, o.keyframes));
    for (const Keyframe& k : kf.keyframes) {
      auto rec = ProbeImage(k.path, k.name);
      if (!rec.ok()) {
        in.skipped.push_back({k.name, rec.status().message()});
        continue;
      }
      rec->time_s = k.time_s;
      records.push_back(*rec);
    }
    in.num_offered = static_cast<int>(kf.keyframes.size());
    default_dir = ParentDir(o.video_path);
    if (telemetry_path.empty()) {
      const fs::path v(o.video_path);
      for (const std::string ext : {".srt", ".SRT"}) {
        fs::path cand = v;
        cand.replace_extension(ext);
        if (fs::exists(cand)) telemetry_path = cand.string();
      }
      const std::string sim = default_dir + "/video_telemetry.csv";
      if (telemetry_path.empty() && fs::exists(sim)) telemetry_path = sim;
    }
  } else {
    in.image_root = o.images_dir;
    HELIMAP_ASSIGN_OR_RETURN(ImageScanResult scan, ScanImageFolder(o.images_dir, o.scan));
    records = scan.images;
    in.skipped = scan.skipped;
    in.num_offered = static_cast<int>(scan.images.size() + scan.skipped.size());
    default_dir = ParentDir(fs::path(o.images_dir).lexically_normal().string() + "/");
    default_dir = ParentDir(default_dir);
    if (default_dir.empty()) default_dir = ".";
    if (telemetry_path.empty() && fs::exists(default_dir + "/gps.csv")) {
      telemetry_path = default_dir + "/gps.csv";
    }
  }
  if (in.num_offered == 0) {
    return Status::FailedPrecondition(
        (o.video_path.empty() ? o.images_dir : o.video_path) +
        ": no images found (supported: jpg, png, tif, bmp, pnm, exr)");
  }
  if (o.use_gps && !telemetry_path.empty()) {
    HELIMAP_ASSIGN_OR_RETURN(telemetry, ReadTelemetry(telemetry_path));
    have_telemetry = true;
    HLOG(INFO) << "GPS from " << telemetry_path << " (" << telemetry.samples.size() << " samples, "
               << telemetry.format << ")";
  }
  // Intrinsics.
  std::string camera_json = o.camera_json;
  if (camera_json.empty() && in.is_video) {
    // A simulator scene keeps the video's own intrinsics beside it (video_cameras.json for
    // video.mp4); aerial/cameras.json describes the stills, whose size and focal may differ.
    const std::string own =
        default_dir + "/" + fs::path(o.video_path).stem().string() + "_cameras.json";
    if (fs::exists(own)) camera_json = own;
  }
  if (camera_json.empty() && fs::exists(default_dir + "/cameras.json")) {
    camera_json = default_dir + "/cameras.json";
  }
  std::optional<CameraIntrinsics> given;
  if (!camera_json.empty()) {
    HELIMAP_ASSIGN_OR_RETURN(CameraIntrinsics c, ReadCamerasJson(camera_json));
    given = c;
    in.intrinsics_given = true;
    HLOG(INFO) << "intrinsics from " << camera_json << " (" << c.model << ")";
  }
  for (const ImageRecord& r : records) {
    InputSet::Item it;
    it.name = r.name;
    it.path = r.path;
    it.time_s = r.time_s;
    if (o.use_gps) {
      it.gps = r.gps;
      if (have_telemetry) {
        std::optional<GpsFix> g = telemetry.ForName(r.name);
        if (!g && r.time_s && (in.is_video || telemetry.samples.front().name.empty())) {
          g = telemetry.At(*r.time_s, 1.0);
        }
        if (g) it.gps = g;
      }
    }
    CameraIntrinsics cam = given ? ScaleIntrinsics(*given, r.width, r.height)
                                 : IntrinsicsPriorFromExif(r, o.camera_model);
    // One camera per distinct (size, prior): a survey with one camera shares its intrinsics.
    int index = -1;
    for (size_t c = 0; c < in.cameras.size(); ++c) {
      const auto& e = in.cameras[c];
      if (e.width == cam.width && e.height == cam.height && e.model == cam.model &&
          std::abs(e.focal_px() - cam.focal_px()) < 1e-3 * cam.focal_px()) {
        index = static_cast<int>(c);
      }
    }
    if (index < 0) {
      in.cameras.push_back(cam);
      index = static_cast<int>(in.cameras.size()) - 1;
      HLOG(INFO) << "camera " << index << ": " << cam.model << " " << cam.width << "x" << cam.height
                 << " f=" << cam.focal_px() << " px (" << cam.source << ")";
    }
    it.camera = index;
    in.images.push_back(it);
  }
  return in;
}

std::string FeatureFilePath(const std::string& work, size_t index) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "/features/%06zu.hfeat", index);
  return work + buf;
}

// uint8 copy of descriptors for the database (COLMAP's mapper ignores them; other COLMAP tools
// expect uint8): float rows become 128 + 255 * value, clamped (SURF components lie in [-1, 1]).
colmap::DescriptorMatrix QuantizeDescriptors(const features::ImageFeatures& f) {
  colmap::DescriptorMatrix d;
  d.rows = static_cast<uint32_t>(f.descriptors.rows);
  d.cols = static_cast<uint32_t>(f.info.type == features::DescriptorType::kFloat32
                                     ? f.descriptors.cols
                                     : f.info.bytes_per_row);
  d.data.resize(size_t{d.rows} * d.cols);
  for (int r = 0; r < f.descriptors.rows; ++r) {
    if (f.info.type == features::DescriptorType::kFloat32) {
      const float* p = f.descriptors.ptr<float>(r);
      for (uint32_t c = 0; c < d.cols; ++c) {
        d.data[size_t{static_cast<uint32_t>(r)} * d.cols + c] =
            cv::saturate_cast<uint8_t>(128.0f + 255.0f * p[c]);
      }
    } else {
      std::memcpy(&d.data[size_t{static_cast<uint32_t>(r)} * d.cols], f.descriptors.ptr(r), d.cols);
    }
  }
  return d;
}

// Every option of the extractor, from the same serialization the package stores (so a new option
// is part of the features stage's hash as soon as the features library stores it).
std::string FeatureOptionsString(const features::FeatureExtractor::Options& f) {
  const featuredb::FeatureConfig c = features::ToFeatureConfig(f);
  std::ostringstream s;
  s << c.extractor << "|" << c.equalization << "|" << static_cast<int>(c.descriptor_type) << "|"
    << c.descriptor_dim;
  for (const auto& [name, value] : c.parameters) s << "|" << name << "=" << value;
  return s.str();
}

// Descriptor row as floats (binary rows unpacked to 0/1) for medoid selection.
std::vector<float> RowAsFloats(const cv::Mat& d, int row, features::DescriptorType type) {
  std::vector<float> v;
  if (type == features::DescriptorType::kFloat32) {
    const float* p = d.ptr<float>(row);
    v.assign(p, p + d.cols);
  } else if (type == features::DescriptorType::kUint8) {
    const uint8_t* p = d.ptr<uint8_t>(row);
    v.assign(p, p + d.cols);
  } else {
    const uint8_t* p = d.ptr<uint8_t>(row);
    for (int c = 0; c < d.cols; ++c) {
      for (int b = 0; b < 8; ++b) v.push_back(static_cast<float>((p[c] >> b) & 1));
    }
  }
  return v;
}

// The features of every database image (index u = id - 1) and their cameras' calibration.
Expected<MatchingImages> LoadMatchingImages(const std::string& work, const InputSet& input,
                                            const std::vector<int>& used, int threads) {
  const int n = static_cast<int>(used.size());
  MatchingImages m;
  m.features.resize(static_cast<size_t>(n));
  std::vector<Status> errs(static_cast<size_t>(n));
  ParallelFor(n, threads, [&](int u) {
    auto f =
        ReadFeatureFile(FeatureFilePath(work, static_cast<size_t>(used[static_cast<size_t>(u)])));
    if (f.ok()) {
      m.features[static_cast<size_t>(u)] = std::move(f).value();
    } else {
      errs[static_cast<size_t>(u)] = f.status();
    }
  });
  for (const auto& e : errs) HELIMAP_RETURN_IF_ERROR(e);
  for (int u = 0; u < n; ++u) {
    const auto& c = input.cameras[static_cast<size_t>(
        input.images[static_cast<size_t>(used[static_cast<size_t>(u)])].camera)];
    m.calibration.push_back(CalibrationMatrix(c.model, c.params));
  }
  return m;
}

}  // namespace

std::string IncompletePackagePath(const std::string& out_package) {
  const fs::path p(out_package);
  return (p.parent_path() / (p.stem().string() + ".incomplete" + p.extension().string())).string();
}

namespace {

PairMatchingOptions MatchingOptionsOf(const BuildOptions& o) {
  PairMatchingOptions m;
  m.matcher = o.matcher;
  m.mutual_matches = o.mutual_matches;
  m.verification = o.verification;
  m.num_threads = o.num_threads;
  return m;
}

json CompletionToJson(const CompletionResult& c) {
  json j;
  j["merged"] = c.merged;
  j["registered_mapper"] = c.registered_mapper;
  j["registered_merged"] = c.registered_merged;
  j["registered_final"] = c.registered_final;
  j["rescue_ran"] = c.rescue_ran;
  j["rescue_pairs"] = c.rescue_pairs;
  j["rescue_verified"] = c.rescue_verified;
  json of = json::object();
  for (const auto& [id, m] : c.mapper_model_of) of[std::to_string(id)] = m;
  j["mapper_model_of"] = of;
  j["models"] = json::array();
  for (const auto& p : c.placements) {
    j["models"].push_back({{"model", p.model},
                           {"images", p.num_images},
                           {"gps_images", p.num_gps},
                           {"placed", p.placed},
                           {"gps_rms_m", p.gps_rms_m},
                           {"reason", p.reason}});
  }
  return j;
}

CompletionResult CompletionFromJson(const json& j) {
  CompletionResult c;
  c.model_dir = j.at("model");
  c.merged = j.at("merged");
  c.registered_mapper = j.at("registered_mapper");
  c.registered_merged = j.at("registered_merged");
  c.registered_final = j.at("registered_final");
  c.rescue_ran = j.at("rescue_ran");
  c.rescue_pairs = j.at("rescue_pairs");
  c.rescue_verified = j.at("rescue_verified");
  for (const auto& [id, m] : j.at("mapper_model_of").items()) {
    c.mapper_model_of[static_cast<uint32_t>(std::stoul(id))] = m.get<int>();
  }
  for (const auto& m : j.at("models")) {
    ModelPlacement p;
    p.model = m.at("model");
    p.num_images = m.at("images");
    p.num_gps = m.at("gps_images");
    p.placed = m.at("placed");
    p.gps_rms_m = m.at("gps_rms_m");
    p.reason = m.at("reason");
    c.placements.push_back(p);
  }
  return c;
}

}  // namespace

Expected<BuildReport> BuildMap(const BuildOptions& options) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  BuildReport report;
  const std::string work =
      options.work_dir.empty() ? options.out_package + ".work" : options.work_dir;
  report.work_dir = work;
  HELIMAP_RETURN_IF_ERROR(CreateDirectories(work));
  HELIMAP_RETURN_IF_ERROR(CreateDirectories(work + "/features"));
  StageState st{work, options.force, &report.timings};

  // ---------------------------------------------------------------- input
  std::ostringstream input_key;
  input_key << "input|" << options.images_dir << "|" << options.video_path << "|"
            << options.telemetry_path << "|" << options.camera_json << "|" << options.camera_model
            << "|" << options.scan.recursive << "|" << options.scan.max_images << "|"
            << options.use_gps << "|" << options.keyframes.target_overlap << "|"
            << options.keyframes.min_overlap << "|" << options.keyframes.blur_ratio << "|"
            << options.keyframes.frame_step << "|" << options.keyframes.max_keyframes;
  // A changed folder content changes the input hash too (names, sizes, modification times).
  if (!options.images_dir.empty() && fs::is_directory(options.images_dir)) {
    std::vector<std::string> entries;
    for (const auto& e : fs::directory_iterator(options.images_dir)) {
      std::error_code ec;
      entries.push_back(e.path().filename().string() + ":" +
                        std::to_string(e.is_regular_file(ec) ? e.file_size(ec) : 0));
    }
    std::sort(entries.begin(), entries.end());
    for (const auto& e : entries) input_key << "|" << e;
  } else if (!options.video_path.empty() && fs::exists(options.video_path)) {
    input_key << "|" << fs::file_size(options.video_path);
  }
  const std::string h_input = HexHash(input_key.str());
  InputSet input;
  {
    json j;
    if (st.Done("input", h_input, &j)) {
      input = InputFromJson(j.at("input"));
      HLOG(INFO) << "input: resumed (" << input.images.size() << " images)";
    } else {
      const double t0 = Now();
      HELIMAP_ASSIGN_OR_RETURN(input, RunInputStage(options, work));
      HELIMAP_RETURN_IF_ERROR(
          st.Complete("input", h_input, Now() - t0, {{"input", InputToJson(input)}}));
    }
  }
  report.num_input_images = input.num_offered;
  report.skipped = input.skipped;

  // ---------------------------------------------------------------- features
  const std::string db_path = work + "/database.db";
  const std::string h_features =
      HexHash(h_input + "|features|" + FeatureOptionsString(options.features));
  std::vector<int> used;  // Indices into input.images that have features, in order.
  std::vector<int> num_features(input.images.size(), 0);
  {
    json j;
    if (st.Done("features", h_features, &j) && PathExists(db_path)) {
      used = j.at("used").get<std::vector<int>>();
      num_features = j.at("num_features").get<std::vector<int>>();
      for (const auto& s : j.at("skipped"))
        report.skipped.push_back({s.at("name"), s.at("reason")});
      HLOG(INFO) << "features: resumed (" << used.size() << " images)";
    } else {
      const double t0 = Now();
      features::FeatureExtractor extractor(options.features);
      const int n = static_cast<int>(input.images.size());
      std::vector<std::string> errors(static_cast<size_t>(n));
      Progress progress("features: images", n);
      ParallelFor(n, options.num_threads, [&](int i) {
        const auto& item = input.images[static_cast<size_t>(i)];
        auto pixels = LoadImage8(item.path);
        if (!pixels.ok()) {
          errors[static_cast<size_t>(i)] = pixels.status().message();
        } else {
          auto f = extractor.Extract(*pixels);
          if (!f.ok()) {
            errors[static_cast<size_t>(i)] = f.status().message();
          } else if (f->keypoints.size() < 20) {
            errors[static_cast<size_t>(i)] =
                "only " + std::to_string(f->keypoints.size()) + " features (blank or blurred?)";
          } else {
            num_features[static_cast<size_t>(i)] = static_cast<int>(f->keypoints.size());
            Status s = WriteFeatureFile(FeatureFilePath(work, static_cast<size_t>(i)), *f);
            if (!s.ok()) errors[static_cast<size_t>(i)] = s.message();
          }
        }
        progress.Increment();
      });
      json skipped = json::array();
      for (int i = 0; i < n; ++i) {
        if (errors[static_cast<size_t>(i)].empty()) {
          used.push_back(i);
        } else {
          const std::string& name = input.images[static_cast<size_t>(i)].name;
          HLOG(WARNING) << name << ": skipped: " << errors[static_cast<size_t>(i)];
          report.skipped.push_back({name, errors[static_cast<size_t>(i)]});
          skipped.push_back({{"name", name}, {"reason", errors[static_cast<size_t>(i)]}});
          num_features[static_cast<size_t>(i)] = 0;
        }
      }
      if (static_cast<int>(used.size()) < options.min_images) {
        return Status::FailedPrecondition("only " + std::to_string(used.size()) +
                                          " usable images of " + std::to_string(input.num_offered) +
                                          " (need at least " + std::to_string(options.min_images) +
                                          "); see the skipped list above");
      }
      // A fresh database, filled in one transaction and renamed into place.
      const std::string tmp = db_path + ".tmp";
      std::error_code ec;
      fs::remove(tmp, ec);
      {
        HELIMAP_ASSIGN_OR_RETURN(colmap::Database db, colmap::Database::Create(tmp));
        HELIMAP_RETURN_IF_ERROR(db.BeginTransaction());
        std::vector<uint32_t> camera_ids;
        for (const auto& c : input.cameras) {
          colmap::Camera cam;
          auto id = colmap::CameraModelIdFromName(c.model);
          if (!id.ok()) return id.status();
          cam.model_id = *id;
          cam.width = static_cast<uint64_t>(c.width);
          cam.height = static_cast<uint64_t>(c.height);
          cam.params = c.params;
          HELIMAP_ASSIGN_OR_RETURN(uint32_t cid, db.AddCamera(cam, true));
          camera_ids.push_back(cid);
        }
        for (size_t u = 0; u < used.size(); ++u) {
          const auto& item = input.images[static_cast<size_t>(used[u])];
          colmap::DatabaseImage im;
          im.image_id = static_cast<uint32_t>(u + 1);
          im.name = item.name;
          im.camera_id = camera_ids[static_cast<size_t>(item.camera)];
          if (item.gps) im.prior_t = {item.gps->lat_deg, item.gps->lon_deg, item.gps->alt_m};
          HELIMAP_RETURN_IF_ERROR(db.AddImage(im).status());
          HELIMAP_ASSIGN_OR_RETURN(
              features::ImageFeatures f,
              ReadFeatureFile(FeatureFilePath(work, static_cast<size_t>(used[u]))));
          colmap::KeypointMatrix k;
          k.rows = static_cast<uint32_t>(f.keypoints.size());
          k.cols = 4;
          k.data.reserve(size_t{k.rows} * 4);
          for (const cv::KeyPoint& kp : f.keypoints) {
            k.data.push_back(kp.pt.x + 0.5f);  // OpenCV -> COLMAP pixel convention.
            k.data.push_back(kp.pt.y + 0.5f);
            k.data.push_back(kp.size);
            k.data.push_back(static_cast<float>(kp.angle >= 0 ? kp.angle * CV_PI / 180.0 : 0.0));
          }
          HELIMAP_RETURN_IF_ERROR(db.WriteKeypoints(im.image_id, k));
          HELIMAP_RETURN_IF_ERROR(db.WriteDescriptors(im.image_id, QuantizeDescriptors(f)));
        }
        HELIMAP_RETURN_IF_ERROR(db.CommitTransaction());
      }
      fs::rename(tmp, db_path, ec);
      if (ec) return Status::IoError(db_path + ": cannot rename database (" + ec.message() + ")");
      HELIMAP_RETURN_IF_ERROR(
          st.Complete("features", h_features, Now() - t0,
                      {{"used", used}, {"num_features", num_features}, {"skipped", skipped}}));
    }
  }
  report.num_used_images = static_cast<int>(used.size());

  // ENU frame for pairs and geo-registration.
  std::optional<geo::EnuConverter> enu;
  {
    std::optional<geo::Geodetic> origin = options.enu_origin;
    if (!origin) {
      for (int i : used) {
        const auto& g = input.images[static_cast<size_t>(i)].gps;
        if (g) {
          origin = geo::Geodetic{g->lat_deg, g->lon_deg, g->has_alt ? g->alt_m : 0.0};
          break;
        }
      }
    }
    if (origin) {
      HELIMAP_ASSIGN_OR_RETURN(geo::EnuConverter c,
                               geo::EnuConverter::Create(options.ellipsoid, *origin));
      enu = c;
    }
  }
  auto gps_enu = [&](int input_index) -> std::optional<Eigen::Vector3d> {
    const auto& g = input.images[static_cast<size_t>(input_index)].gps;
    if (!g || !enu) return std::nullopt;
    return enu->ToEnu({g->lat_deg, g->lon_deg, g->has_alt ? g->alt_m : enu->origin().alt_m});
  };

  // ---------------------------------------------------------------- matching
  std::ostringstream match_key;
  const auto& mo = options.matcher;
  const auto& po = options.pairs;
  const auto& vo = options.verification;
  match_key << h_features << "|match|" << features::MatchAlgorithmName(mo.algorithm) << "|"
            << mo.num_trees << "|" << mo.checks << "|" << mo.ratio_test << "|" << mo.ratio << "|"
            << options.mutual_matches << "|" << PairStrategyName(po.strategy) << "|"
            << po.exhaustive_max_images << "|" << po.sequential_overlap << "|"
            << po.spatial_num_neighbors << "|" << po.spatial_max_distance_m << "|"
            << po.spatial_sequential_overlap << "|" << po.retrieval_num_neighbors << "|"
            << vo.max_error_px << "|" << vo.min_num_inliers << "|" << vo.min_inlier_ratio << "|"
            << vo.max_h_inlier_ratio << "|" << vo.confidence << "|" << vo.max_iterations;
  const std::string h_match = HexHash(match_key.str());
  {
    json j;
    if (st.Done("matching", h_match, &j)) {
      report.num_pairs = j.at("num_pairs");
      report.num_verified_pairs = j.at("num_verified_pairs");
      report.pair_strategy = j.at("strategy");
      HLOG(INFO) << "matching: resumed (" << report.num_verified_pairs << " verified pairs)";
    } else {
      const double t0 = Now();
      const int n = static_cast<int>(used.size());
      HELIMAP_ASSIGN_OR_RETURN(MatchingImages mimages,
                               LoadMatchingImages(work, input, used, options.num_threads));
      const auto& feats = mimages.features;
      PairSelectionInput psi;
      psi.num_images = n;
      psi.is_video = input.is_video;
      bool any_gps = false;
      for (int u = 0; u < n; ++u) {
        psi.positions.push_back(gps_enu(used[static_cast<size_t>(u)]));
        any_gps = any_gps || psi.positions.back().has_value();
      }
      if (!any_gps) psi.positions.clear();
      const bool need_desc = po.strategy == PairStrategy::kRetrieval ||
                             (po.strategy == PairStrategy::kAuto && !any_gps && !input.is_video &&
                              n > po.exhaustive_max_images);
      if (need_desc) {
        for (int u = 0; u < n; ++u) {
          const auto& f = feats[static_cast<size_t>(u)];
          if (f.info.type == features::DescriptorType::kBinary) {
            cv::Mat unpacked(f.descriptors.rows, f.descriptors.cols * 8, CV_32F);
            for (int r = 0; r < f.descriptors.rows; ++r) {
              const auto v = RowAsFloats(f.descriptors, r, f.info.type);
              std::copy(v.begin(), v.end(), unpacked.ptr<float>(r));
            }
            psi.descriptors.push_back(unpacked);
          } else {
            psi.descriptors.push_back(f.descriptors);
          }
        }
      }
      HELIMAP_ASSIGN_OR_RETURN(PairSelectionResult pairs, SelectPairs(psi, po));
      report.pair_strategy = PairStrategyName(pairs.strategy_used);
      report.num_pairs = static_cast<long long>(pairs.pairs.size());
      HLOG(INFO) << "matching: " << pairs.pairs.size() << " pairs (" << report.pair_strategy << ")";
      HELIMAP_ASSIGN_OR_RETURN(std::vector<MatchedPair> matched,
                               MatchAndVerify(mimages, pairs.pairs, MatchingOptionsOf(options)));
      HELIMAP_ASSIGN_OR_RETURN(colmap::Database db, colmap::Database::Open(db_path));
      HELIMAP_RETURN_IF_ERROR(db.ClearMatches());
      HELIMAP_RETURN_IF_ERROR(db.ClearTwoViewGeometries());
      HELIMAP_ASSIGN_OR_RETURN(const long long num_verified, WriteMatchedPairs(&db, matched));
      report.num_verified_pairs = num_verified;
      HLOG(INFO) << "matching: " << num_verified << " of " << pairs.pairs.size()
                 << " pairs verified";
      if (num_verified == 0) {
        return Status::FailedPrecondition(
            "no image pair verified: the images do not overlap or are too different "
            "(check the input, or try --pairs exhaustive)");
      }
      HELIMAP_RETURN_IF_ERROR(st.Complete("matching", h_match, Now() - t0,
                                          {{"num_pairs", report.num_pairs},
                                           {"num_verified_pairs", num_verified},
                                           {"strategy", report.pair_strategy}}));
    }
  }

  // ---------------------------------------------------------------- mapper
  MapperOptions mapper = options.mapper;
  const bool refine =
      options.refine_intrinsics == RefineIntrinsics::kYes ||
      (options.refine_intrinsics == RefineIntrinsics::kAuto && !input.intrinsics_given);
  mapper.refine_focal_length = refine;
  mapper.refine_extra_params = refine;
  std::ostringstream mapper_key;
  mapper_key << h_match << "|mapper|" << mapper.init_min_tri_angle_deg << "|"
             << mapper.init_min_num_inliers << "|" << mapper.min_num_matches << "|"
             << mapper.abs_pose_min_num_inliers << "|" << mapper.tri_min_angle_deg << "|" << refine
             << "|" << mapper.refine_principal_point << "|" << mapper.ba_global_images_ratio << "|"
             << mapper.ba_global_points_ratio << "|" << mapper.ba_global_max_num_iterations << "|"
             << mapper.ba_local_max_num_iterations << "|" << mapper.multiple_models;
  for (const auto& a : mapper.extra_args) mapper_key << "|" << a;
  const std::string h_mapper = HexHash(mapper_key.str());
  const std::string sparse = work + "/sparse";
  std::vector<MapperModel> models;
  {
    json j;
    if (st.Done("mapper", h_mapper, &j) && j.contains("models") &&
        PathExists(j.at("models").at(0).at("path").get<std::string>())) {
      for (const auto& m : j.at("models")) {
        models.push_back({m.at("path"), m.at("index"), m.at("num_images")});
      }
      HLOG(INFO) << "mapper: resumed (" << models.size() << " models)";
    } else {
      const double t0 = Now();
      const std::string tmp = sparse + ".tmp";
      std::error_code ec;
      fs::remove_all(tmp, ec);
      fs::remove(work + "/colmap_mapper.log", ec);
      HELIMAP_ASSIGN_OR_RETURN(
          MapperResult mr,
          RunColmapMapper(db_path, input.image_root, tmp, work + "/colmap_mapper.log",
                          static_cast<int>(used.size()), mapper));
      fs::remove_all(sparse, ec);
      fs::rename(tmp, sparse, ec);
      if (ec)
        return Status::IoError(sparse + ": cannot rename mapper output (" + ec.message() + ")");
      json list = json::array();
      for (const auto& m : mr.models) {
        models.push_back({sparse + "/" + std::to_string(m.index), m.index, m.num_images});
        list.push_back(
            {{"path", models.back().path}, {"index", m.index}, {"num_images", m.num_images}});
      }
      if (mr.models.size() > 1) {
        HLOG(WARNING) << "mapper returned " << mr.models.size() << " models " << list.dump()
                      << "; merging and rescuing next";
      }
      HELIMAP_RETURN_IF_ERROR(st.Complete("mapper", h_mapper, Now() - t0, {{"models", list}}));
    }
  }
  report.num_models = static_cast<int>(models.size());
  for (const auto& m : models) report.model_sizes.push_back(m.num_images);

  // ---------------------------------------------------------------- complete (merge + rescue)
  const auto& co = options.completion;
  std::ostringstream complete_key;
  complete_key << h_mapper << "|complete|" << co.merge << "|" << co.rescue << "|"
               << co.rescue_neighbors << "|" << co.rescue_exhaustive_max_images << "|"
               << co.rescue_abs_pose_min_num_inliers << "|" << co.rescue_min_num_inliers << "|"
               << (enu ? enu->origin().lat_deg : 0) << "," << (enu ? enu->origin().lon_deg : 0)
               << "|" << options.georef.inlier_threshold_m << "|" << options.georef.huber_scale_m
               << "|" << options.georef.vertical_weight << "|" << options.min_gps_images;
  const std::string h_complete = HexHash(complete_key.str());
  std::string model_dir;
  {
    json j;
    if (st.Done("complete", h_complete, &j) && PathExists(j.value("model", ""))) {
      model_dir = j.at("model");
      report.completion = CompletionFromJson(j);
      HLOG(INFO) << "complete: resumed (" << model_dir << ")";
    } else {
      const double t0 = Now();
      CompletionInput ci;
      ci.database_path = db_path;
      ci.image_root = input.image_root;
      ci.work_dir = work;
      ci.models = models;
      ci.num_images = static_cast<int>(used.size());
      ci.gps_enu = [&](uint32_t id) -> std::optional<Eigen::Vector3d> {
        if (id < 1 || id > used.size()) return std::nullopt;
        return gps_enu(used[id - 1]);
      };
      ci.load_images = [&]() -> Expected<MatchingImages> {
        return LoadMatchingImages(work, input, used, options.num_threads);
      };
      ci.matching = MatchingOptionsOf(options);
      ci.mapper = mapper;
      ci.georef = options.georef;
      ci.min_gps_images = options.min_gps_images;
      HELIMAP_ASSIGN_OR_RETURN(report.completion, CompleteModels(ci, co));
      model_dir = report.completion.model_dir;
      json cj = CompletionToJson(report.completion);
      cj["model"] = model_dir;
      HELIMAP_RETURN_IF_ERROR(st.Complete("complete", h_complete, Now() - t0, cj));
    }
  }

  // ---------------------------------------------------------------- georef
  std::ostringstream geo_key;
  geo_key << h_complete << "|georef|" << options.ellipsoid.a_m << "|" << options.ellipsoid.f << "|"
          << (enu ? enu->origin().lat_deg : 0) << "," << (enu ? enu->origin().lon_deg : 0) << ","
          << (enu ? enu->origin().alt_m : 0) << "|" << options.georef.inlier_threshold_m << "|"
          << options.georef.huber_scale_m << "|" << options.georef.vertical_weight << "|"
          << static_cast<int>(options.scale_hint.kind) << "|" << options.scale_hint.value_m << "|"
          << options.min_gps_images;
  const std::string h_geo = HexHash(geo_key.str());
  const std::string georef_dir = work + "/model_georef";
  json georef_json;
  if (!st.Done("georef", h_geo, &georef_json) || !PathExists(georef_dir + "/images.bin")) {
    const double t0 = Now();
    HELIMAP_ASSIGN_OR_RETURN(colmap::Reconstruction rec, colmap::ReadBinaryModel(model_dir));
    std::vector<Eigen::Vector3d> centres, targets, axes, pts;
    std::vector<uint32_t> gps_image_ids;
    for (const auto& [id, im] : rec.images) {
      const auto c = colmap::ImageCentre(im);
      const Eigen::Vector3d centre(c[0], c[1], c[2]);
      const auto r = colmap::RotationMatrixFromQuaternion(im.qvec);
      axes.push_back(Eigen::Vector3d(r[6], r[7], r[8]));  // Third row of R: optical axis in world.
      if (id >= 1 && id <= used.size()) {
        if (auto g = gps_enu(used[id - 1])) {
          centres.push_back(centre);
          targets.push_back(*g);
          gps_image_ids.push_back(id);
        }
      }
    }
    for (const auto& [pid, p] : rec.points3d) pts.push_back({p.xyz[0], p.xyz[1], p.xyz[2]});
    geo::Sim3 t;
    json g;
    if (enu && static_cast<int>(centres.size()) >= options.min_gps_images) {
      const Eigen::Vector3d up = geo::EstimateUpDirection(axes, pts);
      auto fit = geo::EstimateSim3Robust(centres, targets, options.georef,
                                         options.georef.vertical_weight < 1.0 ? &up : nullptr);
      if (fit.ok()) {
        t = fit->dst_from_src;
        g["method"] = "gps-sim3";
        g["rms_inliers_m"] = fit->rms_inliers_m;
        g["rms_all_m"] = fit->rms_all_m;
        g["rms_horizontal_m"] = fit->rms_horizontal_m;
        g["rms_vertical_m"] = fit->rms_vertical_m;
        g["num_inliers"] = fit->num_inliers;
        json res = json::object();
        for (size_t k = 0; k < gps_image_ids.size(); ++k) {
          res[std::to_string(gps_image_ids[k])] = fit->residuals_m[k];
        }
        g["residuals_m"] = res;
        HLOG(INFO) << "georef: GPS similarity over " << centres.size() << " images, "
                   << fit->num_inliers << " inliers, RMS " << fit->rms_inliers_m << " m";
      } else {
        HLOG(WARNING) << "georef: GPS similarity failed (" << fit.status().message()
                      << "); falling back to gravity alignment";
      }
    }
    if (!g.contains("method")) {
      HELIMAP_ASSIGN_OR_RETURN(t, geo::GravityAlignAndScale(
                                      [&] {
                                        std::vector<Eigen::Vector3d> all;
                                        for (const auto& [id, im] : rec.images) {
                                          const auto c = colmap::ImageCentre(im);
                                          all.push_back({c[0], c[1], c[2]});
                                        }
                                        return all;
                                      }(),
                                      axes, pts, options.scale_hint));
      std::string method = "gravity";
      if (options.scale_hint.kind == geo::MetricScaleHint::Kind::kFlyingHeight) {
        method += "+flying-height";
      } else if (options.scale_hint.kind == geo::MetricScaleHint::Kind::kBaseline) {
        method += "+baseline";
      }
      g["method"] = method;
    }
    g["scale"] = t.scale;
    g["q"] = {t.rotation.w(), t.rotation.x(), t.rotation.y(), t.rotation.z()};
    g["t"] = {t.translation.x(), t.translation.y(), t.translation.z()};
    for (auto& [id, im] : rec.images) {
      Eigen::Quaterniond q(im.qvec[0], im.qvec[1], im.qvec[2], im.qvec[3]);
      Eigen::Vector3d tv(im.tvec[0], im.tvec[1], im.tvec[2]);
      t.TransformPose(&q, &tv);
      im.qvec = {q.w(), q.x(), q.y(), q.z()};
      im.tvec = {tv.x(), tv.y(), tv.z()};
    }
    for (auto& [pid, p] : rec.points3d) {
      const Eigen::Vector3d x = t.Apply({p.xyz[0], p.xyz[1], p.xyz[2]});
      p.xyz = {x.x(), x.y(), x.z()};
    }
    HELIMAP_RETURN_IF_ERROR(colmap::WriteBinaryModel(rec, georef_dir));
    HELIMAP_RETURN_IF_ERROR(st.Complete("georef", h_geo, Now() - t0, g));
    georef_json = g;
  }
  report.georef_method = georef_json.at("method");
  report.geo_registered = report.georef_method == "gps-sim3";
  report.gps_rms_m = georef_json.value("rms_inliers_m", 0.0);
  report.gps_rms_all_m = georef_json.value("rms_all_m", 0.0);
  report.gps_rms_horizontal_m = georef_json.value("rms_horizontal_m", 0.0);
  report.gps_rms_vertical_m = georef_json.value("rms_vertical_m", 0.0);
  report.gps_inliers = georef_json.value("num_inliers", 0);
  report.map_from_model.scale = georef_json.at("scale");
  {
    const auto q = georef_json.at("q").get<std::vector<double>>();
    const auto tt = georef_json.at("t").get<std::vector<double>>();
    report.map_from_model.rotation = Eigen::Quaterniond(q[0], q[1], q[2], q[3]);
    report.map_from_model.translation = Eigen::Vector3d(tt[0], tt[1], tt[2]);
  }

  // ---------------------------------------------------------------- package + report
  // (always rebuilt from the stage outputs: cheap, and the package is written atomically).
  const double t_pkg = Now();
  HELIMAP_ASSIGN_OR_RETURN(colmap::Reconstruction rec, colmap::ReadBinaryModel(georef_dir));
  features::FeatureExtractor extractor(options.features);
  const features::DescriptorInfo info = extractor.descriptor_info();
  featuredb::MapPackage pkg;
  pkg.metadata.producer = "helimap 0.1.0 mapbuilder";
  pkg.metadata.dataset_name =
      !options.dataset_name.empty()
          ? options.dataset_name
          : fs::path(options.images_dir.empty() ? options.video_path : options.images_dir)
                .lexically_normal()
                .filename()
                .string();
  if (pkg.metadata.dataset_name.empty()) pkg.metadata.dataset_name = "unnamed";
  pkg.metadata.source_image_count = static_cast<uint32_t>(input.num_offered);
  pkg.metadata.extra.push_back({"georef_method", report.georef_method});
  if (!options.images_dir.empty()) {
    // Where the aerial stills are, so that `tiler build --ortho` finds them without --images.
    pkg.metadata.extra.push_back(
        {"image_root", fs::absolute(options.images_dir).lexically_normal().string()});
  }
  // The features library owns the stored form of its options, so that the rover rebuilds an
  // identical extractor from it (features::MakeExtractorFromConfig).
  pkg.feature_config = features::ToFeatureConfig(options.features);
  if (report.geo_registered) {
    pkg.geo_frame.has_geo = true;
    pkg.geo_frame.ellipsoid.name = options.ellipsoid.name;
    pkg.geo_frame.ellipsoid.a_m = options.ellipsoid.a_m;
    pkg.geo_frame.ellipsoid.f = options.ellipsoid.f;
    pkg.geo_frame.origin_lat_deg = enu->origin().lat_deg;
    pkg.geo_frame.origin_lon_deg = enu->origin().lon_deg;
    pkg.geo_frame.origin_alt_m = enu->origin().alt_m;
  }
  for (const auto& [cid, c] : rec.cameras) {
    featuredb::Camera pc;
    pc.camera_id = cid;
    pc.model = static_cast<featuredb::CameraModel>(static_cast<int32_t>(c.model_id));
    pc.width = static_cast<uint32_t>(c.width);
    pc.height = static_cast<uint32_t>(c.height);
    pc.params = c.params;
    pkg.cameras.push_back(pc);
  }
  std::map<uint32_t, size_t> image_slot;
  std::map<uint32_t, features::ImageFeatures> image_feats;
  for (const auto& [id, im] : rec.images) {
    if (id < 1 || id > used.size()) {
      return Status::Internal("model image id " + std::to_string(id) + " not in the database");
    }
    const int input_index = used[id - 1];
    const auto& item = input.images[static_cast<size_t>(input_index)];
    HELIMAP_ASSIGN_OR_RETURN(
        features::ImageFeatures f,
        ReadFeatureFile(FeatureFilePath(work, static_cast<size_t>(input_index))));
    if (f.keypoints.size() != im.points2d.size()) {
      return Status::Corruption(model_dir + ": image " + im.name + " has " +
                                std::to_string(im.points2d.size()) + " points, features file " +
                                std::to_string(f.keypoints.size()));
    }
    featuredb::MapImage mi;
    mi.image_id = id;
    mi.name = item.name;
    mi.camera_id = im.camera_id;
    mi.cam_from_map_q = im.qvec;
    mi.cam_from_map_t = im.tvec;
    mi.capture_time_s = item.time_s;
    if (item.gps) {
      featuredb::GpsPrior gp;
      gp.lat_deg = item.gps->lat_deg;
      gp.lon_deg = item.gps->lon_deg;
      gp.alt_m = item.gps->alt_m;
      mi.gps_prior = gp;
    }
    mi.keypoints.resize(f.keypoints.size());
    for (size_t k = 0; k < f.keypoints.size(); ++k) {
      const cv::KeyPoint& kp = f.keypoints[k];
      featuredb::Keypoint& o = mi.keypoints[k];
      o.x = kp.pt.x + 0.5f;
      o.y = kp.pt.y + 0.5f;
      o.scale = kp.size;
      o.orientation_deg = kp.angle;
      o.response = kp.response;
      o.octave = static_cast<int16_t>(kp.octave);
      o.class_id = static_cast<int16_t>(kp.class_id);
      const int64_t pid = im.points2d[k].point3d_id;
      o.landmark_id = pid >= 0 ? static_cast<uint64_t>(pid) : featuredb::kNoLandmark;
    }
    const size_t row = static_cast<size_t>(info.bytes_per_row);
    mi.descriptors.resize(f.keypoints.size() * row);
    for (int r = 0; r < f.descriptors.rows; ++r) {
      std::memcpy(&mi.descriptors[static_cast<size_t>(r) * row], f.descriptors.ptr(r), row);
    }
    image_slot[id] = pkg.images.size();
    pkg.images.push_back(std::move(mi));
    image_feats[id] = std::move(f);
  }
  report.track_length_histogram.clear();
  double sum_track = 0;
  for (const auto& [pid, p] : rec.points3d) {
    featuredb::Landmark l;
    l.landmark_id = static_cast<uint64_t>(pid);
    l.position = p.xyz;
    l.color = p.rgb;
    l.mean_reprojection_error_px = static_cast<float>(std::max(0.0, p.error));
    for (const auto& te : p.track) l.track.push_back({te.image_id, te.point2d_idx});
    // Representative descriptor: the track's medoid (smallest summed distance to the others).
    std::vector<std::vector<float>> rows;
    for (const auto& te : p.track) {
      rows.push_back(RowAsFloats(image_feats[te.image_id].descriptors,
                                 static_cast<int>(te.point2d_idx), info.type));
    }
    size_t best = 0;
    double best_sum = 1e300;
    for (size_t a = 0; a < rows.size(); ++a) {
      double s = 0;
      for (size_t b = 0; b < rows.size(); ++b) {
        double d = 0;
        for (size_t c = 0; c < rows[a].size(); ++c) {
          const double e = rows[a][c] - rows[b][c];
          d += e * e;
        }
        s += std::sqrt(d);
      }
      if (s < best_sum) {
        best_sum = s;
        best = a;
      }
    }
    const auto& te = p.track[best];
    const uint8_t* src = image_feats[te.image_id].descriptors.ptr(static_cast<int>(te.point2d_idx));
    l.descriptor.assign(src, src + info.bytes_per_row);
    const int len = static_cast<int>(p.track.size());
    report.track_length_histogram[std::min(len, 10)]++;
    sum_track += len;
    pkg.landmarks.push_back(std::move(l));
  }
  report.num_registered = static_cast<int>(rec.images.size());
  report.num_landmarks = static_cast<long long>(rec.points3d.size());
  report.mean_reprojection_error_px = colmap::MeanReprojectionError(rec);
  report.mean_track_length =
      rec.points3d.empty() ? 0.0 : sum_track / static_cast<double>(rec.points3d.size());
  featuredb::MakeSingleTile(&pkg);
  // Below --min-registered the map is not the survey: it is written beside the requested name,
  // for inspection, so that nothing downstream picks it up as the map.
  const double needed = options.min_registered * report.num_input_images;
  report.complete = report.num_registered >= needed - 1e-9;
  report.package_path = options.out_package;
  if (!report.complete) {
    char buf[256];
    std::snprintf(buf, sizeof(buf),
                  "only %d of %d offered images are in the map (%.0f %%; --min-registered %.2f "
                  "needs %.0f)",
                  report.num_registered, report.num_input_images,
                  100.0 * report.num_registered / std::max(1, report.num_input_images),
                  options.min_registered, std::ceil(needed - 1e-9));
    report.failure = buf;
    report.package_path = IncompletePackagePath(options.out_package);
  }
  {
    const std::string pkg_dir = ParentDir(fs::absolute(report.package_path).string());
    if (!pkg_dir.empty()) HELIMAP_RETURN_IF_ERROR(CreateDirectories(pkg_dir));
    auto written = featuredb::WritePackage(pkg, report.package_path);
    if (!written.ok()) return written.status().WithContext("writing " + report.package_path);
    HLOG(INFO) << "package: " << report.package_path << " (" << written->file_size << " bytes, "
               << pkg.images.size() << " images, " << pkg.landmarks.size() << " landmarks)";
  }
  report.timings.push_back({"package", Now() - t_pkg, false});

  // Report.
  const double t_rep = Now();
  const json residuals = georef_json.value("residuals_m", json::object());
  std::vector<Eigen::Vector3d> cam_centres, gps_positions;
  std::map<uint32_t, std::string> why_not;
  {
    std::set<uint32_t> registered;
    for (const auto& [id, im] : rec.images) registered.insert(id);
    HELIMAP_ASSIGN_OR_RETURN(colmap::Database db, colmap::Database::Open(db_path));
    HELIMAP_ASSIGN_OR_RETURN(
        why_not,
        ExplainUnregistered(db, static_cast<int>(used.size()), registered,
                            report.completion.mapper_model_of, report.completion.placements));
  }
  for (size_t u = 0; u < used.size(); ++u) {
    const uint32_t id = static_cast<uint32_t>(u + 1);
    const auto& item = input.images[static_cast<size_t>(used[u])];
    ImageOutcome io;
    io.name = item.name;
    io.num_features = num_features[static_cast<size_t>(used[u])];
    io.has_gps = item.gps.has_value();
    if (auto m = report.completion.mapper_model_of.find(id);
        m != report.completion.mapper_model_of.end()) {
      io.mapper_model = m->second;
    }
    if (auto w = why_not.find(id); w != why_not.end()) io.reason = w->second;
    auto it = rec.images.find(id);
    if (it != rec.images.end()) {
      io.registered = true;
      for (const auto& p2 : it->second.points2d) io.num_observations += p2.has_point3d() ? 1 : 0;
      const auto c = colmap::ImageCentre(it->second);
      cam_centres.push_back({c[0], c[1], c[2]});
      if (residuals.contains(std::to_string(id))) {
        io.gps_residual_m = residuals.at(std::to_string(id));
      }
      if (report.geo_registered) {
        if (auto g = gps_enu(used[u])) gps_positions.push_back(*g);
      }
    }
    report.images.push_back(io);
  }
  report.report_json_path = work + "/report.json";
  report.report_png_path = work + "/report.png";
  {
    TopViewInput tv;
    tv.camera_centres = cam_centres;
    if (gps_positions.size() == cam_centres.size()) tv.gps_positions = gps_positions;
    for (const auto& [pid, p] : rec.points3d) {
      tv.points.push_back({p.xyz[0], p.xyz[1], p.xyz[2]});
      tv.colors.push_back(p.rgb);
    }
    char title[256];
    std::snprintf(title, sizeof(title), "%s: %d/%d images registered, %lld landmarks, %s",
                  pkg.metadata.dataset_name.c_str(), report.num_registered, report.num_input_images,
                  report.num_landmarks, report.georef_method.c_str());
    tv.title = title;
    HELIMAP_RETURN_IF_ERROR(WriteTopViewPng(tv, report.report_png_path));
  }
  report.timings.push_back({"report", Now() - t_rep, false});
  json r;
  r["package"] = report.package_path;
  r["images_offered"] = report.num_input_images;
  r["images_used"] = report.num_used_images;
  r["images_registered"] = report.num_registered;
  r["skipped"] = json::array();
  for (const auto& s : report.skipped)
    r["skipped"].push_back({{"name", s.name}, {"reason", s.reason}});
  r["complete"] = report.complete;
  if (!report.complete) r["failure"] = report.failure;
  r["min_registered"] = options.min_registered;
  r["models"] = report.num_models;
  r["model_sizes"] = report.model_sizes;
  r["completion"] = CompletionToJson(report.completion);
  r["completion"].erase("mapper_model_of");
  r["not_in_map"] = json::array();
  for (const auto& io : report.images) {
    if (!io.registered) r["not_in_map"].push_back({{"name", io.name}, {"reason", io.reason}});
  }
  for (const auto& sk : report.skipped) {
    r["not_in_map"].push_back({{"name", sk.name}, {"reason", "skipped: " + sk.reason}});
  }
  r["landmarks"] = report.num_landmarks;
  r["mean_reprojection_error_px"] = report.mean_reprojection_error_px;
  r["mean_track_length"] = report.mean_track_length;
  json hist = json::object();
  for (const auto& [len, count] : report.track_length_histogram) {
    hist[len >= 10 ? std::string(">=10") : std::to_string(len)] = count;
  }
  r["track_length_histogram"] = hist;
  r["pairs"] = {{"strategy", report.pair_strategy},
                {"selected", report.num_pairs},
                {"verified", report.num_verified_pairs}};
  r["georef"] = georef_json;
  r["georef"].erase("hash");
  r["georef"].erase("complete");
  r["images"] = json::array();
  for (const auto& io : report.images) {
    r["images"].push_back({{"name", io.name},
                           {"registered", io.registered},
                           {"features", io.num_features},
                           {"observations", io.num_observations},
                           {"has_gps", io.has_gps},
                           {"mapper_model", io.mapper_model},
                           {"reason", io.reason},
                           {"gps_residual_m", io.gps_residual_m}});
  }
  double total = 0;
  for (const auto& t : report.timings) {
    r["timings_s"][t.stage] = {{"seconds", t.seconds}, {"resumed", t.resumed}};
    total += t.seconds;
  }
  r["total_s"] = total;
  HELIMAP_RETURN_IF_ERROR(WriteFileAtomically(report.report_json_path, r.dump(2)));
  return report;
}

}  // namespace mapbuilder
}  // namespace helimap
