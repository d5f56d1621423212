#pragma once

// Time stamps: int64 nanoseconds since the Unix epoch (UTC), convertible to and from the ROS 2
// builtin_interfaces/Time layout {int32 sec, uint32 nanosec} with 0 <= nanosec < 1e9 (a negative
// time has sec < 0 and a positive nanosec, as in ROS 2).

#include <chrono>
#include <cmath>
#include <cstdint>
#include <ctime>
#include <limits>
#include <stdexcept>
#include <string>

namespace emloc::core {

constexpr int64_t kNanosecondsPerSecond = 1000000000;

// builtin_interfaces/Time.
struct RosTime {
  int32_t sec = 0;
  uint32_t nanosec = 0;
};

class Timestamp {
 public:
  constexpr Timestamp() = default;
  constexpr explicit Timestamp(int64_t nanoseconds) : nanoseconds_(nanoseconds) {}

  static constexpr Timestamp FromNanoseconds(int64_t ns) { return Timestamp(ns); }
  // Rounds to the nearest nanosecond. Throws std::invalid_argument when not finite or out of range.
  static Timestamp FromSeconds(double seconds) {
    const double ns = std::round(seconds * 1e9);
    if (!std::isfinite(ns) || std::abs(ns) >= 9.2e18) {
      throw std::invalid_argument(std::string(__FILE__) + ":" + std::to_string(__LINE__) +
                                  ": Timestamp::FromSeconds out of range");
    }
    return Timestamp(static_cast<int64_t>(ns));
  }
  // sec may be any int64 as long as the total fits; nanosec must be < 1e9.
  static Timestamp FromSecNanosec(int64_t sec, uint32_t nanosec) {
    if (nanosec >= static_cast<uint32_t>(kNanosecondsPerSecond) ||
        sec > std::numeric_limits<int64_t>::max() / kNanosecondsPerSecond - 1 ||
        sec < std::numeric_limits<int64_t>::min() / kNanosecondsPerSecond + 1) {
      throw std::invalid_argument(std::string(__FILE__) + ":" + std::to_string(__LINE__) +
                                  ": Timestamp::FromSecNanosec out of range");
    }
    return Timestamp(sec * kNanosecondsPerSecond + static_cast<int64_t>(nanosec));
  }
  static Timestamp FromRosTime(const RosTime& t) { return FromSecNanosec(t.sec, t.nanosec); }

  constexpr int64_t nanoseconds() const { return nanoseconds_; }
  double ToSeconds() const { return static_cast<double>(nanoseconds_) * 1e-9; }
  // Floor division, so nanosec is always in [0, 1e9).
  constexpr int64_t Seconds() const {
    return nanoseconds_ >= 0 ? nanoseconds_ / kNanosecondsPerSecond
                             : -((-(nanoseconds_ + 1)) / kNanosecondsPerSecond) - 1;
  }
  constexpr uint32_t Nanosec() const {
    return static_cast<uint32_t>(nanoseconds_ - Seconds() * kNanosecondsPerSecond);
  }
  // Throws std::invalid_argument when the seconds do not fit ROS 2's int32.
  RosTime ToRosTime() const {
    const int64_t sec = Seconds();
    if (sec > std::numeric_limits<int32_t>::max() || sec < std::numeric_limits<int32_t>::min()) {
      throw std::invalid_argument(std::string(__FILE__) + ":" + std::to_string(__LINE__) +
                                  ": Timestamp does not fit builtin_interfaces/Time");
    }
    return RosTime{static_cast<int32_t>(sec), Nanosec()};
  }

  friend constexpr bool operator==(Timestamp a, Timestamp b) {
    return a.nanoseconds_ == b.nanoseconds_;
  }
  friend constexpr bool operator!=(Timestamp a, Timestamp b) { return !(a == b); }
  friend constexpr bool operator<(Timestamp a, Timestamp b) {
    return a.nanoseconds_ < b.nanoseconds_;
  }
  friend constexpr bool operator<=(Timestamp a, Timestamp b) { return !(b < a); }
  friend constexpr bool operator>(Timestamp a, Timestamp b) { return b < a; }
  friend constexpr bool operator>=(Timestamp a, Timestamp b) { return !(a < b); }
  // Difference in nanoseconds.
  friend constexpr int64_t operator-(Timestamp a, Timestamp b) {
    return a.nanoseconds_ - b.nanoseconds_;
  }

 private:
  int64_t nanoseconds_ = 0;
};

// Milliseconds of steady-clock time since `start` (stage timings).
inline double MsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
}

// CPU time of the process (all its threads) in ms: on a shared machine a stage's wall time also
// counts the waits for a core; its CPU time does not.
inline double ProcessCpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

}  // namespace emloc::core
