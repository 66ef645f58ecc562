// Files on disk: atomic replacement, read-only memory maps, whole-file reads.
//
// Every file the project writes goes through AtomicFileWriter: bytes go to "<path>.tmp-<pid>-<n>",
// are flushed and fsync'ed, and the temporary is renamed over `path` only on Commit(). A crash, a
// kill or a failed write at any point leaves the previous file untouched.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "base/status.h"

namespace helimap {

// Writes one file atomically. Not thread-safe; one writer per object.
class AtomicFileWriter {
 public:
  // Test hook: when set, called before every Append(); a non-OK Status is returned by Append() as
  // if the disk had failed. Lets tests inject a failure after N bytes.
  using FaultInjector = std::function<Status(uint64_t bytes_written_so_far, size_t next_size)>;

  AtomicFileWriter() = default;
  ~AtomicFileWriter();  // Aborts (removes the temporary) if not committed.
  AtomicFileWriter(const AtomicFileWriter&) = delete;
  AtomicFileWriter& operator=(const AtomicFileWriter&) = delete;

  // Creates the temporary file next to `path` (same directory, so rename() is atomic).
  Status Open(const std::string& path);
  // Appends bytes at the end.
  Status Append(const void* data, size_t size);
  Status Append(const std::string& data) { return Append(data.data(), data.size()); }
  // Overwrites bytes already written at `offset` (e.g. a header patched after the body).
  Status WriteAt(uint64_t offset, const void* data, size_t size);
  // Flushes, fsyncs, closes and renames over the target; then fsyncs the directory.
  Status Commit();
  // Closes and removes the temporary; the target is untouched. Idempotent.
  void Abort();

  uint64_t bytes_written() const { return size_; }
  const std::string& temp_path() const { return temp_path_; }
  void set_fault_injector(FaultInjector injector) { fault_injector_ = std::move(injector); }

 private:
  int fd_ = -1;
  std::string path_;
  std::string temp_path_;
  uint64_t size_ = 0;
  FaultInjector fault_injector_;
};

// Writes `data` to `path` atomically (temporary + fsync + rename).
Status WriteFileAtomically(const std::string& path, const void* data, size_t size);
Status WriteFileAtomically(const std::string& path, const std::string& data);

// Reads a whole file; errors name the path.
Expected<std::string> ReadFileToString(const std::string& path);

// A read-only memory map of a whole file. Movable, not copyable. The bytes stay valid for the
// object's lifetime. Thread-safe for concurrent reads.
class MappedFile {
 public:
  MappedFile() = default;
  ~MappedFile();
  MappedFile(MappedFile&& other) noexcept;
  MappedFile& operator=(MappedFile&& other) noexcept;
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;

  // Maps `path` read-only. An empty file maps to size 0 with a null data pointer.
  static Expected<MappedFile> Open(const std::string& path);

  const uint8_t* data() const { return data_; }
  size_t size() const { return size_; }
  const std::string& path() const { return path_; }

 private:
  const uint8_t* data_ = nullptr;
  size_t size_ = 0;
  std::string path_;
};

// True when `path` names an existing regular file or directory.
bool PathExists(const std::string& path);

// The path of the executable `name`: itself when it contains a '/' and is executable, else the
// first executable `dir/name` over the directories of $PATH (/usr/bin:/bin when unset); "" when
// there is none.
std::string FindExecutable(const std::string& name);

// Creates `path` and missing parents; OK if it already exists as a directory.
Status CreateDirectories(const std::string& path);

}  // namespace helimap
