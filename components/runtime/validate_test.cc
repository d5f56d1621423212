#include "emloc/runtime/validate.h"

#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "emloc/runtime/stamp.h"

namespace emloc::runtime {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

geometry_msgs_msg_dds__PoseWithCovarianceStamped_ GoodPose() {
  geometry_msgs_msg_dds__PoseWithCovarianceStamped_ pose{};
  pose.header.stamp.sec = 10;
  pose.header.stamp.nanosec = 500;
  pose.header.frame_id = const_cast<char*>("map");
  pose.pose.pose.position.x = 1.0;
  pose.pose.pose.orientation.z = std::sin(0.25);
  pose.pose.pose.orientation.w = std::cos(0.25);
  for (int i = 0; i < 6; ++i) pose.pose.covariance[i * 6 + i] = 0.1;
  pose.pose.covariance[1] = pose.pose.covariance[6] = 0.02;
  return pose;
}

// Validates and returns why ("" when valid).
template <typename T>
std::string Why(const T& sample) {
  std::string why;
  if (Validate(sample, &why)) return "";
  EXPECT_FALSE(why.empty()) << "a rejection must say why";
  return why;
}

TEST(ValidateTest, PoseAcceptsGoodSample) {
  EXPECT_EQ(Why(GoodPose()), "");
  // why may be null.
  EXPECT_TRUE(Validate(GoodPose(), nullptr));
}

TEST(ValidateTest, PoseRejectsNaNAndInfNamingTheField) {
  auto pose = GoodPose();
  pose.pose.pose.position.y = kNaN;
  EXPECT_EQ(Why(pose).rfind("pose.pose.position.y: not finite", 0), 0u) << Why(pose);
  pose = GoodPose();
  pose.pose.covariance[7] = kInf;
  EXPECT_EQ(Why(pose).rfind("pose.covariance[7]: not finite", 0), 0u) << Why(pose);
  EXPECT_FALSE(Validate(pose, nullptr));
}

TEST(ValidateTest, QuaternionNorm) {
  auto pose = GoodPose();
  pose.pose.pose.orientation = {0.0, 0.0, 0.0, 0.5};
  EXPECT_EQ(Why(pose), "pose.pose.orientation: quaternion norm 0.5 (expected 1)");
  // Within tolerance: accepted.
  pose.pose.pose.orientation = {0.0, 0.0, 0.0, 1.0 + 0.5 * kQuaternionNormTolerance};
  EXPECT_EQ(Why(pose), "");
  pose.pose.pose.orientation = {0.0, 0.0, 0.0, 1.0 + 2.0 * kQuaternionNormTolerance};
  EXPECT_NE(Why(pose), "");
  // An all-zero quaternion is not a rotation.
  pose.pose.pose.orientation = {0.0, 0.0, 0.0, 0.0};
  EXPECT_EQ(Why(pose), "pose.pose.orientation: quaternion norm 0 (expected 1)");
}

TEST(ValidateTest, CovarianceSymmetricWithNonNegativeDiagonal) {
  auto pose = GoodPose();
  pose.pose.covariance[1] = 0.03;  // [6] stays 0.02
  EXPECT_EQ(Why(pose).rfind("pose.covariance: not symmetric: [1]=0.03 vs [6]=0.02", 0), 0u)
      << Why(pose);
  pose = GoodPose();
  pose.pose.covariance[14] = -0.1;
  EXPECT_EQ(Why(pose).rfind("pose.covariance[14]: negative variance", 0), 0u) << Why(pose);
  // All zero ("unknown" in ROS) is accepted.
  pose = GoodPose();
  std::memset(pose.pose.covariance, 0, sizeof(pose.pose.covariance));
  EXPECT_EQ(Why(pose), "");
}

TEST(ValidateTest, Stamp) {
  auto pose = GoodPose();
  pose.header.stamp.nanosec = 1000000000u;
  EXPECT_EQ(Why(pose), "header.stamp.nanosec: 1000000000 >= 1e9");
  pose = GoodPose();
  pose.header.stamp.sec = -1;
  EXPECT_EQ(Why(pose), "header.stamp.sec: negative (-1)");
  pose.header.stamp.sec = 0;
  pose.header.stamp.nanosec = 999999999u;
  EXPECT_EQ(Why(pose), "");
  // A null frame_id is written as "" by Cyclone: accepted.
  pose.header.frame_id = nullptr;
  EXPECT_EQ(Why(pose), "");
}

sensor_msgs_msg_dds__Imu_ GoodImu() {
  sensor_msgs_msg_dds__Imu_ imu{};
  imu.orientation.w = 1.0;
  imu.linear_acceleration.z = 9.81;
  for (int i = 0; i < 3; ++i) {
    imu.orientation_covariance[i * 4] = 0.01;
    imu.angular_velocity_covariance[i * 4] = 0.001;
    imu.linear_acceleration_covariance[i * 4] = 0.1;
  }
  return imu;
}

TEST(ValidateTest, ImuAllowsZeroOrientationOnlyWithoutOrientationEstimate) {
  auto imu = GoodImu();
  EXPECT_EQ(Why(imu), "");
  imu.orientation = {0.0, 0.0, 0.0, 0.0};
  EXPECT_EQ(Why(imu), "orientation: quaternion norm 0 (expected 1)");
  imu.orientation_covariance[0] = -1.0;  // ROS: no orientation estimate
  EXPECT_EQ(Why(imu), "");
  imu.orientation.x = kNaN;  // still must be finite
  EXPECT_EQ(Why(imu).rfind("orientation.x: not finite", 0), 0u) << Why(imu);
  imu = GoodImu();
  imu.angular_velocity.z = kInf;
  EXPECT_EQ(Why(imu).rfind("angular_velocity.z: not finite", 0), 0u) << Why(imu);
  imu = GoodImu();
  imu.linear_acceleration_covariance[4] = -0.5;
  EXPECT_EQ(Why(imu).rfind("linear_acceleration_covariance[4]: negative variance", 0), 0u)
      << Why(imu);
}

TEST(ValidateTest, MagneticField) {
  sensor_msgs_msg_dds__MagneticField_ field{};
  field.magnetic_field = {2e-5, 0.0, -4e-5};
  EXPECT_EQ(Why(field), "");
  field.magnetic_field.y = kNaN;
  EXPECT_EQ(Why(field).rfind("magnetic_field.y: not finite", 0), 0u) << Why(field);
}

struct ImageBuffer {
  sensor_msgs_msg_dds__Image_ image{};
  std::vector<uint8_t> bytes;
  ImageBuffer(uint32_t width, uint32_t height, const char* encoding, uint32_t step, size_t size)
      : bytes(size) {
    image.width = width;
    image.height = height;
    image.encoding = const_cast<char*>(encoding);
    image.step = step;
    image.data._buffer = bytes.data();
    image.data._length = static_cast<uint32_t>(bytes.size());
    image.data._maximum = image.data._length;
  }
};

TEST(ValidateTest, ImageSizes) {
  EXPECT_EQ(Why(ImageBuffer(4, 3, "mono8", 4, 12).image), "");
  EXPECT_EQ(Why(ImageBuffer(4, 3, "bgr8", 16, 48).image), "");  // padded rows
  EXPECT_EQ(Why(ImageBuffer(4, 3, "32FC1", 16, 48).image), "");
  EXPECT_EQ(Why(ImageBuffer(4, 3, "mono8", 4, 11).image), "data: length 11 != step * height 12");
  EXPECT_EQ(Why(ImageBuffer(4, 3, "rgb8", 8, 24).image),
            "step: 8 < width * bytes per pixel 12 ('rgb8')");
  EXPECT_EQ(Why(ImageBuffer(4, 3, "weird", 4, 12).image), "encoding: 'weird' unknown");
  // A length without a buffer would crash the serialiser.
  ImageBuffer broken(4, 3, "mono8", 4, 12);
  broken.image.data._buffer = nullptr;
  EXPECT_EQ(Why(broken.image), "data: length 12 without a buffer");
}

TEST(ValidateTest, BytesPerPixel) {
  EXPECT_EQ(BytesPerPixel("mono8"), 1);
  EXPECT_EQ(BytesPerPixel("mono16"), 2);
  EXPECT_EQ(BytesPerPixel("bgra8"), 4);
  EXPECT_EQ(BytesPerPixel("bayer_rggb16"), 2);
  EXPECT_EQ(BytesPerPixel("8UC3"), 3);
  EXPECT_EQ(BytesPerPixel("64FC1"), 8);
  EXPECT_EQ(BytesPerPixel("16FC1"), 0);
  EXPECT_EQ(BytesPerPixel("8UC5"), 0);
  EXPECT_EQ(BytesPerPixel(""), 0);
  // A long digit run (found by tests/fuzz dds_sample: it overflowed int) is no depth.
  EXPECT_EQ(BytesPerPixel("80000000000UC1"), 0);
  EXPECT_EQ(BytesPerPixel("0000008UC1"), 1);
  EXPECT_EQ(BytesPerPixel("128UC1"), 0);
}

TEST(ValidateTest, CameraInfoDistortionLength) {
  sensor_msgs_msg_dds__CameraInfo_ info{};
  info.width = 640;
  info.height = 480;
  double d[8] = {0.1, -0.05, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0};
  info.d._buffer = d;
  info.distortion_model = const_cast<char*>("plumb_bob");
  info.d._length = info.d._maximum = 5;
  EXPECT_EQ(Why(info), "");
  info.d._length = 4;
  EXPECT_EQ(Why(info), "d: length 4 (distortion_model 'plumb_bob' needs 5)");
  info.distortion_model = const_cast<char*>("equidistant");
  EXPECT_EQ(Why(info), "");
  info.distortion_model = const_cast<char*>("rational_polynomial");
  info.d._length = 8;
  EXPECT_EQ(Why(info), "");
  info.distortion_model = const_cast<char*>("");
  EXPECT_EQ(Why(info), "d: length 8 (distortion_model '' needs 0)");
  info.distortion_model = const_cast<char*>("fisheye62");
  EXPECT_EQ(Why(info).rfind("distortion_model: 'fisheye62' unknown", 0), 0u) << Why(info);
  info.distortion_model = const_cast<char*>("plumb_bob");
  info.d._length = 5;
  info.k[4] = kNaN;
  EXPECT_EQ(Why(info).rfind("k[4]: not finite", 0), 0u) << Why(info);
  info.k[4] = 500.0;
  info.roi = {600, 0, 100, 100, false};
  EXPECT_EQ(Why(info), "roi: x_offset + width 700 > image width 640");
}

TEST(ValidateTest, OdometryTwist) {
  nav_msgs_msg_dds__Odometry_ odom{};
  odom.pose.pose.orientation.w = 1.0;
  EXPECT_EQ(Why(odom), "");
  odom.twist.twist.angular.z = kNaN;
  EXPECT_EQ(Why(odom).rfind("twist.twist.angular.z: not finite", 0), 0u) << Why(odom);
}

emloc_msg_dds__WifiReading_ Reading(uint64_t bssid, float rssi) {
  emloc_msg_dds__WifiReading_ reading{};
  reading.bssid = bssid;
  reading.rssi_dbm = rssi;
  reading.frequency_mhz = 2412;
  return reading;
}

TEST(ValidateTest, WifiScan) {
  emloc_msg_dds__WifiReading_ readings[2] = {Reading(0xA0B1C2D3E4F5ull, -60.0f),
                                            Reading(0x001122334455ull, -150.0f)};
  emloc_msg_dds__WifiScan_ scan{};
  std::strcpy(scan.device_id, "phone1");
  scan.readings._buffer = readings;
  scan.readings._length = scan.readings._maximum = 2;
  EXPECT_EQ(Why(scan), "");
  readings[1].rssi_dbm = 3.0f;
  EXPECT_EQ(Why(scan), "readings[1].rssi_dbm: 3 dBm outside [-150, 0]");
  readings[1].rssi_dbm = -151.0f;
  EXPECT_EQ(Why(scan), "readings[1].rssi_dbm: -151 dBm outside [-150, 0]");
  readings[1].rssi_dbm = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(Why(scan).rfind("readings[1].rssi_dbm: not finite", 0), 0u) << Why(scan);
  readings[1] = Reading(uint64_t{1} << 48, -40.0f);
  EXPECT_EQ(Why(scan).rfind("readings[1].bssid: does not fit in 48 bits", 0), 0u) << Why(scan);
  readings[1] = Reading((uint64_t{1} << 48) - 1, -40.0f);
  EXPECT_EQ(Why(scan), "");
  scan.device_id[0] = '\0';
  EXPECT_EQ(Why(scan), "device_id: empty");
}

TEST(ValidateTest, StepEvent) {
  emloc_msg_dds__StepEvent_ step{};
  std::strcpy(step.device_id, "phone1");
  step.length_m = 0.7;
  step.frequency_hz = 1.8;
  step.covariance[0] = 0.01;
  step.covariance[3] = 0.05;
  EXPECT_EQ(Why(step), "");
  step.length_m = -0.1;
  EXPECT_EQ(Why(step), "length_m: negative (-0.1)");
  step.length_m = 0.7;
  step.covariance[1] = 0.5;
  EXPECT_EQ(Why(step).rfind("covariance: not symmetric", 0), 0u) << Why(step);
}

TEST(ValidateTest, NodeBeliefProbabilities) {
  emloc_msg_dds__NodeProbability_ nodes[3] = {{1, 0.5f}, {7, 0.3f}, {9, 0.2f}};
  emloc_msg_dds__NodeBelief_ belief{};
  std::strcpy(belief.device_id, "glasses");
  belief.n_eff = 120.0f;
  belief.nodes._buffer = nodes;
  belief.nodes._length = belief.nodes._maximum = 3;
  EXPECT_EQ(Why(belief), "");
  nodes[2].probability = 0.3f;
  EXPECT_EQ(Why(belief), "nodes: probabilities sum to 1.1 (> 1)");
  nodes[2].probability = -0.1f;
  EXPECT_EQ(Why(belief), "nodes[2].probability: -0.1 outside [0, 1]");
  nodes[2].probability = 1.5f;
  EXPECT_EQ(Why(belief), "nodes[2].probability: 1.5 outside [0, 1]");
  nodes[2].probability = 0.2f;
  belief.n_eff = -1.0f;
  EXPECT_EQ(Why(belief), "n_eff: negative (-1)");
  // N_eff of normalised weights cannot exceed the particle count; the policy's N_eff must be a
  // finite, non-negative count as well.
  belief.n_eff = 120.0f;
  belief.particle_count = 100;
  EXPECT_EQ(Why(belief), "n_eff: 120 > particle_count 100");
  belief.particle_count = 2000;
  belief.policy_n_eff = std::nanf("");
  EXPECT_EQ(Why(belief).rfind("policy_n_eff: ", 0), 0u) << Why(belief);
  belief.policy_n_eff = 2500.0f;
  EXPECT_EQ(Why(belief), "policy_n_eff: 2500 > particle_count 2000");
  belief.policy_n_eff = 2000.0f;  // every weight equal
  EXPECT_EQ(Why(belief), "");
}

TEST(ValidateTest, MatchRequestNeedsNodesAndImage) {
  uint32_t node_ids[2] = {3, 4};
  uint8_t jpeg[4] = {0xFF, 0xD8, 0xFF, 0xD9};
  emloc_msg_dds__MatchRequest_ request{};
  std::strcpy(request.device_id, "phone1");
  std::strcpy(request.map_id, "ilc");
  request.node_ids._buffer = node_ids;
  request.node_ids._length = request.node_ids._maximum = 2;
  request.image.format = const_cast<char*>("jpeg");
  request.image.data._buffer = jpeg;
  request.image.data._length = request.image.data._maximum = 4;
  request.camera_info.distortion_model = const_cast<char*>("");
  request.min_inliers = 8;
  EXPECT_EQ(Why(request), "");
  request.image.data._length = 0;
  EXPECT_EQ(Why(request), "image.data: empty");
  request.image.data._length = 4;
  request.node_ids._length = 0;
  EXPECT_EQ(Why(request), "node_ids: empty (no node to match)");
  request.node_ids._length = 2;
  request.camera_info.distortion_model = const_cast<char*>("plumb_bob");
  EXPECT_EQ(Why(request), "camera_info.d: length 0 (distortion_model 'plumb_bob' needs 5)");
  request.camera_info.distortion_model = const_cast<char*>("");
  std::vector<uint32_t> many(emloc_msg_dds__kMaxRequestNodes + 1, 3);
  request.node_ids._buffer = many.data();
  request.node_ids._length = request.node_ids._maximum = static_cast<uint32_t>(many.size());
  EXPECT_EQ(Why(request), "node_ids: length 257 > kMaxRequestNodes 256");
  request.node_ids._length = emloc_msg_dds__kMaxRequestNodes;
  EXPECT_EQ(Why(request), "");
}

// Features from the device instead of the image (issue 20): sizes, ranges and NaN.
TEST(ValidateTest, MatchRequestWithFeatures) {
  uint32_t node_ids[1] = {3};
  std::vector<float> keypoints = {10.5f, 20.5f, 959.0f, 539.5f, 0.0f, 540.0f};
  std::vector<uint8_t> descriptors(3 * 128, 7);
  emloc_msg_dds__MatchRequest_ request{};
  std::strcpy(request.device_id, "robot1");
  request.node_ids._buffer = node_ids;
  request.node_ids._length = request.node_ids._maximum = 1;
  request.image.format = const_cast<char*>("");
  request.camera_info.distortion_model = const_cast<char*>("");
  request.min_inliers = 8;
  auto& f = request.features;
  f.image_width = 960;
  f.image_height = 540;
  f.keypoints._buffer = keypoints.data();
  f.keypoints._length = f.keypoints._maximum = static_cast<uint32_t>(keypoints.size());
  f.descriptors._buffer = descriptors.data();
  f.descriptors._length = f.descriptors._maximum = static_cast<uint32_t>(descriptors.size());
  EXPECT_EQ(Why(request), "");  // no image needed

  uint8_t jpeg[4] = {0xFF, 0xD8, 0xFF, 0xD9};
  request.image.data._buffer = jpeg;
  request.image.data._length = request.image.data._maximum = 4;
  EXPECT_EQ(Why(request), "features: sent together with image data (send one of them)");
  request.image.data._length = 0;

  f.keypoints._length = 5;
  EXPECT_EQ(Why(request), "features.keypoints: length 5 is odd (x, y pairs)");
  f.keypoints._length = 4;
  EXPECT_EQ(Why(request), "features.descriptors: length 384 != 128 x 2 keypoints");
  f.keypoints._length = 6;
  f.descriptors._length = 128;
  EXPECT_EQ(Why(request), "features.descriptors: length 128 != 128 x 3 keypoints");
  f.keypoints._length = 0;
  EXPECT_EQ(Why(request), "features.keypoints: empty (descriptors without keypoints)");
  f.keypoints._length = 6;
  f.descriptors._length = 384;
  f.descriptors._buffer = nullptr;
  EXPECT_EQ(Why(request), "features.descriptors: length 384 without a buffer");
  f.descriptors._buffer = descriptors.data();

  keypoints[3] = std::nanf("");
  EXPECT_EQ(Why(request).rfind("features.keypoints[2]: keypoint 1 (", 0), 0u) << Why(request);
  keypoints[3] = 540.5f;  // below the bottom edge
  EXPECT_EQ(Why(request), "features.keypoints[2]: keypoint 1 (959, 540.5) is not finite or outside the 960x540 image");
  keypoints[3] = 539.5f;
  keypoints[0] = -0.25f;
  EXPECT_NE(Why(request).find("keypoint 0 (-0.25, 20.5)"), std::string::npos) << Why(request);
  keypoints[0] = 10.5f;
  f.image_height = 0;
  EXPECT_EQ(Why(request), "features.image_width: image size 960x0 (must be > 0)");
  f.image_height = 540;
  EXPECT_EQ(Why(request), "");

  // Oversize: more keypoints than kMaxQueryFeatures.
  const uint32_t too_many = emloc_msg_dds__kMaxQueryFeatures + 1;
  std::vector<float> many_keypoints(2 * too_many, 1.0f);
  std::vector<uint8_t> many_descriptors(128 * size_t{too_many}, 1);
  f.keypoints._buffer = many_keypoints.data();
  f.keypoints._length = f.keypoints._maximum = 2 * too_many;
  f.descriptors._buffer = many_descriptors.data();
  f.descriptors._length = f.descriptors._maximum = 128 * too_many;
  EXPECT_EQ(Why(request), "features.keypoints: 8193 keypoints > kMaxQueryFeatures 8192");
}

TEST(ValidateTest, MatchResult) {
  emloc_msg_dds__MatchResult_ result{};
  std::strcpy(result.device_id, "phone1");
  result.success = false;
  // A failed match may leave the pose all zero.
  EXPECT_EQ(Why(result), "");
  result.success = true;
  result.num_matches = 40;
  result.num_inliers = 12;
  EXPECT_EQ(Why(result), "world_from_camera.pose.orientation: quaternion norm 0 (expected 1)");
  result.world_from_camera.pose.orientation.w = 1.0;
  EXPECT_EQ(Why(result), "");
  result.num_inliers = 41;
  EXPECT_EQ(Why(result), "num_inliers: 41 > num_matches 40");
  result.num_inliers = 12;
  result.ransac_ms = -1.0f;
  EXPECT_EQ(Why(result), "ransac_ms: negative (-1)");
}

TEST(ValidateTest, LocalizationStatus) {
  emloc_msg_dds__LocalizationStatus_ status{};
  std::strcpy(status.device_id, "robot");
  status.status = emloc_msg_dds__kStatusCoarse;
  status.match_attempts = 5;
  status.match_successes = 2;
  EXPECT_EQ(Why(status), "");
  status.status = 3;
  EXPECT_EQ(Why(status).rfind("status: 3 unknown", 0), 0u) << Why(status);
  status.status = emloc_msg_dds__kStatusLocalized;
  status.match_successes = 6;
  EXPECT_EQ(Why(status), "match_successes: 6 > match_attempts 5");
  status.match_successes = 2;
  status.policy_n_eff = -3.0f;
  EXPECT_EQ(Why(status), "policy_n_eff: negative (-3)");
}

emloc_msg_dds__MapInfo_ GoodMapInfo() {
  emloc_msg_dds__MapInfo_ info{};
  std::strcpy(info.map_id, "ilc");
  std::strcpy(info.units, "m");
  std::strcpy(info.scale_source, "pdr");
  return info;
}

TEST(ValidateTest, MapInfo) {
  auto info = GoodMapInfo();
  EXPECT_EQ(Why(info), "");
  std::strcpy(info.units, "ft");
  EXPECT_EQ(Why(info), "units: 'ft' (expected 'm' or 'unknown')");
  info = GoodMapInfo();
  info.map_id[0] = '\0';
  EXPECT_EQ(Why(info), "map_id: empty");
  info = GoodMapInfo();
  std::strcpy(info.scale_source, "guess");
  EXPECT_EQ(Why(info).rfind("scale_source: 'guess'", 0), 0u) << Why(info);
}

TEST(ValidateTest, MapNodeCameraParamsAndDescriptors) {
  struct Case {
    uint32_t model_id;
    uint32_t count;
  };
  // COLMAP: SIMPLE_PINHOLE 3, PINHOLE 4, SIMPLE_RADIAL 4, RADIAL 5, OPENCV 8.
  const Case cases[] = {{0, 3}, {1, 4}, {2, 4}, {3, 5}, {4, 8}};
  double params[16] = {500.0, 320.0, 240.0, 0.01, 0.0, 0.0, 0.0, 0.0};
  emloc_msg_dds__MapPoint_ points[2]{};
  points[0].position_in_world = {1.0, 2.0, 3.0};
  points[0].descriptor[5] = 200;
  points[1].position_in_world = {1.5, 2.0, 3.0};
  points[1].descriptor[127] = 17;
  emloc_msg_dds__MapNode_ node{};
  std::strcpy(node.map_id, "ilc");
  node.node_id = 42;
  node.world_from_camera.orientation.w = 1.0;
  node.width = 640;
  node.height = 480;
  node.camera_params._buffer = params;
  node.points._buffer = points;
  node.points._length = node.points._maximum = 2;
  for (const Case& c : cases) {
    node.camera_model_id = c.model_id;
    node.camera_params._length = c.count;
    EXPECT_EQ(Why(node), "") << "model " << c.model_id;
    node.camera_params._length = c.count + 1;
    EXPECT_EQ(Why(node), "camera_params: count " + std::to_string(c.count + 1) + " (camera model " +
                             std::to_string(c.model_id) + " needs " + std::to_string(c.count) + ")");
  }
  node.camera_model_id = 99;
  EXPECT_EQ(Why(node), "camera_model_id: 99 unknown");
  node.camera_model_id = 0;
  node.camera_params._length = 3;
  points[1].descriptor[127] = 0;
  EXPECT_EQ(Why(node), "points[1].descriptor: all zero");
  points[1].descriptor[127] = 17;
  points[0].position_in_world.z = kInf;
  EXPECT_EQ(Why(node).rfind("points[0].position_in_world.z: not finite", 0), 0u) << Why(node);
}

TEST(ValidateTest, MapShardRequest) {
  uint32_t ids[1] = {5};
  emloc_msg_dds__MapShardRequest_ request{};
  std::strcpy(request.device_id, "phone1");
  std::strcpy(request.map_id, "ilc");
  request.node_ids._buffer = ids;
  request.node_ids._length = request.node_ids._maximum = 1;
  EXPECT_EQ(Why(request), "");
  request.node_ids._length = 0;
  EXPECT_EQ(Why(request), "node_ids: empty");
  std::vector<uint32_t> many(emloc_msg_dds__kMaxRequestNodes + 1, 5);
  request.node_ids._buffer = many.data();
  request.node_ids._length = request.node_ids._maximum = static_cast<uint32_t>(many.size());
  EXPECT_EQ(Why(request), "node_ids: length 257 > kMaxRequestNodes 256");
  request.node_ids._buffer = ids;
  request.node_ids._length = request.node_ids._maximum = 1;
  request.device_id[0] = '\0';
  EXPECT_EQ(Why(request), "device_id: empty");
}

TEST(ValidateTest, MapBytesRequestAndMapBytes) {
  emloc_msg_dds__MapBytesRequest_ request{};
  std::strcpy(request.device_id, "phone1");
  std::strcpy(request.map_id, "corridor");
  request.length = 4096;
  EXPECT_EQ(Why(request), "");
  request.length = 0;
  EXPECT_EQ(Why(request), "length: 0 not in [1, kMaxMapBytes 1048576]");
  request.length = emloc_msg_dds__kMaxMapBytes + 1;
  EXPECT_EQ(Why(request), "length: 1048577 not in [1, kMaxMapBytes 1048576]");
  request.length = 1;
  request.offset = ~uint64_t{0};
  EXPECT_EQ(Why(request).rfind("offset: ", 0), 0u) << Why(request);
  request.offset = 0;
  request.map_id[0] = '\0';
  EXPECT_EQ(Why(request), "map_id: empty");

  std::vector<uint8_t> bytes(100, 7);
  emloc_msg_dds__MapBytes_ answer{};
  std::strcpy(answer.device_id, "phone1");
  std::strcpy(answer.map_id, "corridor");
  answer.offset = 50;
  answer.file_bytes = 150;
  BorrowSequence(bytes, &answer.data);
  EXPECT_EQ(Why(answer), "");
  answer.file_bytes = 149;
  EXPECT_EQ(Why(answer), "data: 100 bytes at offset 50 past file_bytes 149");
  answer.offset = 200;
  EXPECT_EQ(Why(answer), "data: 100 bytes at offset 200 past file_bytes 149");
  std::strcpy(answer.failure, "version 5 is not served");
  EXPECT_EQ(Why(answer), "data: bytes with a failure");
  answer.data._length = 0;
  EXPECT_EQ(Why(answer), "");
  std::vector<uint8_t> huge(emloc_msg_dds__kMaxMapBytes + 1, 1);
  answer.failure[0] = '\0';
  answer.offset = 0;
  answer.file_bytes = huge.size();
  BorrowSequence(huge, &answer.data);
  EXPECT_EQ(Why(answer), "data: length 1048577 > kMaxMapBytes 1048576");
  answer.data._buffer = nullptr;
  answer.data._length = 3;
  EXPECT_EQ(Why(answer), "data: length 3 without a buffer");
}

TEST(ValidateTest, MatcherPresence) {
  emloc_msg_dds__MatcherPresence_ presence{};
  std::strcpy(presence.matcher_id, "pose_matcher@host:12");
  std::strcpy(presence.map_id, "corridor");
  presence.workers = 2;
  EXPECT_EQ(Why(presence), "");  // host may be empty
  presence.workers = 0;
  EXPECT_EQ(Why(presence), "workers: 0 not in [1, 64]");
  presence.workers = 65;
  EXPECT_EQ(Why(presence), "workers: 65 not in [1, 64]");
  presence.workers = 1;
  presence.map_id[0] = '\0';
  EXPECT_EQ(Why(presence), "map_id: empty");
  std::strcpy(presence.map_id, "corridor");
  presence.matcher_id[0] = '\0';
  EXPECT_EQ(Why(presence), "matcher_id: empty");
}

}  // namespace
}  // namespace emloc::runtime
