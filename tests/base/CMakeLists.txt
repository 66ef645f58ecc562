helimap_add_test(base base_test SRCS base_test.cc DEPS helimap_base)
helimap_add_test(base skip_or_fail SRCS skip_or_fail_test.cc DEPS helimap_base TIMEOUT 30)
helimap_add_test(base random SRCS random_test.cc DEPS helimap_base TIMEOUT 30)
