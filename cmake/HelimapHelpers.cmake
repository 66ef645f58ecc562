# Helper functions so that every library, CLI and test gets the same warnings and options.

set(HELIMAP_WARNINGS -Wall -Wextra -Wnon-virtual-dtor -Woverloaded-virtual -Wno-unused-parameter)
if(HELIMAP_WERROR)
  list(APPEND HELIMAP_WARNINGS -Werror)
endif()

# _GLIBCXX_ASSERTIONS bounds-checks std::vector::operator[] and friends: ASan misses an index past
# size() that is still within capacity().
if(HELIMAP_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined
    -D_GLIBCXX_ASSERTIONS)
  add_link_options(-fsanitize=address,undefined)
endif()

# With HELIMAP_FUZZ every library is instrumented for coverage (fuzzer-no-link) and sanitized, so
# that a fuzz target sees the edges of the parsers it links, not only of its own source file.
if(HELIMAP_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "HELIMAP_FUZZ=ON needs clang: CC=clang CXX=clang++ cmake ...")
  endif()
  # -fno-sanitize-recover: a UBSan report aborts, so that libFuzzer records it as a crash instead
  # of printing it and going on.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
    -fno-sanitize-recover=undefined -D_GLIBCXX_ASSERTIONS)
  add_link_options(-fsanitize=address,undefined)
endif()

function(_helimap_common target)
  target_compile_options(${target} PRIVATE ${HELIMAP_WARNINGS})
endfunction()

# helimap_add_library(NAME SRCS a.cc b.cc DEPS lib1 lib2 [PRIVATE_DEPS ...])
# Builds a static library whose headers are included as "component/file.h" from the repo root.
function(helimap_add_library name)
  cmake_parse_arguments(ARG "" "" "SRCS;DEPS;PRIVATE_DEPS" ${ARGN})
  add_library(${name} STATIC ${ARG_SRCS})
  target_include_directories(${name} PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(${name} PUBLIC ${ARG_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
  set_target_properties(${name} PROPERTIES POSITION_INDEPENDENT_CODE ON)
  _helimap_common(${name})
endfunction()

# helimap_add_executable(NAME SRCS main.cc DEPS lib1 ...): a CLI, installed to bin/.
function(helimap_add_executable name)
  cmake_parse_arguments(ARG "" "" "SRCS;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SRCS})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS})
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
  _helimap_common(${name})
  install(TARGETS ${name} RUNTIME DESTINATION bin)
endfunction()

# helimap_add_test(COMPONENT NAME SRCS x_test.cc DEPS lib [LABELS slow] [TIMEOUT s])
# Registers a GoogleTest binary with CTest as "component/name"; tests run with the source tree's
# root as working directory so that ../shared/datasets is found by its relative path.
function(helimap_add_test component name)
  cmake_parse_arguments(ARG "" "TIMEOUT" "SRCS;DEPS;LABELS" ${ARGN})
  set(target ${component}_${name})
  add_executable(${target} ${ARG_SRCS})
  target_link_libraries(${target} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gtest_main GTest::gmock)
  set_target_properties(${target} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tests)
  _helimap_common(${target})
  add_test(NAME ${component}/${name} COMMAND ${target} WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 600)
  endif()
  set_tests_properties(${component}/${name} PROPERTIES TIMEOUT ${ARG_TIMEOUT}
    ENVIRONMENT "HELIMAP_BIN_DIR=${PROJECT_BINARY_DIR}/bin;HELIMAP_SOURCE_DIR=${PROJECT_SOURCE_DIR};QT_QPA_PLATFORM=offscreen")
  if(ARG_LABELS)
    set_tests_properties(${component}/${name} PROPERTIES LABELS "${ARG_LABELS}")
  endif()
endfunction()

# helimap_add_fuzzer(NAME SRCS f.cc DEPS lib): a libFuzzer target, built only with HELIMAP_FUZZ=ON
# and clang. With a seed corpus in tests/fuzz_corpus/NAME it is also a CTest test, fuzz/NAME
# (label "fuzz"), that runs it for HELIMAP_FUZZ_SECONDS from those seeds and fails on any finding
# (scripts/run_fuzzer.sh). See docs/fuzzing.md.
set(HELIMAP_FUZZ_SECONDS 20 CACHE STRING "Seconds each fuzz/<target> CTest test fuzzes")
function(helimap_add_fuzzer name)
  cmake_parse_arguments(ARG "" "" "SRCS;DEPS" ${ARGN})
  if(NOT HELIMAP_FUZZ)
    return()
  endif()
  add_executable(${name} ${ARG_SRCS})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS})
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/fuzz)
  set(seeds ${PROJECT_SOURCE_DIR}/tests/fuzz_corpus/${name})
  if(EXISTS ${seeds} AND HELIMAP_BUILD_TESTS)
    add_test(NAME fuzz/${name}
      COMMAND ${PROJECT_SOURCE_DIR}/scripts/run_fuzzer.sh $<TARGET_FILE:${name}> ${seeds}
        ${PROJECT_BINARY_DIR}/fuzz/run/${name} ${HELIMAP_FUZZ_SECONDS})
    math(EXPR timeout "${HELIMAP_FUZZ_SECONDS} + 120")
    set_tests_properties(fuzz/${name} PROPERTIES LABELS fuzz TIMEOUT ${timeout})
  endif()
endfunction()
