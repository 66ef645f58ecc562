// libFuzzer target over the map builder's side-file parsers (docs/fuzzing.md). The first input
// byte picks the parser (% 3), the rest is the file:
//   0  a DJI .SRT subtitle file (ParseDjiSrt);
//   1  a telemetry / gps.csv file (ParseTelemetryCsv);
//   2  a cameras.json (ParseCamerasJson), then rescaled (ScaleIntrinsics).
// Whatever parses is used: telemetry is interpolated across its time range, intrinsics are
// rescaled. A crash, a sanitizer report or an unsorted / out-of-range result is a finding.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "mapbuilder/image_input.h"
#include "mapbuilder/telemetry.h"

namespace {

using namespace helimap::mapbuilder;  // NOLINT

void Die(const char* what) {
  std::fprintf(stderr, "fuzz_mapbuilder_inputs: %s\n", what);
  std::abort();
}

void UseTelemetry(const Telemetry& t) {
  if (t.samples.empty()) Die("ok with no samples");
  for (size_t i = 0; i < t.samples.size(); ++i) {
    const TelemetrySample& s = t.samples[i];
    if (!std::isfinite(s.time_s) || !std::isfinite(s.gps.lat_deg) ||
        !std::isfinite(s.gps.lon_deg) || std::abs(s.gps.lat_deg) > 90.0) {
      Die("non-finite or out-of-range sample");
    }
    if (i > 0 && s.time_s < t.samples[i - 1].time_s) Die("samples not sorted by time");
  }
  const double t0 = t.samples.front().time_s, t1 = t.samples.back().time_s;
  for (int k = 0; k <= 8; ++k) {
    const auto g = t.At(t0 + (t1 - t0) * k / 8.0);
    if (g && (!std::isfinite(g->lat_deg) || !std::isfinite(g->lon_deg))) {
      // Interpolating between two finite samples can only overflow for absurd spans.
      if (std::isfinite(t1 - t0)) Die("non-finite interpolation");
    }
  }
  (void)t.ForName(t.samples.front().name);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const std::string text(reinterpret_cast<const char*>(data + 1), size - 1);
  switch (data[0] % 3) {
    case 0:
      if (auto t = ParseDjiSrt(text, "fuzz.srt"); t.ok()) UseTelemetry(*t);
      break;
    case 1:
      if (auto t = ParseTelemetryCsv(text, "fuzz.csv"); t.ok()) UseTelemetry(*t);
      break;
    case 2:
      if (auto c = ParseCamerasJson(text, "fuzz.json"); c.ok()) {
        if (c->width <= 0 || c->height <= 0) Die("non-positive size accepted");
        const CameraIntrinsics half = ScaleIntrinsics(*c, c->width / 2 + 1, c->height / 2 + 1);
        if (half.params.size() != c->params.size()) Die("rescale changed the parameter count");
      }
      break;
  }
  return 0;
}
