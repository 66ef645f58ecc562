// FeatureExtractor::Options <-> the map package's featuredb::FeatureConfig.
//
// The map builder stores the extraction options in the package; the rover rebuilds the identical
// options (and so an extractor computing identical features) from it. The package keeps the
// parameters as ordered text (name, value) pairs; this file defines their names and syntax
// (docs/features.md lists them):
//   - FeatureConfig.extractor = FeatureTypeName(type) ("surf", "sift", "rootsift", "orb",
//     "akaze"; parsed case-insensitively), .equalization = EqualizationName(...), .descriptor_type
//     and .descriptor_dim = DescriptorInfoFor(options);
//   - parameters, in a fixed order: "config_version" ("3"), the shared fields ("selection",
//     "max_features", "grid_cols", "grid_rows", "anms_robustness", "clahe.clip_limit",
//     "clahe.tile_cols", "clahe.tile_rows", "min_features", "adaptive_threshold_factor",
//     "adaptive_min_threshold_ratio", "upsample_below_px"), then every field of every family
//     ("surf.*", "sift.*", "orb.*", "akaze.*", named like the Options members).
// Version 2 configurations (written before the adaptive threshold and the upsampling existed) are
// still read: they lack the four version-3 keys, which then keep their defaults (off), and so
// rebuild exactly the extractor that wrote them. Version 1 (another SURF descriptor layout) and
// unknown versions are Unsupported ("rebuild the map").
// Numbers are written so that they read back to the identical value (integers in decimal, doubles
// with 17 significant digits), booleans as "true"/"false".
//
// Reading is strict: an unknown key, a duplicate, a malformed or out-of-range value, a missing
// shared or active-family key, or a descriptor type/dim that disagrees with the options is an
// InvalidArgument naming the key, and so is a version-3 key in a version-2 configuration. Keys of
// the other (inactive) families may be absent and then keep their defaults.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "base/status.h"
#include "featuredb/map_data.h"
#include "features/feature_extractor.h"

namespace helimap::features {

// The package form of `options` (which should pass Check()).
featuredb::FeatureConfig ToFeatureConfig(const FeatureExtractor::Options& options);

// Rebuilds the options stored by ToFeatureConfig(); see the header comment for the errors.
Expected<FeatureExtractor::Options> FromFeatureConfig(const featuredb::FeatureConfig& config);

// FromFeatureConfig() followed by the FeatureExtractor constructor: what the rover calls on a
// freshly opened package.
Expected<FeatureExtractor> MakeExtractorFromConfig(const featuredb::FeatureConfig& config);

// The package's descriptor element type for ours, and back (same three kinds).
featuredb::DescriptorType ToPackageDescriptorType(DescriptorType type);
DescriptorType FromPackageDescriptorType(featuredb::DescriptorType type);

}  // namespace helimap::features
