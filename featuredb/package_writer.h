// Writing a MapPackage to one `.hmap` file (layout: docs/featuredb_format.md).
//
// The writer validates the package, streams it to a temporary file next to the target
// (base/file_util.h AtomicFileWriter), fsyncs and renames it over the target: an interrupted or
// failed write never damages an existing package. With a fixed package id and creation time the
// output is a pure function of the MapPackage (byte-identical across runs and machines), so that
// builds are reproducible.
#pragma once

#include <cstdint>
#include <string>

#include "base/file_util.h"
#include "base/status.h"
#include "featuredb/map_data.h"

namespace helimap {
namespace featuredb {

// Checks the cross-references and sizes of a package: unique camera/image/landmark ids; every image
// references an existing camera with the right number of parameters; descriptor byte counts match
// the feature configuration (images: keypoints*row bytes; landmarks: one row each); tracks
// reference existing images and keypoint indices whose landmark_id is the landmark's; keypoint
// landmark ids exist or are kNoLandmark; poses, positions and parameters are finite and
// quaternions unit (|q| within 1e-3 of 1); names of tile blobs fit 23 bytes; tiles are inside the
// grid, unique per (col, row) and reference existing landmark indices and image ids; the elevation
// grid has rows*cols heights; feature configuration and geo frame pass Check(). The message names
// the offending element.
Status ValidatePackage(const MapPackage& package);

// How WritePackage() writes.
struct WriteOptions {
  // The id stored in the file: 32 lowercase hex digits. Empty: use package.metadata.package_id if
  // it is non-empty and `fresh_package_id` is false, else draw a fresh random id.
  std::string package_id;
  // Ignore package.metadata.package_id and draw a new one when `package_id` is empty. A package
  // derived from another (e.g. tiled) is a new package and should get a new id.
  bool fresh_package_id = true;
  // Creation time stored in the file, seconds since 1970 UTC; < 0 means "now".
  int64_t creation_time_unix_s = -1;
  // When the package has no tiles, store a single tile covering everything (MakeSingleTile());
  // when false an untiled package is stored with zero tiles.
  bool add_single_tile_if_untiled = true;
  // Test hook passed to the AtomicFileWriter: simulates a disk failure after N bytes.
  AtomicFileWriter::FaultInjector fault_injector;

  // Rejects a package_id that is not 32 lowercase hex digits (when non-empty).
  Status Check() const;
};

// What WritePackage() wrote.
struct WriteSummary {
  std::string package_id;            // The id stored.
  int64_t creation_time_unix_s = 0;  // The creation time stored.
  uint64_t file_size = 0;            // Bytes of the file.
};

// Validates `package` (ValidatePackage()) and writes it to `path` atomically. On any error the file
// at `path`, if there was one, is unchanged and no temporary is left behind.
Expected<WriteSummary> WritePackage(const MapPackage& package, const std::string& path,
                                    const WriteOptions& options = WriteOptions());

// Serializes `package` into memory exactly as WritePackage() would write it (tests, fuzzing seeds).
Expected<std::string> SerializePackage(const MapPackage& package,
                                       const WriteOptions& options = WriteOptions());

// A fresh random package id: 32 lowercase hex digits from std::random_device.
std::string NewPackageId();

}  // namespace featuredb
}  // namespace helimap
