# sim: the Mars-yard simulator (procedural terrain, ray-cast rendering, survey/traverse scenarios,
# scene folders) and the evaluation of estimated poses against its ground truth.
file(GLOB _sim_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER _sim_srcs EXCLUDE REGEX "_main\\.cc$")
# featuredb for the geodesy (featuredb/geodesy.h) behind sim/geodesy.h.
helimap_add_library(helimap_sim
  SRCS ${_sim_srcs}
  DEPS helimap_base helimap_featuredb ${OpenCV_LIBS} Eigen3::Eigen
  PRIVATE_DEPS nlohmann_json::nlohmann_json)
helimap_add_executable(simulate SRCS simulate_main.cc DEPS helimap_sim nlohmann_json::nlohmann_json)
# evaluate reads map packages (--map) to align their frame to the world.
helimap_add_executable(evaluate SRCS evaluate_main.cc
  DEPS helimap_sim helimap_featuredb nlohmann_json::nlohmann_json)
