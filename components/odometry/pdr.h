#pragma once

// Pedestrian dead reckoning: step detection + step length + heading, producing
// one MotionIncrement per step (the particle filter's motion input; see
// motion.h). DDS-free; the walk's map frame is the floor plan's (x, y metres).
//
// Step covariance: a step of length l along map heading h (relative to the
// previous step's heading: delta = h - h_prev) is, in the previous body frame,
// (l cos delta, l sin delta); with independent errors sigma_l (length) and
// sigma_h (heading change) its covariance is J diag(sigma_l^2, sigma_h^2) J^T,
// J = d(dx, dy, dheading)/d(l, delta).

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "emloc/odometry/heading.h"
#include "emloc/odometry/motion.h"
#include "emloc/odometry/step_detector.h"
#include "emloc/odometry/step_length.h"
#include "emloc/core/sensor_trace.h"

namespace emloc::odometry {

struct PdrOptions {
  StepDetectorOptions step;        // step detection
  HeadingOptions heading;          // heading source and filter
  StepLengthModel step_length;     // l = alpha f + b (calibrate with emloc_eval pdr)
  // Map heading = world (east-north-up) heading + this; see heading.h.
  double map_from_north_rad = 0.0;
  // 1-sigma error of one step's length (the calibration's per-step scatter).
  double step_length_sigma_m = 0.15;
  // 1-sigma error of one step's heading change.
  double heading_change_sigma_rad = 0.1;
  // 1-sigma error of the absolute map heading (magnetic disturbance, offset);
  // emloc_eval pdr measures a 9-12 deg median segment error on ILC, i.e. a
  // Gaussian sigma of ~15 deg.
  double heading_sigma_rad = 0.3;

  bool Check(std::string* error) const;
};

struct PdrStep {
  StepEvent event;
  double length_m = 0.0;
  double heading_map_rad = 0.0;  // walking direction during the step, map frame
  Eigen::Vector2d displacement_map_m = Eigen::Vector2d::Zero();
  MotionIncrement increment;     // source kPdr, previous-step body frame
};

class Pdr {
 public:
  // Throws std::invalid_argument when options.Check() fails.
  explicit Pdr(const PdrOptions& options = {});

  // Feed both streams in time order. A step is returned once detected; steps
  // before the first usable heading are dropped (counted in dropped_steps()).
  std::optional<PdrStep> AddImu(const core::ImuSample& sample);
  void AddMagnetic(const core::MagneticSample& sample);

  const StepDetector& detector() const { return detector_; }
  int64_t dropped_steps() const { return dropped_steps_; }

 private:
  PdrOptions options_;
  StepDetector detector_;
  HeadingEstimator heading_;
  // Circular mean of the heading since the previous step: the walking
  // direction, free of the sway within one gait cycle.
  double sum_cos_ = 0.0, sum_sin_ = 0.0;
  std::optional<double> prev_heading_map_rad_;
  int64_t dropped_steps_ = 0;
};

// The motion increment of one step of `length_m` along map heading `heading_map_rad`, in the
// body frame of the previous step's heading (none for a first step: it turns by zero), with the
// covariance of the file comment (sigmas from `options`). Used by Pdr and by consumers of the
// StepEvent topic, so both build the same increment.
MotionIncrement IncrementFromStep(int64_t stamp_ns, int64_t prev_stamp_ns, double length_m, double heading_map_rad,
                                  std::optional<double> prev_heading_map_rad, const PdrOptions& options);

// Runs a whole trace (IMU and magnetometer merged by stamp).
std::vector<PdrStep> RunPdr(const core::SensorTrace& trace, const PdrOptions& options);

// Step length (alpha, b) by CalibrateStepLength over the waypoint segments of `walks`, then the
// heading offset map_from_north by EstimateHeadingOffsetRad over segments of at least
// `min_segment_m` (as emloc_eval sidechannel does on a floor's mapping paths). Other fields of
// `base` are kept; a failed step-length fit keeps base's model (step_length_calibrated false).
struct PdrCalibration {
  PdrOptions options;
  bool step_length_calibrated = false;
  size_t heading_segments = 0;  // segments that entered the heading offset
};
PdrCalibration CalibratePdr(const std::vector<core::SensorTrace>& walks, const PdrOptions& base,
                            double min_segment_m = 2.0);

// A ground-truth segment between consecutive waypoints with the PDR steps
// whose stamps fall in [start, end).
struct PdrSegment {
  int64_t start_ns = 0, end_ns = 0;
  Eigen::Vector2d gt_displacement_m = Eigen::Vector2d::Zero();
  Eigen::Vector2d pdr_displacement_m = Eigen::Vector2d::Zero();  // sum of step displacements
  double pdr_distance_m = 0.0;                                    // sum of step lengths
  std::vector<double> step_frequencies_hz;
};

// Waypoints must be sorted by stamp (ReadIlcPathFile does).
std::vector<PdrSegment> SegmentsFromWaypoints(const std::vector<PdrStep>& steps,
                                              const std::vector<core::Waypoint>& waypoints);

}  // namespace emloc::odometry
