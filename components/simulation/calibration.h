#pragma once

// Calibration of the sensor simulator's SensorModel on real traces (the ILC path files of one
// floor; `emloc_eval simcal`). Estimates (all from the real data, ground truth by linear
// interpolation of the surveyed waypoints):
//   - APs per scan (median and 95th percentile of fresh observations per scan) and the scan
//     interval (median of consecutive scan stamps);
//   - per-scan RSSI noise: the same AP (fresh in both scans) in consecutive scans whose
//     ground-truth positions are within `static_radius_m`: robust std (1.4826 MAD) of the
//     difference / sqrt(2);
//   - path loss: each AP placed at the position of its strongest observation; RSSI =
//     P0_ap - 10 n log10(d) fitted over observations with d >= 1 m (one intercept per AP, one
//     shared n); shadowing sigma_s = sqrt(residual^2 - noise^2); tx power = median P0_ap;
//   - the AP density that makes the model's expected number of detected APs equal the measured
//     median (a numeric integral over distance);
//   - magnetic |B|: median of the walks' mean, RMS of the walks' std around their own mean
//     (spatial variation; the offsets between phones excluded), and the correlation length: the
//     walked distance at which the autocorrelation of |B| (resampled every 0.25 m over
//     walked distance, walk means removed) first drops below exp(-1/2), as for the model's
//     squared-exponential correlation;
//   - the median step frequency of odometry's step detector (PDR).

#include <cstddef>
#include <string>
#include <vector>

#include "emloc/core/sensor_trace.h"
#include "emloc/simulation/sensor_model.h"

namespace emloc::simulation {

struct CalibrationOptions {
  int64_t max_staleness_ns = 3'000'000'000;  // older last_seen: a cached entry, not this scan's
  double static_radius_m = 1.0;              // consecutive scans this close: "nearly static"
  size_t min_observations_per_ap = 20;       // APs seen less often are left out of the fit
  double resample_spacing_m = 0.25;          // magnetic autocorrelation resolution
  double max_correlation_lag_m = 20.0;       // longest lag examined
  bool Check(std::string* error) const;
};

struct CalibrationResult {
  SensorModel model;  // the defaults with every measured value replaced
  size_t traces = 0;
  size_t scans = 0;
  double aps_per_scan_median = 0.0;
  double aps_per_scan_p95 = 0.0;
  double scan_interval_s_median = 0.0;
  double scan_noise_sigma_db = 0.0;
  size_t scan_noise_pairs = 0;        // AP pairs used
  double path_loss_exponent = 0.0;
  double tx_power_dbm_median = 0.0;
  double tx_power_sigma_db = 0.0;
  double max_range_m = 0.0;  // 95th percentile of observation distances from the AP's strongest position
  double fit_residual_sigma_db = 0.0;
  double shadowing_sigma_db = 0.0;
  size_t fitted_aps = 0;
  size_t fitted_observations = 0;
  double ap_density_per_100m2 = 0.0;
  double magnetic_mean_ut = 0.0;
  double magnetic_std_ut = 0.0;        // within a walk
  double magnetic_std_total_ut = 0.0;  // over all samples (includes offsets between phones)
  double magnetic_correlation_m = 0.0;
  size_t magnetic_samples = 0;
  double step_frequency_hz_median = 0.0;
  size_t steps = 0;
};

// False with *error when the traces lack what a value needs (no WiFi scans, no waypoints, no
// magnetometer); every value is measured, none is left at a default silently.
bool CalibrateSensorModel(const std::vector<core::SensorTrace>& traces, const CalibrationOptions& options,
                          CalibrationResult* result, std::string* error);

// Expected number of APs detected per scan for a model (the integral used to derive the density).
double ExpectedApsPerScan(const SensorModel& model);

}  // namespace emloc::simulation
