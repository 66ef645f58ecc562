#include "features/feature_config.h"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <set>
#include <string>
#include <vector>

namespace helimap::features {
namespace {

using Options = FeatureExtractor::Options;

// Version of the stored configuration and of what the extractor computes from it. A map whose
// descriptors were computed by a different version cannot be matched by this build.
//   1: SURF descriptor with Bay et al.'s / OpenCV's layout (20s window, disjoint 5s cells).
//   2: SURF descriptor with the M-SURF layout (24s window, overlapping 9s cells; surf.h).
//   3: version 2's descriptors plus the adaptive threshold and upsampling keys ("min_features",
//      "adaptive_threshold_factor", "adaptive_min_threshold_ratio", "upsample_below_px"). A
//      version-2 configuration computes the same features as version 3 with those options off,
//      so it is still read (the keys must then be absent and keep their defaults, which are off).
constexpr const char* kConfigVersion = "3";
constexpr int kConfigVersionNumber = 3;
constexpr int kOldestReadableVersion = 2;

// Which part of the options a key belongs to; shared keys are always required.
enum class Family { kShared, kSurf, kSift, kOrb, kAkaze };

// One numeric or boolean Options field and how to reach it. Exactly one accessor is set.
// `since_version` is the first config_version that has the key.
struct Field {
  const char* key;
  Family family;
  int* (*int_field)(Options*);
  double* (*double_field)(Options*);
  bool* (*bool_field)(Options*);
  int since_version;
};

Field Int(const char* key, Family family, int* (*f)(Options*), int since_version = 2) {
  return {key, family, f, nullptr, nullptr, since_version};
}
Field Double(const char* key, Family family, double* (*f)(Options*), int since_version = 2) {
  return {key, family, nullptr, f, nullptr, since_version};
}
Field Bool(const char* key, Family family, bool* (*f)(Options*)) {
  return {key, family, nullptr, nullptr, f, 2};
}

// Every numeric/boolean field, in the order they are written. (type, equalization and selection
// are written separately as names.)
const std::vector<Field>& Fields() {
  static const std::vector<Field> fields = {
      Int("max_features", Family::kShared, [](Options* o) { return &o->max_features; }),
      Int("grid_cols", Family::kShared, [](Options* o) { return &o->grid_cols; }),
      Int("grid_rows", Family::kShared, [](Options* o) { return &o->grid_rows; }),
      Double("anms_robustness", Family::kShared, [](Options* o) { return &o->anms_robustness; }),
      Double("clahe.clip_limit", Family::kShared, [](Options* o) { return &o->clahe.clip_limit; }),
      Int("clahe.tile_cols", Family::kShared, [](Options* o) { return &o->clahe.tile_cols; }),
      Int("clahe.tile_rows", Family::kShared, [](Options* o) { return &o->clahe.tile_rows; }),
      Int(
          "min_features", Family::kShared, [](Options* o) { return &o->min_features; }, 3),
      Double(
          "adaptive_threshold_factor", Family::kShared,
          [](Options* o) { return &o->adaptive_threshold_factor; }, 3),
      Double(
          "adaptive_min_threshold_ratio", Family::kShared,
          [](Options* o) { return &o->adaptive_min_threshold_ratio; }, 3),
      Int(
          "upsample_below_px", Family::kShared, [](Options* o) { return &o->upsample_below_px; },
          3),
      Double("surf.hessian_threshold", Family::kSurf,
             [](Options* o) { return &o->surf.hessian_threshold; }),
      Int("surf.num_octaves", Family::kSurf, [](Options* o) { return &o->surf.num_octaves; }),
      Int("surf.num_octave_layers", Family::kSurf,
          [](Options* o) { return &o->surf.num_octave_layers; }),
      Bool("surf.extended", Family::kSurf, [](Options* o) { return &o->surf.extended; }),
      Bool("surf.upright", Family::kSurf, [](Options* o) { return &o->surf.upright; }),
      Int("surf.num_threads", Family::kSurf, [](Options* o) { return &o->surf.num_threads; }),
      Int("sift.num_octave_layers", Family::kSift,
          [](Options* o) { return &o->sift.num_octave_layers; }),
      Double("sift.contrast_threshold", Family::kSift,
             [](Options* o) { return &o->sift.contrast_threshold; }),
      Double("sift.edge_threshold", Family::kSift,
             [](Options* o) { return &o->sift.edge_threshold; }),
      Double("sift.sigma", Family::kSift, [](Options* o) { return &o->sift.sigma; }),
      Bool("sift.uint8_descriptors", Family::kSift,
           [](Options* o) { return &o->sift.uint8_descriptors; }),
      Int("orb.num_candidates", Family::kOrb, [](Options* o) { return &o->orb.num_candidates; }),
      Double("orb.scale_factor", Family::kOrb, [](Options* o) { return &o->orb.scale_factor; }),
      Int("orb.num_levels", Family::kOrb, [](Options* o) { return &o->orb.num_levels; }),
      Int("orb.edge_threshold", Family::kOrb, [](Options* o) { return &o->orb.edge_threshold; }),
      Int("orb.patch_size", Family::kOrb, [](Options* o) { return &o->orb.patch_size; }),
      Int("orb.fast_threshold", Family::kOrb, [](Options* o) { return &o->orb.fast_threshold; }),
      Bool("orb.harris_score", Family::kOrb, [](Options* o) { return &o->orb.harris_score; }),
      Bool("akaze.upright", Family::kAkaze, [](Options* o) { return &o->akaze.upright; }),
      Int("akaze.descriptor_size", Family::kAkaze,
          [](Options* o) { return &o->akaze.descriptor_size; }),
      Int("akaze.descriptor_channels", Family::kAkaze,
          [](Options* o) { return &o->akaze.descriptor_channels; }),
      Double("akaze.threshold", Family::kAkaze, [](Options* o) { return &o->akaze.threshold; }),
      Int("akaze.num_octaves", Family::kAkaze, [](Options* o) { return &o->akaze.num_octaves; }),
      Int("akaze.num_octave_layers", Family::kAkaze,
          [](Options* o) { return &o->akaze.num_octave_layers; }),
      Int("akaze.diffusivity", Family::kAkaze, [](Options* o) { return &o->akaze.diffusivity; }),
  };
  return fields;
}

Family ActiveFamily(FeatureType type) {
  switch (type) {
    case FeatureType::kSurf:
      return Family::kSurf;
    case FeatureType::kSift:
    case FeatureType::kRootSift:
      return Family::kSift;
    case FeatureType::kOrb:
      return Family::kOrb;
    case FeatureType::kAkaze:
      return Family::kAkaze;
  }
  return Family::kSurf;
}

std::string FormatDouble(double v) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.17g", v);
  return buffer;
}

Status BadValue(const std::string& key, const std::string& value, const char* expected) {
  return Status::InvalidArgument("feature config parameter '" + key + "': value '" + value +
                                 "' is not " + expected);
}

Status ParseInt(const std::string& key, const std::string& value, int* out) {
  if (value.empty() || std::isspace(static_cast<unsigned char>(value[0]))) {
    return BadValue(key, value, "an integer");
  }
  errno = 0;
  char* end = nullptr;
  const long long v = std::strtoll(value.c_str(), &end, 10);
  if (errno != 0 || end != value.c_str() + value.size() || v < std::numeric_limits<int>::min() ||
      v > std::numeric_limits<int>::max()) {
    return BadValue(key, value, "an integer in the int range");
  }
  *out = static_cast<int>(v);
  return Status::Ok();
}

Status ParseDouble(const std::string& key, const std::string& value, double* out) {
  if (value.empty() || std::isspace(static_cast<unsigned char>(value[0]))) {
    return BadValue(key, value, "a number");
  }
  errno = 0;
  char* end = nullptr;
  const double v = std::strtod(value.c_str(), &end);
  if (errno != 0 || end != value.c_str() + value.size() || !std::isfinite(v)) {
    return BadValue(key, value, "a finite number");
  }
  *out = v;
  return Status::Ok();
}

Status ParseBool(const std::string& key, const std::string& value, bool* out) {
  if (value == "true") {
    *out = true;
  } else if (value == "false") {
    *out = false;
  } else {
    return BadValue(key, value, "true or false");
  }
  return Status::Ok();
}

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

}  // namespace

featuredb::DescriptorType ToPackageDescriptorType(DescriptorType type) {
  switch (type) {
    case DescriptorType::kFloat32:
      return featuredb::DescriptorType::kFloat32;
    case DescriptorType::kUint8:
      return featuredb::DescriptorType::kUint8;
    case DescriptorType::kBinary:
      return featuredb::DescriptorType::kBinary;
  }
  return featuredb::DescriptorType::kFloat32;
}

DescriptorType FromPackageDescriptorType(featuredb::DescriptorType type) {
  switch (type) {
    case featuredb::DescriptorType::kFloat32:
      return DescriptorType::kFloat32;
    case featuredb::DescriptorType::kUint8:
      return DescriptorType::kUint8;
    case featuredb::DescriptorType::kBinary:
      return DescriptorType::kBinary;
  }
  return DescriptorType::kFloat32;
}

featuredb::FeatureConfig ToFeatureConfig(const FeatureExtractor::Options& options) {
  featuredb::FeatureConfig config;
  config.extractor = FeatureTypeName(options.type);
  config.equalization = EqualizationName(options.equalization);
  const DescriptorInfo info = DescriptorInfoFor(options);
  config.descriptor_type = ToPackageDescriptorType(info.type);
  config.descriptor_dim = static_cast<uint32_t>(info.dim);
  config.parameters.emplace_back("config_version", kConfigVersion);
  config.parameters.emplace_back("selection", SpatialSelectionName(options.selection));
  Options copy = options;
  for (const Field& field : Fields()) {
    std::string value;
    if (field.int_field != nullptr) {
      value = std::to_string(*field.int_field(&copy));
    } else if (field.double_field != nullptr) {
      value = FormatDouble(*field.double_field(&copy));
    } else {
      value = *field.bool_field(&copy) ? "true" : "false";
    }
    config.parameters.emplace_back(field.key, value);
  }
  return config;
}

Expected<FeatureExtractor::Options> FromFeatureConfig(const featuredb::FeatureConfig& config) {
  Options options;
  HELIMAP_ASSIGN_OR_RETURN(options.type, FeatureTypeFromName(Lower(config.extractor)));
  {
    auto equalization = EqualizationFromName(Lower(config.equalization));
    if (!equalization.ok()) return equalization.status().WithContext("feature config");
    options.equalization = *equalization;
  }
  const Family active = ActiveFamily(options.type);
  // The version decides which keys exist, so it is read before the other keys.
  int version = 0;
  for (const auto& [key, value] : config.parameters) {
    if (key != "config_version") continue;
    int v = 0;
    if (!ParseInt(key, value, &v).ok() || v < kOldestReadableVersion || v > kConfigVersionNumber) {
      return Status::Unsupported(
          "feature config parameter 'config_version': version '" + value +
          "', this build reads versions " + std::to_string(kOldestReadableVersion) + " to " +
          kConfigVersion +
          " (the map's descriptors differ from what this build computes: rebuild the map with "
          "this version)");
    }
    version = v;
    break;
  }
  std::set<std::string> seen;
  bool have_selection = false;
  for (const auto& [key, value] : config.parameters) {
    if (!seen.insert(key).second) {
      return Status::InvalidArgument("feature config parameter '" + key + "' appears twice");
    }
    if (key == "config_version") continue;
    if (key == "selection") {
      auto selection = SpatialSelectionFromName(value);
      if (!selection.ok()) {
        return selection.status().WithContext("feature config parameter 'selection'");
      }
      options.selection = *selection;
      have_selection = true;
      continue;
    }
    const auto& fields = Fields();
    // A lambda may not capture a structured binding before C++20 (clang rejects it).
    const std::string& name = key;
    const auto it =
        std::find_if(fields.begin(), fields.end(), [&](const Field& f) { return name == f.key; });
    if (it == fields.end()) {
      return Status::InvalidArgument("feature config parameter '" + key + "' is not known");
    }
    if (version != 0 && version < it->since_version) {
      return Status::InvalidArgument("feature config parameter '" + key +
                                     "' is not known in config_version " + std::to_string(version) +
                                     " (it exists since version " +
                                     std::to_string(it->since_version) + ")");
    }
    if (it->int_field != nullptr) {
      HELIMAP_RETURN_IF_ERROR(ParseInt(key, value, it->int_field(&options)));
    } else if (it->double_field != nullptr) {
      HELIMAP_RETURN_IF_ERROR(ParseDouble(key, value, it->double_field(&options)));
    } else {
      HELIMAP_RETURN_IF_ERROR(ParseBool(key, value, it->bool_field(&options)));
    }
  }
  if (version == 0) {
    return Status::InvalidArgument("feature config parameter 'config_version' is missing");
  }
  if (!have_selection) {
    return Status::InvalidArgument("feature config parameter 'selection' is missing");
  }
  for (const Field& field : Fields()) {
    if ((field.family == Family::kShared || field.family == active) &&
        field.since_version <= version && !seen.count(field.key)) {
      return Status::InvalidArgument(std::string("feature config parameter '") + field.key +
                                     "' is missing (required for extractor '" +
                                     FeatureTypeName(options.type) + "')");
    }
  }
  {
    const Status check = options.Check();
    if (!check.ok()) return check.WithContext("feature config");
  }
  const DescriptorInfo info = DescriptorInfoFor(options);
  if (ToPackageDescriptorType(info.type) != config.descriptor_type ||
      static_cast<uint32_t>(info.dim) != config.descriptor_dim) {
    return Status::InvalidArgument(
        std::string("feature config 'descriptor_type'/'descriptor_dim' (") +
        featuredb::DescriptorTypeName(config.descriptor_type) + ", " +
        std::to_string(config.descriptor_dim) + ") disagree with the parameters, which give (" +
        DescriptorTypeName(info.type) + ", " + std::to_string(info.dim) + ")");
  }
  return options;
}

Expected<FeatureExtractor> MakeExtractorFromConfig(const featuredb::FeatureConfig& config) {
  HELIMAP_ASSIGN_OR_RETURN(FeatureExtractor::Options options, FromFeatureConfig(config));
  return FeatureExtractor(options);
}

}  // namespace helimap::features
