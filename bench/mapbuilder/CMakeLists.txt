# Map builder benchmarks (run by hand): the Caliterra side-by-side and the robustness matrix
# (robustness_matrix.sh), which needs degraded copies of real surveys (degrade_images).
add_executable(degrade_images degrade_images.cc)
target_link_libraries(degrade_images PRIVATE helimap_base OpenImageIO::OpenImageIO)
set_target_properties(degrade_images PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)
target_compile_options(degrade_images PRIVATE ${HELIMAP_WARNINGS})
