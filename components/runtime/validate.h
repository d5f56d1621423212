#pragma once

// Sample validation at the DDS boundary, after Nav2's validateMsg: every
// sample a Reader takes is checked before a component sees it, so a NaN from
// a broken driver or a truncated image from a foreign publisher is dropped,
// counted and logged instead of poisoning a filter.
//
// Each overload returns true when the sample is usable. On false, *why (when
// not null) gets one short reason naming the field path and the value, e.g.
//   "pose.pose.orientation: quaternion norm 0.5 (expected 1)"
// Rules (all types): doubles/floats finite; stamps sec >= 0, nanosec < 1e9;
// quaternions of norm 1 +- kQuaternionNormTolerance; covariances symmetric
// (kCovarianceSymmetryTolerance, relative) with a non-negative diagonal;
// sequence lengths consistent with their buffers. Per type, see validate.cc.
// ROS conventions accepted: an all-zero covariance ("unknown"); in Imu a
// covariance with [0] == -1 ("no estimate"), and then for orientation any
// (finite) quaternion, including all zeros.
//
// Threading: pure functions, no state; call from any thread.

#include <string>

#include "builtin_interfaces.h"
#include "emloc.h"
#include "geometry_msgs.h"
#include "nav_msgs.h"
#include "sensor_msgs.h"
#include "std_msgs.h"

namespace emloc::runtime {

constexpr double kQuaternionNormTolerance = 1e-3;
constexpr double kCovarianceSymmetryTolerance = 1e-6;
// NodeBelief: the probabilities of the listed (top-k) nodes sum to <= 1 + this.
constexpr double kProbabilitySumTolerance = 1e-3;
constexpr float kMinRssiDbm = -150.0f;
constexpr float kMaxRssiDbm = 0.0f;

// Bytes per pixel of a sensor_msgs/Image encoding ("mono8" 1, "bgr8" 3,
// "32FC1" 4, ...); 0 when the encoding is unknown.
int BytesPerPixel(const std::string& encoding);
// Number of camera parameters of a COLMAP camera model id (SIMPLE_PINHOLE 3,
// PINHOLE 4, SIMPLE_RADIAL 4, RADIAL 5, OPENCV 8, ...); -1 when unknown.
int ColmapCameraParamCount(uint32_t model_id);

// builtin_interfaces, std_msgs
bool Validate(const builtin_interfaces_msg_dds__Time_& sample, std::string* why);
bool Validate(const std_msgs_msg_dds__Header_& sample, std::string* why);
// geometry_msgs
bool Validate(const geometry_msgs_msg_dds__Point_& sample, std::string* why);
bool Validate(const geometry_msgs_msg_dds__Vector3_& sample, std::string* why);
bool Validate(const geometry_msgs_msg_dds__Quaternion_& sample, std::string* why);
bool Validate(const geometry_msgs_msg_dds__Pose_& sample, std::string* why);
bool Validate(const geometry_msgs_msg_dds__PoseWithCovariance_& sample, std::string* why);
bool Validate(const geometry_msgs_msg_dds__PoseWithCovarianceStamped_& sample, std::string* why);
bool Validate(const geometry_msgs_msg_dds__Twist_& sample, std::string* why);
bool Validate(const geometry_msgs_msg_dds__TwistWithCovariance_& sample, std::string* why);
// sensor_msgs
bool Validate(const sensor_msgs_msg_dds__Imu_& sample, std::string* why);
bool Validate(const sensor_msgs_msg_dds__MagneticField_& sample, std::string* why);
bool Validate(const sensor_msgs_msg_dds__Image_& sample, std::string* why);
bool Validate(const sensor_msgs_msg_dds__CompressedImage_& sample, std::string* why);
bool Validate(const sensor_msgs_msg_dds__RegionOfInterest_& sample, std::string* why);
bool Validate(const sensor_msgs_msg_dds__CameraInfo_& sample, std::string* why);
// nav_msgs
bool Validate(const nav_msgs_msg_dds__Odometry_& sample, std::string* why);
// emloc project types; an empty key string (device_id, map_id) is invalid.
bool Validate(const emloc_msg_dds__WifiReading_& sample, std::string* why);
bool Validate(const emloc_msg_dds__WifiScan_& sample, std::string* why);
bool Validate(const emloc_msg_dds__StepEvent_& sample, std::string* why);
bool Validate(const emloc_msg_dds__NodeBelief_& sample, std::string* why);
bool Validate(const emloc_msg_dds__MatchRequest_& sample, std::string* why);
bool Validate(const emloc_msg_dds__MatchResult_& sample, std::string* why);
bool Validate(const emloc_msg_dds__LocalizationStatus_& sample, std::string* why);
bool Validate(const emloc_msg_dds__MapInfo_& sample, std::string* why);
bool Validate(const emloc_msg_dds__MapNode_& sample, std::string* why);
bool Validate(const emloc_msg_dds__MapShardRequest_& sample, std::string* why);
// device_id and map_id non-empty, length in [1, kMaxMapBytes], offset + length without overflow.
bool Validate(const emloc_msg_dds__MapBytesRequest_& sample, std::string* why);
// device_id and map_id non-empty, data at most kMaxMapBytes; with a failure no data, without one
// offset + data within file_bytes.
bool Validate(const emloc_msg_dds__MapBytes_& sample, std::string* why);
// matcher_id and map_id non-empty, workers in [1, 64]; host may be empty.
bool Validate(const emloc_msg_dds__MatcherPresence_& sample, std::string* why);

}  // namespace emloc::runtime
