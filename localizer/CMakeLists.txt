# localizer: the rover side. Package + query images (+ odometry) -> pose / belief. Light by design:
# base, featuredb, features, OpenCV (core, imgproc, features2d, flann, calib3d) and Eigen only;
# never COLMAP, Ceres, SQLite or OpenImageIO (it builds with HELIMAP_ROVER_ONLY=ON).
set(_localizer_srcs
  geometry.cc
  image_similarity.cc
  particle_filter.cc
  pnp.cc
)
set(_localizer_deps helimap_base opencv_core opencv_imgproc opencv_features2d opencv_flann
  opencv_calib3d Eigen3::Eigen)
helimap_add_library(helimap_localizer SRCS ${_localizer_srcs} DEPS ${_localizer_deps})
