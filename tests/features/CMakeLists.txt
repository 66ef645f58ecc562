# One CTest per *_test.cc file: features/<file name without _test.cc>.
file(GLOB _feature_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
foreach(src IN LISTS _feature_tests)
  get_filename_component(name ${src} NAME_WE)
  string(REGEX REPLACE "_test$" "" name ${name})
  helimap_add_test(features ${name} SRCS ${src} DEPS helimap_features)
endforeach()
