helimap_add_test(base base_test SRCS base_test.cc DEPS helimap_base)
