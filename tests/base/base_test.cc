#include <gtest/gtest.h>

#include <filesystem>

#include "base/checksum.h"
#include "base/cli.h"
#include "base/file_util.h"
#include "base/status.h"

namespace helimap {
namespace {

std::string TempDir() {
  auto dir =
      std::filesystem::temp_directory_path() / ("helimap_base_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir.string();
}

Expected<int> Half(int x) {
  if (x % 2 != 0) return Status::InvalidArgument("odd");
  return x / 2;
}

Status UseHalf(int x, int* out) {
  HELIMAP_ASSIGN_OR_RETURN(*out, Half(x));
  return Status::Ok();
}

TEST(Base, ExpectedCarriesValueOrError) {
  int out = 0;
  EXPECT_TRUE(UseHalf(4, &out).ok());
  EXPECT_EQ(out, 2);
  Status s = UseHalf(3, &out);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(s.ToString(), "InvalidArgument: odd");
}

TEST(Base, AtomicWriteReplacesWholeFile) {
  const std::string path = TempDir() + "/a.bin";
  ASSERT_TRUE(WriteFileAtomically(path, std::string("first")).ok());
  ASSERT_TRUE(WriteFileAtomically(path, std::string("second")).ok());
  auto data = ReadFileToString(path);
  ASSERT_TRUE(data.ok());
  EXPECT_EQ(*data, "second");
}

TEST(Base, InjectedWriteFailureLeavesOldFileIntact) {
  const std::string path = TempDir() + "/b.bin";
  ASSERT_TRUE(WriteFileAtomically(path, std::string("original")).ok());
  {
    AtomicFileWriter writer;
    ASSERT_TRUE(writer.Open(path).ok());
    writer.set_fault_injector([](uint64_t written, size_t) {
      return written >= 3 ? Status::IoError("injected") : Status::Ok();
    });
    ASSERT_TRUE(writer.Append("abc", 3).ok());
    EXPECT_FALSE(writer.Append("def", 3).ok());
    // Destructor aborts without committing.
  }
  auto data = ReadFileToString(path);
  ASSERT_TRUE(data.ok());
  EXPECT_EQ(*data, "original");
  for (const auto& e :
       std::filesystem::directory_iterator(std::filesystem::path(path).parent_path())) {
    EXPECT_EQ(e.path().string().find(".tmp-"), std::string::npos) << e.path();
  }
}

TEST(Base, MappedFileSeesBytes) {
  const std::string path = TempDir() + "/c.bin";
  ASSERT_TRUE(WriteFileAtomically(path, std::string("hello")).ok());
  auto mapped = MappedFile::Open(path);
  ASSERT_TRUE(mapped.ok());
  ASSERT_EQ(mapped->size(), 5u);
  EXPECT_EQ(std::string(reinterpret_cast<const char*>(mapped->data()), 5), "hello");
  EXPECT_EQ(MappedFile::Open(path + ".missing").status().code(), StatusCode::kNotFound);
}

TEST(Base, Xxh3IncrementalEqualsOneShot) {
  const std::string a = "copter-generated ", b = "map";
  Xxh3Hasher h;
  h.Update(a.data(), a.size());
  h.Update(b.data(), b.size());
  const std::string ab = a + b;
  EXPECT_EQ(h.Digest(), Xxh3_64(ab.data(), ab.size()));
  EXPECT_NE(Xxh3_64("a", 1), Xxh3_64("b", 1));
}

TEST(Base, ArgParserParsesAndRejects) {
  ArgParser args("tool", "does things");
  args.AddPositional("PKG", "package");
  args.AddOption("format", "fmt", "json");
  args.AddFlag("json", "json out");
  const char* argv[] = {"tool", "x.hmp", "--format", "ply", "--json"};
  ASSERT_TRUE(args.Parse(5, argv).ok());
  EXPECT_EQ(args.Get("PKG"), "x.hmp");
  EXPECT_EQ(args.Get("format"), "ply");
  EXPECT_TRUE(args.Flag("json"));

  ArgParser bad("tool", "");
  bad.AddPositional("PKG", "package");
  const char* argv2[] = {"tool", "--nope"};
  EXPECT_EQ(bad.Parse(2, argv2).code(), StatusCode::kInvalidArgument);
}

TEST(FileUtil, FindExecutableSearchesThePath) {
  const std::string sh = FindExecutable("sh");
  ASSERT_FALSE(sh.empty());
  EXPECT_EQ(sh.substr(sh.size() - 3), "/sh");
  EXPECT_EQ(FindExecutable(sh), sh);  // A path is checked, not searched.
  EXPECT_EQ(FindExecutable("helimap-no-such-program"), "");
  EXPECT_EQ(FindExecutable("/nonexistent/sh"), "");
  EXPECT_EQ(FindExecutable(""), "");
}

}  // namespace
}  // namespace helimap
