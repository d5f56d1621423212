#include "emloc/core/sensor_trace.h"

#include <algorithm>
#include <limits>

namespace emloc::core {

int64_t SensorTrace::StartNs() const {
  int64_t start = std::numeric_limits<int64_t>::max();
  if (!imu.empty()) start = std::min(start, imu.front().stamp_ns);
  if (!magnetic.empty()) start = std::min(start, magnetic.front().stamp_ns);
  if (!wifi.empty()) start = std::min(start, wifi.front().stamp_ns);
  if (!waypoints.empty()) start = std::min(start, waypoints.front().stamp_ns);
  if (!images.empty()) start = std::min(start, images.front().stamp_ns);
  if (!odometry.empty()) start = std::min(start, odometry.front().stamp_ns);
  if (!camera_info.empty()) start = std::min(start, camera_info.front().stamp_ns);
  return start == std::numeric_limits<int64_t>::max() ? 0 : start;
}

int64_t SensorTrace::EndNs() const {
  int64_t end = 0;
  if (!imu.empty()) end = std::max(end, imu.back().stamp_ns);
  if (!magnetic.empty()) end = std::max(end, magnetic.back().stamp_ns);
  if (!wifi.empty()) end = std::max(end, wifi.back().stamp_ns);
  if (!waypoints.empty()) end = std::max(end, waypoints.back().stamp_ns);
  if (!images.empty()) end = std::max(end, images.back().stamp_ns);
  if (!odometry.empty()) end = std::max(end, odometry.back().stamp_ns);
  if (!camera_info.empty()) end = std::max(end, camera_info.back().stamp_ns);
  return end;
}

Eigen::Matrix<double, 6, 6> OdometrySample::RosPoseCovariance() const {
  Eigen::Matrix<double, 6, 6> ros = Eigen::Matrix<double, 6, 6>::Zero();
  if (covariance.isZero(0.0)) return ros;
  const int index[3] = {0, 1, 5};  // x, y, yaw
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) ros(index[r], index[c]) = covariance(r, c);
  }
  ros(2, 2) = ros(3, 3) = ros(4, 4) = kUnknownVariance;
  return ros;
}

std::optional<uint64_t> ParseMacAddress(const std::string& text) {
  // Exactly six two-digit hex groups separated by ':'.
  if (text.size() != 17) return std::nullopt;
  uint64_t value = 0;
  for (size_t i = 0; i < 17; ++i) {
    const char c = text[i];
    if (i % 3 == 2) {
      if (c != ':') return std::nullopt;
      continue;
    }
    int digit = 0;
    if (c >= '0' && c <= '9') digit = c - '0';
    else if (c >= 'a' && c <= 'f') digit = c - 'a' + 10;
    else if (c >= 'A' && c <= 'F') digit = c - 'A' + 10;
    else return std::nullopt;
    value = (value << 4) | static_cast<uint64_t>(digit);
  }
  return value;
}

}  // namespace emloc::core
