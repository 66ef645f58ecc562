// Corruption tests of the telemetry side-file parsers (mapbuilder/telemetry.h): every number in a
// DJI .SRT or a telemetry CSV is parsed with a check, and a bad one is a Corruption error naming
// the file and the line, never an exception or undefined behaviour.
#include "mapbuilder/telemetry.h"

#include <gtest/gtest.h>

#include <string>

namespace helimap::mapbuilder {
namespace {

// Two blocks; the second's position is on line 8 of the file.
std::string SrtWithSecondLatitude(const std::string& lat) {
  return "1\n00:00:00,000 --> 00:00:00,033\n[latitude: 22.1] [longitude: 113.9]\n\n"
         "2\n00:00:01,000 --> 00:00:01,033\n[iso: 100]\n[latitude: " +
         lat + "] [longitude: 113.9] [altitude: 50]\n";
}

void ExpectCorruption(const Expected<Telemetry>& t, const std::string& where,
                      const std::string& what) {
  ASSERT_FALSE(t.ok());
  EXPECT_EQ(t.status().code(), StatusCode::kCorruption) << t.status().ToString();
  EXPECT_NE(t.status().message().find(where), std::string::npos) << t.status().message();
  EXPECT_NE(t.status().message().find(what), std::string::npos) << t.status().message();
}

TEST(TelemetrySrt, MalformedNumbersAreErrorsNamingFileAndLine) {
  ASSERT_TRUE(ParseDjiSrt(SrtWithSecondLatitude("22.2"), "x.SRT").ok());
  // "." and "-." match DJI's [\d.]+ field pattern but are no numbers (std::stod threw on them).
  ExpectCorruption(ParseDjiSrt(SrtWithSecondLatitude("."), "x.SRT"), "x.SRT:8:", "latitude '.'");
  ExpectCorruption(ParseDjiSrt(SrtWithSecondLatitude("-."), "x.SRT"), "x.SRT:8:", "'-.'");
  ExpectCorruption(ParseDjiSrt(SrtWithSecondLatitude("1.2.3"), "x.SRT"), "x.SRT:8:", "'1.2.3'");
  ExpectCorruption(
      ParseDjiSrt("1\n00:00:00,000 --> 00:00:01,000\n[latitude: 22.1] [longtitude: ..]\n", "y.srt"),
      "y.srt:3:", "longitude");
  ExpectCorruption(ParseDjiSrt("1\n00:00:00,000 --> 00:00:01,000\n[latitude: 22.1] "
                               "[longitude: 113.9] [rel_alt: 1.0 abs_alt: .]\n",
                               "a.srt"),
                   "a.srt:3:", "altitude");
  // The older GPS(lon, lat, alt) form and its BAROMETER.
  ExpectCorruption(ParseDjiSrt("1\n00:00:02,500 --> 00:00:03,000\nGPS(.,22.5,18)\n", "o.srt"),
                   "o.srt:3:", "GPS longitude");
  ExpectCorruption(
      ParseDjiSrt("1\n00:00:02,500 --> 00:00:03,000\nHOME(113.0,22.0)\nGPS(113.5,22.5,18) "
                  "BAROMETER:.\n",
                  "o.srt"),
      "o.srt:4:", "BAROMETER");
  // An hour count too large for a double.
  ExpectCorruption(ParseDjiSrt("1\n" + std::string(400, '9') +
                                   ":00:00,000 --> 00:00:01,000\n[latitude: 22.1] "
                                   "[longitude: 113.9]\n",
                               "h.srt"),
                   "h.srt:2:", "hours");
}

TEST(TelemetrySrt, LongRunsDoNotExhaustTheStack) {
  // std::regex recursed once per character of a `\s*` or `[\d.]+` run: a run of 100 000
  // characters overflowed the stack. The scanner is linear.
  const std::string spaces(1 << 20, ' ');
  auto t = ParseDjiSrt("1\n00:00:00,000" + spaces + "--> 00:00:01,000\n[latitude:" + spaces +
                           "22.1" + spaces + "] [longitude: 113.9]\n",
                       "long.srt");
  ASSERT_TRUE(t.ok()) << t.status().ToString();
  ASSERT_EQ(t->samples.size(), 1u);
  EXPECT_NEAR(t->samples[0].gps.lat_deg, 22.1, 1e-12);
  const std::string digits(1 << 20, '1');
  ExpectCorruption(ParseDjiSrt("1\n00:00:00,000 --> 00:00:01,000\n[latitude: 1." + digits +
                                   ".1] [longitude: 113.9]\n",
                               "d.srt"),
                   "d.srt:3:", "latitude");
  EXPECT_FALSE(ParseDjiSrt(std::string(1 << 20, '[') + "-->", "b.srt").ok());
}

TEST(TelemetryCsv, FrameNumbersAreRangeChecked) {
  const std::string header = "frame,time_s,lat_deg,lon_deg,alt_m\n";
  ASSERT_TRUE(ParseTelemetryCsv(header + "7,0.0,10.0,20.0,100\n", "t.csv").ok());
  // A double outside int's range converted with undefined behaviour.
  for (const char* frame : {"1e300", "-1", "2147483648", "1.5", "nan"}) {
    ExpectCorruption(
        ParseTelemetryCsv(header + "0,0.0,10.0,20.0,100\n" + frame + ",1.0,10.0,20.0,100\n",
                          "t.csv"),
        "t.csv:3:", "bad frame number");
  }
}

}  // namespace
}  // namespace helimap::mapbuilder
