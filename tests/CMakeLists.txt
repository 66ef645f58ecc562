# One subfolder of tests per component; a component's tests are added when its folder exists.
# tests/e2e runs whole pipelines and is added only when every component is built.
foreach(component IN LISTS HELIMAP_COMPONENTS)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${component}/CMakeLists.txt)
    add_subdirectory(${component})
  endif()
endforeach()
if(NOT HELIMAP_COMPONENTS_FILTER AND NOT HELIMAP_ROVER_ONLY AND
   EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/e2e/CMakeLists.txt)
  add_subdirectory(e2e)
endif()
