// Package size per landmark and per square metre for tiler settings (summarization, compression,
// index trees), with the matching recall each keeps: recall@1 of every track observation of a
// tile's landmarks against that tile's index (a proxy of localization recall until the localizer's
// matching stage exists). Synthetic map (tests/tiler/synthetic_map.h). Run by hand:
//   build-tiler/bin/tiler_size_bench [num_landmarks]
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <optional>
#include <unordered_map>

#include "base/logging.h"
#include "featuredb/package_writer.h"
#include "features/matcher.h"
#include "features/pq_search.h"
#include "tests/tiler/synthetic_map.h"
#include "tiler/tiler.h"

using namespace helimap;
using namespace helimap::tiler;

namespace {
double Recall(const featuredb::MapPackage& p, const featuredb::MapPackage& source) {
  std::unordered_map<uint32_t, size_t> image_index;
  for (size_t i = 0; i < source.images.size(); ++i) image_index[source.images[i].image_id] = i;
  std::unordered_map<uint64_t, size_t> src_landmark;
  for (size_t i = 0; i < source.landmarks.size(); ++i)
    src_landmark[source.landmarks[i].landmark_id] = i;
  size_t hits = 0, total = 0;
  for (const auto& tile : p.tiles) {
    auto train = TileSearchMatrix(p.feature_config, tile);
    const featuredb::Tile* book = CodebookTile(p, tile);
    if (book == nullptr) return -1;
    auto codec = DescriptorCodec::Load(tile.descriptor_encoding, book->codebook.data(),
                                       book->codebook.size());
    if (!train.ok() || !codec.ok()) return -1;
    std::optional<features::PqSearcher> pq;
    std::optional<features::Matcher> m;
    if (codec->product_quantized()) {
      auto s = features::PqSearcher::Create(*codec, tile.search_descriptors.data(),
                                            tile.search_descriptors.size());
      if (!s.ok()) return -1;
      pq = *s;
    } else {
      features::MatcherOptions mo;
      mo.checks = 128;
      auto loaded = features::Matcher::Load(
          tile.index_blob, *train, TileSearchType(p.feature_config, tile.descriptor_encoding), mo);
      if (!loaded.ok()) return -1;
      m = *loaded;
    }
    cv::Mat q(0, 64, CV_32F);
    std::vector<int> expect;
    for (size_t k = 0; k < tile.landmark_indices.size(); ++k) {
      const auto& src =
          source.landmarks[src_landmark[p.landmarks[tile.landmark_indices[k]].landmark_id]];
      for (const auto& e : src.track) {
        const auto& im = source.images[image_index[e.image_id]];
        cv::Mat row(1, 64, CV_32F);
        std::memcpy(row.data, im.descriptors.data() + e.keypoint_index * 256, 256);
        q.push_back(row);
        expect.push_back(static_cast<int>(k));
      }
    }
    auto knn = pq ? pq->KnnSearch(q, 1)
                  : m->KnnSearch(codec->encoding() == "raw" ? q : *codec->Encode(q), 1);
    for (size_t i = 0; i < expect.size(); ++i) {
      hits += !(*knn)[i].empty() && (*knn)[i][0].train_index == expect[i];
    }
    total += expect.size();
  }
  return total ? double(hits) / total : 0;
}
}  // namespace

int main(int argc, char** argv) {
  SetMinLogLevel(LogLevel::kWarning);
  testing::SyntheticMapOptions so;
  so.num_landmarks = argc > 1 ? std::atoi(argv[1]) : 6000;
  const featuredb::MapPackage in = testing::MakeSyntheticMap(so);
  auto input_size = featuredb::SerializePackage(in);
  const double area = so.width_m * so.height_m;
  std::printf("input: %zu landmarks, %zu images, %.0f m^2, %zu bytes (%.0f B/landmark)\n",
              in.landmarks.size(), in.images.size(), area, input_size->size(),
              double(input_size->size()) / in.landmarks.size());
  std::printf("%-28s %7s %9s %10s %10s %9s %8s\n", "setting", "lmks", "file B/lm", "search B/lm",
              "file B/m2", "index B/lm", "recall");
  struct Setting {
    const char* name;
    const char* compress;
    int min_track, cap, trees;
    tiler::KeypointPolicy kp;
    bool shared_codebook = false;
  };
  const Setting settings[] = {
      {"raw, all keypoints", "none", 0, 0, 4, KeypointPolicy::kAll},
      {"raw, landmark keypoints", "none", 2, 0, 4, KeypointPolicy::kLandmarks},
      {"raw, no keypoints", "none", 2, 0, 4, KeypointPolicy::kNone},
      {"min track 6", "none", 6, 0, 4, KeypointPolicy::kNone},
      {"cap 300/tile", "none", 2, 300, 4, KeypointPolicy::kNone},
      {"u8", "u8", 2, 0, 4, KeypointPolicy::kNone},
      {"pca32", "pca32", 2, 0, 4, KeypointPolicy::kNone},
      {"pca32-u8", "pca32-u8", 2, 0, 4, KeypointPolicy::kNone},
      {"pca24-u8", "pca24-u8", 2, 0, 4, KeypointPolicy::kNone},
      {"pca24-u8, 1 tree", "pca24-u8", 2, 0, 1, KeypointPolicy::kNone},
      {"pca16-u8, 1 tree", "pca16-u8", 2, 0, 1, KeypointPolicy::kNone},
      {"pq16 (adc)", "pq16", 2, 0, 1, KeypointPolicy::kNone},
      {"pca32-pq16 (adc)", "pca32-pq16", 2, 0, 1, KeypointPolicy::kNone},
      {"pca32-pq8 (adc)", "pca32-pq8", 2, 0, 1, KeypointPolicy::kNone},
      {"pca32-pq16, shared codebook", "pca32-pq16", 2, 0, 1, KeypointPolicy::kNone, true},
      {"pca32-pq8, shared codebook", "pca32-pq8", 2, 0, 1, KeypointPolicy::kNone, true},
  };
  double raw_recall = 0;
  for (const Setting& s : settings) {
    TilerOptions o;
    o.codec = *ParseCompression(s.compress);
    o.summarize.min_track_length = s.min_track;
    o.summarize.max_landmarks_per_tile = s.cap;
    o.index.num_trees = s.trees;
    o.keypoints = s.kp;
    o.shared_codebook = s.shared_codebook;
    TilerSummary sum;
    auto t = BuildTiledPackage(in, o, &sum);
    if (!t.ok()) {
      std::fprintf(stderr, "%s: %s\n", s.name, t.status().ToString().c_str());
      return 1;
    }
    auto bytes = featuredb::SerializePackage(*t);
    const double refs = double(sum.landmark_references);
    const double search =
        double(sum.search_descriptor_bytes + sum.codebook_bytes + sum.index_bytes);
    const double recall = Recall(*t, in);
    if (raw_recall == 0) raw_recall = recall;
    std::printf("%-28s %7zu %9.0f %10.1f %10.0f %9.1f %7.3f (%.1f%% of raw)\n", s.name,
                sum.output_landmarks, double(bytes->size()) / sum.output_landmarks, search / refs,
                double(bytes->size()) / area, sum.index_bytes / refs, recall,
                100 * recall / raw_recall);
  }
  std::printf(
      "search B/lm = (search descriptors + codebooks + index blobs) / landmark references "
      "(a landmark in the overlap counts once per tile)\n");
  return 0;
}
