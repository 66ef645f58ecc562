# sim: the Mars-yard simulator (procedural terrain, ray-cast rendering, survey/traverse scenarios,
# scene folders) and the evaluation of estimated poses against its ground truth.
file(GLOB _sim_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER _sim_srcs EXCLUDE REGEX "_main\\.cc$")
helimap_add_library(helimap_sim
  SRCS ${_sim_srcs}
  DEPS helimap_base ${OpenCV_LIBS} Eigen3::Eigen
  PRIVATE_DEPS nlohmann_json::nlohmann_json)
foreach(cli simulate evaluate)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${cli}_main.cc)
    helimap_add_executable(${cli} SRCS ${cli}_main.cc DEPS helimap_sim nlohmann_json::nlohmann_json)
  endif()
endforeach()
