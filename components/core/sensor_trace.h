#pragma once

// In-memory sensor trace of one device's walk: timestamped IMU, magnetometer,
// WiFi scans, images, camera intrinsics, wheel odometry and ground-truth waypoints. Times are nanoseconds since the Unix
// epoch; positions are floor metres in the trace's map frame (x right, y up on
// the floor plan). No DDS here: readers fill it, the replay component publishes it.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "emloc/core/camera.h"

namespace emloc::core {

struct ImuSample {
  int64_t stamp_ns = 0;
  Eigen::Vector3d linear_acceleration_mps2 = Eigen::Vector3d::Zero();  // device frame, incl. gravity
  Eigen::Vector3d angular_velocity_radps = Eigen::Vector3d::Zero();    // device frame
  bool has_angular_velocity = false;
  // Device orientation from the phone's rotation-vector sensor (world_from_device,
  // world = east-north-up), when the trace has one.
  std::optional<Eigen::Quaterniond> world_from_device;
};

struct MagneticSample {
  int64_t stamp_ns = 0;
  Eigen::Vector3d field_ut = Eigen::Vector3d::Zero();  // device frame, microtesla
};

struct WifiObservation {
  uint64_t bssid = 0;         // 48-bit MAC in the low bits
  std::string ssid;
  float rssi_dbm = 0.0f;
  uint32_t frequency_mhz = 0;
  int64_t last_seen_ns = 0;   // when the radio last saw the AP (may precede the scan)
};

struct WifiScan {
  int64_t stamp_ns = 0;
  std::vector<WifiObservation> observations;
};

// A camera frame of the walk, by reference (the image file is not loaded here).
struct ImageRef {
  int64_t stamp_ns = 0;
  std::string path;  // relative to the trace file's folder, or absolute
};

struct Waypoint {
  Waypoint() = default;
  Waypoint(int64_t stamp, const Eigen::Vector2d& position, std::optional<double> heading = std::nullopt)
      : stamp_ns(stamp), position_m(position), heading_rad(heading) {}
  int64_t stamp_ns = 0;
  Eigen::Vector2d position_m = Eigen::Vector2d::Zero();  // ground truth, floor metres
  // Ground-truth heading (rad, counter-clockwise from the floor's +x) when known (simulated
  // traces); surveyed ILC waypoints have none.
  std::optional<double> heading_rad;
  // Height (m) in the floor frame when known (simulated traces along camera paths: the camera's
  // height relative to the frame's origin); surveyed ILC waypoints have none.
  std::optional<double> height_m;
};

// A robot's wheel odometry: the pose of its base in its own odometry frame (planar part of
// nav_msgs/Odometry). Consecutive poses give odometry::MotionIncrement (IncrementFromOdometry).
struct OdometrySample {
  int64_t stamp_ns = 0;
  Eigen::Vector2d position_m = Eigen::Vector2d::Zero();  // in the odometry frame
  double yaw_rad = 0.0;                                  // counter-clockwise
  // Covariance of (x, y, yaw) in m^2, m rad, rad^2; all zero: not given.
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();

  // As nav_msgs/Odometry's pose covariance (ROS order x y z roll pitch yaw, row-major): the
  // (x, y, yaw) block, with z, roll and pitch unknown (variance kUnknownVariance); all zero (ROS:
  // unknown) when the sample has none.
  Eigen::Matrix<double, 6, 6> RosPoseCovariance() const;
  static constexpr double kUnknownVariance = 1e6;
};

// A camera's intrinsics as its driver published them (sensor_msgs/CameraInfo's fields a matcher
// uses: ROS conventions, K row-major, pixel centres at integers), stamped like the image it
// belongs to.
struct CameraInfoSample {
  int64_t stamp_ns = 0;
  RosCamera camera;
};

// What a reader saw: counts per record kind and the first few problems, each
// naming file and line, so a bad line is reported and never fatal.
struct TraceReadStats {
  size_t lines = 0;
  size_t records = 0;
  size_t skipped_unknown = 0;   // record types this reader does not use
  size_t malformed = 0;         // lines that could not be parsed
  std::vector<std::string> problems;  // at most kMaxProblems, "file:line: reason"
  static constexpr size_t kMaxProblems = 20;
};

struct SensorTrace {
  std::string name;
  std::vector<ImuSample> imu;
  std::vector<MagneticSample> magnetic;
  std::vector<WifiScan> wifi;
  std::vector<Waypoint> waypoints;
  std::vector<ImageRef> images;
  std::vector<OdometrySample> odometry;  // robots only
  std::vector<CameraInfoSample> camera_info;  // with images, when the camera published them
  // True when the records come from the sensor simulator (components/simulation), not a sensor.
  bool simulated = false;
  TraceReadStats stats;

  // First and last stamp of any record; 0 when the trace is empty.
  int64_t StartNs() const;
  int64_t EndNs() const;
  bool Empty() const {
    return imu.empty() && magnetic.empty() && wifi.empty() && waypoints.empty() && images.empty() &&
           odometry.empty() && camera_info.empty();
  }
};

// Parses a MAC address "aa:bb:cc:dd:ee:ff" into its 48-bit value.
std::optional<uint64_t> ParseMacAddress(const std::string& text);

}  // namespace emloc::core
