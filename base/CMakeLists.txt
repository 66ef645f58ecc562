# base: Status/Expected, logging, atomic files and memory maps, checksums. No third-party deps
# beyond xxHash; everything else builds on it.
helimap_add_library(helimap_base
  SRCS status.cc logging.cc file_util.cc checksum.cc cli.cc
  DEPS Threads::Threads
  PRIVATE_DEPS helimap_xxhash)
