// libFuzzer target over the rover's JSON readers (localizer/io.h; docs/fuzzing.md). The first
// input byte picks the file (% 2), the rest is written to a scratch file in /dev/shm and read:
//   0  cameras.json (ReadCameraJson);
//   1  mount.json (ReadMountJson).
// A crash or a sanitizer report is a finding.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>

#include "localizer/io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  static const std::string* path = [] {
    auto* p = new std::string("/dev/shm/helimap_fuzz_localizer_io_" + std::to_string(::getpid()) +
                              ".json");
    std::atexit([] { std::remove(path->c_str()); });
    return p;
  }();
  std::ofstream(*path, std::ios::binary | std::ios::trunc)
      .write(reinterpret_cast<const char*>(data + 1), static_cast<std::streamsize>(size - 1));
  if (data[0] % 2 == 0) {
    (void)helimap::localizer::ReadCameraJson(*path);
  } else {
    (void)helimap::localizer::ReadMountJson(*path);
  }
  return 0;
}
