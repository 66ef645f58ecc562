// The `tiler` CLI end to end: build, extract by box and corridor, and clear errors.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>

#include "base/file_util.h"
#include "featuredb/package_reader.h"
#include "featuredb/package_writer.h"
#include "tests/skip_or_fail.h"
#include "tests/tiler/synthetic_map.h"
#include "tiler/tiler.h"

namespace helimap::tiler {
namespace {

std::string Bin() {
  const char* dir = std::getenv("HELIMAP_BIN_DIR");
  return std::string(dir ? dir : "build/bin") + "/tiler";
}

int RunTiler(const std::string& args, std::string* out) {
  const std::string cmd = Bin() + " " + args + " 2>&1";
  FILE* f = popen(cmd.c_str(), "r");
  if (f == nullptr) return -1;
  char buf[4096];
  out->clear();
  while (fgets(buf, sizeof(buf), f)) *out += buf;
  const int rc = pclose(f);
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

TEST(TilerCli, BuildAndExtractWritePackagesThatVerify) {
  if (!PathExists(Bin())) HELIMAP_SKIP_OR_FAIL(Bin() + " not built");
  const std::string dir = ::testing::TempDir() + "/tiler_cli_" + std::to_string(getpid());
  ASSERT_TRUE(CreateDirectories(dir).ok());
  testing::SyntheticMapOptions so;
  so.num_landmarks = 1000;
  ASSERT_TRUE(featuredb::WritePackage(testing::MakeSyntheticMap(so), dir + "/map.hmap").ok());
  std::string out;
  ASSERT_EQ(RunTiler("build --help", &out), 0);
  EXPECT_NE(out.find("--tile-size"), std::string::npos);
  ASSERT_EQ(
      RunTiler("build " + dir + "/map.hmap --tile-size 10 --overlap 2 --compress pca32-u8 --out " +
                   dir + "/tiled.hmap",
               &out),
      0)
      << out;
  ASSERT_EQ(
      RunTiler("extract " + dir + "/tiled.hmap --bbox 0,0,5,5 --out " + dir + "/box.hmap", &out), 0)
      << out;
  ASSERT_TRUE(WriteFileAtomically(dir + "/path.geojson",
                                  R"({"type":"LineString","coordinates":[[2,2],[38,4]]})")
                  .ok());
  ASSERT_EQ(RunTiler("extract " + dir + "/tiled.hmap --corridor " + dir +
                         "/path.geojson --buffer 1 --out " + dir + "/corridor.hmap",
                     &out),
            0)
      << out;
  for (const char* name : {"tiled", "box", "corridor"}) {
    auto r = featuredb::PackageReader::Open(dir + "/" + name + ".hmap");
    ASSERT_TRUE(r.ok()) << name;
    EXPECT_TRUE(r->VerifyAll().ok()) << name << ": " << r->VerifyAll().ToString();
  }
  auto tiled = featuredb::PackageReader::Open(dir + "/tiled.hmap");
  auto box = featuredb::PackageReader::Open(dir + "/box.hmap");
  auto corridor = featuredb::PackageReader::Open(dir + "/corridor.hmap");
  EXPECT_EQ(box->num_tiles(), 1u);
  EXPECT_EQ(corridor->num_tiles(), 4u);  // Row 0, columns 0..3 of the 10 m grid.
  EXPECT_LT(corridor->num_tiles(), tiled->num_tiles());
  // PQ tiles: codes of 16 bytes per landmark, no index blob; one shared codebook (first tile),
  // which an extract away from that tile copies into its own first tile.
  ASSERT_EQ(RunTiler("build " + dir + "/map.hmap --compress pca32-pq16 --shared-codebook --out " +
                         dir + "/pq.hmap",
                     &out),
            0)
      << out;
  ASSERT_EQ(RunTiler("extract " + dir + "/pq.hmap --bbox 25,12,28,15 --out " + dir + "/pq_box.hmap",
                     &out),
            0)
      << out;
  for (const char* name : {"pq", "pq_box"}) {
    auto r = featuredb::PackageReader::Open(dir + "/" + name + ".hmap");
    ASSERT_TRUE(r.ok() && r->VerifyAll().ok()) << name;
    for (size_t t = 0; t < r->num_tiles(); ++t) {
      auto view = r->Tile(t);
      ASSERT_TRUE(view.ok());
      EXPECT_EQ(view->descriptor_encoding, "pca32_pq16");
      EXPECT_EQ(view->index_kind, kPqAdcIndexKind);
      EXPECT_EQ(view->search_descriptors.size(), 16 * view->landmark_indices.size());
      // Only the first tile carries the codebook.
      EXPECT_EQ(view->codebook.empty(), t > 0) << name << " tile " << t;
      if (t == 0) {
        EXPECT_TRUE(features::DescriptorCodec::Load("pca32_pq16", view->codebook.data(),
                                                    view->codebook.size())
                        .ok());
      }
    }
  }
  {
    auto full = featuredb::PackageReader::Open(dir + "/pq.hmap")->ReadAll();
    auto box = featuredb::PackageReader::Open(dir + "/pq_box.hmap")->ReadAll();
    ASSERT_TRUE(full.ok() && box.ok());
    EXPECT_NE(box->tiles[0].col, full->tiles[0].col);  // The box does not hold the first tile.
    EXPECT_EQ(box->tiles[0].codebook, full->tiles[0].codebook);
    EXPECT_EQ(CodebookTile(*full, full->tiles.back()), &full->tiles[0]);
  }
  EXPECT_NE(
      RunTiler("build " + dir + "/map.hmap --compress pca30-pq8 --out " + dir + "/x.hmap", &out),
      0);
  EXPECT_NE(out.find("divide"), std::string::npos) << out;
  // Errors: one line naming the problem, non-zero exit.
  EXPECT_NE(RunTiler("build " + dir + "/missing.hmap --out " + dir + "/x.hmap", &out), 0);
  EXPECT_NE(out.find("missing.hmap"), std::string::npos) << out;
  EXPECT_NE(RunTiler("build " + dir + "/map.hmap --compress zip --out " + dir + "/x.hmap", &out),
            0);
  EXPECT_NE(out.find("zip"), std::string::npos) << out;
  EXPECT_NE(RunTiler("extract " + dir + "/tiled.hmap --out " + dir + "/x.hmap", &out), 0);
  EXPECT_FALSE(PathExists(dir + "/x.hmap"));
}

}  // namespace
}  // namespace helimap::tiler
