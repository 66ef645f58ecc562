#include <cstdio>
#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "base/file_util.h"
#include "base/logging.h"
#include "base/parallel.h"
#include "colmap_io/database.h"
#include "features/feature_config.h"
#include "mapbuilder/feature_cache.h"
#include "mapbuilder/stages.h"

namespace helimap {
namespace mapbuilder {
namespace fs = std::filesystem;
using nlohmann::json;

std::string FeatureFilePath(const std::string& work, size_t index) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "/features/%06zu.hfeat", index);
  return work + buf;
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

namespace {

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

// Extracts every input image's features into work/features; an image that fails gets its
// reason in errors[i] (and 0 features).
void ExtractAll(const BuildOptions& options, const InputSet& input, const std::string& work,
                std::vector<std::string>* errors, std::vector<int>* num_features) {
  features::FeatureExtractor extractor(options.features);
  const int n = static_cast<int>(input.images.size());
  errors->assign(static_cast<size_t>(n), std::string());
  Progress progress("features: images", n);
  ParallelFor(n, options.num_threads, [&](int i) {
    const auto& item = input.images[static_cast<size_t>(i)];
    std::string& error = (*errors)[static_cast<size_t>(i)];
    auto pixels = LoadImage8(item.path);
    if (!pixels.ok()) {
      error = pixels.status().message();
    } else {
      auto f = extractor.Extract(*pixels);
      if (!f.ok()) {
        error = f.status().message();
      } else if (f->keypoints.size() < 20) {
        error = "only " + std::to_string(f->keypoints.size()) + " features (blank or blurred?)";
      } else {
        (*num_features)[static_cast<size_t>(i)] = static_cast<int>(f->keypoints.size());
        Status s = WriteFeatureFile(FeatureFilePath(work, static_cast<size_t>(i)), *f);
        if (!s.ok()) error = s.message();
      }
    }
    progress.Increment();
  });
}

// A fresh database (cameras, used images with their GPS priors, keypoints, quantized
// descriptors), filled in one transaction and renamed into place.
Status WriteDatabase(const InputSet& input, const std::vector<int>& used, const std::string& work,
                     const std::string& db_path) {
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
      HELIMAP_ASSIGN_OR_RETURN(features::ImageFeatures f, ReadFeatureFile(FeatureFilePath(
                                                              work, static_cast<size_t>(used[u]))));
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
  return Status::Ok();
}

}  // namespace

json FeaturesKeyJson(const BuildOptions& options) {
  // The features library owns the stored form of its options, so a new extractor option is part
  // of this key as soon as the library stores it in the package.
  const featuredb::FeatureConfig c = features::ToFeatureConfig(options.features);
  json parameters = json::array();
  for (const auto& [name, value] : c.parameters) parameters.push_back({name, value});
  return {{"extractor", c.extractor},
          {"equalization", c.equalization},
          {"descriptor_type", static_cast<int>(c.descriptor_type)},
          {"descriptor_dim", c.descriptor_dim},
          {"parameters", parameters},
          {"min_images", options.min_images}};
}

Expected<FeaturesOutput> RunFeaturesStage(const BuildOptions& options, const InputSet& input,
                                          const std::string& key, StageContext* context) {
  FeaturesOutput out;
  json j;
  if (context->state.Done("features", key, &j) && PathExists(context->db_path)) {
    out.used = j.at("used").get<std::vector<int>>();
    out.num_features = j.at("num_features").get<std::vector<int>>();
    for (const auto& s : j.at("skipped")) out.skipped.push_back({s.at("name"), s.at("reason")});
    HLOG(INFO) << "features: resumed (" << out.used.size() << " images)";
    return out;
  }
  const double t0 = Now();
  const int n = static_cast<int>(input.images.size());
  std::vector<std::string> errors;
  out.num_features.assign(static_cast<size_t>(n), 0);
  ExtractAll(options, input, context->work, &errors, &out.num_features);
  json skipped = json::array();
  for (int i = 0; i < n; ++i) {
    if (errors[static_cast<size_t>(i)].empty()) {
      out.used.push_back(i);
    } else {
      const std::string& name = input.images[static_cast<size_t>(i)].name;
      HLOG(WARNING) << name << ": skipped: " << errors[static_cast<size_t>(i)];
      out.skipped.push_back({name, errors[static_cast<size_t>(i)]});
      skipped.push_back({{"name", name}, {"reason", errors[static_cast<size_t>(i)]}});
      out.num_features[static_cast<size_t>(i)] = 0;
    }
  }
  if (static_cast<int>(out.used.size()) < options.min_images) {
    return Status::FailedPrecondition("only " + std::to_string(out.used.size()) +
                                      " usable images of " + std::to_string(input.num_offered) +
                                      " (need at least " + std::to_string(options.min_images) +
                                      "); see the skipped list above");
  }
  HELIMAP_RETURN_IF_ERROR(WriteDatabase(input, out.used, context->work, context->db_path));
  HELIMAP_RETURN_IF_ERROR(context->state.Complete(
      "features", key, Now() - t0,
      {{"used", out.used}, {"num_features", out.num_features}, {"skipped", skipped}}));
  return out;
}

}  // namespace mapbuilder
}  // namespace helimap
