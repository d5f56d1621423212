#include "emloc/odometry/synthetic_walk.h"

#include <cmath>
#include <random>

namespace emloc::odometry {

Eigen::Vector3d SyntheticMagneticFieldWorldUt() { return Eigen::Vector3d(0.0, 25.0, -40.0); }

core::SensorTrace MakeSyntheticWalk(const SyntheticWalkOptions& options) {
  std::mt19937 rng(options.seed);
  std::normal_distribution<double> unit(0.0, 1.0);
  auto noise3 = [&](double sigma) -> Eigen::Vector3d { return Eigen::Vector3d(unit(rng), unit(rng), unit(rng)) * sigma; };
  const Eigen::Quaterniond q = options.world_from_device.normalized();
  const Eigen::Matrix3d device_from_world = q.conjugate().toRotationMatrix();
  core::SensorTrace trace;
  trace.name = "synthetic_walk";
  const int n = static_cast<int>(std::floor(options.duration_s * options.rate_hz));
  const double dt_s = 1.0 / options.rate_hz;
  for (int i = 0; i < n; ++i) {
    const double t = i * dt_s;
    const int64_t stamp_ns = options.start_ns + static_cast<int64_t>(std::llround(t * 1e9));
    // The accelerometer measures the specific force: +g upwards at rest.
    const double vertical =
        options.vertical_amplitude_mps2 * std::sin(2.0 * M_PI * options.step_frequency_hz * t);
    const Eigen::Vector3d force_world(0.0, 0.0, 9.81 + vertical);
    core::ImuSample s;
    s.stamp_ns = stamp_ns;
    s.linear_acceleration_mps2 = device_from_world * force_world + noise3(options.accel_noise_mps2);
    s.angular_velocity_radps = noise3(options.gyro_noise_radps);
    s.has_angular_velocity = true;
    if (options.with_rotation_vector) s.world_from_device = q;
    trace.imu.push_back(s);
    trace.magnetic.push_back(
        {stamp_ns, device_from_world * SyntheticMagneticFieldWorldUt() + noise3(options.mag_noise_ut)});
  }
  return trace;
}

}  // namespace emloc::odometry
