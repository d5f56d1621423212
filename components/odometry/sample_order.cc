#include "emloc/odometry/sample_order.h"

#include <cmath>
#include <stdexcept>

namespace emloc::odometry {

bool SampleOrderOptions::Check(std::string* error) const {
  if (!(std::isfinite(clock_jump_s) && clock_jump_s > 0.0)) {
    if (error) *error = "SampleOrderOptions: clock_jump_s must be finite and > 0";
    return false;
  }
  if (clock_jump_confirm < 1) {
    if (error) *error = "SampleOrderOptions: clock_jump_confirm must be >= 1";
    return false;
  }
  if (error) error->clear();
  return true;
}

SampleOrder::SampleOrder(const SampleOrderOptions& options) : options_(options) {
  std::string error;
  if (!options_.Check(&error)) {
    throw std::invalid_argument(std::string(__FILE__) + ":" + std::to_string(__LINE__) + ": " + error);
  }
}

void SampleOrder::Reset() {
  have_newest_ = false;
  newest_ns_ = 0;
  run_ = 0;
}

SampleOrder::Verdict SampleOrder::Add(int64_t stamp_ns) {
  if (!have_newest_ || stamp_ns >= newest_ns_) {
    have_newest_ = true;
    newest_ns_ = stamp_ns;
    run_ = 0;
    return Verdict::kInOrder;
  }
  const auto jump_ns = static_cast<int64_t>(std::llround(options_.clock_jump_s * 1e9));
  if (newest_ns_ - stamp_ns <= jump_ns) {
    run_ = 0;
    return Verdict::kOutOfOrder;
  }
  // Far behind: a straggler, or the first samples of a clock that jumped back.
  run_ = run_ > 0 && stamp_ns > run_last_ns_ ? run_ + 1 : 1;
  run_last_ns_ = stamp_ns;
  if (run_ < options_.clock_jump_confirm) return Verdict::kOutOfOrder;
  last_jump_ns_ = newest_ns_ - stamp_ns;
  newest_ns_ = stamp_ns;
  run_ = 0;
  return Verdict::kClockJump;
}

}  // namespace emloc::odometry
