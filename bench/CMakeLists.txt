# Benchmarks: run by hand, each prints a table. One subfolder per component (bench/<component>/).
foreach(component IN LISTS HELIMAP_COMPONENTS)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${component}/CMakeLists.txt)
    add_subdirectory(${component})
  endif()
endforeach()
