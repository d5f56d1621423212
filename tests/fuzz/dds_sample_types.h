#pragma once

// Every idlc-generated type of idl/msg that has a runtime::Validate overload (validate.h): the
// topic types of topic_types.h plus the nested WifiReading_. X(C type, descriptor); the position
// in this list is the type selector of the dds_sample fuzz target (first input byte modulo the
// count), so append new types at the end to keep the corpus meaningful.
#define EMLOC_FUZZ_DDS_TYPES(X)                                                           \
  X(builtin_interfaces_msg_dds__Time_, builtin_interfaces_msg_dds__Time__desc)            \
  X(std_msgs_msg_dds__Header_, std_msgs_msg_dds__Header__desc)                            \
  X(geometry_msgs_msg_dds__Point_, geometry_msgs_msg_dds__Point__desc)                    \
  X(geometry_msgs_msg_dds__Vector3_, geometry_msgs_msg_dds__Vector3__desc)                \
  X(geometry_msgs_msg_dds__Quaternion_, geometry_msgs_msg_dds__Quaternion__desc)          \
  X(geometry_msgs_msg_dds__Pose_, geometry_msgs_msg_dds__Pose__desc)                      \
  X(geometry_msgs_msg_dds__PoseWithCovariance_,                                           \
    geometry_msgs_msg_dds__PoseWithCovariance__desc)                                      \
  X(geometry_msgs_msg_dds__PoseWithCovarianceStamped_,                                    \
    geometry_msgs_msg_dds__PoseWithCovarianceStamped__desc)                               \
  X(geometry_msgs_msg_dds__Twist_, geometry_msgs_msg_dds__Twist__desc)                    \
  X(geometry_msgs_msg_dds__TwistWithCovariance_,                                          \
    geometry_msgs_msg_dds__TwistWithCovariance__desc)                                     \
  X(sensor_msgs_msg_dds__Imu_, sensor_msgs_msg_dds__Imu__desc)                            \
  X(sensor_msgs_msg_dds__MagneticField_, sensor_msgs_msg_dds__MagneticField__desc)        \
  X(sensor_msgs_msg_dds__Image_, sensor_msgs_msg_dds__Image__desc)                        \
  X(sensor_msgs_msg_dds__CompressedImage_, sensor_msgs_msg_dds__CompressedImage__desc)    \
  X(sensor_msgs_msg_dds__RegionOfInterest_, sensor_msgs_msg_dds__RegionOfInterest__desc)  \
  X(sensor_msgs_msg_dds__CameraInfo_, sensor_msgs_msg_dds__CameraInfo__desc)              \
  X(nav_msgs_msg_dds__Odometry_, nav_msgs_msg_dds__Odometry__desc)                        \
  X(emloc_msg_dds__WifiReading_, emloc_msg_dds__WifiReading__desc)                        \
  X(emloc_msg_dds__WifiScan_, emloc_msg_dds__WifiScan__desc)                              \
  X(emloc_msg_dds__StepEvent_, emloc_msg_dds__StepEvent__desc)                            \
  X(emloc_msg_dds__NodeBelief_, emloc_msg_dds__NodeBelief__desc)                          \
  X(emloc_msg_dds__MatchRequest_, emloc_msg_dds__MatchRequest__desc)                      \
  X(emloc_msg_dds__MatchResult_, emloc_msg_dds__MatchResult__desc)                        \
  X(emloc_msg_dds__LocalizationStatus_, emloc_msg_dds__LocalizationStatus__desc)          \
  X(emloc_msg_dds__MapInfo_, emloc_msg_dds__MapInfo__desc)                                \
  X(emloc_msg_dds__MapNode_, emloc_msg_dds__MapNode__desc)                                \
  X(emloc_msg_dds__MapShardRequest_, emloc_msg_dds__MapShardRequest__desc)                \
  X(emloc_msg_dds__MatcherPresence_, emloc_msg_dds__MatcherPresence__desc)                \
  X(emloc_msg_dds__MapBytesRequest_, emloc_msg_dds__MapBytesRequest__desc)                \
  X(emloc_msg_dds__MapBytes_, emloc_msg_dds__MapBytes__desc)
