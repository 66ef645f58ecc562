// The one logging facility. Libraries never write to stdout; they log here, and the log goes to
// stderr (or to a sink a program installs, e.g. a report file or a test capture).
//
//   HLOG(INFO) << "registered " << n << " images";
//   HLOG(WARNING) << path << ": unreadable, skipped";
//
// The minimum level comes from SetMinLogLevel() or the environment variable HELIMAP_LOG_LEVEL
// (debug|info|warning|error). Thread-safe: each message is written whole.
#pragma once

#include <functional>
#include <mutex>
#include <sstream>
#include <string>

namespace helimap {

enum class LogLevel { kDebug = 0, kInfo = 1, kWarning = 2, kError = 3 };

// Messages below `level` are dropped. Default kInfo, or HELIMAP_LOG_LEVEL.
void SetMinLogLevel(LogLevel level);
LogLevel MinLogLevel();

// Replaces the sink (default: "[I hh:mm:ss] message" on stderr). Pass nullptr to restore it.
using LogSink = std::function<void(LogLevel, const std::string&)>;
void SetLogSink(LogSink sink);

// Writes one message now, if `level` passes the filter.
void LogMessage(LogLevel level, const std::string& message);

namespace internal {
// Collects one message and hands it to LogMessage() when it goes out of scope.
class LogLine {
 public:
  explicit LogLine(LogLevel level) : level_(level) {}
  ~LogLine() { LogMessage(level_, stream_.str()); }
  LogLine(const LogLine&) = delete;
  LogLine& operator=(const LogLine&) = delete;
  std::ostringstream& stream() { return stream_; }

 private:
  LogLevel level_;
  std::ostringstream stream_;
};
}  // namespace internal

// Progress of a long step ("matching 120/400 pairs"), rate-limited to about one line per second
// and always printed at 100%. Thread-safe.
class Progress {
 public:
  Progress(std::string label, long long total);
  // Reports that `done` of `total` units are complete.
  void Update(long long done);
  // Adds one unit.
  void Increment();

 private:
  void UpdateLocked(long long done);

  std::mutex mutex_;
  std::string label_;
  long long total_;
  long long done_ = 0;
  double last_print_s_ = -1e9;
};

}  // namespace helimap

#define HELIMAP_LOG_LEVEL_DEBUG ::helimap::LogLevel::kDebug
#define HELIMAP_LOG_LEVEL_INFO ::helimap::LogLevel::kInfo
#define HELIMAP_LOG_LEVEL_WARNING ::helimap::LogLevel::kWarning
#define HELIMAP_LOG_LEVEL_ERROR ::helimap::LogLevel::kError

#define HLOG(severity)                                           \
  if (HELIMAP_LOG_LEVEL_##severity < ::helimap::MinLogLevel()) { \
  } else                                                         \
    ::helimap::internal::LogLine(HELIMAP_LOG_LEVEL_##severity).stream()
