#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>

#include "base/file_util.h"
#include "base/logging.h"
#include "featuredb/map_data.h"
#include "featuredb/package_writer.h"
#include "features/feature_config.h"
#include "mapbuilder/feature_cache.h"
#include "mapbuilder/stages.h"

namespace helimap {
namespace mapbuilder {
namespace fs = std::filesystem;

std::string IncompletePackagePath(const std::string& out_package) {
  const fs::path p(out_package);
  return (p.parent_path() / (p.stem().string() + ".incomplete" + p.extension().string())).string();
}

namespace {

// Metadata, feature configuration, geo frame and cameras of the package.
void AddHeader(const BuildOptions& options, const InputSet& input, const GeoFrame& frame,
               const GeorefOutput& georef, const colmap::Reconstruction& rec,
               featuredb::MapPackage* pkg) {
  pkg->metadata.producer = "helimap 0.1.0 mapbuilder";
  pkg->metadata.dataset_name =
      !options.dataset_name.empty()
          ? options.dataset_name
          : fs::path(options.images_dir.empty() ? options.video_path : options.images_dir)
                .lexically_normal()
                .filename()
                .string();
  if (pkg->metadata.dataset_name.empty()) pkg->metadata.dataset_name = "unnamed";
  pkg->metadata.source_image_count = static_cast<uint32_t>(input.num_offered);
  pkg->metadata.extra.push_back({"georef_method", georef.method});
  if (!options.images_dir.empty()) {
    // Where the aerial stills are, so that `tiler build --ortho` finds them without --images.
    pkg->metadata.extra.push_back(
        {"image_root", fs::absolute(options.images_dir).lexically_normal().string()});
  }
  // The features library owns the stored form of its options, so that the rover rebuilds an
  // identical extractor from it (features::MakeExtractorFromConfig).
  pkg->feature_config = features::ToFeatureConfig(options.features);
  if (georef.geo_registered) {
    pkg->geo_frame.has_geo = true;
    pkg->geo_frame.ellipsoid.name = options.ellipsoid.name;
    pkg->geo_frame.ellipsoid.a_m = options.ellipsoid.a_m;
    pkg->geo_frame.ellipsoid.f = options.ellipsoid.f;
    pkg->geo_frame.origin_lat_deg = frame.enu->origin().lat_deg;
    pkg->geo_frame.origin_lon_deg = frame.enu->origin().lon_deg;
    pkg->geo_frame.origin_alt_m = frame.enu->origin().alt_m;
  }
  for (const auto& [cid, c] : rec.cameras) {
    featuredb::Camera pc;
    pc.camera_id = cid;
    pc.model = static_cast<featuredb::CameraModel>(static_cast<int32_t>(c.model_id));
    pc.width = static_cast<uint32_t>(c.width);
    pc.height = static_cast<uint32_t>(c.height);
    pc.params = c.params;
    pkg->cameras.push_back(pc);
  }
}

// One package image per registered image: pose, GPS prior, keypoints (with their landmarks) and
// descriptors. The features of each image go into *image_feats for the medoids.
Status AddImages(const InputSet& input, const FeaturesOutput& features, const GeorefOutput& georef,
                 const colmap::Reconstruction& rec, const std::string& work,
                 const features::DescriptorInfo& info, featuredb::MapPackage* pkg,
                 std::map<uint32_t, features::ImageFeatures>* image_feats) {
  const std::vector<int>& used = features.used;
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
      return Status::Corruption(georef.source_model_dir + ": image " + im.name + " has " +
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
    pkg->images.push_back(std::move(mi));
    (*image_feats)[id] = std::move(f);
  }
  return Status::Ok();
}

// Index into `track` of the representative descriptor: the track's medoid (smallest summed
// distance to the others).
size_t MedoidOf(const std::vector<colmap::TrackElement>& track,
                std::map<uint32_t, features::ImageFeatures>& image_feats,
                features::DescriptorType type) {
  std::vector<std::vector<float>> rows;
  for (const auto& te : track) {
    rows.push_back(
        RowAsFloats(image_feats[te.image_id].descriptors, static_cast<int>(te.point2d_idx), type));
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
  return best;
}

// Landmarks with their tracks and medoid descriptors; the track-length figures into *out.
void AddLandmarks(const colmap::Reconstruction& rec, const features::DescriptorInfo& info,
                  std::map<uint32_t, features::ImageFeatures>& image_feats,
                  featuredb::MapPackage* pkg, PackageOutput* out) {
  out->track_length_histogram.clear();
  double sum_track = 0;
  for (const auto& [pid, p] : rec.points3d) {
    featuredb::Landmark l;
    l.landmark_id = static_cast<uint64_t>(pid);
    l.position = p.xyz;
    l.color = p.rgb;
    l.mean_reprojection_error_px = static_cast<float>(std::max(0.0, p.error));
    for (const auto& te : p.track) l.track.push_back({te.image_id, te.point2d_idx});
    const auto& te = p.track[MedoidOf(p.track, image_feats, info.type)];
    const uint8_t* src = image_feats[te.image_id].descriptors.ptr(static_cast<int>(te.point2d_idx));
    l.descriptor.assign(src, src + info.bytes_per_row);
    const int len = static_cast<int>(p.track.size());
    out->track_length_histogram[std::min(len, 10)]++;
    sum_track += len;
    pkg->landmarks.push_back(std::move(l));
  }
  out->mean_track_length =
      rec.points3d.empty() ? 0.0 : sum_track / static_cast<double>(rec.points3d.size());
}

}  // namespace

Expected<PackageOutput> RunPackageStage(const BuildOptions& options, const InputSet& input,
                                        const FeaturesOutput& features, const GeoFrame& frame,
                                        const GeorefOutput& georef, StageContext* context) {
  // Always rebuilt from the stage outputs: cheap, and the package is written atomically.
  const double t0 = Now();
  PackageOutput out;
  HELIMAP_ASSIGN_OR_RETURN(out.model, colmap::ReadBinaryModel(georef.model_dir));
  const colmap::Reconstruction& rec = out.model;
  features::FeatureExtractor extractor(options.features);
  const features::DescriptorInfo info = extractor.descriptor_info();
  featuredb::MapPackage pkg;
  AddHeader(options, input, frame, georef, rec, &pkg);
  out.dataset_name = pkg.metadata.dataset_name;
  std::map<uint32_t, features::ImageFeatures> image_feats;
  HELIMAP_RETURN_IF_ERROR(
      AddImages(input, features, georef, rec, context->work, info, &pkg, &image_feats));
  AddLandmarks(rec, info, image_feats, &pkg, &out);
  out.num_registered = static_cast<int>(rec.images.size());
  out.num_landmarks = static_cast<long long>(rec.points3d.size());
  out.mean_reprojection_error_px = colmap::MeanReprojectionError(rec);
  featuredb::MakeSingleTile(&pkg);
  // Below --min-registered the map is not the survey: it is written beside the requested name,
  // for inspection, so that nothing downstream picks it up as the map.
  const double needed = options.min_registered * input.num_offered;
  out.complete = out.num_registered >= needed - 1e-9;
  out.package_path = options.out_package;
  if (!out.complete) {
    char buf[256];
    std::snprintf(buf, sizeof(buf),
                  "only %d of %d offered images are in the map (%.0f %%; --min-registered %.2f "
                  "needs %.0f)",
                  out.num_registered, input.num_offered,
                  100.0 * out.num_registered / std::max(1, input.num_offered),
                  options.min_registered, std::ceil(needed - 1e-9));
    out.failure = buf;
    out.package_path = IncompletePackagePath(options.out_package);
  }
  const std::string pkg_dir =
      fs::path(fs::absolute(out.package_path).string()).lexically_normal().parent_path().string();
  if (!pkg_dir.empty()) HELIMAP_RETURN_IF_ERROR(CreateDirectories(pkg_dir));
  auto written = featuredb::WritePackage(pkg, out.package_path);
  if (!written.ok()) return written.status().WithContext("writing " + out.package_path);
  HLOG(INFO) << "package: " << out.package_path << " (" << written->file_size << " bytes, "
             << pkg.images.size() << " images, " << pkg.landmarks.size() << " landmarks)";
  context->state.timings->push_back({"package", Now() - t0, false});
  return out;
}

}  // namespace mapbuilder
}  // namespace helimap
