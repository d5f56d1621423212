#pragma once

// Streaming step detection from a phone's or wearable's IMU (pedestrian dead
// reckoning, stage 2 of DESIGN.md). Feed ImuSamples in time order; a step is
// reported once its vertical-acceleration peak is complete (a fraction of a
// second after the peak itself; StepEvent::stamp_ns is the peak's time).
//
// Pipeline, per sample:
//  1. "up" in the device frame: from the rotation-vector orientation when the
//     sample has one (world = east-north-up, so up = device_from_world * +z),
//     else the direction of a low-pass of the acceleration (gravity dominates
//     it at walking frequencies). Either way the projection is independent of
//     how the phone is held.
//  2. vertical acceleration = acceleration . up, minus its slow mean (removes
//     g and the accelerometer's bias without knowing either).
//  3. band limit: a second-order Butterworth low-pass at `lowpass_cutoff_hz`
//     (steps are 1.4-2.5 Hz; hand jitter and heel impacts are higher).
//  4. peaks with hysteresis: a peak starts above `high_threshold_mps2` and ends
//     when the signal falls below `low_threshold_mps2`; its maximum is the step.
//     Peaks closer than `min_step_interval_s` to the previous step are rejected
//     (the double peak of one heel strike). A gap longer than
//     `max_step_interval_s` ends the walk: the next step starts a new one.
// Samples with NaN/Inf, non-increasing stamps or a non-unit orientation are
// skipped (orientation: ignored) and counted; they never throw.

#include <cstdint>
#include <deque>
#include <optional>
#include <string>

#include <Eigen/Core>

#include "emloc/core/sensor_trace.h"

namespace emloc::odometry {

struct StepDetectorOptions {
  // Use ImuSample::world_from_device for the up direction when present.
  bool use_rotation_vector = true;
  // Time constant of the gravity low-pass (up direction without orientation).
  double gravity_time_constant_s = 1.0;
  // Time constant of the slow mean removed from the vertical acceleration.
  double mean_time_constant_s = 2.0;
  // Cut-off of the band-limiting low-pass on the vertical acceleration.
  double lowpass_cutoff_hz = 2.5;
  // A peak starts when the filtered vertical acceleration exceeds this...
  // (Chosen with emloc_eval pdr on ILC site1/F3 and site2/F1 over a grid of
  // 0.6-2.0: map-path calibration RMS and test segment distance error both
  // fall up to ~1.6 (ILC handheld peaks are 2-5 m/s^2), beyond that gentle
  // walkers' steps start to be lost. An RMS-adaptive threshold measured worse.)
  double high_threshold_mps2 = 1.6;
  // ...and ends (the step is reported) when it falls below this.
  double low_threshold_mps2 = -0.5;
  // Peaks closer than this to the previous step are the same step (double peak).
  double min_step_interval_s = 0.25;
  // A longer pause between steps ends the walk ("walking" state off).
  double max_step_interval_s = 1.5;
  // Frequency assigned to the first step of a walk (no interval to measure yet).
  double default_step_frequency_hz = 1.8;
  // Step frequency = 1 / mean of the last this-many step intervals of the walk.
  int frequency_window_steps = 2;
  // A hole in the samples longer than this resets the filters.
  double max_sample_gap_s = 0.5;

  bool Check(std::string* error) const;
};

struct StepEvent {
  int64_t stamp_ns = 0;            // time of the vertical-acceleration peak
  int64_t prev_stamp_ns = 0;       // previous step of the same walk (0 for the first)
  double frequency_hz = 0.0;       // step frequency used by the step-length model
  double peak_vertical_acceleration_mps2 = 0.0;  // filtered peak height
  bool first_of_walk = false;      // no previous step within max_step_interval_s
  int64_t index = 0;               // 0, 1, 2, ... over the detector's lifetime
};

struct StepDetectorStats {
  int64_t samples = 0;                // samples offered
  int64_t used = 0;                   // samples that entered the filters
  int64_t skipped_non_finite = 0;     // NaN/Inf acceleration or stamp
  int64_t skipped_non_monotonic = 0;  // stamp <= previous stamp
  int64_t ignored_orientation = 0;    // non-finite or non-unit quaternion (fell back to gravity)
  int64_t gaps = 0;                   // filter resets after a hole in the samples
  int64_t rejected_double_peaks = 0;  // peaks inside min_step_interval_s
  int64_t steps = 0;
};

class StepDetector {
 public:
  // Throws std::invalid_argument when options.Check() fails.
  explicit StepDetector(const StepDetectorOptions& options = {});

  // Consumes one sample; returns the step whose peak this sample completed.
  std::optional<StepEvent> Add(const core::ImuSample& sample);

  // Forgets all state (a new trace).
  void Reset();

  // Last filtered vertical acceleration (for plots and tests).
  double vertical_acceleration_mps2() const { return filtered_; }
  // True while the last step is at most max_step_interval_s old.
  bool walking(int64_t now_ns) const;
  const StepDetectorStats& stats() const { return stats_; }
  const StepDetectorOptions& options() const { return options_; }

 private:
  void ResetFilters();

  StepDetectorOptions options_;
  StepDetectorStats stats_;
  bool have_sample_ = false;
  int64_t last_stamp_ns_ = 0;
  Eigen::Vector3d gravity_lp_ = Eigen::Vector3d::Zero();
  double mean_ = 0.0;
  double filtered_ = 0.0;                          // band-limited vertical acceleration
  double biquad_z1_ = 0.0, biquad_z2_ = 0.0;      // low-pass state
  bool in_peak_ = false;
  double peak_value_ = 0.0;
  int64_t peak_stamp_ns_ = 0;
  // Neighbours of the peak sample, for a parabolic sub-sample peak time
  // (at 50 Hz the raw peak time is quantised to 20 ms, 4 % of a step).
  double prev_value_ = 0.0;
  int64_t prev_stamp_ns_ = 0;
  double before_peak_value_ = 0.0, after_peak_value_ = 0.0;
  double before_peak_dt_s_ = 0.0, after_peak_dt_s_ = 0.0;
  bool need_after_peak_ = false;
  bool have_step_ = false;
  int64_t last_step_ns_ = 0;
  std::deque<double> intervals_s_;  // of the current walk
  int64_t next_index_ = 0;
};

}  // namespace emloc::odometry
