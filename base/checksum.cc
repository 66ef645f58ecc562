#include "base/checksum.h"

#include <xxhash.h>

namespace helimap {

uint64_t Xxh3_64(const void* data, size_t size) {
  static const char kEmpty = 0;
  return XXH3_64bits(data != nullptr ? data : &kEmpty, size);
}

Xxh3Hasher::Xxh3Hasher() : state_(XXH3_createState()) {
  XXH3_64bits_reset(static_cast<XXH3_state_t*>(state_));
}

Xxh3Hasher::~Xxh3Hasher() { XXH3_freeState(static_cast<XXH3_state_t*>(state_)); }

void Xxh3Hasher::Update(const void* data, size_t size) {
  if (size == 0) return;
  XXH3_64bits_update(static_cast<XXH3_state_t*>(state_), data, size);
}

uint64_t Xxh3Hasher::Digest() const {
  return XXH3_64bits_digest(static_cast<XXH3_state_t*>(state_));
}

}  // namespace helimap
