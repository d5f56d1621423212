#pragma once

// Every topic of the live system, by ROS 2 name (the DDS name adds "rt/", see
// RosTopicName in dds.h), with its type and QoS profile (qos.h). One place, so
// publishers and subscribers in different components cannot drift apart.
//
// ROS 2-compatible outputs and standard-typed device streams are per-device,
// keyless topics (a ROS 2 node subscribes to one device); project-internal
// streams share one topic keyed by device_id (or map_id).
//
//   <prefix>/<device>/imu               sensor_msgs/Imu                          sensor
//   <prefix>/<device>/magnetic_field    sensor_msgs/MagneticField                sensor
//   <prefix>/<device>/image/compressed  sensor_msgs/CompressedImage              state (depth kImageDepth)
//   <prefix>/<device>/camera_info       sensor_msgs/CameraInfo                   state
//   <prefix>/<device>/odom              nav_msgs/Odometry (robots)               state
//   <prefix>/<device>/ground_truth      geometry_msgs/PoseWithCovarianceStamped  state
//   <prefix>/<device>/pose              geometry_msgs/PoseWithCovarianceStamped  state  (localiser output)
//   <prefix>/wifi_scan                  emloc/WifiScan (key device_id)           state
//   <prefix>/steps                      emloc/StepEvent (key device_id)          state  (pdr output)
//   <prefix>/node_belief                emloc/NodeBelief (key device_id)         state
//   <prefix>/localization_status        emloc/LocalizationStatus (key device_id) state
//   <prefix>/match_request              emloc/MatchRequest (key device_id)       state
//   <prefix>/match_result               emloc/MatchResult (key device_id)        state
//   <prefix>/map_info                   emloc/MapInfo (key map_id)               map (transient-local)
//   <prefix>/map_shard_request          emloc/MapShardRequest (key device_id)    state
//   <prefix>/map_node                   emloc/MapNode (key map_id, node_id)      state
//   <prefix>/matcher_presence           emloc/MatcherPresence (key matcher_id)   presence (liveliness)
//   <prefix>/map_bytes_request          emloc/MapBytesRequest (key device_id)    state
//   <prefix>/map_bytes                  emloc/MapBytes (key device_id)           state
//
// The default prefix is "emloc".

#include <string>

namespace emloc::runtime {

inline constexpr const char* kDefaultTopicPrefix = "emloc";

inline std::string DeviceTopic(const std::string& prefix, const std::string& device,
                               const std::string& leaf) {
  return prefix + "/" + device + "/" + leaf;
}

inline std::string ImuTopic(const std::string& prefix, const std::string& device) {
  return DeviceTopic(prefix, device, "imu");
}
inline std::string MagneticTopic(const std::string& prefix, const std::string& device) {
  return DeviceTopic(prefix, device, "magnetic_field");
}
inline std::string ImageTopic(const std::string& prefix, const std::string& device) {
  return DeviceTopic(prefix, device, "image/compressed");
}
inline std::string CameraInfoTopic(const std::string& prefix, const std::string& device) {
  return DeviceTopic(prefix, device, "camera_info");
}
inline std::string OdometryTopic(const std::string& prefix, const std::string& device) {
  return DeviceTopic(prefix, device, "odom");
}
inline std::string GroundTruthTopic(const std::string& prefix, const std::string& device) {
  return DeviceTopic(prefix, device, "ground_truth");
}
inline std::string PoseTopic(const std::string& prefix, const std::string& device) {
  return DeviceTopic(prefix, device, "pose");
}
inline std::string WifiTopic(const std::string& prefix) { return prefix + "/wifi_scan"; }
inline std::string StepTopic(const std::string& prefix) { return prefix + "/steps"; }
inline std::string NodeBeliefTopic(const std::string& prefix) { return prefix + "/node_belief"; }
inline std::string StatusTopic(const std::string& prefix) { return prefix + "/localization_status"; }
inline std::string MatchRequestTopic(const std::string& prefix) { return prefix + "/match_request"; }
inline std::string MatchResultTopic(const std::string& prefix) { return prefix + "/match_result"; }
inline std::string MapInfoTopic(const std::string& prefix) { return prefix + "/map_info"; }
inline std::string MapShardRequestTopic(const std::string& prefix) { return prefix + "/map_shard_request"; }
inline std::string MapNodeTopic(const std::string& prefix) { return prefix + "/map_node"; }
inline std::string MatcherPresenceTopic(const std::string& prefix) { return prefix + "/matcher_presence"; }
inline std::string MapBytesRequestTopic(const std::string& prefix) { return prefix + "/map_bytes_request"; }
inline std::string MapBytesTopic(const std::string& prefix) { return prefix + "/map_bytes"; }

// Queue depths (keep-last, per instance): WiFi scans arrive every 1-2 s and must
// not be lost; the IMU runs at 50-200 Hz where the newest matters; images at a
// few Hz, where a matcher that falls behind wants the newest frame.
inline constexpr int kSensorDepth = 50;
inline constexpr int kWifiDepth = 20;
inline constexpr int kImageDepth = 4;
inline constexpr int kStateDepth = 10;

}  // namespace emloc::runtime
