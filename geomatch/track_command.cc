#include "geomatch/track_command.h"

#include <dirent.h>

#include <algorithm>
#include <cstdio>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "base/cli.h"
#include "base/file_util.h"
#include "base/logging.h"
#include "geomatch/georef.h"
#include "geomatch/track_output.h"
#include "geomatch/tracking.h"

namespace helimap::geomatch {
namespace {

constexpr char kProgram[] = "track";

std::string ReplaceExtension(const std::string& path, const std::string& ext) {
  const size_t slash = path.find_last_of('/');
  const size_t dot = path.find_last_of('.');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return path + ext;
  return path.substr(0, dot) + ext;
}

bool HasImageExtension(const std::string& name) {
  const size_t dot = name.find_last_of('.');
  if (dot == std::string::npos) return false;
  std::string ext = name.substr(dot + 1);
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  return ext == "png" || ext == "jpg" || ext == "jpeg" || ext == "tif" || ext == "tiff" ||
         ext == "bmp";
}

Expected<std::vector<std::string>> ListImages(const std::string& dir) {
  DIR* d = opendir(dir.c_str());
  if (d == nullptr) return Status::NotFound(dir + ": cannot open the image folder");
  std::vector<std::string> names;
  while (dirent* e = readdir(d)) {
    const std::string n = e->d_name;
    if (n[0] != '.' && HasImageExtension(n)) names.push_back(n);
  }
  closedir(d);
  std::sort(names.begin(), names.end());
  if (names.empty()) return Status::NotFound(dir + ": no images (png/jpg/tif/bmp) in the folder");
  return names;
}

Status Run(int argc, const char* const* argv, bool* help) {
  ArgParser args(kProgram,
                 "Localizes each frame of an aerial video (or image folder) on a map image by SURF "
                 "matching and a RANSAC homography, and writes the path (GeoJSON, CSV, PNG).");
  args.AddOption("map-image", "the database image (orbital image, orthomosaic, panorama)", "",
                 true);
  args.AddOption("video", "the flight video (any format OpenCV/ffmpeg reads)");
  args.AddOption("images", "a folder of frames, processed in name order");
  args.AddOption("out", "output GeoJSON path", "", true);
  args.AddOption("csv", "output CSV path (default: --out with .csv)");
  args.AddOption("png", "output drawing (default: --out with .png)");
  args.AddOption("georef", "geo-reference JSON of the map image (default: MAP.json beside it)");
  args.AddOption("scene", "simulator scene.json to take the geo origin from");
  args.AddOption("geo-origin", "geodetic origin of the world frame: lat,lon[,alt] (WGS84)");
  args.AddOption("detector", "surf|sift", "surf");
  args.AddOption("hessian", "SURF Hessian threshold", "6000");
  args.AddOption("min-features",
                 "adaptive threshold: re-detect at lower thresholds while a frame has fewer "
                 "features (0 = off, the fixed threshold)",
                 "0");
  args.AddFlag("no-equalize", "skip the luminance histogram equalization");
  args.AddOption("filter", "match filter: min_distance|ratio", "min_distance");
  args.AddOption("k", "min-distance filter factor: keep d <= k * min distance", "2");
  args.AddOption("k-floor", "lower bound of the min-distance threshold (descriptor units)", "0.25");
  args.AddOption("ratio", "ratio-test threshold (with --filter ratio)", "0.8");
  args.AddOption("ransac-threshold", "RANSAC reprojection threshold, map-image pixels", "3");
  args.AddOption("min-inliers", "fewer RANSAC inliers fail a frame", "8");
  args.AddOption("smooth", "smooth the path by a running median of +-N frames (0 = off)", "0");
  args.AddOption("step", "process every N-th frame", "1");
  args.AddOption("max-frames", "stop after this many processed frames (0 = all)", "0");
  HELIMAP_RETURN_IF_ERROR(args.Parse(argc, argv));
  if (args.help_requested()) {
    std::cout << args.Help();
    *help = true;
    return Status::Ok();
  }
  if (args.Has("video") == args.Has("images")) {
    return Status::InvalidArgument("give exactly one of --video FILE or --images DIR");
  }
  TrackerOptions o;
  if (args.Get("detector") == "surf") {
    o.detector = features::FeatureType::kSurf;
  } else if (args.Get("detector") == "sift") {
    o.detector = features::FeatureType::kSift;
  } else {
    return Status::InvalidArgument("--detector must be surf|sift");
  }
  HELIMAP_ASSIGN_OR_RETURN(o.hessian_threshold, args.GetDouble("hessian"));
  {
    HELIMAP_ASSIGN_OR_RETURN(long long mf, args.GetInt("min-features"));
    o.min_features = static_cast<int>(mf);
  }
  o.equalize = !args.Flag("no-equalize");
  HELIMAP_ASSIGN_OR_RETURN(o.filter, MatchFilterFromName(args.Get("filter")));
  HELIMAP_ASSIGN_OR_RETURN(o.min_distance_factor, args.GetDouble("k"));
  HELIMAP_ASSIGN_OR_RETURN(o.min_distance_floor, args.GetDouble("k-floor"));
  HELIMAP_ASSIGN_OR_RETURN(o.ratio, args.GetDouble("ratio"));
  HELIMAP_ASSIGN_OR_RETURN(o.ransac_threshold_px, args.GetDouble("ransac-threshold"));
  HELIMAP_ASSIGN_OR_RETURN(long long min_inliers, args.GetInt("min-inliers"));
  o.min_inliers = static_cast<int>(min_inliers);
  HELIMAP_RETURN_IF_ERROR(o.Check());
  HELIMAP_ASSIGN_OR_RETURN(long long smooth, args.GetInt("smooth"));
  HELIMAP_ASSIGN_OR_RETURN(long long step, args.GetInt("step"));
  HELIMAP_ASSIGN_OR_RETURN(long long max_frames, args.GetInt("max-frames"));
  if (smooth < 0 || step < 1 || max_frames < 0) {
    return Status::InvalidArgument("--smooth and --max-frames must be >= 0, --step >= 1");
  }

  // Geo-reference and geo origin.
  const std::string map_path = args.Get("map-image");
  std::optional<MapGeoref> georef;
  if (args.Has("georef")) {
    HELIMAP_ASSIGN_OR_RETURN(MapGeoref g, ReadGeorefJson(args.Get("georef")));
    georef = g;
  } else {
    HELIMAP_ASSIGN_OR_RETURN(georef, FindGeorefBeside(map_path));
  }
  if (args.Has("scene") || args.Has("geo-origin")) {
    if (!georef) {
      return Status::InvalidArgument(
          "a geo origin needs the map image's geo-reference: pass --georef MAP.json");
    }
    if (args.Has("scene")) {
      HELIMAP_ASSIGN_OR_RETURN(georef->geo_origin, ReadGeoOriginFromSceneJson(args.Get("scene")));
    } else {
      HELIMAP_ASSIGN_OR_RETURN(std::vector<double> v, args.GetDoubles("geo-origin"));
      if (v.size() != 2 && v.size() != 3) {
        return Status::InvalidArgument("--geo-origin must be lat,lon or lat,lon,alt");
      }
      GeoOrigin g;
      g.lat_deg = v[0];
      g.lon_deg = v[1];
      g.alt_m = v.size() == 3 ? v[2] : 0.0;
      HELIMAP_RETURN_IF_ERROR(g.Check().WithContext("--geo-origin"));
      georef->geo_origin = g;
    }
  }

  cv::Mat map_image = cv::imread(map_path, cv::IMREAD_UNCHANGED);
  if (map_image.empty()) {
    if (!PathExists(map_path)) return Status::NotFound(map_path + ": no such map image");
    return Status::InvalidArgument(map_path + ": not a readable image");
  }
  if (map_image.depth() == CV_32F || map_image.depth() == CV_64F) {
    return Status::InvalidArgument(map_path + ": floating-point images are not supported");
  }
  Expected<MapImageTracker> tracker = MapImageTracker::Create(map_image, o);
  if (!tracker.ok()) return tracker.status().WithContext(map_path);
  HLOG(INFO) << map_path << ": " << tracker->num_map_features() << " map features";

  std::vector<FrameResult> frames;
  int processed = 0;
  auto done = [&]() { return max_frames > 0 && processed >= max_frames; };
  if (args.Has("images")) {
    const std::string dir = args.Get("images");
    HELIMAP_ASSIGN_OR_RETURN(std::vector<std::string> names, ListImages(dir));
    Progress progress("tracking frames", static_cast<long long>((names.size() + step - 1) / step));
    for (size_t i = 0; i < names.size() && !done(); i += static_cast<size_t>(step)) {
      const cv::Mat frame = cv::imread(dir + "/" + names[i], cv::IMREAD_UNCHANGED);
      FrameResult r;
      if (frame.empty()) {
        r.frame_index = static_cast<int>(i);
        r.name = names[i];
        r.failure = TrackFailure::kBadImage;
        r.message = dir + "/" + names[i] + ": unreadable image";
        HLOG(WARNING) << r.message;
      } else {
        r = tracker->Track(frame, static_cast<int>(i), names[i]);
      }
      frames.push_back(r);
      ++processed;
      progress.Increment();
    }
  } else {
    const std::string video = args.Get("video");
    if (!PathExists(video)) return Status::NotFound(video + ": no such video");
    cv::VideoCapture capture(video);
    if (!capture.isOpened()) return Status::InvalidArgument(video + ": cannot open the video");
    cv::Mat frame;
    for (int index = 0; capture.read(frame) && !done(); ++index) {
      if (index % step != 0) continue;
      const double t_s = capture.get(cv::CAP_PROP_POS_MSEC) / 1000.0;
      frames.push_back(tracker->Track(frame, index, std::to_string(index), t_s));
      ++processed;
    }
    if (frames.empty()) return Status::InvalidArgument(video + ": no decodable frames");
  }

  const std::vector<PathPoint> path =
      BuildPath(frames, static_cast<int>(smooth), georef ? &*georef : nullptr);
  const std::string out = args.Get("out");
  const std::string csv = args.Has("csv") ? args.Get("csv") : ReplaceExtension(out, ".csv");
  const std::string png = args.Has("png") ? args.Get("png") : ReplaceExtension(out, ".png");
  HELIMAP_RETURN_IF_ERROR(WriteFileAtomically(out, PathToGeoJson(path)));
  HELIMAP_RETURN_IF_ERROR(WriteFileAtomically(csv, PathToCsv(path)));
  HELIMAP_ASSIGN_OR_RETURN(cv::Mat drawing, DrawPath(map_image, path));
  HELIMAP_RETURN_IF_ERROR(WritePng(png, drawing));
  int ok = 0;
  for (const FrameResult& f : frames) ok += f.success ? 1 : 0;
  std::cout << "track: localized " << ok << "/" << frames.size() << " frames; wrote " << out << ", "
            << csv << ", " << png << "\n";
  return Status::Ok();
}

}  // namespace

int RunTrackCommand(int argc, const char* const* argv) {
  return RunCli(kProgram, [&]() {
    bool help = false;
    const Status s = Run(argc, argv, &help);
    if (!s.ok()) return ExitWithError(kProgram, s);
    return 0;
  });
}

}  // namespace helimap::geomatch
