helimap_add_test(featuredb package_io SRCS package_io_test.cc DEPS helimap_featuredb TIMEOUT 120)
helimap_add_test(featuredb corruption SRCS corruption_test.cc DEPS helimap_featuredb TIMEOUT 300)
helimap_add_test(featuredb atomic_write SRCS atomic_write_test.cc DEPS helimap_featuredb TIMEOUT 120)
helimap_add_test(featuredb geodesy SRCS geodesy_test.cc DEPS helimap_featuredb TIMEOUT 60)
if(TARGET featuredb)
  helimap_add_test(featuredb cli SRCS cli_test.cc DEPS helimap_featuredb_export TIMEOUT 120)
endif()
# The featuredb sources are compiled into the fuzzer so that they get libFuzzer's coverage
# instrumentation (helimap_add_fuzzer only instruments the fuzzer's own sources).
helimap_add_fuzzer(fuzz_featuredb_reader
  SRCS fuzz_package_reader.cc
    ${PROJECT_SOURCE_DIR}/featuredb/map_data.cc ${PROJECT_SOURCE_DIR}/featuredb/section_codec.cc
    ${PROJECT_SOURCE_DIR}/featuredb/package_writer.cc
    ${PROJECT_SOURCE_DIR}/featuredb/package_reader.cc
  DEPS helimap_base helimap_xxhash)
