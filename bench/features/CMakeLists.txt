# Benchmarks of feature extraction, run by hand; each prints a table.
#   build/bench/bench_features_surf [--caliterra DIR] [--images N] [--repeats N] [--methods a,b]
# compares the in-house SURF with OpenCV's SIFT, ORB and AKAZE: time per image (minimum of N
# runs), keypoints, correct matches, precision and correct matches per keypoint under rotation and
# scale, the speed-up over SIFT, and SURF's time per stage, on synthetic terrain and on real aerial
# images.
add_executable(bench_features_surf surf_bench.cc)
target_link_libraries(bench_features_surf PRIVATE helimap_features helimap_base ${OpenCV_LIBS})
set_target_properties(bench_features_surf PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)
target_compile_options(bench_features_surf PRIVATE ${HELIMAP_WARNINGS})
