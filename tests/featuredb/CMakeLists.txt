helimap_add_test(featuredb package_io SRCS package_io_test.cc DEPS helimap_featuredb TIMEOUT 120)
helimap_add_test(featuredb corruption SRCS corruption_test.cc DEPS helimap_featuredb TIMEOUT 300)
helimap_add_test(featuredb atomic_write SRCS atomic_write_test.cc DEPS helimap_featuredb TIMEOUT 120)
