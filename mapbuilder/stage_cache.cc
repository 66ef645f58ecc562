#include "mapbuilder/stage_cache.h"

#include <chrono>
#include <cstdio>

#include "base/checksum.h"
#include "base/file_util.h"

namespace helimap {
namespace mapbuilder {
using nlohmann::json;

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

std::string HexHash(const std::string& s) {
  char buf[17];
  std::snprintf(buf, sizeof(buf), "%016llx",
                static_cast<unsigned long long>(Xxh3_64(s.data(), s.size())));
  return buf;
}

std::string StageKey(const std::string& previous_key, const std::string& stage,
                     const json& options) {
  return HexHash(previous_key + "|" + stage + "|" + options.dump());
}

std::string StageState::MarkerPath(const std::string& stage) const {
  return dir + "/stage_" + stage + ".json";
}

bool StageState::Done(const std::string& stage, const std::string& hash, json* out) const {
  if (force) return false;
  auto text = ReadFileToString(MarkerPath(stage));
  if (!text.ok()) return false;
  try {
    json j = json::parse(*text);
    if (j.value("hash", "") != hash || !j.value("complete", false)) return false;
    if (out) *out = j;
    timings->push_back({stage, j.value("seconds", 0.0), true});
    return true;
  } catch (const std::exception&) {
    return false;
  }
}

Status StageState::Complete(const std::string& stage, const std::string& hash, double seconds,
                            json figures) const {
  figures["hash"] = hash;
  figures["complete"] = true;
  figures["seconds"] = seconds;
  timings->push_back({stage, seconds, false});
  return WriteFileAtomically(MarkerPath(stage), figures.dump(1));
}

}  // namespace mapbuilder
}  // namespace helimap
