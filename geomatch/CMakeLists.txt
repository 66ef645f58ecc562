# geomatch: registering imagery on map images.
#   helimap_tracking       flight-video tracking on a map image (papers/000); rover-light:
#                          base + features + OpenCV (nlohmann_json, header-only, privately).
#   helimap_orbital_check  MST / graph-edit-distance consistency of a map package with an orbital
#                          image and robust ICP correction (papers/001).
#   geomatch               CLI: `geomatch track ...` and `geomatch check-orbital ...`.
helimap_add_library(helimap_tracking
  SRCS tracking.cc georef.cc track_output.cc track_command.cc
  DEPS helimap_base helimap_featuredb helimap_features ${OpenCV_LIBS}
  PRIVATE_DEPS nlohmann_json::nlohmann_json)

if(TARGET helimap_featuredb)
  helimap_add_library(helimap_orbital_check
    SRCS graph_match.cc icp2d.cc orbital_check.cc orbital_report.cc check_orbital_command.cc
    DEPS helimap_tracking helimap_featuredb Eigen3::Eigen ${OpenCV_LIBS}
    PRIVATE_DEPS nlohmann_json::nlohmann_json)
  helimap_add_executable(geomatch SRCS geomatch_main.cc DEPS helimap_tracking helimap_orbital_check)
endif()
