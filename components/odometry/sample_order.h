#pragma once

// The time order of one sensor stream, for a consumer that needs it (the step detector and the
// heading filter skip samples that do not advance). A sample older than the newest one is out of
// order and dropped. A device clock that jumped back, though, would make every later sample
// "older" until the new clock passes the old one (for a jump of an hour: for an hour), so a run
// of `clock_jump_confirm` samples, each more than `clock_jump_s` behind the newest and in order
// among themselves, is a backwards clock jump: the stream goes on from the run's last sample (the
// run's earlier samples are dropped) and the consumer restarts whatever holds the old clock.
// One stale sample alone is dropped and changes nothing. The localizer applies the same rule
// across a device's streams (localizer/device_localizer.h), re-basing instead of restarting.
//
// Stamps: ns, the device's clock. Not thread-safe.

#include <cstdint>
#include <string>

namespace emloc::odometry {

struct SampleOrderOptions {
  // Further behind the newest sample than this (s): a clock-jump candidate, not a late sample.
  double clock_jump_s = 10.0;
  // Candidates in a row that confirm a jump back.
  int clock_jump_confirm = 3;

  bool Check(std::string* error) const;
};

class SampleOrder {
 public:
  enum class Verdict {
    kInOrder,     // use the sample
    kOutOfOrder,  // drop it (older than the newest, or an unconfirmed jump candidate)
    kClockJump,   // the clock jumped back: restart what depends on the order, then use the sample
  };

  // Throws std::invalid_argument when options.Check() fails.
  explicit SampleOrder(const SampleOrderOptions& options = {});

  Verdict Add(int64_t stamp_ns);
  // Forgets the stream: the next sample is in order (another stream of the device jumped back).
  void Reset();

  // The newest accepted stamp (0 before the first).
  int64_t newest_ns() const { return newest_ns_; }
  // Size of the last confirmed jump back (positive; 0 before one).
  int64_t last_jump_ns() const { return last_jump_ns_; }

 private:
  SampleOrderOptions options_;
  bool have_newest_ = false;
  int64_t newest_ns_ = 0;
  int run_ = 0;              // jump candidates in a row
  int64_t run_last_ns_ = 0;  // the run's newest candidate
  int64_t last_jump_ns_ = 0;
};

}  // namespace emloc::odometry
