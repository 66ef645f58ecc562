# localizer: the rover side. Package + query images (+ odometry) -> pose / belief. Light by design:
# base, featuredb, features, OpenCV (core, imgproc, features2d, flann, calib3d) and Eigen only;
# never COLMAP, Ceres, SQLite or OpenImageIO (it builds with HELIMAP_ROVER_ONLY=ON).
set(_localizer_srcs
  geometry.cc
  image_similarity.cc
  particle_filter.cc
  pnp.cc
)
if(TARGET helimap_featuredb AND TARGET helimap_features)
  list(APPEND _localizer_srcs localizer.cc tracker.cc)
endif()
set(_localizer_deps helimap_base opencv_core opencv_imgproc opencv_features2d opencv_flann
  opencv_calib3d Eigen3::Eigen)
helimap_add_library(helimap_localizer SRCS ${_localizer_srcs} DEPS ${_localizer_deps})
if(TARGET helimap_featuredb AND TARGET helimap_features)
  target_link_libraries(helimap_localizer PUBLIC helimap_featuredb helimap_features)
  # File readers for the CLI and the example (cameras.json, mount.json, odometry.csv): JSON and image
  # decoding stay out of the rover library itself.
  helimap_add_library(helimap_localizer_io SRCS io.cc DEPS helimap_localizer opencv_imgcodecs
    nlohmann_json::nlohmann_json)
  helimap_add_executable(localizer SRCS localizer_main.cc DEPS helimap_localizer_io)
endif()
# `localizer track` runs the geomatch engineer's video/aerial tracking command when it is built.
if(TARGET localizer AND TARGET helimap_tracking AND EXISTS ${PROJECT_SOURCE_DIR}/geomatch/track_command.h)
  target_link_libraries(localizer PRIVATE helimap_tracking)
  target_compile_definitions(localizer PRIVATE HELIMAP_HAVE_TRACKING=1)
endif()
