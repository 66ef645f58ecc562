# features: contrast equalization, the in-house SURF, OpenCV SIFT/ORB/AKAZE behind one interface,
# spatial selection, matching and serializable indices. Linked bit-for-bit by builder and rover.
file(GLOB _features_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
if(NOT _features_srcs)
  return()
endif()
set(_features_deps helimap_base ${OpenCV_LIBS} Eigen3::Eigen)
if(TARGET helimap_featuredb)
  list(APPEND _features_deps helimap_featuredb)
endif()
helimap_add_library(helimap_features SRCS ${_features_srcs} DEPS ${_features_deps})
