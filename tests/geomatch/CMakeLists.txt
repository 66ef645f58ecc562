# geomatch tests: one CTest per *_test.cc; the simulated-flight test needs helimap_sim.
helimap_add_test(geomatch tracking SRCS tracking_test.cc DEPS helimap_tracking TIMEOUT 120)
helimap_add_test(geomatch georef SRCS georef_test.cc DEPS helimap_tracking TIMEOUT 60)
if(TARGET helimap_orbital_check)
  helimap_add_test(geomatch graph_icp SRCS graph_icp_test.cc DEPS helimap_orbital_check TIMEOUT 60)
endif()
if(TARGET helimap_sim)
  helimap_add_test(geomatch sim_flight SRCS sim_flight_test.cc DEPS helimap_tracking helimap_sim
                   TIMEOUT 300)
endif()
if(TARGET helimap_sim AND TARGET helimap_orbital_check)
  helimap_add_test(geomatch orbital_e2e SRCS orbital_e2e_test.cc
                   DEPS helimap_orbital_check helimap_sim TIMEOUT 300)
endif()
if(TARGET helimap_sim)
  helimap_add_test(geomatch track_video SRCS track_video_test.cc DEPS helimap_tracking helimap_sim
                   TIMEOUT 300)
endif()
if(TARGET helimap_sim AND TARGET helimap_orbital_check AND TARGET helimap_tiler)
  helimap_add_test(geomatch orbital_mosaic SRCS orbital_mosaic_test.cc
                   DEPS helimap_orbital_check helimap_sim helimap_tiler TIMEOUT 300)
endif()
if(TARGET helimap_sim AND TARGET helimap_orbital_check)
  helimap_add_test(geomatch orbital_noharm SRCS orbital_noharm_test.cc
                   DEPS helimap_orbital_check helimap_sim TIMEOUT 600)
endif()
