// An interrupted write (an injected disk failure at any byte, or the writer killed mid-way) leaves
// the previous package intact and readable.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <string>

#include "base/file_util.h"
#include "featuredb/package_reader.h"
#include "featuredb/package_writer.h"
#include "test_package.h"

namespace helimap {
namespace featuredb {
namespace {

namespace fs = std::filesystem;

fs::path FreshDir(const std::string& name) {
  const fs::path dir =
      fs::temp_directory_path() / ("featuredb_atomic_" + std::to_string(::getpid())) / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

WriteOptions Fixed(const std::string& id) {
  WriteOptions o;
  o.package_id = id;
  o.creation_time_unix_s = 5;
  return o;
}

int CountFiles(const fs::path& dir) {
  int n = 0;
  for (const auto& e : fs::directory_iterator(dir)) n += e.is_regular_file() ? 1 : 0;
  return n;
}

TEST(FeaturedbAtomicWrite, InjectedFailureAtAnyByteKeepsThePreviousPackage) {
  const fs::path dir = FreshDir("inject");
  const std::string path = (dir / "map.hmap").string();
  const MapPackage old_package = testing::MakeTestPackage(2, 4, 3, 1);
  ASSERT_TRUE(WritePackage(old_package, path, Fixed("11111111111111111111111111111111")).ok());
  auto old_bytes = ReadFileToString(path);
  ASSERT_TRUE(old_bytes.ok());

  const MapPackage new_package = testing::MakeTestPackage(4, 8, 6, 2);
  auto new_size = SerializePackage(new_package, Fixed("22222222222222222222222222222222"));
  ASSERT_TRUE(new_size.ok());
  int failures = 0;
  for (uint64_t fail_at = 0; fail_at < new_size->size(); fail_at += 37) {
    WriteOptions o = Fixed("22222222222222222222222222222222");
    o.fault_injector = [fail_at](uint64_t written, size_t next) {
      return written + next > fail_at ? Status::IoError("injected: disk full") : Status::Ok();
    };
    auto result = WritePackage(new_package, path, o);
    ASSERT_FALSE(result.ok()) << "fail_at " << fail_at;
    EXPECT_NE(result.status().message().find("injected"), std::string::npos);
    ++failures;
    auto now = ReadFileToString(path);
    ASSERT_TRUE(now.ok());
    ASSERT_EQ(*now, *old_bytes) << "previous package damaged by a failure at byte " << fail_at;
    ASSERT_EQ(CountFiles(dir), 1) << "temporary left behind after failure at " << fail_at;
  }
  EXPECT_GT(failures, 10);
  auto reader = PackageReader::Open(path);
  ASSERT_TRUE(reader.ok());
  EXPECT_TRUE(reader->VerifyAll().ok());
  EXPECT_EQ(reader->metadata().package_id, "11111111111111111111111111111111");

  // Without the fault the new package replaces the old one.
  ASSERT_TRUE(WritePackage(new_package, path, Fixed("22222222222222222222222222222222")).ok());
  auto replaced = ReadFileToString(path);
  ASSERT_TRUE(replaced.ok());
  EXPECT_EQ(*replaced, *new_size);
}

TEST(FeaturedbAtomicWrite, KilledWriterKeepsThePreviousPackage) {
  const fs::path dir = FreshDir("kill");
  const std::string path = (dir / "map.hmap").string();
  ASSERT_TRUE(WritePackage(testing::MakeTestPackage(2, 4, 3, 1), path,
                           Fixed("33333333333333333333333333333333"))
                  .ok());
  auto old_bytes = ReadFileToString(path);
  ASSERT_TRUE(old_bytes.ok());

  int ready[2];
  ASSERT_EQ(::pipe(ready), 0);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    // The child writes a bigger package and stops half-way, telling the parent it is there.
    ::close(ready[0]);
    const MapPackage big = testing::MakeTestPackage(20, 200, 150, 3);
    WriteOptions o = Fixed("44444444444444444444444444444444");
    bool signalled = false;
    o.fault_injector = [&](uint64_t written, size_t) {
      if (written > 20000 && !signalled) {
        signalled = true;
        const char c = 'x';
        (void)!::write(ready[1], &c, 1);
        for (;;) ::pause();  // Killed here, mid-write.
      }
      return Status::Ok();
    };
    (void)WritePackage(big, path, o);
    ::_exit(3);  // Only reached if the write finished before the kill point.
  }
  ::close(ready[1]);
  char c = 0;
  ASSERT_EQ(::read(ready[0], &c, 1), 1) << "the child never reached the middle of its write";
  ::close(ready[0]);
  ASSERT_EQ(::kill(child, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status));

  auto now = ReadFileToString(path);
  ASSERT_TRUE(now.ok());
  EXPECT_EQ(*now, *old_bytes);
  auto reader = PackageReader::Open(path);
  ASSERT_TRUE(reader.ok());
  EXPECT_TRUE(reader->VerifyAll().ok());
  // The killed writer's half-written temporary is all that is left of it; it is not a package.
  bool saw_temp = false;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.path().string() == path) continue;
    saw_temp = true;
    EXPECT_FALSE(PackageReader::Open(e.path().string()).ok());
  }
  EXPECT_TRUE(saw_temp);
}

}  // namespace
}  // namespace featuredb
}  // namespace helimap
