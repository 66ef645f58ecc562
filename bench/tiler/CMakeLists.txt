helimap_add_executable(tiler_size_bench SRCS size_bench.cc DEPS helimap_tiler)
target_include_directories(tiler_size_bench PRIVATE ${PROJECT_SOURCE_DIR})
