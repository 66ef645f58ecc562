if(NOT TARGET helimap_mapbuilder)
  return()
endif()
helimap_add_test(mapbuilder geo_registration SRCS geo_registration_test.cc DEPS helimap_mapbuilder)
if(TARGET helimap_featuredb)
  helimap_add_test(mapbuilder geodesy_agreement SRCS geodesy_agreement_test.cc
    DEPS helimap_mapbuilder helimap_featuredb helimap_geographiclib TIMEOUT 60)
endif()
helimap_add_test(mapbuilder inputs SRCS inputs_test.cc DEPS helimap_mapbuilder)
helimap_add_test(mapbuilder telemetry SRCS telemetry_test.cc DEPS helimap_mapbuilder TIMEOUT 60)
helimap_add_test(mapbuilder matching SRCS matching_test.cc DEPS helimap_mapbuilder)
if(HELIMAP_MAPBUILDER_PIPELINE)
  helimap_add_test(mapbuilder model_completion SRCS model_completion_test.cc
    DEPS helimap_mapbuilder)
  helimap_add_test(mapbuilder stage_keys SRCS stage_keys_test.cc DEPS helimap_mapbuilder)
  helimap_add_test(mapbuilder pipeline SRCS pipeline_test.cc DEPS helimap_mapbuilder TIMEOUT 900)
endif()
if(HELIMAP_MAPBUILDER_PIPELINE)
  # The 75 real Caliterra photographs (skipped when ../shared/datasets/caliterra is absent).
  helimap_add_test(mapbuilder caliterra SRCS caliterra_test.cc DEPS helimap_mapbuilder LABELS e2e
    TIMEOUT 1500)
endif()
if(HELIMAP_MAPBUILDER_PIPELINE AND TARGET helimap_sim)
  helimap_add_test(mapbuilder sim_scene SRCS sim_scene_test.cc DEPS helimap_mapbuilder helimap_sim
    TIMEOUT 900)
endif()
# The telemetry and cameras.json parsers, compiled into the fuzzer with only what they need
# (docs/fuzzing.md).
helimap_add_fuzzer(fuzz_mapbuilder_inputs
  SRCS fuzz_mapbuilder_inputs.cc ${PROJECT_SOURCE_DIR}/mapbuilder/telemetry.cc
    ${PROJECT_SOURCE_DIR}/mapbuilder/image_input.cc
  DEPS helimap_base OpenImageIO::OpenImageIO ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
