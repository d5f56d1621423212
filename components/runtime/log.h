#pragma once

// A tiny logger for the runtime and the components: one line per call,
// `[time] [level] [who] msg`, written to stderr.
//
// Threading: Log() and RateLimitedLog are safe to call from any thread,
// including Cyclone DDS listener threads; lines never interleave.
// Log() never throws (a listener must not throw), it drops the line instead.

#include <chrono>
#include <cstdint>
#include <mutex>
#include <string>
#include <unordered_map>

namespace emloc::runtime {

enum class LogLevel { kDebug = 0, kInfo = 1, kWarn = 2, kError = 3 };

// "debug" | "info" | "warn" | "error" (case-insensitive); false when unknown.
bool ParseLogLevel(const std::string& text, LogLevel* level);
const char* LogLevelName(LogLevel level);

// The minimum level that is printed: from EMLOC_LOG_LEVEL at first use
// (default kInfo), or as last set by SetMinLogLevel.
LogLevel MinLogLevel();
void SetMinLogLevel(LogLevel level);

// Writes `[2026-12-13T12:00:00.123Z] [warn] [who] msg` to stderr when `level`
// is at least MinLogLevel().
void Log(LogLevel level, const std::string& who, const std::string& msg);

// At most one line per `interval` per key; the next line that gets through
// says how many were suppressed in between. Used where a stream of bad samples
// would otherwise flood the log (one key per topic and reason).
class RateLimitedLog {
 public:
  explicit RateLimitedLog(std::chrono::milliseconds interval = std::chrono::seconds(5));

  // Returns true when the line was written (not suppressed and not filtered
  // out by the level).
  bool Log(LogLevel level, const std::string& key, const std::string& who,
           const std::string& msg);

  // Lines suppressed so far for `key` since its last printed line.
  uint64_t Suppressed(const std::string& key) const;

 private:
  struct Entry {
    std::chrono::steady_clock::time_point last_printed;
    uint64_t suppressed = 0;
  };

  const std::chrono::milliseconds interval_;
  mutable std::mutex mutex_;
  std::unordered_map<std::string, Entry> entries_;
};

}  // namespace emloc::runtime
