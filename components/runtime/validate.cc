#include "emloc/runtime/validate.h"
#include "emloc/core/format.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <sstream>

namespace emloc::runtime {
namespace {

// Field paths are built only on failure paths or for short prefixes, so the
// cost on a good sample is a handful of small string concatenations.
std::string Join(const std::string& prefix, const std::string& field) {
  return prefix.empty() ? field : prefix + "." + field;
}

std::string Index(const std::string& prefix, size_t i) {
  return prefix + "[" + std::to_string(i) + "]";
}

bool Fail(std::string* why, const std::string& path, const std::string& reason) {
  if (why != nullptr) *why = path.empty() ? reason : path + ": " + reason;
  return false;
}

bool CheckFinite(double value, const std::string& path, std::string* why) {
  if (std::isfinite(value)) return true;
  return Fail(why, path, "not finite (" + core::Num(value) + ")");
}

bool CheckFiniteArray(const double* values, size_t n, const std::string& path, std::string* why) {
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(values[i])) return Fail(why, Index(path, i), "not finite (" + core::Num(values[i]) + ")");
  }
  return true;
}

bool CheckNonNegative(double value, const std::string& path, std::string* why) {
  if (!CheckFinite(value, path, why)) return false;
  if (value < 0.0) return Fail(why, path, "negative (" + core::Num(value) + ")");
  return true;
}

// A sequence whose length claims elements it has no buffer for would make the
// serialiser (on write) or a consumer (on read) dereference null.
template <typename Seq>
bool CheckSequence(const Seq& seq, const std::string& path, std::string* why) {
  if (seq._length > 0 && seq._buffer == nullptr) {
    return Fail(why, path, "length " + std::to_string(seq._length) + " without a buffer");
  }
  return true;
}

// The IDL bounds node_ids by kMaxRequestNodes; the deserialiser enforces it for
// remote samples, this check for in-process ones and for WriteChecked.
bool CheckRequestNodeCount(uint32_t count, std::string* why) {
  if (count > emloc_msg_dds__kMaxRequestNodes) {
    return Fail(why, "node_ids", "length " + std::to_string(count) + " > kMaxRequestNodes " +
                                     std::to_string(emloc_msg_dds__kMaxRequestNodes));
  }
  return true;
}

bool CheckKey(const char* key, const std::string& path, std::string* why) {
  if (key[0] == '\0') return Fail(why, path, "empty");
  return true;
}

bool CheckTime(const builtin_interfaces_msg_dds__Time_& t, const std::string& path,
               std::string* why) {
  if (t.sec < 0) return Fail(why, Join(path, "sec"), "negative (" + std::to_string(t.sec) + ")");
  if (t.nanosec >= 1000000000u) {
    return Fail(why, Join(path, "nanosec"), std::to_string(t.nanosec) + " >= 1e9");
  }
  return true;
}

bool CheckHeader(const std_msgs_msg_dds__Header_& h, const std::string& path, std::string* why) {
  // frame_id may be null in a locally built sample; Cyclone writes it as "".
  return CheckTime(h.stamp, Join(path, "stamp"), why);
}

bool CheckXyz(double x, double y, double z, const std::string& path, std::string* why) {
  return CheckFinite(x, Join(path, "x"), why) && CheckFinite(y, Join(path, "y"), why) &&
         CheckFinite(z, Join(path, "z"), why);
}

bool CheckQuaternion(const geometry_msgs_msg_dds__Quaternion_& q, const std::string& path,
                     std::string* why, bool allow_any_finite) {
  if (!CheckFinite(q.x, Join(path, "x"), why) || !CheckFinite(q.y, Join(path, "y"), why) ||
      !CheckFinite(q.z, Join(path, "z"), why) || !CheckFinite(q.w, Join(path, "w"), why)) {
    return false;
  }
  if (allow_any_finite) return true;
  const double norm = std::sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w);
  if (std::abs(norm - 1.0) > kQuaternionNormTolerance) {
    return Fail(why, path, "quaternion norm " + core::Num(norm) + " (expected 1)");
  }
  return true;
}

// Row-major n x n covariance.
bool CheckCovariance(const double* c, size_t n, const std::string& path, std::string* why) {
  if (!CheckFiniteArray(c, n * n, path, why)) return false;
  for (size_t i = 0; i < n; ++i) {
    if (c[i * n + i] < 0.0) {
      return Fail(why, Index(path, i * n + i),
                  "negative variance on the diagonal (" + core::Num(c[i * n + i]) + ")");
    }
    for (size_t j = i + 1; j < n; ++j) {
      const double a = c[i * n + j];
      const double b = c[j * n + i];
      const double scale = std::max({1.0, std::abs(a), std::abs(b)});
      if (std::abs(a - b) > kCovarianceSymmetryTolerance * scale) {
        return Fail(why, path,
                    "not symmetric: [" + std::to_string(i * n + j) + "]=" + core::Num(a) + " vs [" +
                        std::to_string(j * n + i) + "]=" + core::Num(b));
      }
    }
  }
  return true;
}

// ROS: covariance[0] == -1 means "this field carries no estimate".
bool ImuCovarianceUnknown(const double* c) { return c[0] == -1.0; }

bool CheckImuCovariance(const double* c, const std::string& path, std::string* why) {
  if (ImuCovarianceUnknown(c)) return CheckFiniteArray(c, 9, path, why);
  return CheckCovariance(c, 3, path, why);
}

bool CheckPose(const geometry_msgs_msg_dds__Pose_& p, const std::string& path, std::string* why,
               bool allow_any_orientation = false) {
  return CheckXyz(p.position.x, p.position.y, p.position.z, Join(path, "position"), why) &&
         CheckQuaternion(p.orientation, Join(path, "orientation"), why, allow_any_orientation);
}

bool CheckPoseWithCovariance(const geometry_msgs_msg_dds__PoseWithCovariance_& p,
                             const std::string& path, std::string* why,
                             bool allow_any_orientation = false) {
  return CheckPose(p.pose, Join(path, "pose"), why, allow_any_orientation) &&
         CheckCovariance(p.covariance, 6, Join(path, "covariance"), why);
}

bool CheckTwist(const geometry_msgs_msg_dds__Twist_& t, const std::string& path,
                std::string* why) {
  return CheckXyz(t.linear.x, t.linear.y, t.linear.z, Join(path, "linear"), why) &&
         CheckXyz(t.angular.x, t.angular.y, t.angular.z, Join(path, "angular"), why);
}

bool CheckTwistWithCovariance(const geometry_msgs_msg_dds__TwistWithCovariance_& t,
                              const std::string& path, std::string* why) {
  return CheckTwist(t.twist, Join(path, "twist"), why) &&
         CheckCovariance(t.covariance, 6, Join(path, "covariance"), why);
}

bool CheckCompressedImage(const sensor_msgs_msg_dds__CompressedImage_& image,
                          const std::string& path, std::string* why, bool require_data) {
  if (!CheckHeader(image.header, Join(path, "header"), why)) return false;
  if (!CheckSequence(image.data, Join(path, "data"), why)) return false;
  if (require_data && image.data._length == 0) return Fail(why, Join(path, "data"), "empty");
  return true;
}

bool CheckRoi(const sensor_msgs_msg_dds__RegionOfInterest_& roi, uint32_t width, uint32_t height,
              const std::string& path, std::string* why) {
  // An all-zero ROI means "the full image" (ROS); otherwise it must fit.
  if (roi.width == 0 && roi.height == 0) return true;
  if (width > 0 && uint64_t{roi.x_offset} + roi.width > width) {
    return Fail(why, path, "x_offset + width " + std::to_string(uint64_t{roi.x_offset} + roi.width) +
                               " > image width " + std::to_string(width));
  }
  if (height > 0 && uint64_t{roi.y_offset} + roi.height > height) {
    return Fail(why, path, "y_offset + height " + std::to_string(uint64_t{roi.y_offset} + roi.height) +
                               " > image height " + std::to_string(height));
  }
  return true;
}

bool CheckCameraInfo(const sensor_msgs_msg_dds__CameraInfo_& info, const std::string& path,
                     std::string* why) {
  if (!CheckHeader(info.header, Join(path, "header"), why)) return false;
  if (!CheckSequence(info.d, Join(path, "d"), why)) return false;
  const std::string model = info.distortion_model == nullptr ? "" : info.distortion_model;
  // Lengths as image_geometry's PinholeCameraModel reads them; an empty model
  // is an uncalibrated camera and carries no coefficients.
  int expected = -1;
  if (model == "plumb_bob") {
    expected = 5;
  } else if (model == "rational_polynomial") {
    expected = 8;
  } else if (model == "equidistant") {
    expected = 4;
  } else if (model.empty()) {
    expected = 0;
  } else {
    return Fail(why, Join(path, "distortion_model"),
                "'" + model + "' unknown (plumb_bob, rational_polynomial, equidistant)");
  }
  if (info.d._length != static_cast<uint32_t>(expected)) {
    return Fail(why, Join(path, "d"),
                "length " + std::to_string(info.d._length) + " (distortion_model '" + model +
                    "' needs " + std::to_string(expected) + ")");
  }
  return CheckFiniteArray(info.d._buffer, info.d._length, Join(path, "d"), why) &&
         CheckFiniteArray(info.k, 9, Join(path, "k"), why) &&
         CheckFiniteArray(info.r, 9, Join(path, "r"), why) &&
         CheckFiniteArray(info.p, 12, Join(path, "p"), why) &&
         CheckRoi(info.roi, info.width, info.height, Join(path, "roi"), why);
}

}  // namespace

int BytesPerPixel(const std::string& encoding) {
  // sensor_msgs/image_encodings.hpp
  if (encoding == "mono8" || encoding == "8UC1" || encoding == "8SC1") return 1;
  if (encoding.rfind("bayer_", 0) == 0) {
    return encoding.size() > 2 && encoding.compare(encoding.size() - 2, 2, "16") == 0 ? 2 : 1;
  }
  if (encoding == "mono16" || encoding == "16UC1" || encoding == "16SC1") return 2;
  if (encoding == "yuv422" || encoding == "uyvy" || encoding == "yuyv" ||
      encoding == "yuv422_yuy2") {
    return 2;
  }
  if (encoding == "rgb8" || encoding == "bgr8") return 3;
  if (encoding == "rgba8" || encoding == "bgra8") return 4;
  if (encoding == "rgb16" || encoding == "bgr16") return 6;
  if (encoding == "rgba16" || encoding == "bgra16") return 8;
  // Generic OpenCV-style "<bits><U|S|F>C<channels>", e.g. "32FC1", "8UC3".
  size_t pos = 0;
  int bits = 0;
  while (pos < encoding.size() && std::isdigit(static_cast<unsigned char>(encoding[pos]))) {
    bits = bits * 10 + (encoding[pos] - '0');
    if (bits > 64) return 0;  // no such depth; also keeps a long digit run from overflowing
    ++pos;
  }
  if (pos == 0 || pos + 3 > encoding.size()) return 0;
  const char kind = encoding[pos];
  if ((kind != 'U' && kind != 'S' && kind != 'F') || encoding[pos + 1] != 'C') return 0;
  const std::string channels_text = encoding.substr(pos + 2);
  if (channels_text.empty() || channels_text.size() > 1 || channels_text[0] < '1' ||
      channels_text[0] > '4') {
    return 0;
  }
  if (bits != 8 && bits != 16 && bits != 32 && bits != 64) return 0;
  if (kind == 'F' && bits < 32) return 0;
  return bits / 8 * (channels_text[0] - '0');
}

int ColmapCameraParamCount(uint32_t model_id) {
  // colmap/sensor/models.h, in model id order.
  switch (model_id) {
    case 0: return 3;   // SIMPLE_PINHOLE f, cx, cy
    case 1: return 4;   // PINHOLE fx, fy, cx, cy
    case 2: return 4;   // SIMPLE_RADIAL f, cx, cy, k
    case 3: return 5;   // RADIAL f, cx, cy, k1, k2
    case 4: return 8;   // OPENCV fx, fy, cx, cy, k1, k2, p1, p2
    case 5: return 8;   // OPENCV_FISHEYE fx, fy, cx, cy, k1..k4
    case 6: return 12;  // FULL_OPENCV
    case 7: return 5;   // FOV
    case 8: return 4;   // SIMPLE_RADIAL_FISHEYE
    case 9: return 5;   // RADIAL_FISHEYE
    case 10: return 12; // THIN_PRISM_FISHEYE
    default: return -1;
  }
}

bool Validate(const builtin_interfaces_msg_dds__Time_& sample, std::string* why) {
  return CheckTime(sample, "", why);
}

bool Validate(const std_msgs_msg_dds__Header_& sample, std::string* why) {
  return CheckHeader(sample, "", why);
}

bool Validate(const geometry_msgs_msg_dds__Point_& sample, std::string* why) {
  return CheckXyz(sample.x, sample.y, sample.z, "", why);
}

bool Validate(const geometry_msgs_msg_dds__Vector3_& sample, std::string* why) {
  return CheckXyz(sample.x, sample.y, sample.z, "", why);
}

bool Validate(const geometry_msgs_msg_dds__Quaternion_& sample, std::string* why) {
  return CheckQuaternion(sample, "", why, false);
}

bool Validate(const geometry_msgs_msg_dds__Pose_& sample, std::string* why) {
  return CheckPose(sample, "", why);
}

bool Validate(const geometry_msgs_msg_dds__PoseWithCovariance_& sample, std::string* why) {
  return CheckPoseWithCovariance(sample, "", why);
}

bool Validate(const geometry_msgs_msg_dds__PoseWithCovarianceStamped_& sample, std::string* why) {
  return CheckHeader(sample.header, "header", why) &&
         CheckPoseWithCovariance(sample.pose, "pose", why);
}

bool Validate(const geometry_msgs_msg_dds__Twist_& sample, std::string* why) {
  return CheckTwist(sample, "", why);
}

bool Validate(const geometry_msgs_msg_dds__TwistWithCovariance_& sample, std::string* why) {
  return CheckTwistWithCovariance(sample, "", why);
}

bool Validate(const sensor_msgs_msg_dds__Imu_& sample, std::string* why) {
  const bool no_orientation = ImuCovarianceUnknown(sample.orientation_covariance);
  return CheckHeader(sample.header, "header", why) &&
         CheckQuaternion(sample.orientation, "orientation", why, no_orientation) &&
         CheckImuCovariance(sample.orientation_covariance, "orientation_covariance", why) &&
         CheckXyz(sample.angular_velocity.x, sample.angular_velocity.y, sample.angular_velocity.z,
                  "angular_velocity", why) &&
         CheckImuCovariance(sample.angular_velocity_covariance, "angular_velocity_covariance",
                            why) &&
         CheckXyz(sample.linear_acceleration.x, sample.linear_acceleration.y,
                  sample.linear_acceleration.z, "linear_acceleration", why) &&
         CheckImuCovariance(sample.linear_acceleration_covariance,
                            "linear_acceleration_covariance", why);
}

bool Validate(const sensor_msgs_msg_dds__MagneticField_& sample, std::string* why) {
  return CheckHeader(sample.header, "header", why) &&
         CheckXyz(sample.magnetic_field.x, sample.magnetic_field.y, sample.magnetic_field.z,
                  "magnetic_field", why) &&
         CheckCovariance(sample.magnetic_field_covariance, 3, "magnetic_field_covariance", why);
}

bool Validate(const sensor_msgs_msg_dds__Image_& sample, std::string* why) {
  if (!CheckHeader(sample.header, "header", why)) return false;
  if (!CheckSequence(sample.data, "data", why)) return false;
  const std::string encoding = sample.encoding == nullptr ? "" : sample.encoding;
  const int bpp = BytesPerPixel(encoding);
  if (bpp == 0) return Fail(why, "encoding", "'" + encoding + "' unknown");
  const uint64_t min_step = uint64_t{sample.width} * static_cast<uint64_t>(bpp);
  if (sample.step < min_step) {
    return Fail(why, "step", std::to_string(sample.step) + " < width * bytes per pixel " +
                                 std::to_string(min_step) + " ('" + encoding + "')");
  }
  const uint64_t expected = uint64_t{sample.step} * sample.height;
  if (sample.data._length != expected) {
    return Fail(why, "data", "length " + std::to_string(sample.data._length) +
                                 " != step * height " + std::to_string(expected));
  }
  if (sample.is_bigendian > 1) {
    return Fail(why, "is_bigendian", std::to_string(sample.is_bigendian) + " (expected 0 or 1)");
  }
  return true;
}

bool Validate(const sensor_msgs_msg_dds__CompressedImage_& sample, std::string* why) {
  return CheckCompressedImage(sample, "", why, false);
}

bool Validate(const sensor_msgs_msg_dds__RegionOfInterest_& sample, std::string* why) {
  return CheckRoi(sample, 0, 0, "", why);
}

bool Validate(const sensor_msgs_msg_dds__CameraInfo_& sample, std::string* why) {
  return CheckCameraInfo(sample, "", why);
}

bool Validate(const nav_msgs_msg_dds__Odometry_& sample, std::string* why) {
  return CheckHeader(sample.header, "header", why) &&
         CheckPoseWithCovariance(sample.pose, "pose", why) &&
         CheckTwistWithCovariance(sample.twist, "twist", why);
}

bool Validate(const emloc_msg_dds__WifiReading_& sample, std::string* why) {
  if (sample.bssid >= (uint64_t{1} << 48)) {
    return Fail(why, "bssid", "does not fit in 48 bits (" + std::to_string(sample.bssid) + ")");
  }
  if (!CheckFinite(sample.rssi_dbm, "rssi_dbm", why)) return false;
  if (sample.rssi_dbm < kMinRssiDbm || sample.rssi_dbm > kMaxRssiDbm) {
    return Fail(why, "rssi_dbm", core::Num(sample.rssi_dbm) + " dBm outside [-150, 0]");
  }
  return true;
}

bool Validate(const emloc_msg_dds__WifiScan_& sample, std::string* why) {
  if (!CheckKey(sample.device_id, "device_id", why)) return false;
  if (!CheckHeader(sample.header, "header", why)) return false;
  if (!CheckSequence(sample.readings, "readings", why)) return false;
  for (uint32_t i = 0; i < sample.readings._length; ++i) {
    std::string reason;
    if (!Validate(sample.readings._buffer[i], &reason)) {
      if (why != nullptr) *why = Index("readings", i) + "." + reason;
      return false;
    }
  }
  return true;
}

bool Validate(const emloc_msg_dds__StepEvent_& sample, std::string* why) {
  return CheckKey(sample.device_id, "device_id", why) &&
         CheckHeader(sample.header, "header", why) &&
         CheckNonNegative(sample.length_m, "length_m", why) &&
         CheckNonNegative(sample.frequency_hz, "frequency_hz", why) &&
         CheckFinite(sample.heading_rad, "heading_rad", why) &&
         CheckCovariance(sample.covariance, 2, "covariance", why);
}

bool Validate(const emloc_msg_dds__NodeBelief_& sample, std::string* why) {
  if (!CheckKey(sample.device_id, "device_id", why)) return false;
  if (!CheckHeader(sample.header, "header", why)) return false;
  if (!CheckNonNegative(sample.n_eff, "n_eff", why)) return false;
  if (!CheckNonNegative(sample.policy_n_eff, "policy_n_eff", why)) return false;
  // 1 / sum(w^2) of normalised weights is at most the particle count (float rounding allowed).
  const double most = sample.particle_count * (1.0 + 1e-4) + 1e-3;
  for (const auto& [value, name] : {std::pair{sample.n_eff, "n_eff"}, std::pair{sample.policy_n_eff, "policy_n_eff"}}) {
    if (sample.particle_count > 0 && value > most) {
      return Fail(why, name, core::Num(value) + " > particle_count " + std::to_string(sample.particle_count));
    }
  }
  if (!CheckSequence(sample.nodes, "nodes", why)) return false;
  double sum = 0.0;
  for (uint32_t i = 0; i < sample.nodes._length; ++i) {
    const float p = sample.nodes._buffer[i].probability;
    const std::string path = Index("nodes", i) + ".probability";
    if (!CheckFinite(p, path, why)) return false;
    if (p < 0.0f || p > 1.0f) return Fail(why, path, core::Num(p) + " outside [0, 1]");
    sum += p;
  }
  if (sum > 1.0 + kProbabilitySumTolerance) {
    return Fail(why, "nodes", "probabilities sum to " + core::Num(sum) + " (> 1)");
  }
  return true;
}

// Features sent instead of the image: x/y pairs, one 128-byte descriptor each, at least one and at
// most kMaxQueryFeatures (the IDL bounds; the deserialiser enforces them for remote samples), a
// known image size, every keypoint finite and inside the image.
bool CheckQueryFeatures(const emloc_msg_dds__QueryFeatures_& f, const std::string& path, std::string* why) {
  const std::string keypoints = Join(path, "keypoints"), descriptors = Join(path, "descriptors");
  if (!CheckSequence(f.keypoints, keypoints, why) || !CheckSequence(f.descriptors, descriptors, why)) return false;
  if (f.keypoints._length % 2 != 0) {
    return Fail(why, keypoints, "length " + std::to_string(f.keypoints._length) + " is odd (x, y pairs)");
  }
  const uint32_t n = f.keypoints._length / 2;
  if (n == 0) return Fail(why, keypoints, "empty (descriptors without keypoints)");
  if (n > emloc_msg_dds__kMaxQueryFeatures) {
    return Fail(why, keypoints, std::to_string(n) + " keypoints > kMaxQueryFeatures " +
                                    std::to_string(emloc_msg_dds__kMaxQueryFeatures));
  }
  if (uint64_t{f.descriptors._length} != uint64_t{n} * 128) {
    return Fail(why, descriptors, "length " + std::to_string(f.descriptors._length) + " != 128 x " +
                                      std::to_string(n) + " keypoints");
  }
  if (f.image_width == 0 || f.image_height == 0) {
    return Fail(why, Join(path, "image_width"), "image size " + std::to_string(f.image_width) + "x" +
                                                    std::to_string(f.image_height) + " (must be > 0)");
  }
  for (uint32_t i = 0; i < n; ++i) {
    const float x = f.keypoints._buffer[2 * i], y = f.keypoints._buffer[2 * i + 1];
    if (!std::isfinite(x) || !std::isfinite(y) || x < 0.0f || y < 0.0f || x > f.image_width ||
        y > f.image_height) {
      return Fail(why, Index(keypoints, 2 * i), "keypoint " + std::to_string(i) + " (" + core::Num(x) + ", " +
                                                    core::Num(y) + ") is not finite or outside the " +
                                                    std::to_string(f.image_width) + "x" +
                                                    std::to_string(f.image_height) + " image");
    }
  }
  return true;
}

bool Validate(const emloc_msg_dds__MatchRequest_& sample, std::string* why) {
  if (!CheckKey(sample.device_id, "device_id", why)) return false;
  if (!CheckHeader(sample.header, "header", why)) return false;
  if (!CheckSequence(sample.node_ids, "node_ids", why)) return false;
  if (sample.node_ids._length == 0) return Fail(why, "node_ids", "empty (no node to match)");
  if (!CheckRequestNodeCount(sample.node_ids._length, why)) return false;
  // Either the image or its features.
  const bool features = sample.features.keypoints._length > 0 || sample.features.descriptors._length > 0;
  if (!CheckCompressedImage(sample.image, "image", why, !features)) return false;
  if (features) {
    if (sample.image.data._length > 0) {
      return Fail(why, "features", "sent together with image data (send one of them)");
    }
    if (!CheckQueryFeatures(sample.features, "features", why)) return false;
  }
  return CheckCameraInfo(sample.camera_info, "camera_info", why);
}

bool Validate(const emloc_msg_dds__MatchResult_& sample, std::string* why) {
  if (!CheckKey(sample.device_id, "device_id", why)) return false;
  if (!CheckHeader(sample.header, "header", why)) return false;
  if (!CheckSequence(sample.node_ids, "node_ids", why)) return false;
  if (sample.num_inliers > sample.num_matches) {
    return Fail(why, "num_inliers", std::to_string(sample.num_inliers) + " > num_matches " +
                                        std::to_string(sample.num_matches));
  }
  // A failed match carries no pose; its orientation may be left all zero.
  return CheckPoseWithCovariance(sample.world_from_camera, "world_from_camera", why,
                                 !sample.success) &&
         CheckNonNegative(sample.extract_ms, "extract_ms", why) &&
         CheckNonNegative(sample.match_ms, "match_ms", why) &&
         CheckNonNegative(sample.ransac_ms, "ransac_ms", why);
}

bool Validate(const emloc_msg_dds__LocalizationStatus_& sample, std::string* why) {
  if (!CheckKey(sample.device_id, "device_id", why)) return false;
  if (!CheckHeader(sample.header, "header", why)) return false;
  if (sample.status > emloc_msg_dds__kStatusLocalized) {
    return Fail(why, "status", std::to_string(sample.status) + " unknown (0 lost, 1 coarse, 2 localized)");
  }
  if (!CheckNonNegative(sample.n_eff, "n_eff", why)) return false;
  if (!CheckNonNegative(sample.policy_n_eff, "policy_n_eff", why)) return false;
  if (sample.match_successes > sample.match_attempts) {
    return Fail(why, "match_successes", std::to_string(sample.match_successes) +
                                            " > match_attempts " +
                                            std::to_string(sample.match_attempts));
  }
  return CheckTime(sample.last_fix_stamp, "last_fix_stamp", why);
}

bool Validate(const emloc_msg_dds__MapInfo_& sample, std::string* why) {
  if (!CheckKey(sample.map_id, "map_id", why)) return false;
  const std::string units = sample.units;
  if (units != "m" && units != "unknown") {
    return Fail(why, "units", "'" + units + "' (expected 'm' or 'unknown')");
  }
  const std::string scale = sample.scale_source;
  if (scale != "none" && scale != "known_distance" && scale != "pdr" && scale != "ground_truth") {
    return Fail(why, "scale_source",
                "'" + scale + "' (expected none, known_distance, pdr or ground_truth)");
  }
  if (!CheckSequence(sample.nodes, "nodes", why)) return false;
  for (uint32_t i = 0; i < sample.nodes._length; ++i) {
    const auto& p = sample.nodes._buffer[i].position_in_world;
    if (!CheckXyz(p.x, p.y, p.z, Index("nodes", i) + ".position_in_world", why)) return false;
  }
  return true;
}

bool Validate(const emloc_msg_dds__MapNode_& sample, std::string* why) {
  if (!CheckKey(sample.map_id, "map_id", why)) return false;
  if (!CheckPose(sample.world_from_camera, "world_from_camera", why)) return false;
  if (sample.width == 0 || sample.height == 0) {
    return Fail(why, "width", "image size " + std::to_string(sample.width) + "x" +
                                  std::to_string(sample.height) + " is empty");
  }
  if (!CheckSequence(sample.camera_params, "camera_params", why)) return false;
  const int expected = ColmapCameraParamCount(sample.camera_model_id);
  if (expected < 0) {
    return Fail(why, "camera_model_id", std::to_string(sample.camera_model_id) + " unknown");
  }
  if (sample.camera_params._length != static_cast<uint32_t>(expected)) {
    return Fail(why, "camera_params",
                "count " + std::to_string(sample.camera_params._length) + " (camera model " +
                    std::to_string(sample.camera_model_id) + " needs " + std::to_string(expected) +
                    ")");
  }
  if (!CheckFiniteArray(sample.camera_params._buffer, sample.camera_params._length,
                        "camera_params", why)) {
    return false;
  }
  if (!CheckSequence(sample.points, "points", why)) return false;
  for (uint32_t i = 0; i < sample.points._length; ++i) {
    const emloc_msg_dds__MapPoint_& point = sample.points._buffer[i];
    const std::string path = Index("points", i);
    const auto& p = point.position_in_world;
    if (!CheckXyz(p.x, p.y, p.z, path + ".position_in_world", why)) return false;
    // A SIFT descriptor is L2-normalised before quantisation: all zeros means
    // the array was never filled.
    bool all_zero = true;
    for (uint8_t byte : point.descriptor) all_zero = all_zero && byte == 0;
    if (all_zero) return Fail(why, path + ".descriptor", "all zero");
  }
  return true;
}

bool Validate(const emloc_msg_dds__MapShardRequest_& sample, std::string* why) {
  if (!CheckKey(sample.device_id, "device_id", why) || !CheckKey(sample.map_id, "map_id", why)) {
    return false;
  }
  if (!CheckSequence(sample.node_ids, "node_ids", why)) return false;
  if (sample.node_ids._length == 0) return Fail(why, "node_ids", "empty");
  return CheckRequestNodeCount(sample.node_ids._length, why);
}

bool Validate(const emloc_msg_dds__MapBytesRequest_& sample, std::string* why) {
  if (!CheckKey(sample.device_id, "device_id", why) || !CheckKey(sample.map_id, "map_id", why)) {
    return false;
  }
  if (sample.length == 0 || sample.length > emloc_msg_dds__kMaxMapBytes) {
    return Fail(why, "length", std::to_string(sample.length) + " not in [1, kMaxMapBytes " +
                                   std::to_string(emloc_msg_dds__kMaxMapBytes) + "]");
  }
  if (sample.offset > (uint64_t{1} << 62)) return Fail(why, "offset", std::to_string(sample.offset) + " > 2^62");
  return true;
}

bool Validate(const emloc_msg_dds__MapBytes_& sample, std::string* why) {
  if (!CheckKey(sample.device_id, "device_id", why) || !CheckKey(sample.map_id, "map_id", why)) {
    return false;
  }
  if (!CheckSequence(sample.data, "data", why)) return false;
  if (sample.data._length > emloc_msg_dds__kMaxMapBytes) {
    return Fail(why, "data", "length " + std::to_string(sample.data._length) + " > kMaxMapBytes " +
                                 std::to_string(emloc_msg_dds__kMaxMapBytes));
  }
  if (sample.failure[0] != '\0') {
    if (sample.data._length > 0) return Fail(why, "data", "bytes with a failure");
    return true;
  }
  if (sample.offset > sample.file_bytes || sample.data._length > sample.file_bytes - sample.offset) {
    return Fail(why, "data", std::to_string(sample.data._length) + " bytes at offset " + std::to_string(sample.offset) +
                                 " past file_bytes " + std::to_string(sample.file_bytes));
  }
  return true;
}

bool Validate(const emloc_msg_dds__MatcherPresence_& sample, std::string* why) {
  if (!CheckKey(sample.matcher_id, "matcher_id", why) || !CheckKey(sample.map_id, "map_id", why)) {
    return false;
  }
  if (sample.workers < 1 || sample.workers > 64) {
    return Fail(why, "workers", std::to_string(sample.workers) + " not in [1, 64]");
  }
  return true;
}

}  // namespace emloc::runtime
