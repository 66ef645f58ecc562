// Tests of tests/skip_or_fail.h: which values of $CI make a missing dependency fail a test, and
// that the macro reports a skip or a fatal failure accordingly.
#include "tests/skip_or_fail.h"

#include <gtest/gtest-spi.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <optional>
#include <string>

namespace helimap::testing {
namespace {

TEST(SkipOrFail, CiTrueOrOneFailsAnythingElseSkips) {
  EXPECT_EQ(MissingDependencyActionFor(nullptr), MissingDependencyAction::kSkip);
  for (const char* ci : {"true", "TRUE", "True", "1", " true\n", "1 "}) {
    EXPECT_EQ(MissingDependencyActionFor(ci), MissingDependencyAction::kFail) << "'" << ci << "'";
  }
  for (const char* ci : {"", "false", "0", "no", "yes", "truee", "10", " "}) {
    EXPECT_EQ(MissingDependencyActionFor(ci), MissingDependencyAction::kSkip) << "'" << ci << "'";
  }
}

// Sets $CI for the scope (unset for nullopt) and restores the previous value.
class ScopedCiEnv {
 public:
  explicit ScopedCiEnv(const std::optional<std::string>& value) {
    if (const char* old = std::getenv("CI")) old_ = old;
    if (value) {
      setenv("CI", value->c_str(), 1);
    } else {
      unsetenv("CI");
    }
  }
  ~ScopedCiEnv() {
    if (old_) {
      setenv("CI", old_->c_str(), 1);
    } else {
      unsetenv("CI");
    }
  }
  ScopedCiEnv(const ScopedCiEnv&) = delete;
  ScopedCiEnv& operator=(const ScopedCiEnv&) = delete;

 private:
  std::optional<std::string> old_;
};

void MissingTool() { HELIMAP_SKIP_OR_FAIL(std::string("frobnicator not installed")); }

// Runs MissingTool() with $CI = `ci` and returns the single test-part result it reported.
::testing::TestPartResult ReportOfMissingTool(const std::optional<std::string>& ci) {
  ScopedCiEnv env(ci);
  ::testing::TestPartResultArray results;
  {
    ::testing::ScopedFakeTestPartResultReporter reporter(
        ::testing::ScopedFakeTestPartResultReporter::INTERCEPT_ONLY_CURRENT_THREAD, &results);
    MissingTool();
  }
  EXPECT_EQ(results.size(), 1);
  return results.size() > 0
             ? results.GetTestPartResult(0)
             : ::testing::TestPartResult(::testing::TestPartResult::kSuccess, "", 0, "no result");
}

TEST(SkipOrFail, MacroSkipsOffCiAndFailsUnderCi) {
  const ::testing::TestPartResult off_ci = ReportOfMissingTool(std::nullopt);
  EXPECT_TRUE(off_ci.skipped());
  EXPECT_NE(std::string(off_ci.message()).find("frobnicator not installed"), std::string::npos);
  EXPECT_TRUE(ReportOfMissingTool(std::string("false")).skipped());

  const ::testing::TestPartResult under_ci = ReportOfMissingTool(std::string("true"));
  EXPECT_TRUE(under_ci.fatally_failed());
  EXPECT_NE(std::string(under_ci.message()).find("frobnicator not installed"), std::string::npos);
  EXPECT_NE(std::string(under_ci.message()).find("missing dependency under CI"), std::string::npos);
  EXPECT_TRUE(ReportOfMissingTool(std::string("1")).fatally_failed());
}

}  // namespace
}  // namespace helimap::testing
