#include "emloc/odometry/step_detector.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>

namespace emloc::odometry {

namespace {

// First-order low-pass gain for a step of dt with time constant tau.
double LowPassGain(double dt_s, double tau_s) { return dt_s / (tau_s + dt_s); }

}  // namespace

bool StepDetectorOptions::Check(std::string* error) const {
  auto fail = [error](const char* what) {
    if (error) *error = std::string("StepDetectorOptions: ") + what;
    return false;
  };
  auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (!positive(gravity_time_constant_s)) return fail("gravity_time_constant_s must be > 0");
  if (!positive(mean_time_constant_s)) return fail("mean_time_constant_s must be > 0");
  if (!positive(lowpass_cutoff_hz)) return fail("lowpass_cutoff_hz must be > 0");
  if (!std::isfinite(high_threshold_mps2) || !std::isfinite(low_threshold_mps2) ||
      !(high_threshold_mps2 > low_threshold_mps2)) {
    return fail("high_threshold_mps2 must be finite and greater than low_threshold_mps2");
  }
  if (!positive(min_step_interval_s)) return fail("min_step_interval_s must be > 0");
  if (!(max_step_interval_s > min_step_interval_s) || !std::isfinite(max_step_interval_s)) {
    return fail("max_step_interval_s must be finite and greater than min_step_interval_s");
  }
  if (!positive(default_step_frequency_hz)) return fail("default_step_frequency_hz must be > 0");
  if (frequency_window_steps < 1) return fail("frequency_window_steps must be >= 1");
  if (!positive(max_sample_gap_s)) return fail("max_sample_gap_s must be > 0");
  if (error) error->clear();
  return true;
}

StepDetector::StepDetector(const StepDetectorOptions& options) : options_(options) {
  std::string error;
  if (!options_.Check(&error)) {
    throw std::invalid_argument(std::string(__FILE__) + ":" + std::to_string(__LINE__) + ": " + error);
  }
}

void StepDetector::Reset() {
  stats_ = {};
  have_step_ = false;
  last_step_ns_ = 0;
  intervals_s_.clear();
  next_index_ = 0;
  ResetFilters();
}

void StepDetector::ResetFilters() {
  have_sample_ = false;
  in_peak_ = false;
  need_after_peak_ = false;
  filtered_ = biquad_z1_ = biquad_z2_ = mean_ = prev_value_ = 0.0;
  prev_stamp_ns_ = 0;
}

bool StepDetector::walking(int64_t now_ns) const {
  return have_step_ && static_cast<double>(now_ns - last_step_ns_) * 1e-9 <= options_.max_step_interval_s;
}

std::optional<StepEvent> StepDetector::Add(const core::ImuSample& sample) {
  ++stats_.samples;
  const Eigen::Vector3d& a = sample.linear_acceleration_mps2;
  if (!a.allFinite()) {
    ++stats_.skipped_non_finite;
    return std::nullopt;
  }
  if (have_sample_ && sample.stamp_ns <= last_stamp_ns_) {
    ++stats_.skipped_non_monotonic;
    return std::nullopt;
  }
  double dt_s = have_sample_ ? static_cast<double>(sample.stamp_ns - last_stamp_ns_) * 1e-9 : 0.0;
  if (have_sample_ && dt_s > options_.max_sample_gap_s) {
    ++stats_.gaps;
    ResetFilters();
    dt_s = 0.0;
  }

  // Up direction in the device frame.
  std::optional<Eigen::Vector3d> up_from_orientation;
  if (options_.use_rotation_vector && sample.world_from_device) {
    const Eigen::Quaterniond& q = *sample.world_from_device;
    if (q.coeffs().allFinite() && std::abs(q.norm() - 1.0) < 1e-3) {
      up_from_orientation = q.conjugate() * Eigen::Vector3d::UnitZ();
    } else {
      ++stats_.ignored_orientation;
    }
  }
  if (!have_sample_) {
    gravity_lp_ = a;
  } else {
    gravity_lp_ += LowPassGain(dt_s, options_.gravity_time_constant_s) * (a - gravity_lp_);
  }
  Eigen::Vector3d up;
  if (up_from_orientation) {
    up = *up_from_orientation;
  } else if (gravity_lp_.norm() > 1e-6) {
    up = gravity_lp_.normalized();
  } else {
    up = Eigen::Vector3d::UnitZ();
  }

  const double projected = a.dot(up);
  if (!have_sample_) {
    mean_ = projected;
    filtered_ = biquad_z1_ = biquad_z2_ = prev_value_ = 0.0;
    prev_stamp_ns_ = sample.stamp_ns;
    have_sample_ = true;
    last_stamp_ns_ = sample.stamp_ns;
    ++stats_.used;
    return std::nullopt;
  }
  mean_ += LowPassGain(dt_s, options_.mean_time_constant_s) * (projected - mean_);
  // Second-order Butterworth low-pass (RBJ biquad, bilinear transform with
  // pre-warping, transposed direct form II); the coefficients follow each
  // sample's dt, so a jittery rate does not shift the cut-off. Flatter in the
  // walking band than two cascaded first-order filters, so a high threshold
  // still sees gentle steps (ILC site2/F1 at 1.6 m/s^2: 369 instead of 341
  // calibration segments kept, test segment RMS 0.97 instead of 1.17 m).
  const double x = projected - mean_;
  const double k = std::tan(M_PI * std::min(options_.lowpass_cutoff_hz * dt_s, 0.45));
  const double inv_q = std::sqrt(2.0);
  const double norm = 1.0 / (1.0 + k * inv_q + k * k);
  const double b0 = k * k * norm, b1 = 2.0 * b0, b2 = b0;
  const double a1 = 2.0 * (k * k - 1.0) * norm, a2 = (1.0 - k * inv_q + k * k) * norm;
  filtered_ = b0 * x + biquad_z1_;
  biquad_z1_ = b1 * x - a1 * filtered_ + biquad_z2_;
  biquad_z2_ = b2 * x - a2 * filtered_;
  last_stamp_ns_ = sample.stamp_ns;
  ++stats_.used;

  const double v = filtered_;
  const double prev_value = prev_value_;
  const int64_t prev_stamp_ns = prev_stamp_ns_;
  prev_value_ = v;
  prev_stamp_ns_ = sample.stamp_ns;
  if (need_after_peak_) {
    after_peak_value_ = v;
    after_peak_dt_s_ = dt_s;
    need_after_peak_ = false;
  }
  auto new_peak = [&] {
    peak_value_ = v;
    peak_stamp_ns_ = sample.stamp_ns;
    before_peak_value_ = prev_value;
    before_peak_dt_s_ = static_cast<double>(sample.stamp_ns - prev_stamp_ns) * 1e-9;
    need_after_peak_ = true;
  };
  if (!in_peak_) {
    if (v > options_.high_threshold_mps2) {
      in_peak_ = true;
      new_peak();
    }
    return std::nullopt;
  }
  if (v > peak_value_) new_peak();
  if (v >= options_.low_threshold_mps2) return std::nullopt;

  // The peak is complete. Refine its time with the parabola through the peak
  // sample and its two neighbours (equal spacing assumed; skipped otherwise).
  in_peak_ = false;
  if (!need_after_peak_ && before_peak_dt_s_ > 0.0 &&
      std::abs(before_peak_dt_s_ - after_peak_dt_s_) < 0.25 * before_peak_dt_s_) {
    const double denom = before_peak_value_ - 2.0 * peak_value_ + after_peak_value_;
    if (denom < 0.0) {
      const double offset = std::clamp(0.5 * (before_peak_value_ - after_peak_value_) / denom, -0.5, 0.5);
      peak_stamp_ns_ += static_cast<int64_t>(std::llround(offset * before_peak_dt_s_ * 1e9));
    }
  }
  need_after_peak_ = false;
  const double since_last_s =
      have_step_ ? static_cast<double>(peak_stamp_ns_ - last_step_ns_) * 1e-9 : 1e30;
  if (since_last_s < options_.min_step_interval_s) {
    ++stats_.rejected_double_peaks;
    return std::nullopt;
  }
  StepEvent step;
  step.stamp_ns = peak_stamp_ns_;
  step.peak_vertical_acceleration_mps2 = peak_value_;
  step.index = next_index_++;
  if (since_last_s <= options_.max_step_interval_s) {
    step.prev_stamp_ns = last_step_ns_;
    intervals_s_.push_back(since_last_s);
    while (static_cast<int>(intervals_s_.size()) > options_.frequency_window_steps) {
      intervals_s_.pop_front();
    }
    const double mean_interval_s =
        std::accumulate(intervals_s_.begin(), intervals_s_.end(), 0.0) / intervals_s_.size();
    step.frequency_hz = 1.0 / mean_interval_s;
  } else {
    intervals_s_.clear();
    step.first_of_walk = true;
    step.frequency_hz = options_.default_step_frequency_hz;
  }
  have_step_ = true;
  last_step_ns_ = peak_stamp_ns_;
  ++stats_.steps;
  return step;
}

}  // namespace emloc::odometry
