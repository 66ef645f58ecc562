#include "base/logging.h"

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <mutex>

namespace helimap {
namespace {

std::mutex& SinkMutex() {
  static std::mutex m;
  return m;
}

LogSink& Sink() {
  static LogSink sink;
  return sink;
}

LogLevel LevelFromEnv() {
  const char* env = std::getenv("HELIMAP_LOG_LEVEL");
  if (env == nullptr) return LogLevel::kInfo;
  const std::string v(env);
  if (v == "debug") return LogLevel::kDebug;
  if (v == "warning") return LogLevel::kWarning;
  if (v == "error") return LogLevel::kError;
  return LogLevel::kInfo;
}

LogLevel& MinLevel() {
  static LogLevel level = LevelFromEnv();
  return level;
}

double NowSeconds() {
  using Clock = std::chrono::steady_clock;
  return std::chrono::duration<double>(Clock::now().time_since_epoch()).count();
}

}  // namespace

void SetMinLogLevel(LogLevel level) { MinLevel() = level; }
LogLevel MinLogLevel() { return MinLevel(); }

void SetLogSink(LogSink sink) {
  std::lock_guard<std::mutex> lock(SinkMutex());
  Sink() = std::move(sink);
}

void LogMessage(LogLevel level, const std::string& message) {
  if (level < MinLevel()) return;
  std::lock_guard<std::mutex> lock(SinkMutex());
  if (Sink()) {
    Sink()(level, message);
    return;
  }
  static const char kLetters[] = {'D', 'I', 'W', 'E'};
  const std::time_t now = std::time(nullptr);
  std::tm tm_now{};
  localtime_r(&now, &tm_now);
  std::fprintf(stderr, "[%c %02d:%02d:%02d] %s\n", kLetters[static_cast<int>(level)],
               tm_now.tm_hour, tm_now.tm_min, tm_now.tm_sec, message.c_str());
  std::fflush(stderr);
}

Progress::Progress(std::string label, long long total) : label_(std::move(label)), total_(total) {}

void Progress::Update(long long done) {
  std::lock_guard<std::mutex> lock(mutex_);
  UpdateLocked(done);
}

void Progress::Increment() {
  std::lock_guard<std::mutex> lock(mutex_);
  UpdateLocked(done_ + 1);
}

void Progress::UpdateLocked(long long done) {
  done_ = done;
  const double now = NowSeconds();
  if (done_ < total_ && now - last_print_s_ < 1.0) return;
  last_print_s_ = now;
  const double pct =
      total_ > 0 ? 100.0 * static_cast<double>(done_) / static_cast<double>(total_) : 100.0;
  char buf[64];
  std::snprintf(buf, sizeof(buf), " %lld/%lld (%.0f%%)", done_, total_, pct);
  LogMessage(LogLevel::kInfo, label_ + buf);
}

}  // namespace helimap
