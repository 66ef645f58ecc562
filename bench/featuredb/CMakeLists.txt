# featuredb benchmark, run by hand; prints a table:
#   build/bin/bench_featuredb [--landmarks 1000000] [--images 200] [--dir /tmp/featuredb_bench]
# Time and peak memory to open a .hmap package and touch every landmark (record + 128-byte
# descriptor), beside reading the same data from a COLMAP database.db + binary model.
if(TARGET helimap_colmap_db)
  helimap_add_executable(bench_featuredb SRCS package_bench.cc
    DEPS helimap_featuredb helimap_colmap_db)
endif()
