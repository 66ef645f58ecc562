# One CTest per *_test.cc: tiler/<name>.
file(GLOB _tiler_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
foreach(src IN LISTS _tiler_tests)
  get_filename_component(name ${src} NAME_WE)
  string(REGEX REPLACE "_test$" "" name ${name})
  set(_deps helimap_tiler)
  if(TARGET helimap_sim)
    list(APPEND _deps helimap_sim)
  endif()
  helimap_add_test(tiler ${name} SRCS ${src} DEPS ${_deps} OpenImageIO::OpenImageIO helimap_geotiff
                   TIMEOUT 300)
endforeach()
