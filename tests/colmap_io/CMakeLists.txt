# colmap_io tests. The model tests build in every configuration (also HELIMAP_ROVER_ONLY); the
# database tests and the tests that run the colmap binary only in the full build.
helimap_add_test(colmap_io model SRCS model_test.cc DEPS helimap_colmap_model TIMEOUT 120)
if(NOT HELIMAP_ROVER_ONLY)
  helimap_add_test(colmap_io model_colmap SRCS model_colmap_test.cc DEPS helimap_colmap_model
    TIMEOUT 120)
  helimap_add_test(colmap_io database SRCS database_test.cc DEPS helimap_colmap_db SQLite::SQLite3
    TIMEOUT 120)
  helimap_add_test(colmap_io database_colmap SRCS database_colmap_test.cc DEPS helimap_colmap_db
    TIMEOUT 300)
endif()
helimap_add_fuzzer(fuzz_colmap_model SRCS fuzz_colmap_model.cc DEPS helimap_colmap_model)
