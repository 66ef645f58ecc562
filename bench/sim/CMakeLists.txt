# Benchmarks of the simulator: terrain generation, shadow maps and frame rendering times.
add_executable(bench_sim_render render_bench.cc)
target_link_libraries(bench_sim_render PRIVATE helimap_sim)
set_target_properties(bench_sim_render PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)
target_compile_options(bench_sim_render PRIVATE ${HELIMAP_WARNINGS})
