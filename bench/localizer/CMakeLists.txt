# Benchmarks of the rover localizer, run by hand; each prints a table (docs/localizer.md).
#   build/bench/bench_localizer oracle --scene DIR --out MAP.hmap     oracle package of a scene
#   build/bench/bench_localizer accuracy [--presets small] [--seeds N] [--work DIR]
#   build/bench/bench_localizer latency --scene DIR --map MAP.hmap     per-query time and memory
if(NOT TARGET helimap_localizer_oracle OR NOT TARGET helimap_sim)
  return()
endif()
add_executable(bench_localizer localizer_bench.cc)
target_link_libraries(bench_localizer PRIVATE helimap_localizer_oracle helimap_sim helimap_base)
set_target_properties(bench_localizer PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)
target_compile_options(bench_localizer PRIVATE ${HELIMAP_WARNINGS})

# Real imagery: caliterra frames held out of a map (bench/localizer/caliterra_heldout.sh).
add_executable(bench_caliterra_heldout caliterra_heldout.cc)
target_link_libraries(bench_caliterra_heldout PRIVATE helimap_localizer helimap_featuredb helimap_base
                      opencv_imgcodecs)
set_target_properties(bench_caliterra_heldout PROPERTIES RUNTIME_OUTPUT_DIRECTORY
                      ${PROJECT_BINARY_DIR}/bench)
target_compile_options(bench_caliterra_heldout PRIVATE ${HELIMAP_WARNINGS})

# Issue 7's benchmark beside COLMAP's image_registrator on a ~1400-image aerial map
# (bench/localizer/registrator_bench.sh drives registrator_prepare and the colmap CLI).
if(TARGET helimap_colmap_db)
  add_executable(registrator_prepare registrator_prepare.cc)
  target_link_libraries(registrator_prepare PRIVATE helimap_localizer_oracle helimap_sim
                        helimap_colmap_db helimap_base opencv_imgcodecs)
  set_target_properties(registrator_prepare PROPERTIES RUNTIME_OUTPUT_DIRECTORY
                        ${PROJECT_BINARY_DIR}/bench)
  target_compile_options(registrator_prepare PRIVATE ${HELIMAP_WARNINGS})
endif()

# The descriptor search alone on a real package: kd-tree build and k-NN CPU time per query, exact
# 1-NN agreement (bench/localizer/matcher_speed.cc).
add_executable(matcher_speed matcher_speed.cc)
target_link_libraries(matcher_speed PRIVATE helimap_localizer_io helimap_localizer helimap_featuredb
                      helimap_base)
set_target_properties(matcher_speed PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)
target_compile_options(matcher_speed PRIVATE ${HELIMAP_WARNINGS})
