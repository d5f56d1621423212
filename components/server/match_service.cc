#include "components/server/match_service.h"

#include <chrono>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <unordered_set>

#include "components/matcher/localize.h"
#include "components/core/time.h"
#include "components/core/format.h"

namespace emloc::server {
namespace {

MatchAnswer Fail(MatchAnswer answer, const std::string& why) {
  answer.success = false;
  answer.failure = why;
  return answer;
}

}  // namespace

std::optional<core::Camera> CameraFromRos(const RosCamera& ros, uint32_t image_width,
                                          uint32_t image_height, std::string* error) {
  const double fx = ros.k[0], fy = ros.k[4], cx = ros.k[2], cy = ros.k[5];
  for (double v : {fx, fy, cx, cy}) {
    if (!std::isfinite(v)) {
      *error = "camera_info: K is not finite";
      return std::nullopt;
    }
  }
  if (fx <= 0.0 || fy <= 0.0) {
    *error = "camera_info: focal length fx " + core::Num(fx) + ", fy " + core::Num(fy) + " must be > 0";
    return std::nullopt;
  }
  if ((ros.width != 0 || ros.height != 0) &&
      (ros.width != image_width || ros.height != image_height)) {
    *error = "camera_info: size " + std::to_string(ros.width) + "x" + std::to_string(ros.height) +
             " differs from the image's " + std::to_string(image_width) + "x" +
             std::to_string(image_height);
    return std::nullopt;
  }
  for (double v : ros.d) {
    if (!std::isfinite(v)) {
      *error = "camera_info: distortion coefficient not finite";
      return std::nullopt;
    }
  }
  bool all_zero = true;
  for (double v : ros.d) all_zero = all_zero && v == 0.0;
  core::Camera camera;
  camera.width = image_width;
  camera.height = image_height;
  // ROS puts the centre of the top-left pixel at (0, 0), COLMAP at (0.5, 0.5).
  if (all_zero) {
    camera.model = core::CameraModelId::kPinhole;
    camera.params = {fx, fy, cx + 0.5, cy + 0.5};
  } else if (ros.distortion_model == "plumb_bob" && ros.d.size() == 5) {
    if (ros.d[4] != 0.0) {
      *error = "camera_info: plumb_bob k3 = " + core::Num(ros.d[4]) +
               " is not supported (camera models without k3)";
      return std::nullopt;
    }
    camera.model = core::CameraModelId::kOpenCv;
    camera.params = {fx, fy, cx + 0.5, cy + 0.5, ros.d[0], ros.d[1], ros.d[2], ros.d[3]};
  } else {
    *error = "camera_info: distortion model '" + ros.distortion_model + "' with " +
             std::to_string(ros.d.size()) + " coefficients is not supported";
    return std::nullopt;
  }
  if (!camera.Check(error)) {
    *error = "camera_info: " + *error;
    return std::nullopt;
  }
  return camera;
}

bool MatchServiceOptions::Check(std::string* error) const {
  if (map_id.empty()) {
    *error = "map_id must not be empty";
    return false;
  }
  return image.Check(error) && features.Check(error) && matcher.Check(error) && pose.Check(error);
}

MatchService::MatchService(const core::Map& map, const MatchServiceOptions& options)
    : map_(map), options_(options), matcher_(map, options.matcher) {
  std::string error;
  if (!options_.Check(&error)) throw std::invalid_argument("MatchServiceOptions: " + error);
  for (const core::Node& node : map.nodes) node_ids_.insert(node.node_id);
}

MatchAnswer MatchService::Process(const MatchQuery& query) {
  MatchAnswer answer;
  if (!query.map_id.empty() && query.map_id != options_.map_id) {
    return Fail(answer, "map '" + query.map_id + "' is not served here (map '" + options_.map_id + "')");
  }
  if (query.node_ids.empty()) return Fail(answer, "no node ids (no global fallback)");
  std::unordered_set<uint32_t> seen;
  for (uint32_t id : query.node_ids) {
    if (!seen.insert(id).second) continue;
    if (node_ids_.count(id) > 0) answer.node_ids.push_back(id);
  }
  if (answer.node_ids.empty()) {
    return Fail(answer, "none of the " + std::to_string(query.node_ids.size()) +
                            " requested nodes is in map '" + options_.map_id + "'");
  }

  const auto start = std::chrono::steady_clock::now();
  std::string error;
  const std::optional<cv::Mat> gray = matcher::DecodeQueryImage(query.image, options_.image, &error);
  if (!gray) {
    answer.extract_ms = core::MsSince(start);
    return Fail(answer, "image: " + error);
  }
  const std::optional<core::Camera> camera =
      CameraFromRos(query.camera, static_cast<uint32_t>(gray->cols),
                    static_cast<uint32_t>(gray->rows), &error);
  if (!camera) {
    answer.extract_ms = core::MsSince(start);
    return Fail(answer, error);
  }
  const matcher::QueryFeatures features = matcher::ExtractFeatures(*gray, options_.features);
  answer.extract_ms = core::MsSince(start);

  matcher::PoseEstimatorOptions pose_options = options_.pose;
  if (query.min_inliers > 0) pose_options.min_inliers = static_cast<int>(query.min_inliers);
  const matcher::LocalizationResult result =
      matcher::LocalizeAgainstNodes(matcher_, features, answer.node_ids, *camera, pose_options);
  answer.match_ms = result.match_ms;
  answer.ransac_ms = result.ransac_ms;
  answer.num_matches = static_cast<uint32_t>(result.pose.num_correspondences);
  answer.num_inliers = static_cast<uint32_t>(result.pose.num_inliers);
  if (!result.pose.success) {
    return Fail(answer, result.pose.failure.empty() ? "no pose" : result.pose.failure);
  }
  answer.success = true;
  answer.world_from_camera = result.pose.world_from_camera;
  answer.covariance = result.pose.covariance;
  return answer;
}

void CovarianceToRos(const core::Matrix6d& covariance, double out[36]) {
  const core::Matrix6d ros = core::CovarianceToRosOrder(covariance);
  for (int i = 0; i < 36; ++i) out[i] = ros(i / 6, i % 6);
}

}  // namespace emloc::server
