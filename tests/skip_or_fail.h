// What a test does when something it needs is absent: a tool (COLMAP, ffmpeg, a built CLI), a data
// set under ../shared/datasets, an environment that ctest sets.
//
// On a developer's machine the test skips and says why. Under CI (the environment variable CI is
// "true" or "1", as GitHub Actions, GitLab CI and most runners set it) the test fails instead, so
// that a skip never passes for a pass where the dependency was meant to be there
// (the house style's rule for tests). Use it where GTEST_SKIP() would otherwise stand:
//
//   if (!PathExists(Bin())) HELIMAP_SKIP_OR_FAIL(Bin() + " not built");
//
// Like GTEST_SKIP() and FAIL(), the macro returns from the enclosing void function (a test body,
// SetUp()), so it cannot be used in a function that returns a value.
#pragma once

#include <gtest/gtest.h>

#include <cctype>
#include <cstdlib>
#include <string>

namespace helimap::testing {

// The decision of HELIMAP_SKIP_OR_FAIL.
enum class MissingDependencyAction {
  kSkip,  // Not under CI: skip, with the message.
  kFail,  // Under CI: a missing dependency is a failure.
};

// The action for a value of the CI environment variable (nullptr when unset). "true" and "1" (any
// letter case, surrounding blanks ignored) mean CI; anything else, including "false", "0" and "",
// means a developer's machine.
inline MissingDependencyAction MissingDependencyActionFor(const char* ci_env) {
  if (ci_env == nullptr) return MissingDependencyAction::kSkip;
  std::string v(ci_env);
  const size_t a = v.find_first_not_of(" \t\r\n");
  const size_t b = v.find_last_not_of(" \t\r\n");
  v = a == std::string::npos ? "" : v.substr(a, b - a + 1);
  for (char& c : v) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return v == "true" || v == "1" ? MissingDependencyAction::kFail : MissingDependencyAction::kSkip;
}

// The action for this process's environment ($CI).
inline MissingDependencyAction MissingDependencyActionFromEnv() {
  return MissingDependencyActionFor(std::getenv("CI"));
}

}  // namespace helimap::testing

// Skips the current test with `msg` (anything convertible to std::string), or fails it when the
// tests run under CI. Returns from the enclosing function either way.
#define HELIMAP_SKIP_OR_FAIL(msg)                                                          \
  do {                                                                                     \
    const std::string helimap_missing_dependency_msg_ = (msg);                             \
    if (::helimap::testing::MissingDependencyActionFromEnv() ==                            \
        ::helimap::testing::MissingDependencyAction::kFail) {                              \
      FAIL() << "missing dependency under CI (CI=" << std::getenv("CI")                    \
             << "), which fails instead of skipping: " << helimap_missing_dependency_msg_; \
    }                                                                                      \
    GTEST_SKIP() << helimap_missing_dependency_msg_;                                       \
  } while (false)
