// libFuzzer target over the COLMAP model parsers (binary and text). The first input byte picks
// the parser; the rest is the file. Whatever parses must re-serialize and re-parse to the same
// value (compared through a second serialization, so NaNs compare equal).
//   cmake -B build-fuzz -G Ninja -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
//     -DHELIMAP_FUZZ=ON -DHELIMAP_COMPONENTS_FILTER="base;colmap_io"
//   ninja -C build-fuzz fuzz_colmap_model && build-fuzz/fuzz/fuzz_colmap_model -max_total_time=60
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "colmap_io/model.h"

namespace {

template <typename Map>
void CheckBinary(const uint8_t* data, size_t size,
                 helimap::Expected<Map> (*parse)(const uint8_t*, size_t),
                 std::string (*serialize)(const Map&)) {
  auto parsed = parse(data, size);
  if (!parsed.ok()) return;
  // Records come back sorted by id, so compare a second generation with the first.
  const std::string bytes = serialize(*parsed);
  auto again = parse(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
  if (!again.ok() || serialize(*again) != bytes) std::abort();
  // Sorted input is reproduced byte for byte.
  if (bytes.size() != size) std::abort();
}

template <typename Map>
void CheckText(const std::string& text, helimap::Expected<Map> (*parse)(const std::string&),
               std::string (*serialize)(const Map&)) {
  auto parsed = parse(text);
  if (!parsed.ok()) return;
  // Image names and tokens survive; doubles print with 17 digits, so a second pass is exact.
  auto again = parse(serialize(*parsed));
  if (!again.ok()) std::abort();
  if (serialize(*again) != serialize(*parsed)) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace helimap::colmap;
  if (size == 0) return 0;
  const uint8_t selector = data[0] % 6;
  const uint8_t* body = data + 1;
  const size_t n = size - 1;
  switch (selector) {
    case 0:
      CheckBinary(body, n, &ParseCamerasBin, &SerializeCamerasBin);
      break;
    case 1:
      CheckBinary(body, n, &ParseImagesBin, &SerializeImagesBin);
      break;
    case 2:
      CheckBinary(body, n, &ParsePoints3DBin, &SerializePoints3DBin);
      break;
    case 3:
      CheckText(std::string(reinterpret_cast<const char*>(body), n), &ParseCamerasText,
                &SerializeCamerasText);
      break;
    case 4:
      CheckText(std::string(reinterpret_cast<const char*>(body), n), &ParseImagesText,
                &SerializeImagesText);
      break;
    case 5:
      CheckText(std::string(reinterpret_cast<const char*>(body), n), &ParsePoints3DText,
                &SerializePoints3DText);
      break;
  }
  return 0;
}
