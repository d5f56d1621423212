#include "emloc/runtime/log.h"

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <ctime>

namespace emloc::runtime {
namespace {

std::mutex& StderrMutex() {
  static std::mutex mutex;
  return mutex;
}

LogLevel LevelFromEnvironment() {
  LogLevel level = LogLevel::kInfo;
  const char* env = std::getenv("EMLOC_LOG_LEVEL");
  if (env != nullptr && !ParseLogLevel(env, &level)) {
    std::fprintf(stderr, "[emloc] EMLOC_LOG_LEVEL='%s' unknown (debug|info|warn|error), using info\n",
                 env);
  }
  return level;
}

std::atomic<int>& MinLevelStorage() {
  static std::atomic<int> level{static_cast<int>(LevelFromEnvironment())};
  return level;
}

// UTC, millisecond resolution, ISO 8601: sortable and unambiguous across hosts.
std::string NowString() {
  const auto now = std::chrono::system_clock::now();
  const std::time_t seconds = std::chrono::system_clock::to_time_t(now);
  const auto millis =
      std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() % 1000;
  std::tm tm{};
  gmtime_r(&seconds, &tm);
  char buffer[40];
  const size_t n = std::strftime(buffer, sizeof(buffer), "%Y-%m-%dT%H:%M:%S", &tm);
  std::snprintf(buffer + n, sizeof(buffer) - n, ".%03dZ", static_cast<int>(millis));
  return buffer;
}

}  // namespace

bool ParseLogLevel(const std::string& text, LogLevel* level) {
  std::string lower = text;
  std::transform(lower.begin(), lower.end(), lower.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (lower == "debug") {
    *level = LogLevel::kDebug;
  } else if (lower == "info") {
    *level = LogLevel::kInfo;
  } else if (lower == "warn" || lower == "warning") {
    *level = LogLevel::kWarn;
  } else if (lower == "error") {
    *level = LogLevel::kError;
  } else {
    return false;
  }
  return true;
}

const char* LogLevelName(LogLevel level) {
  switch (level) {
    case LogLevel::kDebug: return "debug";
    case LogLevel::kInfo: return "info";
    case LogLevel::kWarn: return "warn";
    case LogLevel::kError: return "error";
  }
  return "?";
}

LogLevel MinLogLevel() { return static_cast<LogLevel>(MinLevelStorage().load()); }

void SetMinLogLevel(LogLevel level) { MinLevelStorage().store(static_cast<int>(level)); }

void Log(LogLevel level, const std::string& who, const std::string& msg) {
  if (static_cast<int>(level) < static_cast<int>(MinLogLevel())) return;
  try {
    const std::string line =
        "[" + NowString() + "] [" + LogLevelName(level) + "] [" + who + "] " + msg + "\n";
    std::lock_guard<std::mutex> lock(StderrMutex());
    std::fwrite(line.data(), 1, line.size(), stderr);
    std::fflush(stderr);
  } catch (...) {
    // Out of memory while formatting: losing one log line beats terminating.
  }
}

RateLimitedLog::RateLimitedLog(std::chrono::milliseconds interval) : interval_(interval) {}

bool RateLimitedLog::Log(LogLevel level, const std::string& key, const std::string& who,
                         const std::string& msg) {
  uint64_t suppressed = 0;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto now = std::chrono::steady_clock::now();
    auto [it, inserted] = entries_.try_emplace(key);
    Entry& entry = it->second;
    if (!inserted && now - entry.last_printed < interval_) {
      ++entry.suppressed;
      return false;
    }
    suppressed = entry.suppressed;
    entry.suppressed = 0;
    entry.last_printed = now;
  }
  if (static_cast<int>(level) < static_cast<int>(MinLogLevel())) return false;
  if (suppressed == 0) {
    runtime::Log(level, who, msg);
  } else {
    runtime::Log(level, who,
                 msg + " (" + std::to_string(suppressed) + " similar suppressed)");
  }
  return true;
}

uint64_t RateLimitedLog::Suppressed(const std::string& key) const {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto it = entries_.find(key);
  return it == entries_.end() ? 0 : it->second.suppressed;
}

}  // namespace emloc::runtime
