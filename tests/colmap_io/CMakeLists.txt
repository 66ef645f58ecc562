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
# model.cc is compiled into the fuzzer itself so that it gets libFuzzer's coverage
# instrumentation (helimap_add_fuzzer only instruments the fuzzer's own sources).
helimap_add_fuzzer(fuzz_colmap_model
  SRCS fuzz_colmap_model.cc ${PROJECT_SOURCE_DIR}/colmap_io/model.cc
  DEPS helimap_base)
# The database reader against rows a corrupt database can hold (docs/fuzzing.md).
if(NOT HELIMAP_ROVER_ONLY)
  helimap_add_fuzzer(fuzz_colmap_database
    SRCS fuzz_colmap_database.cc ${PROJECT_SOURCE_DIR}/colmap_io/database.cc
      ${PROJECT_SOURCE_DIR}/colmap_io/model.cc
    DEPS helimap_base SQLite::SQLite3)
endif()
