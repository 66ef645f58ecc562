helimap_add_executable(tiler_size_bench SRCS size_bench.cc DEPS helimap_tiler)
target_include_directories(tiler_size_bench PRIVATE ${PROJECT_SOURCE_DIR})
# Size and recall on a simulated scene with a map from the map builder (needs the localizer for
# the bird's-eye queries and PnP, and the simulate/mapbuilder CLIs when it builds its own scene).
if(TARGET helimap_localizer_io)
  helimap_add_executable(tiler_recall_bench SRCS recall_bench.cc
                         DEPS helimap_tiler helimap_localizer helimap_localizer_io)
  target_include_directories(tiler_recall_bench PRIVATE ${PROJECT_SOURCE_DIR})
endif()
