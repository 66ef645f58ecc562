# One CTest per *_test.cc file: sim/<file name without _test.cc>.
file(GLOB _sim_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
foreach(src IN LISTS _sim_tests)
  get_filename_component(name ${src} NAME_WE)
  string(REGEX REPLACE "_test$" "" name ${name})
  helimap_add_test(sim ${name} SRCS ${src} DEPS helimap_sim nlohmann_json::nlohmann_json TIMEOUT 300)
endforeach()
# The estimate/particle/ground-truth CSV and camera JSON readers (docs/fuzzing.md).
helimap_add_fuzzer(fuzz_sim_readers
  SRCS fuzz_sim_readers.cc ${PROJECT_SOURCE_DIR}/sim/evaluate.cc ${PROJECT_SOURCE_DIR}/sim/camera.cc
  DEPS helimap_base ${OpenCV_LIBS} Eigen3::Eigen nlohmann_json::nlohmann_json)
