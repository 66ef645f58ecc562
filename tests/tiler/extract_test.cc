// Extracts contain exactly the tiles a corridor or box touches and are valid, self-contained
// packages; GeoJSON corridors in lon/lat land where the map says.
#include "tiler/extract.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <fstream>
#include <random>
#include <set>

#include "base/file_util.h"
#include "featuredb/package_reader.h"
#include "featuredb/package_writer.h"
#include "tests/tiler/synthetic_map.h"
#include "tiler/tiler.h"

namespace helimap::tiler {
namespace {

using featuredb::MapPackage;

std::string TempFile(const std::string& name) {
  return ::testing::TempDir() + "/tiler_extract_" + std::to_string(getpid()) + "_" + name;
}

MapPackage Tiled() {
  testing::SyntheticMapOptions so;
  so.num_landmarks = 1500;
  auto t = BuildTiledPackage(testing::MakeSyntheticMap(so), TilerOptions());
  EXPECT_TRUE(t.ok()) << t.status().ToString();
  return *t;
}

// Reference distance from a rectangle to a segment by dense sampling of the segment.
double SampledDistance(const Box2& b, const std::array<double, 2>& p,
                       const std::array<double, 2>& q, double step) {
  const double len = std::hypot(q[0] - p[0], q[1] - p[1]);
  const int n = std::max(1, static_cast<int>(len / step));
  double best = 1e30;
  for (int i = 0; i <= n; ++i) {
    const double x = p[0] + (q[0] - p[0]) * i / n, y = p[1] + (q[1] - p[1]) * i / n;
    const double dx = std::max({b.min_x - x, 0.0, x - b.max_x});
    const double dy = std::max({b.min_y - y, 0.0, y - b.max_y});
    best = std::min(best, std::hypot(dx, dy));
  }
  return best;
}

TEST(TilerExtract, CorridorExtractHoldsExactlyTheTilesItTouches) {
  const MapPackage tiled = Tiled();
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> ux(-5, 45), uy(-5, 35), ub(0.5, 6);
  int nontrivial = 0;
  for (int trial = 0; trial < 20; ++trial) {
    Corridor c;
    for (int k = 0; k < 4; ++k) c.points_m.push_back({ux(rng), uy(rng)});
    const double buffer = ub(rng);
    const std::vector<size_t> got = TilesAlongCorridors(tiled, {c}, buffer);
    std::vector<size_t> expected;
    for (size_t t = 0; t < tiled.tiles.size(); ++t) {
      const Box2 core = TileBounds(tiled.tile_grid, tiled.tiles[t].col, tiled.tiles[t].row);
      double d = 1e30;
      for (size_t k = 0; k + 1 < c.points_m.size(); ++k) {
        d = std::min(d, SampledDistance(core, c.points_m[k], c.points_m[k + 1], 1e-3));
      }
      if (std::abs(d - buffer) < 2e-3) continue;  // Too close to call by sampling.
      if (d <= buffer) expected.push_back(t);
      const bool in_got = std::find(got.begin(), got.end(), t) != got.end();
      EXPECT_EQ(in_got, d <= buffer) << "trial " << trial << " tile " << t << " d " << d;
    }
    nontrivial += !expected.empty() && expected.size() < tiled.tiles.size();
    if (trial == 0 && !got.empty()) {
      auto small = ExtractTiles(tiled, got);
      ASSERT_TRUE(small.ok());
      std::set<std::pair<uint32_t, uint32_t>> want, have;
      for (size_t t : got) want.insert({tiled.tiles[t].col, tiled.tiles[t].row});
      for (const auto& t : small->tiles) have.insert({t.col, t.row});
      EXPECT_EQ(want, have);
    }
  }
  EXPECT_GT(nontrivial, 10);
}

TEST(TilerExtract, ExtractIsAValidSelfContainedPackage) {
  const MapPackage tiled = Tiled();
  const std::vector<size_t> picked = TilesInBox(tiled, Box2{0, 0, 12, 6});
  ASSERT_GE(picked.size(), 2u);
  ASSERT_LT(picked.size(), tiled.tiles.size());
  auto small = ExtractTiles(tiled, picked);
  ASSERT_TRUE(small.ok()) << small.status().ToString();
  const std::string path = TempFile("small.hmap");
  auto written = featuredb::WritePackage(*small, path);
  ASSERT_TRUE(written.ok()) << written.status().ToString();
  auto reader = featuredb::PackageReader::Open(path);
  ASSERT_TRUE(reader.ok());
  EXPECT_TRUE(reader->VerifyAll().ok()) << reader->VerifyAll().ToString();
  EXPECT_LT(small->landmarks.size(), tiled.landmarks.size());
  EXPECT_LT(small->images.size(), tiled.images.size());
  ASSERT_TRUE(small->elevation.has_value());
  EXPECT_LT(small->elevation->heights_m.size(), tiled.elevation->heights_m.size());
  // Each tile keeps its landmarks (same positions, same order) and its blobs.
  for (size_t k = 0; k < picked.size(); ++k) {
    const auto& a = tiled.tiles[picked[k]];
    const auto& b = small->tiles[k];
    ASSERT_EQ(a.landmark_indices.size(), b.landmark_indices.size());
    for (size_t i = 0; i < a.landmark_indices.size(); ++i) {
      EXPECT_EQ(tiled.landmarks[a.landmark_indices[i]].landmark_id,
                small->landmarks[b.landmark_indices[i]].landmark_id);
    }
    EXPECT_EQ(a.index_blob, b.index_blob);
    EXPECT_EQ(a.search_descriptors, b.search_descriptors);
    EXPECT_EQ(a.image_ids, b.image_ids);
  }
  EXPECT_EQ(ExtractTiles(tiled, {}).status().code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(ExtractTiles(tiled, {tiled.tiles.size()}).status().code(),
            StatusCode::kInvalidArgument);
  std::remove(path.c_str());
}

TEST(TilerExtract, GeoJsonCorridorInLonLatMapsBackToTheMapFrame) {
  featuredb::GeoFrame geo;
  geo.has_geo = true;
  geo.ellipsoid = featuredb::Ellipsoid::Mars();
  geo.origin_lat_deg = 18.44;
  geo.origin_lon_deg = 77.45;
  geo.origin_alt_m = -2500;
  geo.enu_from_map_q = {std::cos(0.2), 0, 0, std::sin(0.2)};
  geo.enu_from_map_t = {3, -4, 0};
  const std::vector<std::array<double, 2>> pts = {{1, 2}, {15.5, 7.25}, {30, 28}};
  std::string json = R"({"type":"FeatureCollection","features":[{"type":"Feature","properties":{},
    "geometry":{"type":"LineString","coordinates":[)";
  for (size_t i = 0; i < pts.size(); ++i) {
    const auto g = GeodeticFromMap(geo, pts[i][0], pts[i][1], 0);
    char buf[128];
    std::snprintf(buf, sizeof(buf), "%s[%.12f,%.12f,%.4f]", i ? "," : "", g[1], g[0], g[2]);
    json += buf;
  }
  json += "]}}]}";
  const std::string path = TempFile("corridor.geojson");
  ASSERT_TRUE(WriteFileAtomically(path, json).ok());
  auto c = ReadCorridorGeoJson(path, geo);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  ASSERT_EQ(c->size(), 1u);
  ASSERT_EQ((*c)[0].points_m.size(), 3u);
  for (size_t i = 0; i < pts.size(); ++i) {
    EXPECT_NEAR((*c)[0].points_m[i][0], pts[i][0], 1e-4);
    EXPECT_NEAR((*c)[0].points_m[i][1], pts[i][1], 1e-4);
  }
  // Map-frame coordinates when the file says so.
  ASSERT_TRUE(WriteFileAtomically(path, R"({"type":"LineString","helimap_frame":"map",
      "coordinates":[[1,2],[3,4]]})")
                  .ok());
  c = ReadCorridorGeoJson(path, geo);
  ASSERT_TRUE(c.ok());
  EXPECT_EQ((*c)[0].points_m[1][0], 3.0);
  // Bad input names the file.
  ASSERT_TRUE(WriteFileAtomically(path, R"({"type":"LineString","coordinates":[[1]]})").ok());
  auto bad = ReadCorridorGeoJson(path, geo);
  EXPECT_EQ(bad.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(bad.status().message().find(path), std::string::npos);
  ASSERT_TRUE(WriteFileAtomically(path, "not json").ok());
  EXPECT_FALSE(ReadCorridorGeoJson(path, geo).ok());
  EXPECT_EQ(ReadCorridorGeoJson(path + ".missing", geo).status().code(), StatusCode::kNotFound);
  std::remove(path.c_str());
}

}  // namespace
}  // namespace helimap::tiler
