# geomatch benchmarks (run by hand; each prints a table).
if(TARGET helimap_sim AND TARGET helimap_tracking)
  helimap_add_executable(track_sweep SRCS track_sweep.cc DEPS helimap_tracking helimap_sim)
endif()
if(TARGET helimap_sim AND TARGET helimap_orbital_check AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/orbital_sweep.cc)
  helimap_add_executable(orbital_sweep SRCS orbital_sweep.cc DEPS helimap_orbital_check helimap_sim)
endif()
if(TARGET helimap_sim AND TARGET helimap_orbital_check AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/orbital_seeds.cc)
  helimap_add_executable(orbital_seeds SRCS orbital_seeds.cc DEPS helimap_orbital_check helimap_sim)
endif()
if(TARGET helimap_sim AND TARGET helimap_featuredb)
  helimap_add_executable(orbital_noharm SRCS orbital_noharm.cc
                         DEPS helimap_sim helimap_featuredb nlohmann_json::nlohmann_json)
endif()
