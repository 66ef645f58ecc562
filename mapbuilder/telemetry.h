// GPS telemetry side files for videos and for images without EXIF GPS.
//
// Supported formats (detected from the content, not the extension):
//  - the simulator's CSV: header `frame,time_s,lat_deg,lon_deg,alt_m` (video_telemetry.csv) or
//    `name,time_s,lat_deg,lon_deg,alt_m` (gps.csv for stills);
//  - DJI `.SRT` subtitles: numbered blocks "N / HH:MM:SS,mmm --> HH:MM:SS,mmm / text", the text
//    holding the position in one of DJI's conventions: `[latitude: 22.1] [longitude: 113.9]`
//    (also misspelt `longtitude`) with `[altitude: ..]` or `[rel_alt: .. abs_alt: ..]`, or the
//    older `GPS(lon,lat,alt)` / `GPS (lon, lat, alt)` form. The time is the block's start.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "base/status.h"
#include "mapbuilder/image_input.h"

namespace helimap {
namespace mapbuilder {

// One telemetry sample.
struct TelemetrySample {
  int frame = -1;       // Video frame index when the file gives one, else -1.
  std::string name;     // Image name when the file gives one (gps.csv), else "".
  double time_s = 0.0;  // Seconds from the start of the video (or the file's time column).
  GpsFix gps;
};

// A parsed telemetry file, sorted by time.
struct Telemetry {
  std::vector<TelemetrySample> samples;
  std::string format;  // "csv" or "dji-srt".

  // GPS at `time_s` by linear interpolation between the two nearest samples; nullopt outside the
  // covered time range by more than `max_gap_s`, or when empty.
  std::optional<GpsFix> At(double time_s, double max_gap_s = 1.0) const;
  // The sample whose `name` equals `name`, if any.
  std::optional<GpsFix> ForName(const std::string& name) const;
};

// Parses the simulator-style CSV. Errors name the file and the line.
Expected<Telemetry> ParseTelemetryCsv(const std::string& text, const std::string& path_for_errors);
// Parses a DJI SRT subtitle file. Blocks without a position are ignored; no position at all is
// a Corruption error.
Expected<Telemetry> ParseDjiSrt(const std::string& text, const std::string& path_for_errors);
// Reads a file and dispatches on its content (CSV header or SRT blocks).
Expected<Telemetry> ReadTelemetry(const std::string& path);

}  // namespace mapbuilder
}  // namespace helimap
