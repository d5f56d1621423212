#pragma once

// A synthetic walk for tests, benchmarks and demos: a device with a fixed
// orientation relative to the walker, bouncing vertically at the step
// frequency (a sinusoid of vertical acceleration, one period per step) plus
// white noise, walking straight along a given world heading. Simulated, not
// real: reports using it say so.

#include <cstdint>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "emloc/core/sensor_trace.h"

namespace emloc::odometry {

struct SyntheticWalkOptions {
  double duration_s = 20.0;
  double rate_hz = 50.0;                    // IMU and magnetometer rate
  double step_frequency_hz = 1.8;           // one vertical-acceleration period per step
  double vertical_amplitude_mps2 = 3.0;     // of the sinusoid (handheld phones on ILC: 2-5)
  double accel_noise_mps2 = 0.3;            // white, per axis
  double gyro_noise_radps = 0.01;           // white, per axis
  double mag_noise_ut = 0.5;                // white, per axis
  // Orientation of the device: world_from_device (world = east-north-up).
  Eigen::Quaterniond world_from_device = Eigen::Quaterniond::Identity();
  bool with_rotation_vector = true;         // fill ImuSample::world_from_device
  int64_t start_ns = 1'000'000'000'000;     // first stamp
  uint32_t seed = 1;
};

// Field of a world with north +y, inclination ~60 degrees down (Hangzhou-like).
Eigen::Vector3d SyntheticMagneticFieldWorldUt();

// IMU and magnetometer samples of the walk; no WiFi, no waypoints.
core::SensorTrace MakeSyntheticWalk(const SyntheticWalkOptions& options);

}  // namespace emloc::odometry
