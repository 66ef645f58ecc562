#include "features/feature_config.h"

#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

#include "featuredb/package_reader.h"
#include "featuredb/package_writer.h"
#include "features/matcher.h"
#include "tests/features/test_images.h"

namespace helimap::features {
namespace {

using Options = FeatureExtractor::Options;

// Options with every field away from its default (values chosen to be exactly representable
// or not, to exercise the 17-digit formatting).
Options UnusualOptions(FeatureType type) {
  Options o;
  o.type = type;
  o.equalization = Equalization::kClahe;
  o.clahe.clip_limit = 3.3;
  o.clahe.tile_cols = 5;
  o.clahe.tile_rows = 7;
  o.surf.hessian_threshold = 1234.5678;
  o.surf.num_octaves = 3;
  o.surf.num_octave_layers = 2;
  o.surf.extended = true;
  o.surf.upright = true;
  o.surf.num_threads = 2;
  o.sift.num_octave_layers = 4;
  o.sift.contrast_threshold = 0.1 / 3.0;
  o.sift.edge_threshold = 12.25;
  o.sift.sigma = 1.4;
  o.sift.uint8_descriptors = true;
  o.orb.num_candidates = 777;
  o.orb.scale_factor = 1.3;
  o.orb.num_levels = 5;
  o.orb.edge_threshold = 15;
  o.orb.patch_size = 15;
  o.orb.fast_threshold = 9;
  o.orb.harris_score = false;
  o.akaze.upright = true;
  o.akaze.descriptor_size = 256;
  o.akaze.descriptor_channels = 2;
  o.akaze.threshold = 0.0007;
  o.akaze.num_octaves = 3;
  o.akaze.num_octave_layers = 3;
  o.akaze.diffusivity = 2;
  o.max_features = 321;
  o.selection = SpatialSelection::kAnms;
  o.grid_cols = 3;
  o.grid_rows = 9;
  o.anms_robustness = 0.85;
  return o;
}

// Every Options field compared, so that a field forgotten by the conversion fails here.
void ExpectSameOptions(const Options& a, const Options& b) {
  EXPECT_EQ(a.type, b.type);
  EXPECT_EQ(a.equalization, b.equalization);
  EXPECT_EQ(a.clahe.clip_limit, b.clahe.clip_limit);
  EXPECT_EQ(a.clahe.tile_cols, b.clahe.tile_cols);
  EXPECT_EQ(a.clahe.tile_rows, b.clahe.tile_rows);
  EXPECT_EQ(a.surf.hessian_threshold, b.surf.hessian_threshold);
  EXPECT_EQ(a.surf.num_octaves, b.surf.num_octaves);
  EXPECT_EQ(a.surf.num_octave_layers, b.surf.num_octave_layers);
  EXPECT_EQ(a.surf.extended, b.surf.extended);
  EXPECT_EQ(a.surf.upright, b.surf.upright);
  EXPECT_EQ(a.surf.num_threads, b.surf.num_threads);
  EXPECT_EQ(a.sift.num_octave_layers, b.sift.num_octave_layers);
  EXPECT_EQ(a.sift.contrast_threshold, b.sift.contrast_threshold);
  EXPECT_EQ(a.sift.edge_threshold, b.sift.edge_threshold);
  EXPECT_EQ(a.sift.sigma, b.sift.sigma);
  EXPECT_EQ(a.sift.uint8_descriptors, b.sift.uint8_descriptors);
  EXPECT_EQ(a.orb.num_candidates, b.orb.num_candidates);
  EXPECT_EQ(a.orb.scale_factor, b.orb.scale_factor);
  EXPECT_EQ(a.orb.num_levels, b.orb.num_levels);
  EXPECT_EQ(a.orb.edge_threshold, b.orb.edge_threshold);
  EXPECT_EQ(a.orb.patch_size, b.orb.patch_size);
  EXPECT_EQ(a.orb.fast_threshold, b.orb.fast_threshold);
  EXPECT_EQ(a.orb.harris_score, b.orb.harris_score);
  EXPECT_EQ(a.akaze.upright, b.akaze.upright);
  EXPECT_EQ(a.akaze.descriptor_size, b.akaze.descriptor_size);
  EXPECT_EQ(a.akaze.descriptor_channels, b.akaze.descriptor_channels);
  EXPECT_EQ(a.akaze.threshold, b.akaze.threshold);
  EXPECT_EQ(a.akaze.num_octaves, b.akaze.num_octaves);
  EXPECT_EQ(a.akaze.num_octave_layers, b.akaze.num_octave_layers);
  EXPECT_EQ(a.akaze.diffusivity, b.akaze.diffusivity);
  EXPECT_EQ(a.max_features, b.max_features);
  EXPECT_EQ(a.selection, b.selection);
  EXPECT_EQ(a.grid_cols, b.grid_cols);
  EXPECT_EQ(a.grid_rows, b.grid_rows);
  EXPECT_EQ(a.anms_robustness, b.anms_robustness);
}

bool SameFeatures(const ImageFeatures& a, const ImageFeatures& b) {
  if (a.keypoints.size() != b.keypoints.size()) return false;
  for (size_t i = 0; i < a.keypoints.size(); ++i) {
    if (std::memcmp(&a.keypoints[i], &b.keypoints[i], sizeof(cv::KeyPoint)) != 0) return false;
  }
  return a.descriptors.size() == b.descriptors.size() &&
         (a.descriptors.empty() || cv::norm(a.descriptors, b.descriptors, cv::NORM_INF) == 0.0);
}

TEST(FeatureConfig, EveryFieldRoundTripsForEveryType) {
  for (FeatureType type : {FeatureType::kSurf, FeatureType::kSift, FeatureType::kRootSift,
                           FeatureType::kOrb, FeatureType::kAkaze}) {
    SCOPED_TRACE(FeatureTypeName(type));
    for (const Options& original : {Options(), UnusualOptions(type)}) {
      Options o = original;
      o.type = type;
      if (type == FeatureType::kRootSift) o.sift.uint8_descriptors = false;
      ASSERT_TRUE(o.Check().ok()) << o.Check().ToString();
      const featuredb::FeatureConfig config = ToFeatureConfig(o);
      EXPECT_TRUE(config.Check().ok()) << config.Check().ToString();
      auto back = FromFeatureConfig(config);
      ASSERT_TRUE(back.ok()) << back.status().ToString();
      ExpectSameOptions(o, *back);
      EXPECT_EQ(ToFeatureConfig(*back), config);
    }
  }
}

TEST(FeatureConfig, RoundTripsThroughAPackageAndRebuildsAnIdenticalExtractor) {
  Options o;
  o.type = FeatureType::kSift;
  o.equalization = Equalization::kGlobalLuma;
  o.max_features = 300;
  o.selection = SpatialSelection::kGrid;
  o.grid_cols = 4;
  o.grid_rows = 3;
  o.sift.contrast_threshold = 0.03;
  const FeatureExtractor builder_side(o);
  const cv::Mat image = testing::TexturedImage(320, 240, 77);
  auto map_features = builder_side.Extract(image);
  ASSERT_TRUE(map_features.ok());

  // Package with the config and a tile holding a serialized index over the map descriptors.
  featuredb::MapPackage package;
  package.metadata.producer = "features test";
  package.feature_config = ToFeatureConfig(o);
  MatcherOptions mo;
  auto matcher = Matcher::Build(map_features->descriptors, map_features->info.type, mo);
  ASSERT_TRUE(matcher.ok());
  featuredb::MakeSingleTile(&package);
  package.tiles[0].index_kind = MatchAlgorithmName(mo.algorithm);
  package.tiles[0].index_blob = *matcher->SerializeIndex();
  auto bytes = featuredb::SerializePackage(package);
  ASSERT_TRUE(bytes.ok()) << bytes.status().ToString();
  auto reader = featuredb::PackageReader::OpenBuffer(*bytes, "test.hmap",
                                                     featuredb::PackageReader::Options());
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();

  // Rover side.
  auto rover_options = FromFeatureConfig(reader->feature_config());
  ASSERT_TRUE(rover_options.ok()) << rover_options.status().ToString();
  ExpectSameOptions(o, *rover_options);
  auto made = MakeExtractorFromConfig(reader->feature_config());
  ASSERT_TRUE(made.ok()) << made.status().ToString();
  ExpectSameOptions(o, made->options());
  const FeatureExtractor& rover_side = *made;
  auto rover_features = rover_side.Extract(image);
  ASSERT_TRUE(rover_features.ok());
  EXPECT_TRUE(SameFeatures(*map_features, *rover_features));

  auto tile = reader->Tile(0);
  ASSERT_TRUE(tile.ok()) << tile.status().ToString();
  auto kind = MatchAlgorithmFromName(std::string(tile->index_kind));
  ASSERT_TRUE(kind.ok());
  MatcherOptions rover_mo;
  rover_mo.algorithm = *kind;
  auto loaded = Matcher::Load(tile->index_blob.data(), tile->index_blob.size(),
                              map_features->descriptors, map_features->info.type, rover_mo);
  ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
  auto matches = loaded->Match(rover_features->descriptors);
  ASSERT_TRUE(matches.ok());
  // Identical images: every feature that passes the ratio test matches itself.
  ASSERT_GT(matches->size(), 100u);
  for (const cv::DMatch& m : *matches) {
    EXPECT_EQ(m.queryIdx, m.trainIdx);
    EXPECT_EQ(m.distance, 0.0f);
  }
}

featuredb::FeatureConfig GoodConfig() { return ToFeatureConfig(Options()); }

std::string ErrorOf(const featuredb::FeatureConfig& config) {
  auto r = FromFeatureConfig(config);
  return r.ok() ? std::string("OK") : r.status().message();
}

TEST(FeatureConfig, BadConfigsAreErrorsNamingTheKey) {
  featuredb::FeatureConfig c = GoodConfig();
  c.parameters.emplace_back("surf.hessian_treshold", "100");
  EXPECT_NE(ErrorOf(c).find("surf.hessian_treshold"), std::string::npos);

  c = GoodConfig();
  c.SetParameter("max_features", "12x");
  EXPECT_NE(ErrorOf(c).find("max_features"), std::string::npos);

  c = GoodConfig();
  c.SetParameter("max_features", "99999999999");
  EXPECT_NE(ErrorOf(c).find("max_features"), std::string::npos);

  c = GoodConfig();
  c.SetParameter("surf.hessian_threshold", "nan");
  EXPECT_NE(ErrorOf(c).find("surf.hessian_threshold"), std::string::npos);

  c = GoodConfig();
  c.SetParameter("surf.upright", "yes");
  EXPECT_NE(ErrorOf(c).find("surf.upright"), std::string::npos);

  c = GoodConfig();
  c.SetParameter("grid_cols", "0");  // Parses, fails Check().
  EXPECT_NE(ErrorOf(c).find("grid_cols"), std::string::npos);

  c = GoodConfig();
  c.SetParameter("selection", "random");
  EXPECT_NE(ErrorOf(c).find("selection"), std::string::npos);

  c = GoodConfig();
  c.parameters.emplace_back("max_features", "10");
  EXPECT_NE(ErrorOf(c).find("twice"), std::string::npos);

  c = GoodConfig();
  c.parameters.erase(c.parameters.begin() + 5);
  const std::string removed = GoodConfig().parameters[5].first;
  EXPECT_NE(ErrorOf(c).find(removed), std::string::npos) << removed;

  c = GoodConfig();
  c.SetParameter("config_version", "999");
  EXPECT_NE(ErrorOf(c).find("config_version"), std::string::npos);

  c = GoodConfig();
  c.extractor = "brisk";
  EXPECT_NE(ErrorOf(c).find("brisk"), std::string::npos);

  c = GoodConfig();
  c.equalization = "gamma";
  EXPECT_NE(ErrorOf(c).find("gamma"), std::string::npos);

  c = GoodConfig();
  c.descriptor_dim = 128;  // SURF default is 64.
  EXPECT_NE(ErrorOf(c).find("descriptor_dim"), std::string::npos);

  c = GoodConfig();
  c.descriptor_type = featuredb::DescriptorType::kUint8;
  EXPECT_NE(ErrorOf(c).find("descriptor_type"), std::string::npos);
}

TEST(FeatureConfig, InactiveFamilyKeysMayBeAbsentActiveOnesMayNot) {
  featuredb::FeatureConfig c = GoodConfig();  // SURF.
  std::vector<std::pair<std::string, std::string>> kept;
  for (const auto& kv : c.parameters) {
    if (kv.first.rfind("orb.", 0) != 0) kept.push_back(kv);
  }
  c.parameters = kept;
  EXPECT_EQ(ErrorOf(c), "OK");
  c.extractor = "orb";
  c.descriptor_type = featuredb::DescriptorType::kBinary;
  c.descriptor_dim = 256;
  EXPECT_NE(ErrorOf(c).find("orb."), std::string::npos);
  // Upper-case extractor names (as other tools may write them) are accepted.
  featuredb::FeatureConfig upper = GoodConfig();
  upper.extractor = "SURF";
  EXPECT_EQ(ErrorOf(upper), "OK");
}

}  // namespace
}  // namespace helimap::features
