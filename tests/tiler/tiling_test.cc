#include "tiler/tiling.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <set>
#include <unordered_map>

#include "featuredb/package_writer.h"
#include "tests/tiler/synthetic_map.h"
#include "tiler/orthomosaic.h"
#include "tiler/tiler.h"

namespace helimap::tiler {
namespace {

using featuredb::MapPackage;

TEST(Tiler, DefaultOptionsPassCheck) {
  EXPECT_TRUE(TilerOptions().Check().ok());
  EXPECT_TRUE(SummarizeOptions().Check().ok());
  EXPECT_TRUE(CodecOptions().Check().ok());
  EXPECT_TRUE(ElevationOptions().Check().ok());
  EXPECT_TRUE(OrthoOptions().Check().ok());
  TilerOptions bad;
  bad.overlap_m = -1;
  EXPECT_NE(bad.Check().message().find("overlap_m"), std::string::npos);
  SummarizeOptions s;
  s.distinctiveness_weight = 2;
  EXPECT_NE(s.Check().message().find("distinctiveness_weight"), std::string::npos);
}

TEST(Tiler, QueryPositionMapsToTheTileWhoseCoreContainsIt) {
  auto grid = MakeTileGrid(Box2{-3, 2, 27, 19}, 10, 5);
  ASSERT_TRUE(grid.ok());
  EXPECT_EQ(grid->num_cols, 4u);  // floor(30 / 10) + 1: the max edge lies inside a core.
  EXPECT_EQ(grid->num_rows, 4u);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> ux(-3, 27), uy(2, 19);
  for (int i = 0; i < 2000; ++i) {
    const double x = ux(rng), y = uy(rng);
    auto t = TileOfPoint(*grid, x, y);
    ASSERT_TRUE(t.has_value());
    const Box2 b = TileBounds(*grid, t->first, t->second);
    EXPECT_TRUE(x >= b.min_x && x < b.max_x && y >= b.min_y && y < b.max_y);
  }
  // Edges are half-open: x = 7 (= -3 + 10) belongs to column 1.
  EXPECT_EQ(TileOfPoint(*grid, 7.0, 2.0)->first, 1u);
  EXPECT_EQ(TileOfPoint(*grid, 27.0, 19.0), std::make_optional(TileCoord{3u, 3u}));
  EXPECT_FALSE(TileOfPoint(*grid, -3.0001, 5).has_value());
  EXPECT_FALSE(TileOfPoint(*grid, 5, 22.01).has_value());
  EXPECT_FALSE(MakeTileGrid(Box2(), 10, 10).ok());
  EXPECT_FALSE(MakeTileGrid(Box2{0, 0, 1, 1}, 0, 10).ok());
}

TEST(Tiler, EveryLandmarkLandsInExactlyTheTilesWhoseBoundsContainIt) {
  const MapPackage in = testing::MakeSyntheticMap();
  TilerOptions o;
  o.tile_size_x_m = 10;
  o.tile_size_y_m = 8;
  o.overlap_m = 2;
  o.summarize.min_track_length = 10;
  TilerSummary summary;
  auto out = BuildTiledPackage(in, o, &summary);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  ASSERT_TRUE(featuredb::ValidatePackage(*out).ok()) << featuredb::ValidatePackage(*out).ToString();
  // Every input landmark with a long enough track survives (no cap).
  size_t expected = 0;
  std::set<uint64_t> out_ids;
  for (const auto& l : out->landmarks) out_ids.insert(l.landmark_id);
  for (const auto& l : in.landmarks) {
    if (l.track.size() >= 10) {
      ++expected;
      EXPECT_TRUE(out_ids.count(l.landmark_id)) << l.landmark_id;
    } else {
      EXPECT_FALSE(out_ids.count(l.landmark_id)) << l.landmark_id;
    }
  }
  EXPECT_EQ(out->landmarks.size(), expected);
  EXPECT_EQ(summary.output_landmarks, expected);
  EXPECT_LT(expected, in.landmarks.size());  // Some landmarks were seen once: the filter matters.
  // Membership is exactly "inside the core expanded by the overlap".
  std::set<std::pair<uint32_t, uint32_t>> coords;
  size_t references = 0;
  for (const auto& tile : out->tiles) {
    EXPECT_TRUE(coords.insert({tile.col, tile.row}).second);
    const Box2 bounds = TileBounds(out->tile_grid, tile.col, tile.row).Expanded(o.overlap_m);
    std::set<uint32_t> held(tile.landmark_indices.begin(), tile.landmark_indices.end());
    for (uint32_t i = 0; i < out->landmarks.size(); ++i) {
      const auto& p = out->landmarks[i].position;
      EXPECT_EQ(held.count(i) == 1, bounds.Contains(p[0], p[1]))
          << "tile (" << tile.col << "," << tile.row << ") landmark " << i;
    }
    references += tile.landmark_indices.size();
  }
  EXPECT_GT(references, out->landmarks.size());  // The overlap duplicates edge landmarks.
  // A landmark's own core tile holds it and is in the package.
  for (const auto& l : out->landmarks) {
    auto t = TileOfPoint(out->tile_grid, l.position[0], l.position[1]);
    ASSERT_TRUE(t.has_value());
    ASSERT_NE(FindTile(*out, *t), nullptr);
  }
}

TEST(Tiler, TilesListEveryImageThatObservesTheirLandmarks) {
  const MapPackage in = testing::MakeSyntheticMap();
  TilerOptions o;
  auto out = BuildTiledPackage(in, o);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  for (const auto& tile : out->tiles) {
    std::set<uint32_t> ids(tile.image_ids.begin(), tile.image_ids.end());
    EXPECT_LT(ids.size(), out->images.size());  // Not every image touches every tile.
    for (uint32_t i : tile.landmark_indices) {
      for (const auto& e : out->landmarks[i].track) EXPECT_TRUE(ids.count(e.image_id));
    }
  }
}

TEST(Tiler, KeypointPoliciesKeepConsistentTracks) {
  const MapPackage in = testing::MakeSyntheticMap();
  for (KeypointPolicy policy :
       {KeypointPolicy::kAll, KeypointPolicy::kLandmarks, KeypointPolicy::kNone}) {
    TilerOptions o;
    o.keypoints = policy;
    o.summarize.max_landmarks_per_tile = 100;
    auto out = BuildTiledPackage(in, o);
    ASSERT_TRUE(out.ok()) << out.status().ToString();
    EXPECT_TRUE(featuredb::ValidatePackage(*out).ok())
        << KeypointPolicyName(policy) << ": " << featuredb::ValidatePackage(*out).ToString();
    size_t keypoints = 0;
    for (const auto& im : out->images) keypoints += im.keypoints.size();
    size_t in_keypoints = 0;
    for (const auto& im : in.images) in_keypoints += im.keypoints.size();
    if (policy == KeypointPolicy::kAll) {
      EXPECT_EQ(keypoints, in_keypoints);
    }
    if (policy == KeypointPolicy::kLandmarks) {
      EXPECT_LT(keypoints, in_keypoints);
    }
    if (policy == KeypointPolicy::kNone) {
      EXPECT_EQ(keypoints, 0u);
    }
  }
}

TEST(Tiler, CapKeepsTheMostObservedLandmarksWhenDistinctivenessIsOff) {
  const MapPackage in = testing::MakeSyntheticMap();
  TilerOptions o;
  o.summarize.max_landmarks_per_tile = 50;
  o.summarize.distinctiveness_weight = 0.0;
  o.overlap_m = 0;
  auto out = BuildTiledPackage(in, o);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  std::unordered_map<uint64_t, size_t> in_track;
  for (const auto& l : in.landmarks) in_track[l.landmark_id] = l.track.size();
  for (const auto& tile : out->tiles) {
    EXPECT_LE(tile.landmark_indices.size(), 50u);
    size_t min_kept = 1 << 30;
    std::set<uint64_t> kept;
    for (uint32_t i : tile.landmark_indices) {
      kept.insert(out->landmarks[i].landmark_id);
      min_kept = std::min(min_kept, in_track[out->landmarks[i].landmark_id]);
    }
    // No dropped landmark of this tile's core had a longer track than the shortest kept one.
    const Box2 core = TileBounds(out->tile_grid, tile.col, tile.row);
    for (const auto& l : in.landmarks) {
      if (l.track.size() < 2 || kept.count(l.landmark_id)) continue;
      const bool inside = l.position[0] >= core.min_x && l.position[0] < core.max_x &&
                          l.position[1] >= core.min_y && l.position[1] < core.max_y;
      if (inside && tile.landmark_indices.size() == 50) {
        EXPECT_LE(l.track.size(), min_kept);
      }
    }
  }
}

TEST(Tiler, MedoidIsTheTrackDescriptorWithSmallestSummedDistance) {
  const MapPackage in = testing::MakeSyntheticMap();
  std::unordered_map<uint32_t, size_t> index;
  for (size_t i = 0; i < in.images.size(); ++i) index[in.images[i].image_id] = i;
  int checked = 0;
  for (const auto& l : in.landmarks) {
    if (l.track.size() < 3) continue;
    auto m = TrackMedoid(in, l, index, 64);
    ASSERT_TRUE(m.ok());
    double best = 1e30;
    std::vector<uint8_t> expect;
    for (const auto& a : l.track) {
      const auto& ia = in.images[index[a.image_id]];
      const uint8_t* ra = ia.descriptors.data() + a.keypoint_index * 256;
      double s = 0;
      for (const auto& b : l.track) {
        const auto& ib = in.images[index[b.image_id]];
        s += DescriptorDistance(in.feature_config, ra,
                                ib.descriptors.data() + b.keypoint_index * 256);
      }
      if (s < best) best = s, expect.assign(ra, ra + 256);
    }
    EXPECT_EQ(*m, expect);
    if (++checked == 50) break;
  }
  EXPECT_EQ(checked, 50);
}

TEST(Tiler, TileSizeDerivedFromTheImageFootprint) {
  const MapPackage in = testing::MakeSyntheticMap();
  auto fp = MedianFootprintSize(in);
  ASSERT_TRUE(fp.ok());
  // 400 x 300 px at f = 300 px from 20 m: 26.7 x 20 m on the ground (plus relief).
  EXPECT_NEAR((*fp)[0], 400.0 / 300 * 20, 1.5);
  EXPECT_NEAR((*fp)[1], 300.0 / 300 * 20, 1.5);
  TilerOptions o;
  o.tile_size_x_m = o.tile_size_y_m = 0;
  auto out = BuildTiledPackage(in, o);
  ASSERT_TRUE(out.ok());
  EXPECT_NEAR(out->tile_grid.tile_size_x_m, (*fp)[0], 1e-9);
  EXPECT_NEAR(out->tile_grid.tile_size_y_m, (*fp)[1], 1e-9);
}

}  // namespace
}  // namespace helimap::tiler
