#pragma once

// The particle filter's motion input: one increment type for people (PDR steps)
// and robots (wheel / visual odometry shaped like ROS 2 nav_msgs/Odometry), so a
// wearable and a robot drive the same filter on the same map.
//
// Frame choice: the increment is expressed in the BODY frame of the previous
// pose (x forward, y left, planar, right-handed, yaw counter-clockwise), as
// nav2_amcl's and most odometry motion models do. That makes it independent of
// any world frame: a particle whose pose lives relative to a graph node composes
// it with its own heading (ComposeIncrement), and odometry whose world frame is
// arbitrary (a robot's `odom`) needs no alignment. A PDR step also knows its
// absolute heading in the map frame (magnetometer / rotation vector, after
// `map_from_north_rad`); that extra observation travels in `heading_map_rad`.

#include <cstdint>
#include <optional>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace emloc::odometry {

enum class MotionSource {
  kPdr,       // a detected step of a walking person
  kOdometry,  // the difference of two successive odometry poses (robots)
};

struct MotionIncrement {
  int64_t stamp_ns = 0;       // time of the end of the increment
  int64_t prev_stamp_ns = 0;  // time of its start (previous step / odometry message)
  // Translation in the previous pose's body frame (x forward, y left), metres.
  Eigen::Vector2d delta_position_m = Eigen::Vector2d::Zero();
  // Heading change, counter-clockwise, wrapped to (-pi, pi].
  double delta_heading_rad = 0.0;
  // Covariance of (dx_m, dy_m, dheading_rad), same frame as the increment.
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity() * 1e-6;
  MotionSource source = MotionSource::kPdr;
  // PDR only: absolute heading of the walking direction in the map frame
  // (counter-clockwise from the map's +x) and its variance; empty for odometry.
  std::optional<double> heading_map_rad;
  double heading_variance_rad2 = 0.0;
};

// A planar pose: position and yaw (counter-clockwise from +x) in some frame.
struct Pose2 {
  Eigen::Vector2d position_m = Eigen::Vector2d::Zero();
  double yaw_rad = 0.0;
};

// One odometry message as nav_msgs/Odometry carries it: the pose of the robot's
// base in its odometry frame (`odom_from_base`), 3D. Only the planar part
// (x, y, yaw about odom's +z) enters the increment.
struct OdometryPose {
  int64_t stamp_ns = 0;
  Eigen::Vector3d position_m = Eigen::Vector3d::Zero();                       // in odom
  Eigen::Quaterniond odom_from_base = Eigen::Quaterniond::Identity();
};

// Wraps an angle to (-pi, pi].
double WrapAngleRad(double angle_rad);

// The planar increment between two successive odometry poses, expressed in the
// previous base frame, with the given covariance of (dx, dy, dyaw) in that frame
// (for example from IncrementCovarianceFromPoseCovariances, or a per-metre model).
// Throws std::invalid_argument on non-finite poses, a non-unit quaternion,
// pose.stamp_ns < prev.stamp_ns, or a covariance that is not symmetric PSD.
MotionIncrement IncrementFromOdometry(const OdometryPose& prev, const OdometryPose& pose,
                                      const Eigen::Matrix3d& covariance);

// nav_msgs/Odometry's pose covariance is that of the accumulated pose in odom
// (row-major 6x6 over x, y, z, roll, pitch, yaw). For dead-reckoned odometry
// it grows monotonically, so the increment's covariance is approximately the
// growth of its planar (x, y, yaw) block, rotated into the previous base frame;
// eigenvalues are clamped to `min_variance` so the result is always usable.
Eigen::Matrix3d IncrementCovarianceFromPoseCovariances(const Eigen::Matrix<double, 6, 6>& prev_cov,
                                                       const Eigen::Matrix<double, 6, 6>& cov,
                                                       double prev_yaw_rad,
                                                       double min_variance = 1e-9);

// pose (+) increment: where a body at `pose` ends up after the increment.
Pose2 ComposeIncrement(const Pose2& pose, const MotionIncrement& increment);

// The planar yaw of a 3D orientation (rotation of the body's +x about +z).
double YawFromQuaternion(const Eigen::Quaterniond& q);

}  // namespace emloc::odometry
