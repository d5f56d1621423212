#pragma once

// TopicTraits<T>: what Writer<T> and Reader<T> need to know about an
// idlc-generated C type: its topic descriptor and its validation rule.
// Specialised here, once, for every type in idl/msg; a Writer or Reader of any
// other type does not compile (TopicTraits<T> is incomplete).
//
// Adding a type: add its IDL, a Validate() overload in validate.h, and one
// EMLOC_DDS_TOPIC_TYPE line below.

#include <dds/dds.h>

#include <string>

#include "emloc/runtime/validate.h"

namespace emloc::runtime {

template <typename T>
struct TopicTraits;

}  // namespace emloc::runtime

// Must be used at global scope.
#define EMLOC_DDS_TOPIC_TYPE(CType, descriptor)                                     \
  namespace emloc::runtime {                                                        \
  template <>                                                                       \
  struct TopicTraits<CType> {                                                       \
    using Type = CType;                                                             \
    static const dds_topic_descriptor_t* Descriptor() { return &(descriptor); }     \
    /* DDS type name, e.g. "geometry_msgs::msg::dds_::PoseWithCovarianceStamped_" */ \
    static const char* TypeName() { return (descriptor).m_typename; }               \
    static bool Validate(const CType& sample, std::string* why) {                   \
      return ::emloc::runtime::Validate(sample, why);                               \
    }                                                                               \
  };                                                                                \
  }

// ROS 2 standard types (@final, keyless).
EMLOC_DDS_TOPIC_TYPE(builtin_interfaces_msg_dds__Time_, builtin_interfaces_msg_dds__Time__desc)
EMLOC_DDS_TOPIC_TYPE(std_msgs_msg_dds__Header_, std_msgs_msg_dds__Header__desc)
EMLOC_DDS_TOPIC_TYPE(geometry_msgs_msg_dds__Point_, geometry_msgs_msg_dds__Point__desc)
EMLOC_DDS_TOPIC_TYPE(geometry_msgs_msg_dds__Vector3_, geometry_msgs_msg_dds__Vector3__desc)
EMLOC_DDS_TOPIC_TYPE(geometry_msgs_msg_dds__Quaternion_, geometry_msgs_msg_dds__Quaternion__desc)
EMLOC_DDS_TOPIC_TYPE(geometry_msgs_msg_dds__Pose_, geometry_msgs_msg_dds__Pose__desc)
EMLOC_DDS_TOPIC_TYPE(geometry_msgs_msg_dds__PoseWithCovariance_,
                     geometry_msgs_msg_dds__PoseWithCovariance__desc)
EMLOC_DDS_TOPIC_TYPE(geometry_msgs_msg_dds__PoseWithCovarianceStamped_,
                     geometry_msgs_msg_dds__PoseWithCovarianceStamped__desc)
EMLOC_DDS_TOPIC_TYPE(geometry_msgs_msg_dds__Twist_, geometry_msgs_msg_dds__Twist__desc)
EMLOC_DDS_TOPIC_TYPE(geometry_msgs_msg_dds__TwistWithCovariance_,
                     geometry_msgs_msg_dds__TwistWithCovariance__desc)
EMLOC_DDS_TOPIC_TYPE(sensor_msgs_msg_dds__Imu_, sensor_msgs_msg_dds__Imu__desc)
EMLOC_DDS_TOPIC_TYPE(sensor_msgs_msg_dds__MagneticField_, sensor_msgs_msg_dds__MagneticField__desc)
EMLOC_DDS_TOPIC_TYPE(sensor_msgs_msg_dds__Image_, sensor_msgs_msg_dds__Image__desc)
EMLOC_DDS_TOPIC_TYPE(sensor_msgs_msg_dds__CompressedImage_,
                     sensor_msgs_msg_dds__CompressedImage__desc)
EMLOC_DDS_TOPIC_TYPE(sensor_msgs_msg_dds__RegionOfInterest_,
                     sensor_msgs_msg_dds__RegionOfInterest__desc)
EMLOC_DDS_TOPIC_TYPE(sensor_msgs_msg_dds__CameraInfo_, sensor_msgs_msg_dds__CameraInfo__desc)
EMLOC_DDS_TOPIC_TYPE(nav_msgs_msg_dds__Odometry_, nav_msgs_msg_dds__Odometry__desc)

// Project types (@appendable, keyed by device_id or map_id).
EMLOC_DDS_TOPIC_TYPE(emloc_msg_dds__WifiScan_, emloc_msg_dds__WifiScan__desc)
EMLOC_DDS_TOPIC_TYPE(emloc_msg_dds__StepEvent_, emloc_msg_dds__StepEvent__desc)
EMLOC_DDS_TOPIC_TYPE(emloc_msg_dds__NodeBelief_, emloc_msg_dds__NodeBelief__desc)
EMLOC_DDS_TOPIC_TYPE(emloc_msg_dds__MatchRequest_, emloc_msg_dds__MatchRequest__desc)
EMLOC_DDS_TOPIC_TYPE(emloc_msg_dds__MatchResult_, emloc_msg_dds__MatchResult__desc)
EMLOC_DDS_TOPIC_TYPE(emloc_msg_dds__LocalizationStatus_, emloc_msg_dds__LocalizationStatus__desc)
EMLOC_DDS_TOPIC_TYPE(emloc_msg_dds__MapInfo_, emloc_msg_dds__MapInfo__desc)
EMLOC_DDS_TOPIC_TYPE(emloc_msg_dds__MapNode_, emloc_msg_dds__MapNode__desc)
EMLOC_DDS_TOPIC_TYPE(emloc_msg_dds__MapShardRequest_, emloc_msg_dds__MapShardRequest__desc)
EMLOC_DDS_TOPIC_TYPE(emloc_msg_dds__MatcherPresence_, emloc_msg_dds__MatcherPresence__desc)
EMLOC_DDS_TOPIC_TYPE(emloc_msg_dds__MapBytesRequest_, emloc_msg_dds__MapBytesRequest__desc)
EMLOC_DDS_TOPIC_TYPE(emloc_msg_dds__MapBytes_, emloc_msg_dds__MapBytes__desc)
