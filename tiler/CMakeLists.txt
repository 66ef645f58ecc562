# tiler: CGM package -> tiled package (keypoint tiles with prebuilt indices, summarization and
# compression), elevation model, orthomosaic (tiled mip-mapped TIFF, XYZ tiles, GeoTIFF) and
# mission extracts; the `tiler` CLI. Ground segment only (OpenImageIO, libgeotiff).
find_path(GEOTIFF_INCLUDE_DIR geotiff.h PATH_SUFFIXES geotiff)
find_library(GEOTIFF_LIBRARY geotiff)
find_path(TIFF_INCLUDE_DIR tiffio.h)
find_library(TIFF_LIBRARY tiff)
if(NOT GEOTIFF_INCLUDE_DIR OR NOT GEOTIFF_LIBRARY OR NOT TIFF_LIBRARY)
  message(FATAL_ERROR "tiler needs libgeotiff and libtiff (scripts/install_deps.sh: libgeotiff-dev)")
endif()
add_library(helimap_geotiff INTERFACE)
target_include_directories(helimap_geotiff SYSTEM INTERFACE ${GEOTIFF_INCLUDE_DIR} ${TIFF_INCLUDE_DIR})
target_link_libraries(helimap_geotiff INTERFACE ${GEOTIFF_LIBRARY} ${TIFF_LIBRARY})

file(GLOB _tiler_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER _tiler_srcs EXCLUDE REGEX "_main\\.cc$")
helimap_add_library(helimap_tiler
  SRCS ${_tiler_srcs}
  DEPS helimap_base helimap_featuredb helimap_features ${OpenCV_LIBS} Eigen3::Eigen
  PRIVATE_DEPS nlohmann_json::nlohmann_json helimap_geographiclib OpenImageIO::OpenImageIO
               helimap_geotiff)
helimap_add_executable(tiler SRCS tiler_main.cc DEPS helimap_tiler)
