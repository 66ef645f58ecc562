// The `featuredb` CLI: info, verify (exit codes, failing section), export json|ply|colmap-text
// (read back with colmap_io, and by `colmap model_converter` when colmap is installed).
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "base/file_util.h"
#include "colmap_io/model.h"
#include "featuredb/package_writer.h"
#include "test_package.h"
#include "tests/skip_or_fail.h"

namespace helimap {
namespace featuredb {
namespace {

namespace fs = std::filesystem;

struct CliRun {
  int exit_code = -1;
  std::string out, err;
};

// Runs a shell command, capturing stdout and stderr into files.
CliRun Shell(const std::string& command, const fs::path& dir) {
  const std::string out = (dir / "stdout.txt").string(), err = (dir / "stderr.txt").string();
  const int rc = std::system((command + " >" + out + " 2>" + err).c_str());
  CliRun r;
  r.exit_code = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  r.out = ReadFileToString(out).value();
  r.err = ReadFileToString(err).value();
  return r;
}

class FeaturedbCli : public ::testing::Test {
 protected:
  void SetUp() override {
    const char* bin = std::getenv("HELIMAP_BIN_DIR");
    ASSERT_NE(bin, nullptr) << "HELIMAP_BIN_DIR is not set (run through ctest)";
    exe_ = std::string(bin) + "/featuredb";
    ASSERT_TRUE(fs::exists(exe_)) << exe_;
    dir_ = fs::temp_directory_path() / ("featuredb_cli_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    package_ = testing::MakeTestPackage(4, 7, 5);
    pkg_ = (dir_ / "map.hmap").string();
    WriteOptions o;
    o.package_id = "abcdefabcdefabcdefabcdefabcdef01";
    o.creation_time_unix_s = 1234;
    ASSERT_TRUE(WritePackage(package_, pkg_, o).ok());
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string exe_;
  fs::path dir_;
  MapPackage package_;
  std::string pkg_;
};

TEST_F(FeaturedbCli, InfoPrintsCountsAndSections) {
  CliRun r = Shell(exe_ + " info " + pkg_, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("abcdefabcdefabcdefabcdefabcdef01"), std::string::npos);
  EXPECT_NE(r.out.find("5 landmarks"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("Mars2000"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("hessian_threshold = 6000"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("LDSC"), std::string::npos) << r.out;

  CliRun j = Shell(exe_ + " info --json " + pkg_, dir_);
  ASSERT_EQ(j.exit_code, 0) << j.err;
  const auto doc = nlohmann::json::parse(j.out);
  EXPECT_EQ(doc["counts"]["landmarks"], 5);
  EXPECT_EQ(doc["counts"]["keypoints"], 28);
  EXPECT_EQ(doc["feature_config"]["extractor"], "SURF");
  EXPECT_EQ(doc["feature_config"]["descriptor_bytes"], 32);
  EXPECT_EQ(doc["tile_grid"]["tiles"].size(), 3u);
  EXPECT_DOUBLE_EQ(doc["geo_frame"]["ellipsoid"]["a_m"].get<double>(), 3396190.0);
  uint64_t total = 128;
  for (const auto& s : doc["sections"]) total += s["size_bytes"].get<uint64_t>();
  EXPECT_LE(total, doc["file_size_bytes"].get<uint64_t>());
}

TEST_F(FeaturedbCli, VerifyExitCodes) {
  CliRun good = Shell(exe_ + " verify " + pkg_, dir_);
  EXPECT_EQ(good.exit_code, 0) << good.err;
  EXPECT_NE(good.out.find("OK"), std::string::npos);

  // Damage one landmark byte: verify fails and names the section.
  std::string bytes = ReadFileToString(pkg_).value();
  CliRun info = Shell(exe_ + " info --json " + pkg_, dir_);
  uint64_t lmks = 0;
  const auto info_doc = nlohmann::json::parse(info.out);
  for (const auto& s : info_doc["sections"]) {
    if (s["name"] == "LMKS") lmks = s["offset"];
  }
  ASSERT_GT(lmks, 0u);
  bytes[lmks + 20] ^= 0x40;
  const std::string bad = (dir_ / "bad.hmap").string();
  ASSERT_TRUE(WriteFileAtomically(bad, bytes).ok());
  CliRun r = Shell(exe_ + " verify " + bad, dir_);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("section LMKS"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("bad.hmap"), std::string::npos) << r.err;

  ASSERT_TRUE(WriteFileAtomically((dir_ / "t.hmap").string(),
                                  ReadFileToString(pkg_).value().substr(0, 1000))
                  .ok());
  CliRun t = Shell(exe_ + " verify " + (dir_ / "t.hmap").string(), dir_);
  EXPECT_EQ(t.exit_code, 1);
  EXPECT_NE(t.err.find("truncated"), std::string::npos) << t.err;

  CliRun missing = Shell(exe_ + " verify " + (dir_ / "nope.hmap").string(), dir_);
  EXPECT_NE(missing.exit_code, 0);
  CliRun usage = Shell(exe_ + " frobnicate", dir_);
  EXPECT_EQ(usage.exit_code, 2);
}

TEST_F(FeaturedbCli, ExportPlyAndJson) {
  const std::string out = (dir_ / "export").string();
  CliRun ply = Shell(exe_ + " export " + pkg_ + " --format ply --out " + out, dir_);
  ASSERT_EQ(ply.exit_code, 0) << ply.err;
  const std::string bytes = ReadFileToString(out + "/landmarks.ply").value();
  const std::string end = "end_header\n";
  const size_t header_end = bytes.find(end);
  ASSERT_NE(header_end, std::string::npos);
  EXPECT_NE(bytes.find("element vertex 5\n"), std::string::npos);
  EXPECT_EQ(bytes.size() - header_end - end.size(), 5u * 19u);
  float x = 0;
  std::memcpy(&x, bytes.data() + header_end + end.size() + 19 * 2, 4);
  EXPECT_FLOAT_EQ(x, static_cast<float>(package_.landmarks[2].position[0]));

  CliRun json = Shell(exe_ + " export " + pkg_ + " --format json --out " + out, dir_);
  ASSERT_EQ(json.exit_code, 0) << json.err;
  const auto doc = nlohmann::json::parse(ReadFileToString(out + "/summary.json").value());
  ASSERT_EQ(doc["images"].size(), 4u);
  EXPECT_EQ(doc["images"][3]["name"], "img_3.png");
  EXPECT_EQ(doc["images"][3]["keypoints"], 7);
  // Centre = -R^T t; image 0 has the identity rotation.
  EXPECT_DOUBLE_EQ(doc["images"][0]["centre_m"][2].get<double>(), -30.0);

  CliRun bad = Shell(exe_ + " export " + pkg_ + " --format obj --out " + out, dir_);
  EXPECT_EQ(bad.exit_code, 2);
}

TEST_F(FeaturedbCli, ExportColmapTextReadsBack) {
  const std::string out = (dir_ / "colmap").string();
  CliRun r = Shell(exe_ + " export " + pkg_ + " --format colmap-text --out " + out, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto rec = colmap::ReadTextModel(out);
  ASSERT_TRUE(rec.ok()) << rec.status().ToString();
  ASSERT_EQ(rec->images.size(), 4u);
  ASSERT_EQ(rec->points3d.size(), 5u);
  ASSERT_EQ(rec->cameras.size(), 2u);
  const MapImage& image = package_.images[1];
  const colmap::Image& ci = rec->images.at(image.image_id);
  EXPECT_EQ(ci.name, image.name);
  EXPECT_EQ(ci.qvec, image.cam_from_map_q);
  ASSERT_EQ(ci.points2d.size(), image.keypoints.size());
  EXPECT_EQ(ci.points2d[3].x, image.keypoints[3].x);
  const Landmark& l = package_.landmarks[4];
  const colmap::Point3D& p = rec->points3d.at(static_cast<int64_t>(l.landmark_id));
  EXPECT_EQ(p.xyz, l.position);
  EXPECT_EQ(p.track.size(), l.track.size());

  // COLMAP itself accepts the model (when installed).
  if (std::system("command -v colmap >/dev/null 2>&1") != 0) {
    HELIMAP_SKIP_OR_FAIL("colmap not installed; skipped model_converter check");
  }
  const std::string bin = (dir_ / "colmap_bin").string();
  fs::create_directories(bin);
  CliRun conv = Shell(
      "colmap model_converter --input_path " + out + " --output_path " + bin + " --output_type BIN",
      dir_);
  ASSERT_EQ(conv.exit_code, 0) << conv.err;
  auto back = colmap::ReadBinaryModel(bin);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back->points3d.size(), 5u);
  EXPECT_EQ(back->images.at(image.image_id).points2d.size(), image.keypoints.size());
}

}  // namespace
}  // namespace featuredb
}  // namespace helimap
