# Tests of the rover localizer. Unit tests use synthetic likelihoods, constructed correspondences
# and synthetic geometry; integration tests (with helimap_sim) build a small oracle package.
if(NOT TARGET helimap_localizer)
  return()
endif()
helimap_add_test(localizer particle_filter SRCS particle_filter_test.cc DEPS helimap_localizer
  TIMEOUT 120)
helimap_add_test(localizer image_similarity SRCS image_similarity_test.cc DEPS helimap_localizer
  TIMEOUT 60)
helimap_add_test(localizer geometry SRCS geometry_test.cc DEPS helimap_localizer TIMEOUT 60)
if(TARGET helimap_localizer_io)
  helimap_add_test(localizer localizer SRCS localizer_test.cc DEPS helimap_localizer TIMEOUT 120)
endif()
