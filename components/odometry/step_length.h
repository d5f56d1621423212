#pragma once

// Step length from step frequency, l = alpha * f + b (the paper's linear,
// Weinberg-like model), and its calibration on traces with ground truth.
//
// Calibration: ground truth is a few waypoints per walk, not per step, so each
// segment between consecutive waypoints gives one equation
//   sum_{steps i in segment} (alpha * f_i + b) = alpha * F + b * N = D,
// F = sum of the step frequencies, N = step count, D = ground-truth distance.
// alpha, b minimise sum_s (alpha F_s + b N_s - D_s)^2 (2x2 normal equations),
// then segments whose residual exceeds `outlier_factor` times the RMS are
// dropped and the fit repeated (a missed turn or a stop in a segment breaks
// the straight-line ground truth). The straight line between two waypoints is
// shorter than a curved walk, so the model slightly underestimates on curves.

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

namespace emloc::odometry {

struct StepLengthModel {
  double alpha_m_per_hz = 0.3;  // metres of step per hertz of step frequency
  double b_m = 0.2;             // offset, metres
  double min_length_m = 0.2;    // clamp: no step is shorter...
  double max_length_m = 1.2;    // ...or longer than this
  double LengthM(double frequency_hz) const;
  bool Check(std::string* error) const;
};

// The model `emloc_eval pdr` calibrated on the map paths of ILC site1/F3 (components/odometry/
// README.md: alpha -0.224 m/Hz, b 1.131 m, 0.70 m at the floor's 1.92 Hz median cadence): a
// walker's model when none of their own walks calibrates one (the defaults above are not
// calibrated).
StepLengthModel IlcSite1F3StepLength();

// One ground-truth segment: the straight distance between two consecutive
// waypoints and the frequencies of the steps detected between them.
struct StepLengthSegment {
  double distance_m = 0.0;
  std::vector<double> step_frequencies_hz;
};

struct StepLengthCalibrationOptions {
  double min_distance_m = 2.0;  // shorter segments carry too little signal
  size_t min_steps = 3;         // segments with fewer steps are skipped
  double outlier_factor = 3.0;  // residual > factor * rms is dropped (<= 0: no rejection)
  int max_iterations = 3;       // fit / reject rounds
  bool Check(std::string* error) const;
};

struct StepLengthCalibration {
  double alpha_m_per_hz = 0.0;
  double b_m = 0.0;
  double rms_error_m = 0.0;  // RMS of (predicted - ground-truth) segment distance, kept segments
  size_t segments_used = 0;
  size_t segments_rejected = 0;  // as outliers
};

// Empty when fewer than two usable segments remain or the system is singular
// (every segment has the same mean frequency: alpha and b cannot be separated).
// Throws std::invalid_argument when options.Check() fails.
std::optional<StepLengthCalibration> CalibrateStepLength(const std::vector<StepLengthSegment>& segments,
                                                         const StepLengthCalibrationOptions& options = {});

// Predicted segment distance: sum of model.LengthM(f_i).
double PredictedDistanceM(const StepLengthModel& model, const StepLengthSegment& segment);

}  // namespace emloc::odometry
