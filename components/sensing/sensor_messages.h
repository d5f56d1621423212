#pragma once

// Sensor records (core/sensor_trace.h) as DDS samples, shared by the components that publish traces
// (sensor_replay, sensor_sim), and DDS samples as records, for the components that take them in
// (sensor_recorder, pdr, localizer). The samples point into `frame_id` and the readings storage,
// which must outlive the Write. Header-only: the sensing library itself has no DDS dependency.

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_types.h"
#include "emloc/core/sensor_trace.h"
#include "emloc.h"
#include "geometry_msgs.h"
#include "nav_msgs.h"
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

// A stored frame's encoded bytes as CompressedImage: format "png" when the bytes say PNG, else
// "jpeg". Points into `bytes` and `frame_id`.
inline sensor_msgs_msg_dds__CompressedImage_ CompressedImageMessage(int64_t stamp_ns, const std::vector<uint8_t>& bytes,
                                                                    const std::string& frame_id) {
  const bool png = bytes.size() >= 4 && bytes[0] == 0x89 && bytes[1] == 'P' && bytes[2] == 'N' && bytes[3] == 'G';
  sensor_msgs_msg_dds__CompressedImage_ msg{};
  msg.header.stamp = runtime::ToRosTime(stamp_ns);
  msg.header.frame_id = const_cast<char*>(frame_id.c_str());
  msg.format = const_cast<char*>(png ? "png" : "jpeg");
  msg.data._length = msg.data._maximum = static_cast<uint32_t>(bytes.size());
  msg.data._buffer = const_cast<uint8_t*>(bytes.data());
  msg.data._release = false;
  return msg;
}

// A planar odometry pose as nav_msgs/Odometry (z 0, yaw about z, OdometrySample::RosPoseCovariance).
inline nav_msgs_msg_dds__Odometry_ OdometryMessage(const core::OdometrySample& s, const std::string& frame_id,
                                                   const std::string& child_frame_id) {
  nav_msgs_msg_dds__Odometry_ msg{};
  msg.header.stamp = runtime::ToRosTime(s.stamp_ns);
  msg.header.frame_id = const_cast<char*>(frame_id.c_str());
  msg.child_frame_id = const_cast<char*>(child_frame_id.c_str());
  msg.pose.pose.position = {s.position_m.x(), s.position_m.y(), 0.0};
  msg.pose.pose.orientation = {0.0, 0.0, std::sin(0.5 * s.yaw_rad), std::cos(0.5 * s.yaw_rad)};
  const Eigen::Matrix<double, 6, 6> cov = s.RosPoseCovariance();
  for (int i = 0; i < 36; ++i) msg.pose.covariance[i] = cov(i / 6, i % 6);
  return msg;
}

// A camera's intrinsics as CameraInfo: K, R = identity, P = [K | 0], the distortion. Points into
// `camera` and `frame_id`.
inline sensor_msgs_msg_dds__CameraInfo_ CameraInfoMessage(int64_t stamp_ns, const core::RosCamera& camera,
                                                          const std::string& frame_id) {
  sensor_msgs_msg_dds__CameraInfo_ info{};
  info.header.stamp = runtime::ToRosTime(stamp_ns);
  info.header.frame_id = const_cast<char*>(frame_id.c_str());
  info.width = camera.width;
  info.height = camera.height;
  info.distortion_model = const_cast<char*>(camera.distortion_model.c_str());
  const double* k = camera.k;
  const double r[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  const double p[12] = {k[0], k[1], k[2], 0, k[3], k[4], k[5], 0, k[6], k[7], k[8], 0};
  std::copy(k, k + 9, info.k);
  std::copy(r, r + 9, info.r);
  std::copy(p, p + 12, info.p);
  info.d._length = info.d._maximum = static_cast<uint32_t>(camera.d.size());
  info.d._buffer = const_cast<double*>(camera.d.data());
  info.d._release = false;
  return info;
}

// The other way: a received sample as a record (copies everything: the sample is a loan).

// Angular velocity and orientation only when given (ROS 2: covariance[0] = -1 says "none").
inline core::ImuSample ImuSampleFrom(const sensor_msgs_msg_dds__Imu_& m) {
  core::ImuSample s;
  s.stamp_ns = runtime::FromRosTime(m.header.stamp);
  s.linear_acceleration_mps2 = {m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z};
  if (m.angular_velocity_covariance[0] != -1.0) {
    s.has_angular_velocity = true;
    s.angular_velocity_radps = {m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z};
  }
  if (m.orientation_covariance[0] != -1.0) {
    const Eigen::Quaterniond q(m.orientation.w, m.orientation.x, m.orientation.y, m.orientation.z);
    if (q.norm() > 0.5) s.world_from_device = q.normalized();
  }
  return s;
}

inline core::MagneticSample MagneticSampleFrom(const sensor_msgs_msg_dds__MagneticField_& m) {
  core::MagneticSample s;
  s.stamp_ns = runtime::FromRosTime(m.header.stamp);
  s.field_ut = Eigen::Vector3d(m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z) * 1e6;  // T -> uT
  return s;
}

inline core::WifiScan WifiScanFrom(const emloc_msg_dds__WifiScan_& m) {
  core::WifiScan scan;
  scan.stamp_ns = runtime::FromRosTime(m.header.stamp);
  scan.observations.reserve(m.readings._length);
  for (uint32_t i = 0; i < m.readings._length; ++i) {
    const emloc_msg_dds__WifiReading_& r = m.readings._buffer[i];
    core::WifiObservation o;
    o.bssid = r.bssid;
    o.ssid = std::string(r.ssid, strnlen(r.ssid, sizeof(r.ssid)));
    o.rssi_dbm = r.rssi_dbm;
    o.frequency_mhz = r.frequency_mhz;
    o.last_seen_ns = r.last_seen_ns;
    scan.observations.push_back(std::move(o));
  }
  return scan;
}

// The planar part: x, y, the yaw about z, and the covariance of (x, y, yaw).
inline core::OdometrySample OdometrySampleFrom(const nav_msgs_msg_dds__Odometry_& m) {
  core::OdometrySample s;
  s.stamp_ns = runtime::FromRosTime(m.header.stamp);
  s.position_m = {m.pose.pose.position.x, m.pose.pose.position.y};
  const auto& q = m.pose.pose.orientation;
  s.yaw_rad = std::atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z));
  const int index[3] = {0, 1, 5};  // x, y, yaw of ROS's (x y z roll pitch yaw)
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) s.covariance(r, c) = m.pose.covariance[index[r] * 6 + index[c]];
  }
  return s;
}

inline core::CameraInfoSample CameraInfoFrom(const sensor_msgs_msg_dds__CameraInfo_& m) {
  core::CameraInfoSample c;
  c.stamp_ns = runtime::FromRosTime(m.header.stamp);
  c.camera.width = m.width;
  c.camera.height = m.height;
  std::copy(m.k, m.k + 9, c.camera.k);
  c.camera.distortion_model = m.distortion_model ? m.distortion_model : "";
  c.camera.d.assign(m.d._buffer, m.d._buffer + m.d._length);
  return c;
}

// The floor position (x, y) of a ground-truth pose.
inline core::Waypoint WaypointFrom(const geometry_msgs_msg_dds__PoseWithCovarianceStamped_& m) {
  return core::Waypoint(runtime::FromRosTime(m.header.stamp),
                        Eigen::Vector2d(m.pose.pose.position.x, m.pose.pose.position.y));
}

}  // namespace emloc::sensing
