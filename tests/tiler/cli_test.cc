// The `tiler` CLI end to end: build, extract by box and corridor, and clear errors.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>

#include "base/file_util.h"
#include "featuredb/package_reader.h"
#include "featuredb/package_writer.h"
#include "tests/tiler/synthetic_map.h"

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
  if (!PathExists(Bin())) GTEST_SKIP() << Bin() << " not built";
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
