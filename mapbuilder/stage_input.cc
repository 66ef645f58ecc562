#include <algorithm>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "base/logging.h"
#include "mapbuilder/stages.h"
#include "mapbuilder/telemetry.h"

namespace helimap {
namespace mapbuilder {
namespace fs = std::filesystem;
using nlohmann::json;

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

std::string ParentDir(const std::string& p) {
  return fs::path(p).lexically_normal().parent_path().string();
}

// Lists images or selects keyframes; GPS; intrinsics priors.
Expected<InputSet> ListInput(const BuildOptions& o, const std::string& work) {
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

}  // namespace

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

namespace {

// One entry of the input's file listing: name, size and modification time (file clock ticks).
json FileKeyJson(const fs::directory_entry& e, const std::string& name) {
  std::error_code ec;
  const bool regular = e.is_regular_file(ec);
  const auto mtime = fs::last_write_time(e.path(), ec);
  return {{"name", name},
          {"size", regular ? static_cast<long long>(e.file_size(ec)) : 0LL},
          {"mtime", ec ? 0LL : static_cast<long long>(mtime.time_since_epoch().count())}};
}

}  // namespace

json InputKeyJson(const BuildOptions& o) {
  json j;
  j["images_dir"] = o.images_dir;
  j["video_path"] = o.video_path;
  j["telemetry_path"] = o.telemetry_path;
  j["camera_json"] = o.camera_json;
  j["camera_model"] = o.camera_model;
  j["scan"] = {{"recursive", o.scan.recursive}, {"max_images", o.scan.max_images}};
  const KeyframeOptions& k = o.keyframes;
  j["keyframes"] = {{"target_overlap", k.target_overlap},
                    {"min_overlap", k.min_overlap},
                    {"blur_ratio", k.blur_ratio},
                    {"black_mean_level", k.black_mean_level},
                    {"flat_stddev_level", k.flat_stddev_level},
                    {"analysis_width", k.analysis_width},
                    {"max_corners", k.max_corners},
                    {"min_track_fraction", k.min_track_fraction},
                    {"max_keyframes", k.max_keyframes},
                    {"frame_step", k.frame_step}};
  j["use_gps"] = o.use_gps;
  // A changed folder content changes the input key too (names, sizes, modification times).
  json files = json::array();
  std::error_code ec;
  if (!o.images_dir.empty() && fs::is_directory(o.images_dir, ec)) {
    std::vector<std::pair<std::string, json>> entries;
    const fs::path root(o.images_dir);
    auto add = [&](const fs::directory_entry& e) {
      const std::string name = e.path().lexically_relative(root).generic_string();
      entries.emplace_back(name, FileKeyJson(e, name));
    };
    if (o.scan.recursive) {
      for (const auto& e : fs::recursive_directory_iterator(root, ec)) add(e);
    } else {
      for (const auto& e : fs::directory_iterator(root, ec)) add(e);
    }
    std::sort(entries.begin(), entries.end(),
              [](const auto& a, const auto& b) { return a.first < b.first; });
    for (auto& e : entries) files.push_back(std::move(e.second));
  } else if (!o.video_path.empty() && fs::exists(o.video_path, ec)) {
    files.push_back(FileKeyJson(fs::directory_entry(o.video_path, ec), o.video_path));
  }
  j["files"] = files;
  return j;
}

Expected<InputSet> RunInputStage(const BuildOptions& o, const std::string& key,
                                 StageContext* context) {
  json j;
  if (context->state.Done("input", key, &j)) {
    InputSet input = InputFromJson(j.at("input"));
    HLOG(INFO) << "input: resumed (" << input.images.size() << " images)";
    return input;
  }
  const double t0 = Now();
  HELIMAP_ASSIGN_OR_RETURN(InputSet input, ListInput(o, context->work));
  HELIMAP_RETURN_IF_ERROR(
      context->state.Complete("input", key, Now() - t0, {{"input", InputToJson(input)}}));
  return input;
}

}  // namespace mapbuilder
}  // namespace helimap
