#pragma once

// SIMULATED side channels for data that has none (an image walk has no radio): the noise and
// field models of the sensor simulator, and the simulated world they define.
//
// World: the floor frame of the trajectory (x, y metres, z up; core::HorizontalFrame), taken as
// east-north-up for the simulated sensors (map_from_north = 0). Everything is deterministic from
// (model, seed): WiFi access points are drawn per 20 m x 20 m tile from a hash of (seed, tile),
// so their placement never depends on which part of the floor is queried (a map and a query walk
// over different areas see the same APs); fields are sums of random Fourier features.
//
// Models:
//   WiFi   RSSI = P0_ap - 10 n log10(max(d, 1 m)) + s_ap(x) + e,  s_ap a smooth Gaussian field
//          (std shadowing_sigma_db, correlation length shadowing_correlation_m) fixed per AP and
//          place, e ~ N(0, scan_noise_sigma_db) per scan; detected when >= detection_floor_dbm;
//          the strongest max_aps_per_scan are kept.
//   |B|    magnetic_mean_ut + magnetic_std_ut * f(x), f a unit-variance smooth field with
//          squared-exponential correlation exp(-d^2 / (2 l^2)), l = magnetic_correlation_m; the
//          vector field points along the Earth field's direction (odometry/synthetic_walk.h).
//
// Random Fourier features (Rahimi & Recht 2007): f(x) = sqrt(2/K) sum_k cos(w_k . x + b_k),
// w_k ~ N(0, I / l^2), b_k ~ U[0, 2 pi) is a stationary field with unit variance whose
// correlation tends to exp(-|d|^2 / (2 l^2)) as K grows.
//
// The defaults marked "ILC site1/F3" are the values measured by `emloc_eval simcal` on the real
// ILC floor (components/simulation/README.md); the rest are stated assumptions.

#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

namespace emloc::simulation {

struct SensorModel {
  // --- WiFi ---
  // Access points per 100 m^2 of floor (derived by simcal so that the expected number of APs
  // above the detection floor equals the measured median APs per scan).
  double ap_density_per_100m2 = 0.767;
  // Median RSSI at 1 m of an AP, dBm (ILC site1/F3: median per-AP intercept of the fit).
  double tx_power_dbm = -55.5;
  // Spread of that intercept between APs, dB (ILC site1/F3).
  double tx_power_sigma_db = 7.0;
  // Path-loss exponent n (ILC site1/F3).
  double path_loss_exponent = 1.54;
  // Shadowing std sigma_s, dB (ILC site1/F3: fit residual without the per-scan noise).
  double shadowing_sigma_db = 6.21;
  // Correlation length of the shadowing field, m (assumption: a few metres indoors).
  double shadowing_correlation_m = 4.0;
  // Per-scan RSSI noise, dB (ILC site1/F3: same AP in consecutive scans close together).
  double scan_noise_sigma_db = 2.10;
  // No AP is heard beyond this distance, m (ILC site1/F3: 95th percentile of the distance of an
  // AP's observations from its strongest position; the fitted law alone would reach through the
  // whole city, a building's walls and floors do not).
  double max_range_m = 80.4;
  // APs weaker than this are not reported, dBm.
  double detection_floor_dbm = -95.0;
  // Time between scans, s (ILC site1/F3: median).
  double scan_interval_s = 2.12;
  // At most this many APs per scan, the strongest (ILC site1/F3: 95th percentile per scan).
  int max_aps_per_scan = 236;
  // Scans per node for a map fingerprint (AttachSimulatedFingerprints).
  int fingerprint_scans = 3;

  // --- magnetic field magnitude ---
  double magnetic_mean_ut = 40.95;         // ILC site1/F3: median of the walks' mean |B|
  double magnetic_std_ut = 4.54;           // ILC site1/F3: std of |B| along a walk (its mean removed)
  double magnetic_correlation_m = 2.17;    // ILC site1/F3: autocorrelation vs walked distance
  double magnetometer_noise_ut = 0.5;      // white, per axis (assumption: phone magnetometers)
  int field_features = 64;                 // random Fourier features per field

  // --- IMU ---
  double imu_rate_hz = 50.0;               // IMU and magnetometer rate
  double step_frequency_hz = 1.92;         // ILC site1/F3: median step frequency (people)
  double vertical_amplitude_mps2 = 3.0;    // of the per-step bounce (ILC handheld: 2-5)
  double accel_noise_mps2 = 0.3;           // white, per axis
  double gyro_noise_radps = 0.01;          // white, per axis
  double orientation_noise_rad = 0.02;     // white heading noise of the rotation vector

  // --- robot wheel odometry ---
  double odometry_rate_hz = 20.0;               // nav_msgs/Odometry rate
  double odometry_translation_sigma_per_m = 0.02;  // std of a translation per metre driven
  double odometry_rotation_sigma_per_rad = 0.05;   // std of a rotation per radian turned
  // Systematic relative error of every translation the odometry reports, as a wrong wheel radius
  // gives (0.01: the odometry reads 1 % more distance than driven). The heading is left exact (a
  // gyro-aided yaw, or a wheel base calibrated with the same radius). 0: none.
  double odometry_scale_error = 0.0;

  // --- ground truth ---
  double ground_truth_rate_hz = 10.0;      // waypoints of the simulated trace

  bool Check(std::string* error) const;
};

// One simulated access point.
struct SimulatedAp {
  uint64_t bssid = 0;                  // 48-bit, locally administered (02:..): marks simulated
  Eigen::Vector2d position_m = Eigen::Vector2d::Zero();
  double tx_power_dbm = 0.0;           // RSSI at 1 m without shadowing
  uint32_t frequency_mhz = 2437;
  std::vector<Eigen::Vector3d> shadow_features;  // (wx, wy, phase) of its shadowing field
};

// A smooth random scalar field with unit variance (random Fourier features, see above).
class SmoothField {
 public:
  SmoothField() = default;
  // Throws std::invalid_argument for correlation_m <= 0 or features < 1.
  SmoothField(uint64_t seed, double correlation_m, int features);
  double operator()(const Eigen::Vector2d& position_m) const;

 private:
  std::vector<Eigen::Vector3d> features_;  // (wx, wy, phase)
};

// The simulated world: APs and fields, deterministic from (model, seed). Not thread-safe (APs
// are generated lazily per tile and cached).
class SimulatedWorld {
 public:
  // Throws std::invalid_argument when model.Check() fails.
  SimulatedWorld(const SensorModel& model, uint64_t seed);

  const SensorModel& model() const { return model_; }
  uint64_t seed() const { return seed_; }

  // Mean RSSI (path loss + shadowing, no per-scan noise) of `ap` at a position, dBm.
  double MeanRssiDbm(const SimulatedAp& ap, const Eigen::Vector2d& position_m) const;
  // The APs whose mean RSSI can reach the detection floor near `position_m`.
  std::vector<const SimulatedAp*> ApsNear(const Eigen::Vector2d& position_m) const;
  // One scan at a position: (ap, RSSI dBm) of the detected APs, strongest first, at most
  // max_aps_per_scan. `noise_stream` picks the per-scan noise (same stream: same noise).
  std::vector<std::pair<const SimulatedAp*, double>> Scan(const Eigen::Vector2d& position_m,
                                                          uint64_t noise_stream) const;
  // Magnetic field magnitude at a position, microtesla (no sensor noise).
  double MagneticMagnitudeUt(const Eigen::Vector2d& position_m) const;
  // The field vector in the world (east-north-up) frame, microtesla.
  Eigen::Vector3d MagneticFieldWorldUt(const Eigen::Vector2d& position_m) const;

  static constexpr double kTileM = 20.0;

 private:
  const std::vector<SimulatedAp>& Tile(int64_t ix, int64_t iy) const;

  SensorModel model_;
  uint64_t seed_;
  double reach_m_ = 0.0;  // beyond this no AP reaches the floor (+4 sigma)
  SmoothField magnetic_;
  mutable std::map<std::pair<int64_t, int64_t>, std::vector<SimulatedAp>> tiles_;
};

// SplitMix64: a well-mixed 64-bit hash, for seeds derived from (seed, stream, index).
uint64_t MixSeed(uint64_t a, uint64_t b = 0, uint64_t c = 0);

}  // namespace emloc::simulation
