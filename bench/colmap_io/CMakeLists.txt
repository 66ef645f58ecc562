# colmap_io reader benchmark: prints a table, run by hand (build/bin/bench_colmap_io).
helimap_add_executable(bench_colmap_io SRCS colmap_io_bench.cc DEPS helimap_colmap_db)
