#include "mapbuilder/telemetry.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <initializer_list>
#include <limits>
#include <optional>
#include <sstream>

#include "base/file_util.h"

namespace helimap {
namespace mapbuilder {
namespace {

std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string item;
  while (std::getline(ss, item, ',')) {
    while (!item.empty() && (item.back() == '\r' || item.back() == ' ')) item.pop_back();
    while (!item.empty() && item.front() == ' ') item.erase(item.begin());
    out.push_back(item);
  }
  return out;
}

bool ParseDouble(const std::string& s, double* v) {
  if (s.empty()) return false;
  char* end = nullptr;
  *v = std::strtod(s.c_str(), &end);
  return end != nullptr && *end == '\0' && std::isfinite(*v);
}

bool ValidFix(const GpsFix& g) {
  return std::abs(g.lat_deg) <= 90.0 && std::abs(g.lon_deg) <= 360.0 &&
         !(g.lat_deg == 0.0 && g.lon_deg == 0.0);
}

// One blank-line separated block of an .SRT file.
struct SrtBlock {
  std::string text;    // The block's lines, each ending in '\n' ('\r' removed).
  int first_line = 1;  // 1-based line of the file on which the block starts.
};

bool IsSpace(char c) { return std::isspace(static_cast<unsigned char>(c)) != 0; }
bool IsDigit(char c) { return c >= '0' && c <= '9'; }

// Finds DJI's fields in one SRT block. A hand-written scanner rather than std::regex: libstdc++'s
// regex executor recurses once per character of a `\s*` or `[\d.]+` run, so one long run in a
// (corrupt or hostile) file overflowed the stack (a 100 000-character run did). Every search
// here is linear in the block's length and matches what these regular expressions matched
// (ECMAScript `\s` and `\d`, leftmost match):
//   time      (\d+):(\d+):(\d+)[,.](\d+)\s*-->
//   bracketed \[\s*NAME\s*:\s*(-?[\d.]+)\s*\]          NAME case-insensitive
//   keyed     NAME\s*:\s*(-?[\d.]+)                    (BAROMETER: the colon optional)
//   GPS       GPS\s*\(\s*(num)\s*,\s*(num)\s*(?:,\s*(num))?\s*\)
// Captures are only located here; Number() converts them with a checked parse whose error names
// the file and line.
class SrtScanner {
 public:
  struct Capture {
    size_t begin = 0;
    size_t end = 0;  // One past the last character.
  };
  struct TimeFields {
    Capture hours, minutes, seconds, fraction;
  };

  SrtScanner(const SrtBlock& block, const std::string& path) : block_(block), path_(path) {}

  // The block's first "HH:MM:SS,mmm -->" (the start time).
  std::optional<TimeFields> FindTime() const {
    for (size_t i = 0; i < s().size(); ++i) {
      if (!IsDigit(s()[i]) || (i > 0 && IsDigit(s()[i - 1]))) continue;  // Digit runs only.
      TimeFields f;
      size_t p = i;
      if (!Digits(&p, &f.hours) || !Char(&p, ':') || !Digits(&p, &f.minutes) || !Char(&p, ':') ||
          !Digits(&p, &f.seconds) || !(Char(&p, ',') || Char(&p, '.')) ||
          !Digits(&p, &f.fraction)) {
        continue;
      }
      SkipSpace(&p);
      if (s().compare(p, 3, "-->") == 0) return f;
    }
    return std::nullopt;
  }

  // The first "[NAME: number]" for any of `names` (case-insensitive), leftmost in the block.
  std::optional<Capture> FindBracketed(std::initializer_list<const char*> names) const {
    for (size_t i = 0; i < s().size(); ++i) {
      if (s()[i] != '[') continue;
      for (const char* name : names) {
        size_t p = i + 1;
        SkipSpace(&p);
        if (!Literal(&p, name, /*icase=*/true)) continue;
        SkipSpace(&p);
        if (!Char(&p, ':')) continue;
        SkipSpace(&p);
        Capture c;
        if (!NumberChars(&p, &c)) continue;
        SkipSpace(&p);
        if (Char(&p, ']')) return c;
      }
    }
    return std::nullopt;
  }

  // The first "NAME: number" (the colon may be absent when `colon_optional`).
  std::optional<Capture> FindKeyed(const char* name, bool icase, bool colon_optional) const {
    for (size_t i = 0; i < s().size(); ++i) {
      size_t p = i;
      if (!Literal(&p, name, icase)) continue;
      SkipSpace(&p);
      if (!Char(&p, ':') && !colon_optional) continue;
      SkipSpace(&p);
      Capture c;
      if (NumberChars(&p, &c)) return c;
    }
    return std::nullopt;
  }

  // The first "GPS(lon, lat[, alt])"; out[2] stays empty without the altitude.
  bool FindGps(std::optional<Capture> out[3]) const {
    for (size_t i = 0; i < s().size(); ++i) {
      size_t p = i;
      if (!Literal(&p, "GPS", /*icase=*/false)) continue;
      SkipSpace(&p);
      if (!Char(&p, '(')) continue;
      Capture c[3];
      SkipSpace(&p);
      if (!NumberChars(&p, &c[0])) continue;
      SkipSpace(&p);
      if (!Char(&p, ',')) continue;
      SkipSpace(&p);
      if (!NumberChars(&p, &c[1])) continue;
      SkipSpace(&p);
      bool has_third = false;
      if (Char(&p, ',')) {
        SkipSpace(&p);
        if (!NumberChars(&p, &c[2])) continue;
        SkipSpace(&p);
        has_third = true;
      }
      if (!Char(&p, ')')) continue;
      out[0] = c[0];
      out[1] = c[1];
      if (has_third) out[2] = c[2];
      return true;
    }
    return false;
  }

  // Converts a capture (with `prefix` in front, e.g. "0." for a fraction) to a finite double; a
  // capture such as "." or "1.2.3" is a Corruption error naming the file, the line and `what`.
  Status Number(const Capture& c, const char* what, double* v, const char* prefix = "") const {
    const std::string digits = s().substr(c.begin, c.end - c.begin);
    if (ParseDouble(prefix + digits, v)) return Status::Ok();
    const int line =
        block_.first_line +
        static_cast<int>(std::count(s().begin(), s().begin() + static_cast<long>(c.begin), '\n'));
    return Status::Corruption(path_ + ":" + std::to_string(line) + ": bad " + what + " '" + digits +
                              "' (not a finite number)");
  }

 private:
  const std::string& s() const { return block_.text; }
  void SkipSpace(size_t* p) const {
    while (*p < s().size() && IsSpace(s()[*p])) ++*p;
  }
  bool Char(size_t* p, char c) const {
    if (*p >= s().size() || s()[*p] != c) return false;
    ++*p;
    return true;
  }
  bool Literal(size_t* p, const char* lit, bool icase) const {
    size_t q = *p;
    for (const char* l = lit; *l != '\0'; ++l, ++q) {
      if (q >= s().size()) return false;
      const char a = s()[q];
      const bool same = icase ? std::tolower(static_cast<unsigned char>(a)) ==
                                    std::tolower(static_cast<unsigned char>(*l))
                              : a == *l;
      if (!same) return false;
    }
    *p = q;
    return true;
  }
  bool Digits(size_t* p, Capture* c) const {
    c->begin = *p;
    while (*p < s().size() && IsDigit(s()[*p])) ++*p;
    c->end = *p;
    return c->end > c->begin;
  }
  // -?[\d.]+
  bool NumberChars(size_t* p, Capture* c) const {
    size_t q = *p;
    c->begin = q;
    if (q < s().size() && s()[q] == '-') ++q;
    const size_t first = q;
    while (q < s().size() && (IsDigit(s()[q]) || s()[q] == '.')) ++q;
    if (q == first) return false;
    c->end = q;
    *p = q;
    return true;
  }

  const SrtBlock& block_;
  const std::string& path_;
};

}  // namespace

std::optional<GpsFix> Telemetry::At(double time_s, double max_gap_s) const {
  if (samples.empty()) return std::nullopt;
  if (time_s <= samples.front().time_s) {
    if (samples.front().time_s - time_s > max_gap_s) return std::nullopt;
    return samples.front().gps;
  }
  if (time_s >= samples.back().time_s) {
    if (time_s - samples.back().time_s > max_gap_s) return std::nullopt;
    return samples.back().gps;
  }
  auto it = std::lower_bound(samples.begin(), samples.end(), time_s,
                             [](const TelemetrySample& s, double t) { return s.time_s < t; });
  const TelemetrySample& b = *it;
  const TelemetrySample& a = *(it - 1);
  if (b.time_s - a.time_s > 2.0 * max_gap_s + 1e-9 &&
      std::min(time_s - a.time_s, b.time_s - time_s) > max_gap_s) {
    return std::nullopt;
  }
  const double w = b.time_s > a.time_s ? (time_s - a.time_s) / (b.time_s - a.time_s) : 0.0;
  GpsFix g;
  g.lat_deg = a.gps.lat_deg + w * (b.gps.lat_deg - a.gps.lat_deg);
  g.lon_deg = a.gps.lon_deg + w * (b.gps.lon_deg - a.gps.lon_deg);
  g.alt_m = a.gps.alt_m + w * (b.gps.alt_m - a.gps.alt_m);
  g.has_alt = a.gps.has_alt && b.gps.has_alt;
  return g;
}

std::optional<GpsFix> Telemetry::ForName(const std::string& name) const {
  for (const auto& s : samples) {
    if (s.name == name) return s.gps;
  }
  return std::nullopt;
}

Expected<Telemetry> ParseTelemetryCsv(const std::string& text, const std::string& path) {
  std::stringstream ss(text);
  std::string line;
  if (!std::getline(ss, line)) return Status::Corruption(path + ": empty telemetry file");
  const std::vector<std::string> header = SplitCsv(line);
  auto col = [&](const std::string& n) {
    for (size_t i = 0; i < header.size(); ++i) {
      if (header[i] == n) return static_cast<int>(i);
    }
    return -1;
  };
  const int c_frame = col("frame"), c_name = col("name"), c_time = col("time_s"),
            c_lat = col("lat_deg"), c_lon = col("lon_deg"), c_alt = col("alt_m");
  if (c_lat < 0 || c_lon < 0 || (c_time < 0 && c_name < 0 && c_frame < 0)) {
    return Status::Corruption(path +
                              ": expected a CSV header with lat_deg, lon_deg and one of "
                              "frame, name, time_s (got '" +
                              line + "')");
  }
  Telemetry t;
  t.format = "csv";
  int line_no = 1;
  while (std::getline(ss, line)) {
    ++line_no;
    if (line.empty() || line == "\r") continue;
    const std::vector<std::string> f = SplitCsv(line);
    const int need = std::max({c_frame, c_name, c_time, c_lat, c_lon, c_alt});
    if (static_cast<int>(f.size()) <= need) {
      return Status::Corruption(path + ":" + std::to_string(line_no) + ": expected " +
                                std::to_string(header.size()) + " fields");
    }
    TelemetrySample s;
    double v = 0.0;
    if (c_frame >= 0) {
      // A frame index is a non-negative integer; range-checked before the cast (a double out
      // of int's range converts with undefined behaviour).
      if (!ParseDouble(f[static_cast<size_t>(c_frame)], &v) || v < 0.0 ||
          v > static_cast<double>(std::numeric_limits<int>::max()) || v != std::floor(v)) {
        return Status::Corruption(path + ":" + std::to_string(line_no) + ": bad frame number '" +
                                  f[static_cast<size_t>(c_frame)] + "'");
      }
      s.frame = static_cast<int>(v);
    }
    if (c_name >= 0) s.name = f[static_cast<size_t>(c_name)];
    if (c_time >= 0) {
      if (!ParseDouble(f[static_cast<size_t>(c_time)], &s.time_s)) {
        return Status::Corruption(path + ":" + std::to_string(line_no) + ": bad time_s");
      }
    }
    if (!ParseDouble(f[static_cast<size_t>(c_lat)], &s.gps.lat_deg) ||
        !ParseDouble(f[static_cast<size_t>(c_lon)], &s.gps.lon_deg)) {
      return Status::Corruption(path + ":" + std::to_string(line_no) + ": bad latitude/longitude");
    }
    if (c_alt >= 0 && ParseDouble(f[static_cast<size_t>(c_alt)], &s.gps.alt_m)) {
      s.gps.has_alt = true;
    }
    if (!ValidFix(s.gps)) {
      return Status::Corruption(path + ":" + std::to_string(line_no) +
                                ": latitude/longitude out of range");
    }
    t.samples.push_back(s);
  }
  if (t.samples.empty()) return Status::Corruption(path + ": no telemetry rows");
  std::stable_sort(
      t.samples.begin(), t.samples.end(),
      [](const TelemetrySample& a, const TelemetrySample& b) { return a.time_s < b.time_s; });
  return t;
}

Expected<Telemetry> ParseDjiSrt(const std::string& text, const std::string& path) {
  Telemetry t;
  t.format = "dji-srt";
  // Split into blank-line separated blocks, remembering the line each block starts on.
  std::vector<SrtBlock> blocks;
  {
    std::stringstream ss(text);
    std::string line;
    SrtBlock cur;
    int line_no = 0;
    while (std::getline(ss, line)) {
      ++line_no;
      if (!line.empty() && line.back() == '\r') line.pop_back();
      if (line.find_first_not_of(" \t") == std::string::npos) {
        if (!cur.text.empty()) blocks.push_back(cur);
        cur.text.clear();
      } else {
        if (cur.text.empty()) cur.first_line = line_no;
        cur.text += line + "\n";
      }
    }
    if (!cur.text.empty()) blocks.push_back(cur);
  }
  int index = 0;
  for (const SrtBlock& b : blocks) {
    SrtScanner scan(b, path);
    std::optional<SrtScanner::TimeFields> time = scan.FindTime();
    if (!time) continue;
    double h = 0.0, m = 0.0, sec = 0.0, frac = 0.0;
    HELIMAP_RETURN_IF_ERROR(scan.Number(time->hours, "hours", &h));
    HELIMAP_RETURN_IF_ERROR(scan.Number(time->minutes, "minutes", &m));
    HELIMAP_RETURN_IF_ERROR(scan.Number(time->seconds, "seconds", &sec));
    HELIMAP_RETURN_IF_ERROR(scan.Number(time->fraction, "fraction of a second", &frac, "0."));
    TelemetrySample s;
    s.time_s = h * 3600.0 + m * 60.0 + sec + frac;
    s.frame = index++;
    const std::optional<SrtScanner::Capture> lat = scan.FindBracketed({"latitude"});
    const std::optional<SrtScanner::Capture> lon =
        scan.FindBracketed({"longitude", "longtitude", "lontitude", "lonitude"});
    std::optional<SrtScanner::Capture> gps[3];
    if (lat && lon) {
      HELIMAP_RETURN_IF_ERROR(scan.Number(*lat, "latitude", &s.gps.lat_deg));
      HELIMAP_RETURN_IF_ERROR(scan.Number(*lon, "longitude", &s.gps.lon_deg));
      std::optional<SrtScanner::Capture> alt = scan.FindKeyed("abs_alt", /*icase=*/true, false);
      if (!alt) alt = scan.FindBracketed({"altitude"});
      if (!alt) alt = scan.FindKeyed("rel_alt", /*icase=*/true, false);
      if (alt) {
        HELIMAP_RETURN_IF_ERROR(scan.Number(*alt, "altitude", &s.gps.alt_m));
        s.gps.has_alt = true;
      }
    } else if (scan.FindGps(gps)) {
      // DJI's older form is GPS(longitude, latitude, altitude).
      HELIMAP_RETURN_IF_ERROR(scan.Number(*gps[0], "GPS longitude", &s.gps.lon_deg));
      HELIMAP_RETURN_IF_ERROR(scan.Number(*gps[1], "GPS latitude", &s.gps.lat_deg));
      if (gps[2]) {
        HELIMAP_RETURN_IF_ERROR(scan.Number(*gps[2], "GPS altitude", &s.gps.alt_m));
        s.gps.has_alt = true;
      }
      // BAROMETER gives the height when the GPS altitude is a satellite count or absent.
      if (auto baro = scan.FindKeyed("BAROMETER", /*icase=*/false, /*colon_optional=*/true)) {
        HELIMAP_RETURN_IF_ERROR(scan.Number(*baro, "BAROMETER", &s.gps.alt_m));
        s.gps.has_alt = true;
      }
    } else {
      continue;
    }
    if (!ValidFix(s.gps)) continue;
    t.samples.push_back(s);
  }
  if (t.samples.empty()) {
    return Status::Corruption(path +
                              ": no GPS position found in any SRT block (expected DJI "
                              "[latitude: ..] [longitude: ..] or GPS(lon,lat,alt))");
  }
  std::stable_sort(
      t.samples.begin(), t.samples.end(),
      [](const TelemetrySample& x, const TelemetrySample& y) { return x.time_s < y.time_s; });
  return t;
}

Expected<Telemetry> ReadTelemetry(const std::string& path) {
  HELIMAP_ASSIGN_OR_RETURN(const std::string text, ReadFileToString(path));
  const size_t first_nl = text.find('\n');
  const std::string first = text.substr(0, first_nl);
  if (first.find("lat_deg") != std::string::npos) return ParseTelemetryCsv(text, path);
  if (text.find("-->") != std::string::npos) return ParseDjiSrt(text, path);
  return Status::Corruption(path +
                            ": unknown telemetry format (expected a CSV with a lat_deg column or "
                            "a DJI .SRT file)");
}

}  // namespace mapbuilder
}  // namespace helimap
