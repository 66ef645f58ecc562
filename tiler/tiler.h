// The tiler: turns a copter-generated map package into a tiled package that a rover loads tile by
// tile. See docs/tiler.md for the options, the per-tile data and the extract workflow.
//
// BuildTiledPackage() runs, in order:
//   1. landmark summarization (summarize.h): track-length filter and medoid descriptors;
//   2. the tile grid (tiling.h) over the landmarks' x/y extent, with tiles of the given size or,
//      when the size is 0, of the median aerial image footprint;
//   3. landmark assignment with the overlap margin, then the per-tile cap; landmarks held by no
//      tile are dropped from the package, keypoints follow the KeypointPolicy;
//   4. the images whose ground footprint touches each tile;
//   5. per tile: search descriptors in the chosen encoding (descriptor_codec.h; codebook trained
//      once on all kept landmark descriptors and stored in every tile so that a tile is
//      self-contained) and a prebuilt features::Matcher index serialized into Tile::index_blob;
//   6. the elevation model (elevation.h) stored in the package.
// The orthomosaic and the per-tile orthophoto patches are a separate step (orthomosaic.h).
//
// Tile contract for the localizer (also in docs/tiler.md): row i of Tile::search_descriptors is
// the encoded descriptor of landmark Tile::landmark_indices[i]; Tile::index_kind is a
// features::MatchAlgorithmName() and Tile::index_blob a features::Matcher::SerializeIndex() blob
// over exactly those rows (CV_32F rows for float encodings, CV_8U for u8 and binary ones). The
// metadata entries "tiler.overlap_m" and "tiler.encoding" record the overlap and encoding, and
// "tiler.codebook" is "per_tile" or "shared" (TilerOptions::shared_codebook). PQ tiles
// ("pq<M>", "pca<D>_pq<M>") have index_kind "pq_adc" and no index blob: their codes are searched by
// features::PqSearcher.
#pragma once

#include <cstdint>
#include <string>

#include "base/status.h"
#include "featuredb/map_data.h"
#include "features/descriptor_codec.h"
#include "features/matcher.h"
#include "tiler/elevation.h"
#include "tiler/summarize.h"
#include "tiler/tiling.h"

namespace helimap::tiler {

// Tile::index_kind of PQ tiles: no index blob, the codes are searched by asymmetric distance
// computation (features::PqSearcher over the tile's codebook and search_descriptors).
inline constexpr char kPqAdcIndexKind[] = "pq_adc";

// The descriptor codec lives in features/ so that the rover can decode tiles without the tiler.
using features::CodecOptions;
using features::DescriptorCodec;
using features::ParseCompression;

// Which image keypoints the tiled package keeps.
enum class KeypointPolicy {
  kAll,        // Every keypoint and descriptor (dropped landmarks' keypoints become unassigned).
  kLandmarks,  // Only keypoints that observe a kept landmark, with their descriptors.
  kNone,       // No keypoints; landmark tracks are emptied (poses and names stay).
};
// "all" | "landmarks" | "none".
const char* KeypointPolicyName(KeypointPolicy policy);
Expected<KeypointPolicy> ParseKeypointPolicy(const std::string& name);

struct TilerOptions {
  double tile_size_x_m = 10.0;  // Tile extent along x, metres; 0 = median image footprint width.
  double tile_size_y_m = 10.0;  // Tile extent along y, metres; 0 = median image footprint height.
  double overlap_m = 2.0;       // Margin around each tile's core whose landmarks it also holds, m.
  SummarizeOptions summarize;   // Track filter, medoids, cap per tile.
  CodecOptions codec;           // Search-descriptor compression (default raw).
  // Store the codebook (one codec is trained for the whole package) in the first tile only; the
  // other tiles of the same encoding carry an empty codebook and use that one (CodebookTile()).
  // Saves (tiles - 1) x codebook bytes, e.g. 41 KB per tile for pca32_pq16, at the price of tiles
  // that are not self-contained (extracts copy the codebook into their first tile).
  bool shared_codebook = false;
  bool build_index = true;         // Serialize a prebuilt nearest-neighbour index into each tile.
  features::MatcherOptions index;  // Index structure and build parameters (search fields unused).
  KeypointPolicy keypoints = KeypointPolicy::kLandmarks;  // Image keypoints kept.
  bool build_elevation = true;                            // Store a DEM built from the landmarks.
  ElevationOptions elevation;                             // DEM options.
  std::string producer = "helimap tiler";                 // Stored in PackageMetadata::producer.

  // Rejects negative sizes or overlap and invalid nested options; names the field.
  Status Check() const;
};

// Figures of a BuildTiledPackage() run.
struct TilerSummary {
  size_t input_landmarks = 0;      // Landmarks of the input package.
  size_t after_track_filter = 0;   // ... with at least min_track_length observations.
  size_t output_landmarks = 0;     // ... held by at least one tile after the cap.
  size_t tiles = 0;                // Non-empty tiles written.
  size_t landmark_references = 0;  // Sum over tiles of their landmark counts (>= output, overlap).
  uint64_t search_descriptor_bytes = 0;  // Sum of Tile::search_descriptors sizes.
  uint64_t codebook_bytes = 0;           // Sum of Tile::codebook sizes.
  uint64_t index_bytes = 0;              // Sum of Tile::index_blob sizes.
  featuredb::TileGrid grid;              // The grid used.
  std::string encoding;                  // Descriptor encoding of the tiles.
};

// Builds the tiled package from `input` (which must pass featuredb::ValidatePackage()).
// FailedPrecondition when no landmark survives the filters.
Expected<featuredb::MapPackage> BuildTiledPackage(const featuredb::MapPackage& input,
                                                  const TilerOptions& options,
                                                  TilerSummary* summary = nullptr);

// The tile whose codebook `tile` uses: `tile` itself when its codebook is non-empty or its
// encoding needs none ("raw"/empty), else the first tile of `package` with the same encoding and a
// codebook (shared_codebook); nullptr when there is none (a damaged package).
const featuredb::Tile* CodebookTile(const featuredb::MapPackage& package,
                                    const featuredb::Tile& tile);

// The tile of `package` at (col, row), or nullptr when the package has no such tile.
const featuredb::Tile* FindTile(const featuredb::MapPackage& package, const TileCoord& coord);

// Encodes and indexes the landmarks of `tile` (its landmark_indices into package.landmarks) with
// `codec` and `options`: fills search_descriptors, codebook, descriptor_encoding and, when
// options.build_index, index_kind and index_blob.
Status EncodeAndIndexTile(const featuredb::MapPackage& package, const DescriptorCodec& codec,
                          const TilerOptions& options, featuredb::Tile* tile);

// The matrix a localizer wraps around a tile's search descriptors: CV_32F rows for float
// encodings (raw float32, "pca<D>"), CV_8U for quantized and raw uint8/binary ones.
Expected<cv::Mat> TileSearchMatrix(const featuredb::FeatureConfig& config,
                                   const featuredb::Tile& tile);

// The features-library descriptor type of a tile's search descriptors.
features::DescriptorType TileSearchType(const featuredb::FeatureConfig& config,
                                        const std::string& encoding);

}  // namespace helimap::tiler
