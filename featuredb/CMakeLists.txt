# featuredb: the map package (.hmap) data model, writer and lazy zero-copy reader, plus the
# `featuredb` CLI. The library stays minimal for the rover: base + xxHash only, no OpenCV.
helimap_add_library(helimap_featuredb
  SRCS map_data.cc section_codec.cc package_writer.cc package_reader.cc
  DEPS helimap_base
  PRIVATE_DEPS helimap_xxhash)
