# One subfolder of tests per component; a component's tests are added when its folder exists.
# Whole-pipeline tests live with the component they end in (e.g. tests/localizer/real_chain_test.cc).
foreach(component IN LISTS HELIMAP_COMPONENTS)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${component}/CMakeLists.txt)
    add_subdirectory(${component})
  endif()
endforeach()
