// Checksums for every byte the project writes: XXH3-64 (xxHash 0.8, Debian's libxxhash).
#pragma once

#include <cstddef>
#include <cstdint>

namespace helimap {

// XXH3 64-bit hash of `size` bytes with seed 0. `data` may be null when size is 0.
uint64_t Xxh3_64(const void* data, size_t size);

// Incremental XXH3-64 over several buffers; Digest() equals Xxh3_64 of their concatenation.
class Xxh3Hasher {
 public:
  Xxh3Hasher();
  ~Xxh3Hasher();
  Xxh3Hasher(const Xxh3Hasher&) = delete;
  Xxh3Hasher& operator=(const Xxh3Hasher&) = delete;
  void Update(const void* data, size_t size);
  uint64_t Digest() const;

 private:
  void* state_;  // XXH3_state_t*, opaque to keep xxhash.h out of this header.
};

}  // namespace helimap
