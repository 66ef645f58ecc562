// Views of a map package for people and other tools: a JSON summary (`featuredb info --json`),
// the landmarks as a PLY point cloud (MeshLab, CloudCompare) and the whole model as a COLMAP 3.8
// text model (cameras.txt, images.txt, points3D.txt) that `colmap model_converter` and the COLMAP
// GUI open. Part of helimap_featuredb_export, which adds nlohmann_json and colmap_io's model
// library to the minimal helimap_featuredb; the rover does not need it.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "base/status.h"
#include "colmap_io/model.h"
#include "featuredb/package_reader.h"

namespace helimap {
namespace featuredb {

// Counts, extent, geo frame, feature configuration, tile grid and per-tile counts, and the size
// of every section. Reads only the header, the metadata and the tile records (no landmarks).
Expected<nlohmann::json> PackageSummaryJson(const PackageReader& reader);

// The same as human-readable text, one fact per line.
Expected<std::string> PackageSummaryText(const PackageReader& reader);

// Converts the package to a COLMAP reconstruction: cameras as they are, images with their
// keypoints as points2D (x, y in COLMAP's pixel convention, as stored) and landmark ids as
// point3D ids, landmarks as points3D with their tracks. InvalidArgument when a landmark id does not
// fit COLMAP's non-negative int64.
Expected<colmap::Reconstruction> ToColmapReconstruction(const PackageReader& reader);

// Writes `dir`/landmarks.ply: binary little-endian PLY, one vertex per landmark with float x, y, z
// (map frame, metres), uchar red, green, blue, and float error (mean reprojection error, px).
Status ExportPly(const PackageReader& reader, const std::string& dir);

// Writes cameras.txt, images.txt and points3D.txt into `dir` (colmap::WriteTextModel()).
Status ExportColmapText(const PackageReader& reader, const std::string& dir);

// Writes `dir`/summary.json: PackageSummaryJson() plus the list of images (id, name, camera,
// pose, centre in the map frame, keypoint count, capture time and GPS prior when known).
Status ExportJson(const PackageReader& reader, const std::string& dir);

}  // namespace featuredb
}  // namespace helimap
