#include "components/server/match_service.h"

#include <algorithm>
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

bool CheckQueryFeatures(const matcher::QueryFeatures& features, uint32_t width, uint32_t height, size_t max_features,
                        std::string* error) {
  const size_t n = features.keypoints.size();
  if (n == 0) {
    *error = "features: no keypoints";
    return false;
  }
  if (n > max_features) {
    *error = "features: " + std::to_string(n) + " keypoints (at most " + std::to_string(max_features) + ")";
    return false;
  }
  const cv::Mat& d = features.descriptors;
  if (d.type() != CV_8UC1 || d.cols != 128 || d.rows < 0 || static_cast<size_t>(d.rows) != n) {
    *error = "features: descriptors " + std::to_string(d.rows) + " x " + std::to_string(d.cols) +
             (d.type() == CV_8UC1 ? "" : " (not 8-bit)") + " for " + std::to_string(n) +
             " keypoints (need one 128-byte row each)";
    return false;
  }
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector2d& k = features.keypoints[i];
    if (!k.allFinite() || k.x() < 0.0 || k.y() < 0.0 || k.x() > width || k.y() > height) {
      *error = "features: keypoint " + std::to_string(i) + " (" + core::Num(k.x()) + ", " + core::Num(k.y()) +
               ") is not finite or outside the " + std::to_string(width) + "x" + std::to_string(height) + " image";
      return false;
    }
  }
  return true;
}

bool MatchServiceOptions::Check(std::string* error) const {
  if (map_id.empty()) {
    *error = "map_id must not be empty";
    return false;
  }
  return image.Check(error) && features.Check(error) && matcher.Check(error) && pose.Check(error);
}

MatchService::MatchService(const core::Map& map, const MatchServiceOptions& options)
    : options_(options), matcher_(map, options.matcher) {
  std::string error;
  if (!options_.Check(&error)) throw std::invalid_argument("MatchServiceOptions: " + error);
  for (const core::Node& node : map.nodes) node_ids_.insert(node.node_id);
}

MatchService::MatchService(std::unique_ptr<ShardNodeSource> shards, const MatchServiceOptions& options)
    : options_(options),
      shards_(std::move(shards)),
      matcher_(shards_.get(), options.matcher) {  // throws std::invalid_argument for a null source
  std::string error;
  if (!options_.Check(&error)) throw std::invalid_argument("MatchServiceOptions: " + error);
  for (uint32_t id : shards_->reader().NodeIds()) node_ids_.insert(id);
}

std::unique_ptr<MatchService> MatchService::OpenShards(const std::filesystem::path& path,
                                                       const MatchServiceOptions& options, std::string* error) {
  std::unique_ptr<ShardNodeSource> shards = ShardNodeSource::Open(path, error);
  if (!shards) return nullptr;
  return std::make_unique<MatchService>(std::move(shards), options);
}

MatchServiceStats MatchService::stats() const {
  MatchServiceStats s;
  s.requests = requests_;
  s.successes = successes_;
  s.cache_hits = matcher_.counters().cache_hits;
  s.cache_misses = matcher_.counters().cache_misses;
  if (shards_) {
    s.shard_loads = shards_->stats().loads;
    s.shard_failures = shards_->stats().failures;
  }
  return s;
}

MatchAnswer MatchService::Process(const MatchQuery& query) {
  ++requests_;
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

  std::string error;
  std::optional<core::Camera> camera;
  std::optional<matcher::QueryFeatures> extracted;
  if (query.features) {
    // Precomputed: the image size is camera_info's, else the features' own.
    const matcher::QueryFeatures& f = *query.features;
    const auto fw = static_cast<uint32_t>(std::max(f.image_width, 0)), fh = static_cast<uint32_t>(std::max(f.image_height, 0));
    if ((query.camera.width != 0 || query.camera.height != 0) && (fw != 0 || fh != 0) &&
        (query.camera.width != fw || query.camera.height != fh)) {
      return Fail(answer, "camera_info: size " + std::to_string(query.camera.width) + "x" +
                              std::to_string(query.camera.height) + " differs from the features' image " +
                              std::to_string(fw) + "x" + std::to_string(fh));
    }
    const uint32_t width = query.camera.width != 0 ? query.camera.width : fw;
    const uint32_t height = query.camera.height != 0 ? query.camera.height : fh;
    if (width == 0 || height == 0) return Fail(answer, "features: image size unknown (camera_info and features give none)");
    if (!CheckQueryFeatures(f, width, height, static_cast<size_t>(options_.features.max_num_features), &error)) {
      return Fail(answer, error);
    }
    camera = CameraFromRos(query.camera, width, height, &error);
    if (!camera) return Fail(answer, error);
  } else {
    // The camera is checked against the decoded size before the (costly) extraction.
    const auto start = std::chrono::steady_clock::now();
    const std::optional<cv::Mat> gray = matcher::DecodeQueryImage(query.image, options_.image, &error);
    if (!gray) {
      answer.extract_ms = core::MsSince(start);
      return Fail(answer, "image: " + error);
    }
    camera = CameraFromRos(query.camera, static_cast<uint32_t>(gray->cols), static_cast<uint32_t>(gray->rows), &error);
    if (!camera) {
      answer.extract_ms = core::MsSince(start);
      return Fail(answer, error);
    }
    extracted = matcher::ExtractFeatures(*gray, options_.features);
    answer.extract_ms = core::MsSince(start);
  }
  const matcher::QueryFeatures& features = query.features ? *query.features : *extracted;

  matcher::PoseEstimatorOptions pose_options = options_.pose;
  if (query.min_inliers > 0) pose_options.min_inliers = static_cast<int>(query.min_inliers);
  matcher::LocalizationResult result;
  const auto match_start = std::chrono::steady_clock::now();
  try {
    result = matcher::LocalizeAgainstNodes(matcher_, features, answer.node_ids, *camera, pose_options);
  } catch (const matcher::NodeSourceError& e) {
    answer.match_ms = core::MsSince(match_start);
    return Fail(answer, std::string("map: ") + e.what());
  }
  answer.match_ms = result.match_ms;
  answer.ransac_ms = result.ransac_ms;
  answer.num_matches = static_cast<uint32_t>(result.pose.num_correspondences);
  answer.num_inliers = static_cast<uint32_t>(result.pose.num_inliers);
  if (!result.pose.success) {
    return Fail(answer, result.pose.failure.empty() ? "no pose" : result.pose.failure);
  }
  answer.success = true;
  ++successes_;
  answer.world_from_camera = result.pose.world_from_camera;
  answer.covariance = result.pose.covariance;
  return answer;
}

std::optional<matcher::QueryFeatures> MatchService::ExtractFeatures(const std::vector<uint8_t>& image,
                                                                    std::string* error) const {
  // The two steps of Process for a query image, with the same options.
  const std::optional<cv::Mat> gray = matcher::DecodeQueryImage(image, options_.image, error);
  if (!gray) return std::nullopt;
  return matcher::ExtractFeatures(*gray, options_.features);
}

void CovarianceToRos(const core::Matrix6d& covariance, double out[36]) {
  const core::Matrix6d ros = core::CovarianceToRosOrder(covariance);
  for (int i = 0; i < 36; ++i) out[i] = ros(i / 6, i % 6);
}

}  // namespace emloc::server
