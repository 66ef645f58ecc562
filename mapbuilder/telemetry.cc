#include "mapbuilder/telemetry.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <regex>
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
      if (!ParseDouble(f[static_cast<size_t>(c_frame)], &v)) {
        return Status::Corruption(path + ":" + std::to_string(line_no) + ": bad frame number");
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
  static const std::regex kTime(R"((\d+):(\d+):(\d+)[,.](\d+)\s*-->)");
  static const std::regex kLat(R"(\[\s*latitude\s*:\s*(-?[\d.]+)\s*\])", std::regex::icase);
  static const std::regex kLon(R"(\[\s*long?t?itude\s*:\s*(-?[\d.]+)\s*\])", std::regex::icase);
  static const std::regex kAbsAlt(R"(abs_alt\s*:\s*(-?[\d.]+))", std::regex::icase);
  static const std::regex kRelAlt(R"(rel_alt\s*:\s*(-?[\d.]+))", std::regex::icase);
  static const std::regex kAlt(R"(\[\s*altitude\s*:\s*(-?[\d.]+)\s*\])", std::regex::icase);
  static const std::regex kGps(
      R"(GPS\s*\(\s*(-?[\d.]+)\s*,\s*(-?[\d.]+)\s*(?:,\s*(-?[\d.]+))?\s*\))");
  Telemetry t;
  t.format = "dji-srt";
  // Split into blank-line separated blocks.
  std::vector<std::string> blocks;
  {
    std::stringstream ss(text);
    std::string line, cur;
    while (std::getline(ss, line)) {
      if (!line.empty() && line.back() == '\r') line.pop_back();
      if (line.find_first_not_of(" \t") == std::string::npos) {
        if (!cur.empty()) blocks.push_back(cur);
        cur.clear();
      } else {
        cur += line + "\n";
      }
    }
    if (!cur.empty()) blocks.push_back(cur);
  }
  int index = 0;
  for (const std::string& b : blocks) {
    std::smatch m;
    if (!std::regex_search(b, m, kTime)) continue;
    const double time_s = std::stod(m[1]) * 3600.0 + std::stod(m[2]) * 60.0 + std::stod(m[3]) +
                          std::stod("0." + m[4].str());
    TelemetrySample s;
    s.time_s = time_s;
    s.frame = index++;
    std::smatch a, o;
    if (std::regex_search(b, a, kLat) && std::regex_search(b, o, kLon)) {
      s.gps.lat_deg = std::stod(a[1]);
      s.gps.lon_deg = std::stod(o[1]);
      std::smatch h;
      if (std::regex_search(b, h, kAbsAlt) || std::regex_search(b, h, kAlt) ||
          std::regex_search(b, h, kRelAlt)) {
        s.gps.alt_m = std::stod(h[1]);
        s.gps.has_alt = true;
      }
    } else if (std::regex_search(b, a, kGps)) {
      s.gps.lon_deg = std::stod(a[1]);  // DJI's older form is GPS(longitude, latitude, altitude).
      s.gps.lat_deg = std::stod(a[2]);
      if (a[3].matched) {
        s.gps.alt_m = std::stod(a[3]);
        s.gps.has_alt = true;
      }
      // BAROMETER gives the height when the GPS altitude is a satellite count or absent.
      static const std::regex kBaro(R"(BAROMETER\s*:?\s*(-?[\d.]+))");
      std::smatch br;
      if (std::regex_search(b, br, kBaro)) {
        s.gps.alt_m = std::stod(br[1]);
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
