# One subfolder of tests per component; a component's tests are added when its folder exists.
foreach(component IN LISTS HELIMAP_COMPONENTS ITEMS e2e)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${component}/CMakeLists.txt AND
     (component STREQUAL "e2e" OR TARGET ${component} OR TARGET helimap_${component}))
    add_subdirectory(${component})
  endif()
endforeach()
