# colmap_io: COLMAP 3.8's own files. helimap_colmap_model (binary/text sparse models) depends on
# base only and is part of the rover build; helimap_colmap_db (database.db via SQLite) is not.
helimap_add_library(helimap_colmap_model
  SRCS model.cc
  DEPS helimap_base)

if(NOT HELIMAP_ROVER_ONLY)
  helimap_add_library(helimap_colmap_db
    SRCS database.cc
    DEPS helimap_colmap_model SQLite::SQLite3)
endif()
