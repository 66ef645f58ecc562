cmake_minimum_required(VERSION 3.22)
project(helimap VERSION 0.1.0 LANGUAGES C CXX)

# helimap: aerial images -> copter-generated map (CGM) package -> rover localization.
# Layering (one way): base <- colmap_io/featuredb <- features <- geomatch <- {localizer, mapbuilder,
# tiler} <- CLIs.

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(HELIMAP_ROVER_ONLY "Build only what a rover needs: base, featuredb, features, localizer (no COLMAP, OpenImageIO, Ceres, SQLite)" OFF)
option(HELIMAP_WERROR "Treat compiler warnings as errors (CI turns this on)" OFF)
option(HELIMAP_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(HELIMAP_FUZZ "Build libFuzzer targets (needs clang)" OFF)
option(HELIMAP_BUILD_TESTS "Build the GoogleTest suites" ON)
option(HELIMAP_BUILD_BENCH "Build the benchmarks in bench/" ON)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake /usr/share/cmake/geographiclib)
include(HelimapHelpers)

# --- Dependencies. The rover set is OpenCV + Eigen + xxHash only. ---
find_package(Threads REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs features2d flann calib3d videoio video)
find_package(nlohmann_json 3 REQUIRED)
find_path(XXHASH_INCLUDE_DIR xxhash.h REQUIRED)
find_library(XXHASH_LIBRARY xxhash REQUIRED)
add_library(helimap_xxhash INTERFACE)
target_include_directories(helimap_xxhash SYSTEM INTERFACE ${XXHASH_INCLUDE_DIR})
target_link_libraries(helimap_xxhash INTERFACE ${XXHASH_LIBRARY})

if(NOT HELIMAP_ROVER_ONLY)
  find_package(SQLite3 REQUIRED)
  find_package(Ceres REQUIRED)
  find_package(OpenImageIO REQUIRED)
  find_package(GeographicLib REQUIRED)  # Debian ships FindGeographicLib.cmake, no targets.
  add_library(helimap_geographiclib INTERFACE)
  target_include_directories(helimap_geographiclib SYSTEM INTERFACE ${GeographicLib_INCLUDE_DIRS})
  target_link_libraries(helimap_geographiclib INTERFACE ${GeographicLib_LIBRARIES})
  find_program(COLMAP_EXECUTABLE colmap)
  if(NOT COLMAP_EXECUTABLE)
    message(WARNING "colmap not found: mapbuilder will fail at run time; run scripts/install_deps.sh")
  endif()
endif()

if(HELIMAP_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
endif()

# --- Components. Each folder is one library plus a thin CLI; a folder that is not there yet is
# skipped so that components can land one at a time. ---
# HELIMAP_COMPONENTS_FILTER (a ;-list) restricts the build to some components, e.g. to work on one
# while another does not build; empty means all.
set(HELIMAP_COMPONENTS_FILTER "" CACHE STRING "Only build these components (;-separated); empty = all")
set(HELIMAP_ROVER_COMPONENTS base colmap_io featuredb features geomatch localizer)
set(HELIMAP_GROUND_COMPONENTS sim mapbuilder tiler)
set(HELIMAP_COMPONENTS ${HELIMAP_ROVER_COMPONENTS})
if(NOT HELIMAP_ROVER_ONLY)
  list(APPEND HELIMAP_COMPONENTS ${HELIMAP_GROUND_COMPONENTS})
endif()
if(HELIMAP_COMPONENTS_FILTER)
  set(_kept "")
  foreach(component IN LISTS HELIMAP_COMPONENTS)
    if(component IN_LIST HELIMAP_COMPONENTS_FILTER)
      list(APPEND _kept ${component})
    endif()
  endforeach()
  set(HELIMAP_COMPONENTS ${_kept})
endif()
foreach(component IN LISTS HELIMAP_COMPONENTS)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${component}/CMakeLists.txt)
    add_subdirectory(${component})
  endif()
endforeach()

if(HELIMAP_BUILD_TESTS)
  add_subdirectory(tests)
endif()
if(HELIMAP_BUILD_BENCH AND NOT HELIMAP_ROVER_ONLY AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/bench/CMakeLists.txt)
  add_subdirectory(bench)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/examples/CMakeLists.txt)
  add_subdirectory(examples)
endif()
