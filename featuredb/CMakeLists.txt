# featuredb: the map package (.hmap) data model, writer and lazy zero-copy reader, plus the
# `featuredb` CLI. The library stays minimal for the rover: base + xxHash only, no OpenCV.
helimap_add_library(helimap_featuredb
  SRCS map_data.cc section_codec.cc package_writer.cc package_reader.cc geodesy.cc
  DEPS helimap_base
  PRIVATE_DEPS helimap_xxhash)

# Export (JSON / PLY / COLMAP text) and the CLI need colmap_io's model library and nlohmann_json;
# they are not part of the rover's minimal set.
if(TARGET helimap_colmap_model)
  helimap_add_library(helimap_featuredb_export
    SRCS package_export.cc
    DEPS helimap_featuredb helimap_colmap_model nlohmann_json::nlohmann_json
    PRIVATE_DEPS Eigen3::Eigen)
  helimap_add_executable(featuredb SRCS featuredb_main.cc DEPS helimap_featuredb_export)
endif()
