#pragma once

// The metric scale of a recorded mapping session: metres per model unit of a monocular SfM
// reconstruction (COLMAP), from the session's own metric motion sensor, either a robot's wheel
// odometry or a person's PDR steps. No DDS.
//
// Inputs: the registered frames as stamped camera centres in model units (any order; frames SfM
// did not register are simply absent), and the reference stream in metres on the same clock.
//
// Method: compare distance travelled over windows.
//  1. Frames are sorted by stamp; frames outside the reference's time span are dropped (counted).
//     At each frame the reference gives its cumulative distance D (odometry: path length of the
//     odometry poses, interpolated linearly at the frame's stamp; steps: cumulative step length,
//     each step's length spread linearly over its interval, previous step to its peak).
//  2. Windows: consecutive frames are grouped until D has grown by window_length_m since the
//     window's first frame; the window's last frame opens the next one (windows are contiguous and
//     do not overlap). Inside a window, frames become knots every knot_spacing_m of D. The model
//     distance is the length of the polyline through the knots' camera centres; the reference
//     distance is, for odometry, the length of the polyline through the odometry positions at the
//     same knots (both sides cut the same corners), for steps the growth of D (a person's steps
//     measure the walked arc). A frame more than max_frame_gap_m of D after the previous one (a
//     stretch SfM did not register) breaks the open window: it is dropped, counted, and the next
//     window opens there. A trailing window shorter than window_length_m is not used.
//  3. Each window's ratio r_k = reference_k / model_k (metres per unit). Outliers: ratios more
//     than outlier_sigmas robust sigmas (1.4826 MAD) from the median of all ratios; a window
//     without camera motion (model_k = 0) is one. The estimate is the total-distance ratio of the
//     inliers, s = sum reference_k / sum model_k: the weighted least-squares slope of
//     reference_k = s model_k + e_k when Var(e_k) grows in proportion to the window's length,
//     as it does for odometry increments and for independent step-length errors.
//  4. sigma: the standard error of that slope from the inliers' scatter,
//     sigma^2 = [sum_k e_k^2 / model_k / (n - 1)] / sum_k model_k, multiplied by
//     sqrt((1 + rho) / (1 - rho)) when the lag-1 correlation rho of adjacent inlier windows'
//     standardised residuals is positive (slow drifts make neighbouring windows agree, and n
//     windows then carry the information of fewer; rho is clamped to [0, 0.9]).
//
// What sigma means, and what it does not: it is the statistical 1-sigma uncertainty of the scale
// AS THE REFERENCE MEASURES IT, from the window-to-window scatter (odometry noise, step detection
// and step-length noise, SfM jitter of the window ends, SfM scale drift across the model). It
// contains no error the reference makes on every window alike: a wheel-radius calibration error
// or a step-length model that does not fit this walker (about 10 % per segment on ILC's real
// walkers, components/odometry/README.md) moves metres_per_unit by the same fraction, and sigma
// does not grow. Nor does it contain the frames' time-stamp offset to the reference clock.
//
// Distances: 3D between camera centres by default, right for a device on one level floor
// whatever the model's orientation. With up_in_model set, camera displacements are projected on
// the plane perpendicular to it first (planar odometry and PDR measure horizontal distance; use
// it when the model's up is known and the camera's height changes, e.g. stairs between floors).
//
// Failure model: bad options throw std::invalid_argument (a caller's bug). Everything that comes
// from data returns nullopt with *error saying what is wrong: fewer than 2 frames, a non-finite
// centre or reference value, duplicate frame stamps, a reference stream out of time order or with
// duplicate stamps, a negative step length, no frame in the reference's time span, fewer than
// min_windows windows (the device did not move far enough, or the cameras did not move).
// The odometry's covariance is not used: a dead-reckoned pose's covariance grows with the whole
// path, and a window needs the covariance of its own increment, which two poses' covariances do
// not give; the windows' scatter is the measured noise instead.

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "emloc/core/sensor_trace.h"
#include "emloc/odometry/pdr.h"

namespace emloc::mapping {

// A registered frame of the SfM model.
struct StampedCameraCentre {
  int64_t stamp_ns = 0;                                       // capture time, the reference's clock
  Eigen::Vector3d centre_in_model = Eigen::Vector3d::Zero();  // camera centre, model units
};

struct SessionScaleOptions {
  // A window of PDR steps closes when the reference has moved this far (metres). 2 m is about three steps of a
  // walker (0.7 m each), so a window's ends fall at arbitrary phases of a step and its length error
  // from step quantisation is a fraction of one step; SfM jitter of the two end centres is divided
  // by 2 m; and a 60 m corridor still gives about 30 windows for the median and MAD.
  double window_length_m = 2.0;
  // The same for wheel odometry (FitScaleToOdometry), which has no step quantisation: two knot
  // spacings, the shortest window whose polyline still has a bend to follow. The estimate is the
  // inliers' total-distance ratio whatever the window length (step 3); the window sets how many
  // ratios the outlier gate and sigma see, so a short robot session (the bundled 7.8 m corridor
  // walk: 7 windows, against 3 of 2 m) still gets a robust fit.
  double odometry_window_length_m = 1.0;
  // Knots of a window's polylines every this far of reference distance (metres). SfM noise sigma on
  // each centre lengthens a polyline of segments d by about 2 (sigma / d)^2: at a frame spacing of
  // 0.13 m (a corridor walk) 1 cm of jitter would add 1.2 %, at 0.5 m 0.08 %; a chord of 0.5 m
  // across a corner of 1 m radius is 1 % shorter than the arc (odometry sees the same chord).
  double knot_spacing_m = 0.5;
  // Consecutive frames further apart than this (metres of reference distance) break the window:
  // a chord across a longer unregistered stretch may cut a corner the reference walked round.
  // Two knot spacings: the polyline stays as dense as the knots ask within a factor of two.
  double max_frame_gap_m = 1.0;
  // Fewer usable windows: no fit. The median and MAD of 5 ratios still stand with 2 outliers
  // (50 % breakdown), and the standard error keeps at least 2 degrees of freedom.
  int min_windows = 5;
  // A window is an outlier beyond this many robust sigmas (1.4826 MAD) from the median ratio;
  // 3: a Gaussian window is rejected with probability 0.3 %. Infinity: no rejection.
  double outlier_sigmas = 3.0;
  // The model's up direction (any length > 0): when set, distances are measured in the plane
  // perpendicular to it; unset: 3D distances (see the file comment).
  std::optional<Eigen::Vector3d> up_in_model;

  bool Check(std::string* error) const;
};

// One complete window, in time order.
struct ScaleWindow {
  int64_t start_ns = 0, end_ns = 0;  // stamps of its first and last frame
  size_t frames = 0;                 // registered frames in it, both ends included
  double model_distance = 0.0;       // model units, along its knots
  double reference_distance_m = 0.0;
  double metres_per_unit = 0.0;      // reference / model; +inf when the cameras did not move
  bool inlier = false;
};

struct SessionScale {
  double metres_per_unit = 0.0;
  double sigma = 0.0;         // 1-sigma of metres_per_unit, statistical only (file comment)
  std::string source;         // "wheel_odometry" or "pdr_steps"
  size_t windows_used = 0;    // inliers
  size_t windows_total = 0;   // complete windows
  // Relative 1-sigma scatter of the inlier windows' ratios around metres_per_unit.
  double inlier_spread = 0.0;
  // Lag-1 correlation of adjacent inlier windows' standardised residuals (0 with fewer than 3
  // adjacent pairs); a positive value inflated sigma.
  double residual_lag1_correlation = 0.0;
  size_t frames = 0;                    // frames given
  size_t frames_outside_reference = 0;  // dropped: outside the reference's time span
  size_t windows_broken = 0;            // open windows dropped at a gap (max_frame_gap_m)
  std::vector<ScaleWindow> windows;
};

// Wheel odometry: poses in the odometry frame, stamps strictly increasing. Throws
// std::invalid_argument when options.Check() fails; nullopt with *error for bad data (file comment).
std::optional<SessionScale> FitScaleToOdometry(const std::vector<StampedCameraCentre>& cameras,
                                               const std::vector<core::OdometrySample>& odometry,
                                               const SessionScaleOptions& options, std::string* error);

// PDR steps as odometry::Pdr / RunPdr produce them (stamp = the step's peak, length from the
// calibrated StepLengthModel), stamps strictly increasing. A step's interval starts at the previous
// step of its walk; the first step of a walk takes one step period (1 / frequency_hz) before its
// peak. Between walks the person stands. Throws and fails as FitScaleToOdometry.
std::optional<SessionScale> FitScaleToSteps(const std::vector<StampedCameraCentre>& cameras,
                                            const std::vector<odometry::PdrStep>& steps,
                                            const SessionScaleOptions& options, std::string* error);

}  // namespace emloc::mapping
