// Stage markers of the map builder pipeline (mapbuilder/pipeline.h): a stage that completed writes
// `stage_<name>.json` into the work folder, holding its cache key, its wall time and the figures
// a resumed run needs instead of running it again. A stage's key is the hash of the previous
// stage's key and of the serialized options the stage reads (mapbuilder/stages.h), so a changed
// option re-runs its stage and every later one.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "base/status.h"
#include "mapbuilder/pipeline.h"

namespace helimap {
namespace mapbuilder {

// Seconds of a monotonic clock (for stage wall times).
double Now();

// XXH3-64 of `s` as 16 lower-case hex digits.
std::string HexHash(const std::string& s);

// A stage's cache key: HexHash of the previous stage's key ("" for the first stage), the stage's
// name and the compact JSON dump of the options it reads.
std::string StageKey(const std::string& previous_key, const std::string& stage,
                     const nlohmann::json& options);

// The completed-stage markers of one work folder. Not thread-safe (the driver is sequential).
struct StageState {
  std::string dir;                              // The work folder.
  bool force = false;                           // Ignore markers: every stage runs.
  std::vector<StageTiming>* timings = nullptr;  // Receives one entry per Done() / Complete().

  // work/stage_<stage>.json.
  std::string MarkerPath(const std::string& stage) const;

  // True (and the stored figures in *out when out is not null) when `stage` completed with
  // `hash`; records the stored wall time as resumed.
  bool Done(const std::string& stage, const std::string& hash, nlohmann::json* out) const;

  // Writes the marker of `stage` (figures + hash, complete, seconds) atomically and records the
  // wall time.
  Status Complete(const std::string& stage, const std::string& hash, double seconds,
                  nlohmann::json figures) const;
};

}  // namespace mapbuilder
}  // namespace helimap
