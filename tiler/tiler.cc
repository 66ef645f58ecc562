#include "tiler/tiler.h"

#include <algorithm>
#include <cstring>
#include <map>
#include <sstream>
#include <unordered_map>

#include "base/logging.h"

namespace helimap::tiler {

using featuredb::DescriptorType;
using featuredb::Landmark;
using featuredb::MapImage;
using featuredb::MapPackage;
using featuredb::Tile;

const char* KeypointPolicyName(KeypointPolicy policy) {
  switch (policy) {
    case KeypointPolicy::kAll:
      return "all";
    case KeypointPolicy::kLandmarks:
      return "landmarks";
    case KeypointPolicy::kNone:
      return "none";
  }
  return "unknown";
}

Expected<KeypointPolicy> ParseKeypointPolicy(const std::string& name) {
  for (KeypointPolicy p :
       {KeypointPolicy::kAll, KeypointPolicy::kLandmarks, KeypointPolicy::kNone}) {
    if (name == KeypointPolicyName(p)) return p;
  }
  return Status::InvalidArgument("keypoint policy '" + name + "': expected all, landmarks or none");
}

Status TilerOptions::Check() const {
  if (!(tile_size_x_m >= 0) || !(tile_size_y_m >= 0)) {
    return Status::InvalidArgument("TilerOptions.tile_size_x_m/tile_size_y_m must be >= 0");
  }
  if (!(overlap_m >= 0)) return Status::InvalidArgument("TilerOptions.overlap_m must be >= 0");
  HELIMAP_RETURN_IF_ERROR(summarize.Check());
  HELIMAP_RETURN_IF_ERROR(codec.Check());
  HELIMAP_RETURN_IF_ERROR(index.Check());
  HELIMAP_RETURN_IF_ERROR(elevation.Check());
  return Status::Ok();
}

const Tile* CodebookTile(const MapPackage& package, const Tile& tile) {
  if (!tile.codebook.empty() || tile.descriptor_encoding.empty() ||
      tile.descriptor_encoding == "raw") {
    return &tile;
  }
  for (const Tile& t : package.tiles) {
    if (t.descriptor_encoding == tile.descriptor_encoding && !t.codebook.empty()) return &t;
  }
  return nullptr;
}

const Tile* FindTile(const MapPackage& package, const TileCoord& coord) {
  for (const Tile& t : package.tiles) {
    if (t.col == coord.first && t.row == coord.second) return &t;
  }
  return nullptr;
}

features::DescriptorType TileSearchType(const featuredb::FeatureConfig& config,
                                        const std::string& encoding) {
  if (encoding == "raw" || encoding.empty()) return ToFeaturesType(config.descriptor_type);
  const bool bytes = (encoding.size() >= 2 && encoding.substr(encoding.size() - 2) == "u8") ||
                     encoding.find("pq") != std::string::npos;
  return bytes ? features::DescriptorType::kUint8 : features::DescriptorType::kFloat32;
}

Expected<cv::Mat> TileSearchMatrix(const featuredb::FeatureConfig& config, const Tile& tile) {
  const features::DescriptorType type = TileSearchType(config, tile.descriptor_encoding);
  const size_t rows = tile.landmark_indices.size();
  if (rows == 0) return cv::Mat();
  const size_t bytes = tile.search_descriptors.size();
  const size_t elem = type == features::DescriptorType::kFloat32 ? 4 : 1;
  if (bytes % (rows * elem) != 0) {
    return Status::Corruption("tile (" + std::to_string(tile.col) + ", " +
                              std::to_string(tile.row) + "): " + std::to_string(bytes) +
                              " search descriptor bytes for " + std::to_string(rows) +
                              " landmarks");
  }
  const int cols = static_cast<int>(bytes / (rows * elem));
  cv::Mat m(static_cast<int>(rows), cols, elem == 4 ? CV_32F : CV_8U);
  std::memcpy(m.data, tile.search_descriptors.data(), bytes);
  return m;
}

Status EncodeAndIndexTile(const MapPackage& package, const DescriptorCodec& codec,
                          const TilerOptions& options, Tile* tile) {
  const featuredb::FeatureConfig& config = package.feature_config;
  const size_t row_bytes = config.DescriptorBytes();
  std::vector<uint8_t> rows(tile->landmark_indices.size() * row_bytes);
  for (size_t k = 0; k < tile->landmark_indices.size(); ++k) {
    const Landmark& l = package.landmarks[tile->landmark_indices[k]];
    std::memcpy(rows.data() + k * row_bytes, l.descriptor.data(), row_bytes);
  }
  tile->descriptor_encoding = codec.encoding();
  tile->codebook = codec.SerializeCodebook();
  cv::Mat search;
  if (codec.encoding() == "raw") {
    tile->search_descriptors = rows;
    search = DescriptorMatrix(config, rows.data(), tile->landmark_indices.size());
  } else {
    cv::Mat in = DescriptorMatrix(config, rows.data(), tile->landmark_indices.size());
    if (in.type() != CV_32F) in.convertTo(in, CV_32F);
    HELIMAP_ASSIGN_OR_RETURN(search, codec.Encode(in));
    tile->search_descriptors.assign(search.data, search.data + search.total() * search.elemSize());
  }
  tile->index_kind.clear();
  tile->index_blob.clear();
  if (codec.product_quantized()) {
    // PQ codes are searched exhaustively by ADC (features/pq_search.h): no index bytes.
    if (search.rows > 0) tile->index_kind = kPqAdcIndexKind;
    return Status::Ok();
  }
  if (!options.build_index || search.rows == 0) return Status::Ok();
  features::MatcherOptions mo = options.index;
  const features::DescriptorType type = TileSearchType(config, codec.encoding());
  if (type == features::DescriptorType::kBinary &&
      mo.algorithm == features::MatchAlgorithm::kFlannKdTree) {
    mo.algorithm = features::MatchAlgorithm::kFlannHierarchical;
  }
  HELIMAP_ASSIGN_OR_RETURN(features::Matcher matcher, features::Matcher::Build(search, type, mo));
  HELIMAP_ASSIGN_OR_RETURN(tile->index_blob, matcher.SerializeIndex());
  tile->index_kind = features::MatchAlgorithmName(mo.algorithm);
  return Status::Ok();
}

namespace {

void SetExtra(MapPackage* p, const std::string& key, const std::string& value) {
  for (auto& kv : p->metadata.extra) {
    if (kv.first == key) {
      kv.second = value;
      return;
    }
  }
  p->metadata.extra.emplace_back(key, value);
}

std::string Num(double v) {
  std::ostringstream s;
  s.precision(17);
  s << v;
  return s.str();
}

// Keeps landmarks[i] for keep[i] and rewrites tracks, keypoint landmark ids and image keypoints per
// `policy`. Returns old index -> new index (or -1).
std::vector<int64_t> CompactLandmarks(MapPackage* p, const std::vector<bool>& keep,
                                      KeypointPolicy policy) {
  std::vector<int64_t> remap(p->landmarks.size(), -1);
  std::vector<Landmark> kept;
  for (size_t i = 0; i < p->landmarks.size(); ++i) {
    if (!keep[i]) continue;
    remap[i] = static_cast<int64_t>(kept.size());
    kept.push_back(std::move(p->landmarks[i]));
  }
  p->landmarks = std::move(kept);
  std::unordered_map<uint64_t, size_t> kept_ids;
  for (size_t i = 0; i < p->landmarks.size(); ++i) kept_ids[p->landmarks[i].landmark_id] = i;
  const size_t row_bytes = p->feature_config.DescriptorBytes();
  std::unordered_map<uint32_t, std::vector<int64_t>> keypoint_remap;  // image id -> old -> new.
  for (MapImage& image : p->images) {
    for (auto& kp : image.keypoints) {
      if (kp.landmark_id != featuredb::kNoLandmark && !kept_ids.count(kp.landmark_id)) {
        kp.landmark_id = featuredb::kNoLandmark;
      }
    }
    if (policy == KeypointPolicy::kAll) continue;
    std::vector<int64_t>& map = keypoint_remap[image.image_id];
    map.assign(image.keypoints.size(), -1);
    std::vector<featuredb::Keypoint> kps;
    std::vector<uint8_t> desc;
    if (policy == KeypointPolicy::kLandmarks) {
      for (size_t k = 0; k < image.keypoints.size(); ++k) {
        if (image.keypoints[k].landmark_id == featuredb::kNoLandmark) continue;
        map[k] = static_cast<int64_t>(kps.size());
        kps.push_back(image.keypoints[k]);
        desc.insert(desc.end(), image.descriptors.begin() + k * row_bytes,
                    image.descriptors.begin() + (k + 1) * row_bytes);
      }
    }
    image.keypoints = std::move(kps);
    image.descriptors = std::move(desc);
  }
  for (Landmark& l : p->landmarks) {
    if (policy == KeypointPolicy::kAll) {
      continue;
    }
    if (policy == KeypointPolicy::kNone) {
      l.track.clear();
      continue;
    }
    std::vector<featuredb::TrackElement> track;
    for (const auto& e : l.track) {
      auto it = keypoint_remap.find(e.image_id);
      if (it == keypoint_remap.end() || e.keypoint_index >= it->second.size()) continue;
      const int64_t k = it->second[e.keypoint_index];
      if (k >= 0) track.push_back({e.image_id, static_cast<uint32_t>(k)});
    }
    l.track = std::move(track);
  }
  return remap;
}

}  // namespace

Expected<MapPackage> BuildTiledPackage(const MapPackage& input, const TilerOptions& options,
                                       TilerSummary* summary_out) {
  HELIMAP_RETURN_IF_ERROR(options.Check());
  TilerSummary summary;
  summary.input_landmarks = input.landmarks.size();
  MapPackage p = input;
  p.tiles.clear();
  p.metadata.producer = options.producer;

  std::unordered_map<uint32_t, size_t> image_index_by_id;
  for (size_t i = 0; i < p.images.size(); ++i) image_index_by_id[p.images[i].image_id] = i;

  // 1. Track filter and medoid descriptors.
  std::vector<bool> keep(p.landmarks.size(), true);
  for (size_t i = 0; i < p.landmarks.size(); ++i) {
    keep[i] = static_cast<int>(p.landmarks[i].track.size()) >= options.summarize.min_track_length;
  }
  summary.after_track_filter = static_cast<size_t>(std::count(keep.begin(), keep.end(), true));
  if (options.summarize.medoid_descriptor) {
    Progress progress("tiler: medoid descriptors", static_cast<long long>(p.landmarks.size()));
    for (size_t i = 0; i < p.landmarks.size(); ++i) {
      if (keep[i]) {
        HELIMAP_ASSIGN_OR_RETURN(p.landmarks[i].descriptor,
                                 TrackMedoid(input, input.landmarks[i], image_index_by_id,
                                             options.summarize.max_medoid_track));
      }
      if (i % 1024 == 0) progress.Update(static_cast<long long>(i));
    }
    progress.Update(static_cast<long long>(p.landmarks.size()));
  }

  // 2. Grid over the surviving landmarks.
  Box2 extent;
  for (size_t i = 0; i < p.landmarks.size(); ++i) {
    if (keep[i]) extent.Extend(p.landmarks[i].position[0], p.landmarks[i].position[1]);
  }
  if (extent.empty()) {
    return Status::FailedPrecondition("tiler: no landmark has a track of at least " +
                                      std::to_string(options.summarize.min_track_length) +
                                      " observations; lower --min-track");
  }
  double sx = options.tile_size_x_m, sy = options.tile_size_y_m;
  if (sx == 0 || sy == 0) {
    HELIMAP_ASSIGN_OR_RETURN(auto fp, MedianFootprintSize(input));
    if (sx == 0) sx = fp[0];
    if (sy == 0) sy = fp[1];
    if (!(sx > 0) || !(sy > 0)) {
      return Status::FailedPrecondition(
          "tiler: cannot derive the tile size from the image footprints; give --tile-size");
    }
    HLOG(INFO) << "tiler: tile size from the median image footprint: " << sx << " x " << sy << " m";
  }
  HELIMAP_ASSIGN_OR_RETURN(p.tile_grid, MakeTileGrid(extent, sx, sy));
  summary.grid = p.tile_grid;

  // 3. Assignment with overlap, then the cap.
  std::map<TileCoord, std::vector<uint32_t>> candidates;
  for (size_t i = 0; i < p.landmarks.size(); ++i) {
    if (!keep[i]) continue;
    for (const TileCoord& t : TilesHoldingPoint(p.tile_grid, p.landmarks[i].position[0],
                                                p.landmarks[i].position[1], options.overlap_m)) {
      candidates[t].push_back(static_cast<uint32_t>(i));
    }
  }
  std::vector<bool> held(p.landmarks.size(), false);
  for (auto& [coord, list] : candidates) {
    HELIMAP_ASSIGN_OR_RETURN(list, SelectTileLandmarks(p, list, options.summarize));
    for (uint32_t i : list) held[i] = true;
  }

  // Footprints are computed before keypoints are pruned (they use the observed landmarks).
  const double ground_z = MedianLandmarkHeight(input);
  std::vector<Box2> footprints(p.images.size());
  for (size_t i = 0; i < p.images.size(); ++i) {
    HELIMAP_ASSIGN_OR_RETURN(footprints[i], ImageFootprint(input, input.images[i], ground_z));
  }

  const std::vector<int64_t> remap = CompactLandmarks(&p, held, options.keypoints);
  summary.output_landmarks = p.landmarks.size();

  // 4./5. Tiles: landmarks, images, search data and indices.
  DescriptorCodec codec;
  if (!options.codec.is_raw()) {
    if (p.feature_config.descriptor_type == DescriptorType::kBinary) {
      return Status::InvalidArgument(
          "tiler: compression of binary descriptors is not supported; use --compress none");
    }
    cv::Mat all;
    {
      std::vector<uint8_t> rows;
      for (const Landmark& l : p.landmarks)
        rows.insert(rows.end(), l.descriptor.begin(), l.descriptor.end());
      all = DescriptorMatrix(p.feature_config, rows.data(), p.landmarks.size());
    }
    if (all.type() != CV_32F) all.convertTo(all, CV_32F);
    HELIMAP_ASSIGN_OR_RETURN(codec, DescriptorCodec::Train(all, options.codec));
  } else {
    HELIMAP_ASSIGN_OR_RETURN(codec, DescriptorCodec::Load("raw", nullptr, 0));
  }
  Progress progress("tiler: indexing tiles", static_cast<long long>(candidates.size()));
  for (const auto& [coord, list] : candidates) {
    Tile tile;
    tile.col = coord.first;
    tile.row = coord.second;
    for (uint32_t old : list) tile.landmark_indices.push_back(static_cast<uint32_t>(remap[old]));
    const Box2 bounds = TileBounds(p.tile_grid, tile.col, tile.row).Expanded(options.overlap_m);
    for (size_t i = 0; i < p.images.size(); ++i) {
      if (footprints[i].Intersects(bounds)) tile.image_ids.push_back(p.images[i].image_id);
    }
    HELIMAP_RETURN_IF_ERROR(EncodeAndIndexTile(p, codec, options, &tile));
    summary.landmark_references += tile.landmark_indices.size();
    summary.search_descriptor_bytes += tile.search_descriptors.size();
    summary.codebook_bytes += tile.codebook.size();
    summary.index_bytes += tile.index_blob.size();
    p.tiles.push_back(std::move(tile));
    progress.Increment();
  }
  if (options.shared_codebook) {
    for (size_t t = 1; t < p.tiles.size(); ++t) {
      summary.codebook_bytes -= p.tiles[t].codebook.size();
      p.tiles[t].codebook.clear();
    }
  }
  summary.tiles = p.tiles.size();
  summary.encoding = codec.encoding();

  // 6. Elevation.
  if (options.build_elevation) {
    HELIMAP_ASSIGN_OR_RETURN(p.elevation, BuildElevationModel(p.landmarks, options.elevation));
  }

  SetExtra(&p, "tiler.overlap_m", Num(options.overlap_m));
  SetExtra(&p, "tiler.encoding", codec.encoding());
  SetExtra(&p, "tiler.codebook", options.shared_codebook ? "shared" : "per_tile");
  SetExtra(&p, "tiler.min_track_length", std::to_string(options.summarize.min_track_length));
  SetExtra(&p, "tiler.max_landmarks_per_tile",
           std::to_string(options.summarize.max_landmarks_per_tile));
  SetExtra(&p, "tiler.keypoints", KeypointPolicyName(options.keypoints));
  HLOG(INFO) << "tiler: " << summary.tiles << " tiles (" << p.tile_grid.num_cols << " x "
             << p.tile_grid.num_rows << " grid of " << sx << " x " << sy << " m), "
             << summary.output_landmarks << "/" << summary.input_landmarks
             << " landmarks kept, encoding " << summary.encoding;
  if (summary_out != nullptr) *summary_out = summary;
  return p;
}

}  // namespace helimap::tiler
