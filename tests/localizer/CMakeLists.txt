# Tests of the rover localizer. Unit tests use synthetic likelihoods, constructed correspondences
# and synthetic geometry; integration tests build a small oracle package (a textured plane, or a
# simulated scene's ground truth through helimap_localizer_oracle, which bench/localizer reuses).
if(NOT TARGET helimap_localizer)
  return()
endif()
helimap_add_test(localizer particle_filter SRCS particle_filter_test.cc DEPS helimap_localizer
  TIMEOUT 120)
helimap_add_test(localizer image_similarity SRCS image_similarity_test.cc DEPS helimap_localizer
  TIMEOUT 60)
helimap_add_test(localizer geometry SRCS geometry_test.cc DEPS helimap_localizer TIMEOUT 60)
if(TARGET helimap_localizer_io)
  helimap_add_test(localizer localizer SRCS localizer_test.cc DEPS helimap_localizer TIMEOUT 120)
  # Oracle map packages from a simulated scene folder (true poses + true DEM); a test/bench helper,
  # not part of the rover library.
  helimap_add_library(helimap_localizer_oracle SRCS oracle_map.cc DEPS helimap_localizer_io
    helimap_featuredb helimap_features opencv_imgcodecs)
  if(TARGET helimap_sim AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/sim_e2e_test.cc)
    helimap_add_test(localizer sim_e2e SRCS sim_e2e_test.cc DEPS helimap_localizer_oracle
      helimap_sim nlohmann_json::nlohmann_json LABELS e2e TIMEOUT 300)
    add_dependencies(localizer_sim_e2e localizer)  # The test runs the CLI too.
  endif()
  # The real chain through the CLIs (simulate -> mapbuilder -> tiler -> localizer -> evaluate).
  if(TARGET simulate AND TARGET mapbuilder AND TARGET tiler AND TARGET evaluate)
    helimap_add_test(localizer real_chain SRCS real_chain_test.cc DEPS helimap_localizer_io
      helimap_sim nlohmann_json::nlohmann_json LABELS e2e TIMEOUT 900)
    add_dependencies(localizer_real_chain localizer simulate mapbuilder tiler evaluate featuredb)
  endif()
endif()
# cameras.json / mount.json readers, compiled into the fuzzer with only what they need
# (docs/fuzzing.md).
helimap_add_fuzzer(fuzz_localizer_io
  SRCS fuzz_localizer_io.cc ${PROJECT_SOURCE_DIR}/localizer/io.cc
    ${PROJECT_SOURCE_DIR}/localizer/geometry.cc
  DEPS helimap_base ${OpenCV_LIBS} Eigen3::Eigen nlohmann_json::nlohmann_json)
