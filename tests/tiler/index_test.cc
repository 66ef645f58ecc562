// Serialized per-tile indices give the same neighbours as freshly built ones, the codec round-trips
// through its codebook, and compression keeps most of the matching recall.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstring>

#include "featuredb/package_reader.h"
#include "featuredb/package_writer.h"
#include "features/descriptor_codec.h"
#include "features/matcher.h"
#include "features/pq_search.h"
#include "tests/tiler/synthetic_map.h"
#include "tiler/tiler.h"

namespace helimap::tiler {
namespace {

using featuredb::MapPackage;

std::string TempFile(const std::string& name) {
  return ::testing::TempDir() + "/tiler_index_" + std::to_string(getpid()) + "_" + name;
}

// Recall@1 of matching every track observation of a tile's landmarks against the tile (the
// correct landmark must be the nearest neighbour), over all tiles.
double TileRecall(const MapPackage& p) {
  size_t hits = 0, total = 0;
  std::unordered_map<uint32_t, size_t> image_index;
  for (size_t i = 0; i < p.images.size(); ++i) image_index[p.images[i].image_id] = i;
  for (const auto& tile : p.tiles) {
    auto train = TileSearchMatrix(p.feature_config, tile);
    EXPECT_TRUE(train.ok());
    auto codec =
        DescriptorCodec::Load(tile.descriptor_encoding, tile.codebook.data(), tile.codebook.size());
    EXPECT_TRUE(codec.ok()) << codec.status().ToString();
    features::MatcherOptions mo;
    auto m = features::Matcher::Load(
        tile.index_blob, *train, TileSearchType(p.feature_config, tile.descriptor_encoding), mo);
    EXPECT_TRUE(m.ok()) << m.status().ToString();
    cv::Mat queries(0, 64, CV_32F);
    std::vector<int> expected;
    for (size_t k = 0; k < tile.landmark_indices.size(); ++k) {
      for (const auto& e : p.landmarks[tile.landmark_indices[k]].track) {
        const auto& im = p.images[image_index[e.image_id]];
        cv::Mat row(1, 64, CV_32F);
        std::memcpy(row.data, im.descriptors.data() + e.keypoint_index * 256, 256);
        queries.push_back(row);
        expected.push_back(static_cast<int>(k));
      }
    }
    cv::Mat encoded = queries;
    if (codec->encoding() != "raw") encoded = *codec->Encode(queries);
    auto knn = m->KnnSearch(encoded, 1);
    EXPECT_TRUE(knn.ok());
    for (size_t q = 0; q < expected.size(); ++q) {
      hits += !(*knn)[q].empty() && (*knn)[q][0].train_index == expected[q];
      ++total;
    }
  }
  return total ? double(hits) / total : 0.0;
}

TEST(TilerIndex, SerializedIndicesGiveTheSameNeighboursAsFreshOnes) {
  testing::SyntheticMapOptions so;
  so.num_landmarks = 2000;
  const MapPackage in = testing::MakeSyntheticMap(so);
  for (const std::string compress : {"none", "pca24-u8"}) {
    TilerOptions o;
    o.codec = *ParseCompression(compress);
    o.keypoints = KeypointPolicy::kAll;
    auto tiled = BuildTiledPackage(in, o);
    ASSERT_TRUE(tiled.ok()) << tiled.status().ToString();
    const std::string path = TempFile(compress + ".hmap");
    ASSERT_TRUE(featuredb::WritePackage(*tiled, path).ok());
    auto reader = featuredb::PackageReader::Open(path);
    ASSERT_TRUE(reader.ok()) << reader.status().ToString();
    ASSERT_TRUE(reader->VerifyAll().ok());
    ASSERT_EQ(reader->num_tiles(), tiled->tiles.size());
    for (size_t t = 0; t < reader->num_tiles(); ++t) {
      auto view = reader->Tile(t);
      ASSERT_TRUE(view.ok());
      EXPECT_EQ(view->index_kind, "flann_kdtree");
      EXPECT_EQ(view->descriptor_encoding, compress == "none" ? "raw" : "pca24_u8");
      const auto type =
          TileSearchType(tiled->feature_config, std::string(view->descriptor_encoding));
      const int rows = static_cast<int>(view->landmark_indices.size());
      const int cols =
          static_cast<int>(view->search_descriptors.size() /
                           (rows * (type == features::DescriptorType::kFloat32 ? 4 : 1)));
      // Zero-copy wrap of the mapped bytes, as a rover does.
      const cv::Mat train(rows, cols, type == features::DescriptorType::kFloat32 ? CV_32F : CV_8U,
                          const_cast<uint8_t*>(view->search_descriptors.data()));
      features::MatcherOptions mo;
      auto loaded = features::Matcher::Load(view->index_blob.data(), view->index_blob.size(), train,
                                            type, mo);
      ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
      auto fresh = features::Matcher::Build(train, type, o.index);
      ASSERT_TRUE(fresh.ok());
      // Queries: the training rows perturbed.
      cv::Mat queries = train.clone();
      if (queries.type() == CV_32F) {
        cv::Mat noise(queries.size(), CV_32F);
        cv::randn(noise, 0, 0.02);
        queries += noise;
      }
      auto a = loaded->KnnSearch(queries, 3);
      auto b = fresh->KnnSearch(queries, 3);
      ASSERT_TRUE(a.ok() && b.ok());
      ASSERT_EQ(a->size(), b->size());
      for (size_t q = 0; q < a->size(); ++q) {
        ASSERT_EQ((*a)[q].size(), (*b)[q].size());
        for (size_t k = 0; k < (*a)[q].size(); ++k) {
          EXPECT_EQ((*a)[q][k].train_index, (*b)[q][k].train_index);
          EXPECT_EQ((*a)[q][k].distance, (*b)[q][k].distance);
        }
      }
    }
    std::remove(path.c_str());
  }
}

TEST(TilerIndex, CodecRoundTripsThroughItsCodebookAndRejectsCorruption) {
  cv::Mat samples(500, 64, CV_32F);
  cv::randn(samples, 0, 1);
  for (const std::string name : {"u8", "pca16", "pca16_u8"}) {
    auto options = ParseCompression(name);
    ASSERT_TRUE(options.ok());
    auto codec = DescriptorCodec::Train(samples, *options);
    ASSERT_TRUE(codec.ok()) << codec.status().ToString();
    EXPECT_EQ(codec->encoding(), name);
    const auto book = codec->SerializeCodebook();
    auto loaded = DescriptorCodec::Load(name, book.data(), book.size());
    ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
    const cv::Mat a = *codec->Encode(samples), b = *loaded->Encode(samples);
    EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
    EXPECT_EQ(a.cols, name == "u8" ? 64 : 16);
    auto corrupt = book;
    corrupt[20] ^= 1;
    EXPECT_EQ(DescriptorCodec::Load(name, corrupt.data(), corrupt.size()).status().code(),
              StatusCode::kCorruption);
    EXPECT_EQ(DescriptorCodec::Load(name, book.data(), book.size() - 1).status().code(),
              StatusCode::kCorruption);
  }
  EXPECT_FALSE(ParseCompression("pca").ok());
  EXPECT_FALSE(ParseCompression("zip").ok());
  EXPECT_EQ(ParseCompression("pca32-u8")->EncodingName(), "pca32_u8");
}

TEST(TilerIndex, CompressionKeepsMostOfTheRawRecall) {
  testing::SyntheticMapOptions so;
  so.num_landmarks = 2000;
  const MapPackage in = testing::MakeSyntheticMap(so);
  TilerOptions o;
  o.keypoints = KeypointPolicy::kAll;
  o.index.checks = 256;
  auto raw = BuildTiledPackage(in, o);
  ASSERT_TRUE(raw.ok());
  o.codec = *ParseCompression("pca24-u8");
  auto small = BuildTiledPackage(in, o);
  ASSERT_TRUE(small.ok());
  const double r_raw = TileRecall(*raw), r_small = TileRecall(*small);
  EXPECT_GT(r_raw, 0.9);
  EXPECT_GE(r_small, 0.95 * r_raw) << "raw " << r_raw << " pca24_u8 " << r_small;
  size_t raw_bytes = 0, small_bytes = 0;
  for (const auto& t : raw->tiles) raw_bytes += t.search_descriptors.size();
  for (const auto& t : small->tiles) small_bytes += t.search_descriptors.size();
  EXPECT_EQ(raw_bytes, small_bytes * 256 / 24);
}

// PQ tiles: M bytes per landmark, no index blob (index_kind "pq_adc"), the codebook in every tile,
// and ADC search over the mapped bytes finds a landmark from its track observations nearly as
// often as the raw kd-tree does.
TEST(TilerIndex, ProductQuantizedTilesAreSearchedByAdc) {
  testing::SyntheticMapOptions so;
  so.num_landmarks = 2000;
  const MapPackage in = testing::MakeSyntheticMap(so);
  TilerOptions o;
  o.keypoints = KeypointPolicy::kAll;
  o.index.checks = 256;
  auto raw = BuildTiledPackage(in, o);
  ASSERT_TRUE(raw.ok());
  o.codec = *ParseCompression("pca32-pq16");
  TilerSummary summary;
  auto pq = BuildTiledPackage(in, o, &summary);
  ASSERT_TRUE(pq.ok()) << pq.status().ToString();
  EXPECT_EQ(summary.encoding, "pca32_pq16");
  EXPECT_EQ(summary.index_bytes, 0u);
  EXPECT_EQ(summary.search_descriptor_bytes, 16 * summary.landmark_references);
  const std::string path = TempFile("pq.hmap");
  ASSERT_TRUE(featuredb::WritePackage(*pq, path).ok());
  auto reader = featuredb::PackageReader::Open(path);
  ASSERT_TRUE(reader.ok() && reader->VerifyAll().ok());
  std::unordered_map<uint32_t, size_t> image_index;
  for (size_t i = 0; i < in.images.size(); ++i) image_index[in.images[i].image_id] = i;
  size_t hits = 0, total = 0;
  for (size_t t = 0; t < reader->num_tiles(); ++t) {
    auto view = reader->Tile(t);
    ASSERT_TRUE(view.ok());
    EXPECT_EQ(view->index_kind, kPqAdcIndexKind);
    EXPECT_TRUE(view->index_blob.empty());
    EXPECT_EQ(TileSearchType(pq->feature_config, std::string(view->descriptor_encoding)),
              features::DescriptorType::kUint8);
    auto codec = DescriptorCodec::Load(std::string(view->descriptor_encoding),
                                       view->codebook.data(), view->codebook.size());
    ASSERT_TRUE(codec.ok()) << codec.status().ToString();
    auto searcher = features::PqSearcher::Create(*codec, view->search_descriptors.data(),
                                                 view->search_descriptors.size());
    ASSERT_TRUE(searcher.ok()) << searcher.status().ToString();
    ASSERT_EQ(static_cast<size_t>(searcher->size()), view->landmark_indices.size());
    cv::Mat queries(0, 64, CV_32F);
    std::vector<int> expected;
    for (size_t k = 0; k < view->landmark_indices.size(); ++k) {
      for (const auto& e : pq->landmarks[view->landmark_indices[k]].track) {
        const auto& im = pq->images[image_index[e.image_id]];
        cv::Mat row(1, 64, CV_32F);
        std::memcpy(row.data, im.descriptors.data() + e.keypoint_index * 256, 256);
        queries.push_back(row);
        expected.push_back(static_cast<int>(k));
      }
    }
    auto knn = searcher->KnnSearch(queries, 1);
    ASSERT_TRUE(knn.ok());
    for (size_t q = 0; q < expected.size(); ++q) {
      hits += (*knn)[q][0].train_index == expected[q];
      ++total;
    }
  }
  const double r_pq = double(hits) / total, r_raw = TileRecall(*raw);
  EXPECT_GE(r_pq, 0.95 * r_raw) << "raw " << r_raw << " pca32_pq16 " << r_pq;
  // PQ sub-quantizers that do not divide the PCA dimension are refused up front.
  o.codec = *ParseCompression("pca30-pq8");
  EXPECT_EQ(BuildTiledPackage(in, o).status().code(), StatusCode::kInvalidArgument);
  std::remove(path.c_str());
}

// A shared codebook: one copy in the first tile, identical codes, every tile resolves to it.
TEST(TilerIndex, SharedCodebookIsStoredOnceAndResolvedByEveryTile) {
  testing::SyntheticMapOptions so;
  so.num_landmarks = 1500;
  const MapPackage in = testing::MakeSyntheticMap(so);
  TilerOptions o;
  o.codec = *ParseCompression("pca32-pq16");
  TilerSummary per_tile, shared;
  auto a = BuildTiledPackage(in, o, &per_tile);
  o.shared_codebook = true;
  auto b = BuildTiledPackage(in, o, &shared);
  ASSERT_TRUE(a.ok() && b.ok());
  ASSERT_GT(b->tiles.size(), 2u);
  ASSERT_EQ(a->tiles.size(), b->tiles.size());
  EXPECT_EQ(shared.codebook_bytes, b->tiles[0].codebook.size());
  EXPECT_EQ(per_tile.codebook_bytes, a->tiles.size() * shared.codebook_bytes);
  for (size_t t = 0; t < b->tiles.size(); ++t) {
    EXPECT_EQ(b->tiles[t].search_descriptors, a->tiles[t].search_descriptors);
    EXPECT_EQ(b->tiles[t].codebook.empty(), t > 0);
    EXPECT_EQ(CodebookTile(*b, b->tiles[t]), &b->tiles[0]);
    EXPECT_EQ(CodebookTile(*a, a->tiles[t]), &a->tiles[t]);
  }
  bool found = false;
  for (const auto& kv : b->metadata.extra) {
    if (kv.first == "tiler.codebook") found = kv.second == "shared";
  }
  EXPECT_TRUE(found);
  // Without any codebook a PQ tile cannot be resolved.
  MapPackage broken = *b;
  broken.tiles[0].codebook.clear();
  EXPECT_EQ(CodebookTile(broken, broken.tiles[1]), nullptr);
}

}  // namespace
}  // namespace helimap::tiler
