if(TARGET helimap_localizer_io)
  helimap_add_executable(rover_localization SRCS rover_localization.cc DEPS helimap_localizer_io)
endif()
