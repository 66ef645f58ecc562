// The map builder's per-image feature file (work/features/NNNNNN.hfeat): the extractor's full
// keypoints and descriptors, kept between stages so that matching and the package use exactly what
// was extracted (COLMAP's database holds only x, y, scale, orientation and uint8 descriptors).
//
// Layout (little-endian):
//   char[8]  magic "HMBFEAT1"
//   uint32   version (1)
//   uint32   num_keypoints N
//   uint32   descriptor type (features::DescriptorType as int), uint32 descriptor dim,
//   uint32   bytes per descriptor row B, uint32 descriptor matrix columns
//   uint64   XXH3-64 of everything after this field
//   N x { float x, y, size, angle, response; int32 octave, class_id }   (OpenCV pixel convention)
//   N x B descriptor bytes
// The reader verifies magic, version, sizes and the checksum before it trusts a count.
#pragma once

#include <string>

#include "base/status.h"
#include "features/feature_extractor.h"

namespace helimap {
namespace mapbuilder {

// Writes `features` to `path` atomically.
Status WriteFeatureFile(const std::string& path, const features::ImageFeatures& features);

// Reads a file written by WriteFeatureFile(); Corruption naming the file on any inconsistency.
Expected<features::ImageFeatures> ReadFeatureFile(const std::string& path);

}  // namespace mapbuilder
}  // namespace helimap
