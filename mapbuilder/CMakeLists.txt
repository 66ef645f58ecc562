# mapbuilder: aerial images or video -> COLMAP SfM -> geo-registered copter-generated map package.
# The stand-alone parts (image/EXIF input, telemetry, video keyframes, COLMAP subprocess, pair
# selection, geometric verification, geo-registration, report) always build; the pipeline and the
# CLI need colmap_io, featuredb and features and are added when those targets exist.
set(_mb_srcs
  geo_registration.cc
  image_input.cc
  telemetry.cc
  colmap_runner.cc
  pair_selection.cc
  geometric_verification.cc
  video_input.cc
  report.cc)
# calcOpticalFlowPyrLK lives in OpenCV's video module, which the top level does not request.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs features2d flann calib3d videoio video)
set(_mb_deps helimap_base ${OpenCV_LIBS} Eigen3::Eigen Ceres::ceres helimap_geographiclib
  OpenImageIO::OpenImageIO nlohmann_json::nlohmann_json Threads::Threads)
set(HELIMAP_MAPBUILDER_PIPELINE OFF)
if(TARGET helimap_colmap_db AND TARGET helimap_colmap_model AND TARGET helimap_featuredb AND
   TARGET helimap_features)
  set(HELIMAP_MAPBUILDER_PIPELINE ON)
  list(APPEND _mb_srcs pipeline.cc stage_cache.cc stage_input.cc stage_features.cc
    stage_matching.cc stage_mapper.cc stage_georef.cc stage_package.cc stage_report.cc feature_cache.cc pair_matching.cc model_merge.cc
    model_completion.cc)
  list(APPEND _mb_deps helimap_colmap_db helimap_colmap_model helimap_featuredb helimap_features)
endif()
foreach(_src IN LISTS _mb_srcs)
  if(NOT EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${_src})
    list(REMOVE_ITEM _mb_srcs ${_src})
  endif()
endforeach()
helimap_add_library(helimap_mapbuilder SRCS ${_mb_srcs} DEPS ${_mb_deps})
set(HELIMAP_MAPBUILDER_PIPELINE ${HELIMAP_MAPBUILDER_PIPELINE} PARENT_SCOPE)
if(HELIMAP_MAPBUILDER_PIPELINE AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/main.cc)
  helimap_add_executable(mapbuilder SRCS main.cc DEPS helimap_mapbuilder)
  # `mapbuilder check-orbital` is geomatch's command (geomatch/check_orbital_command.h), present
  # when geomatch is built.
  if(TARGET helimap_orbital_check)
    target_link_libraries(mapbuilder PRIVATE helimap_orbital_check)
    target_compile_definitions(mapbuilder PRIVATE HELIMAP_HAVE_ORBITAL_CHECK=1)
  endif()
endif()
