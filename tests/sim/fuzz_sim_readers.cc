// libFuzzer target over the simulator's and evaluator's file readers (docs/fuzzing.md). The
// first input byte picks the reader (% 4), the rest is the input:
//   0  an estimate CSV (ParseEstimates);
//   1  a particle CSV (ParseParticles);
//   2  a camera JSON (CameraModel::FromJson);
//   3  a scene's ground truth and an estimate: the rest split at NUL bytes into rover/path.csv,
//      rover/poses.csv, aerial/poses.csv (written to a scratch folder in /dev/shm and read by
//      ReadGroundTruth) and an estimate CSV, then Evaluate() and its JSON/text reports.
// A crash or a sanitizer report is a finding.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "sim/camera.h"
#include "sim/evaluate.h"

namespace {

using namespace helimap::sim;  // NOLINT

const std::string& ScratchDir() {
  static const std::string* dir = [] {
    auto* d = new std::string("/dev/shm/helimap_fuzz_sim_" + std::to_string(::getpid()));
    std::filesystem::create_directories(*d + "/rover");
    std::filesystem::create_directories(*d + "/aerial");
    std::atexit([] { std::filesystem::remove_all(ScratchDir()); });
    return d;
  }();
  return *dir;
}

void WriteOrRemove(const std::string& path, const std::vector<std::string>& parts, size_t i) {
  if (i < parts.size()) {
    std::ofstream(path, std::ios::binary | std::ios::trunc) << parts[i];
  } else {
    std::remove(path.c_str());
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const std::string text(reinterpret_cast<const char*>(data + 1), size - 1);
  switch (data[0] % 4) {
    case 0:
      (void)ParseEstimates(text, "fuzz.csv");
      break;
    case 1:
      (void)ParseParticles(text, "fuzz.csv");
      break;
    case 2:
      if (auto c = CameraModel::FromJson(text, "fuzz.json"); c.ok()) {
        if (!CameraModel::FromJson(c->ToJson(), "again.json").ok()) std::abort();
      }
      break;
    case 3: {
      std::vector<std::string> parts(1);
      for (char ch : text) {
        if (ch == '\0') {
          parts.emplace_back();
        } else {
          parts.back() += ch;
        }
      }
      const std::string& dir = ScratchDir();
      WriteOrRemove(dir + "/rover/path.csv", parts, 0);
      WriteOrRemove(dir + "/rover/poses.csv", parts, 1);
      WriteOrRemove(dir + "/aerial/poses.csv", parts, 2);
      auto truth = ReadGroundTruth(dir);
      if (!truth.ok() || parts.size() < 4) break;
      auto estimates = ParseEstimates(parts[3], "fuzz_estimates.csv");
      if (!estimates.ok()) break;
      auto result = Evaluate(*truth, *estimates, EvaluationOptions());
      if (result.ok()) {
        (void)EvaluationToJson(*result);
        (void)EvaluationToText(*result);
      }
      break;
    }
  }
  return 0;
}
