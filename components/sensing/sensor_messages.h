#pragma once

// Sensor records (core/sensor_trace.h) as DDS samples, shared by the components that publish traces
// (sensor_replay, sensor_sim). The samples point into `frame_id` and the readings storage, which
// must outlive the Write. Header-only: the sensing library itself has no DDS dependency.

#include <algorithm>
#include <string>
#include <vector>

#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_types.h"
#include "emloc/core/sensor_trace.h"
#include "emloc.h"
#include "sensor_msgs.h"

namespace emloc::sensing {

inline sensor_msgs_msg_dds__Imu_ ImuMessage(const core::ImuSample& s, const std::string& frame_id) {
  sensor_msgs_msg_dds__Imu_ msg{};
  msg.header.stamp = runtime::ToRosTime(s.stamp_ns);
  msg.header.frame_id = const_cast<char*>(frame_id.c_str());
  if (s.world_from_device) {
    msg.orientation = {s.world_from_device->x(), s.world_from_device->y(), s.world_from_device->z(),
                       s.world_from_device->w()};
  } else {
    msg.orientation = {0.0, 0.0, 0.0, 1.0};
    msg.orientation_covariance[0] = -1.0;  // ROS 2: no orientation estimate
  }
  if (s.has_angular_velocity) {
    msg.angular_velocity = {s.angular_velocity_radps.x(), s.angular_velocity_radps.y(), s.angular_velocity_radps.z()};
  } else {
    msg.angular_velocity_covariance[0] = -1.0;
  }
  msg.linear_acceleration = {s.linear_acceleration_mps2.x(), s.linear_acceleration_mps2.y(),
                             s.linear_acceleration_mps2.z()};
  return msg;
}

inline sensor_msgs_msg_dds__MagneticField_ MagneticMessage(const core::MagneticSample& s, const std::string& frame_id) {
  sensor_msgs_msg_dds__MagneticField_ msg{};
  msg.header.stamp = runtime::ToRosTime(s.stamp_ns);
  msg.header.frame_id = const_cast<char*>(frame_id.c_str());
  const Eigen::Vector3d tesla = s.field_ut * 1e-6;  // ROS 2 carries tesla
  msg.magnetic_field = {tesla.x(), tesla.y(), tesla.z()};
  return msg;
}

// At most emloc_msg_dds__kMaxAccessPoints readings (*truncated says whether some were dropped),
// stored in *readings.
inline emloc_msg_dds__WifiScan_ WifiMessage(const core::WifiScan& scan, const std::string& device_id,
                                            const std::string& frame_id,
                                            std::vector<emloc_msg_dds__WifiReading_>* readings, bool* truncated) {
  const size_t n = std::min<size_t>(scan.observations.size(), emloc_msg_dds__kMaxAccessPoints);
  *truncated = n < scan.observations.size();
  readings->assign(n, emloc_msg_dds__WifiReading_{});
  for (size_t i = 0; i < n; ++i) {
    const core::WifiObservation& o = scan.observations[i];
    emloc_msg_dds__WifiReading_& r = (*readings)[i];
    r.bssid = o.bssid;
    runtime::CopyBounded(o.ssid, r.ssid);
    r.rssi_dbm = o.rssi_dbm;
    r.frequency_mhz = o.frequency_mhz;
    r.last_seen_ns = o.last_seen_ns;
  }
  emloc_msg_dds__WifiScan_ msg{};
  runtime::CopyBounded(device_id, msg.device_id);
  msg.header.stamp = runtime::ToRosTime(scan.stamp_ns);
  msg.header.frame_id = const_cast<char*>(frame_id.c_str());
  msg.readings._length = msg.readings._maximum = static_cast<uint32_t>(n);
  msg.readings._buffer = readings->data();
  msg.readings._release = false;
  return msg;
}

}  // namespace emloc::sensing
