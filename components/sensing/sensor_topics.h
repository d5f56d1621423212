#pragma once

// Topic names of the sensing streams (ROS 2 naming; the DDS name adds "rt/").
// Per-device standard types live on per-device keyless topics, so a ROS 2 node
// can subscribe to one device; WiFi scans share one topic keyed by device_id.
//   <prefix>/<device>/imu              sensor_msgs/Imu               sensor QoS
//   <prefix>/<device>/magnetic_field   sensor_msgs/MagneticField     sensor QoS
//   <prefix>/<device>/ground_truth     geometry_msgs/PoseWithCovarianceStamped (state QoS)
//   <prefix>/wifi_scan                 emloc/WifiScan (key device_id) state QoS

#include <string>

namespace emloc::sensing {

inline std::string ImuTopic(const std::string& prefix, const std::string& device) {
  return prefix + "/" + device + "/imu";
}
inline std::string MagneticTopic(const std::string& prefix, const std::string& device) {
  return prefix + "/" + device + "/magnetic_field";
}
inline std::string GroundTruthTopic(const std::string& prefix, const std::string& device) {
  return prefix + "/" + device + "/ground_truth";
}
inline std::string WifiTopic(const std::string& prefix) { return prefix + "/wifi_scan"; }

// Queue depths: WiFi scans arrive every ~2 s and must not be lost, the IMU at
// 50-200 Hz where the newest matters.
constexpr int kSensorDepth = 50;
constexpr int kWifiDepth = 20;

}  // namespace emloc::sensing
