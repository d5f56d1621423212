#pragma once

// One match request end to end, without DDS: decode the query image (guarded), build the query
// camera from ROS CameraInfo conventions, extract SIFT, match against the requested map nodes and
// estimate the pose (components/matcher). A query may carry precomputed features instead of an
// image (MatchQuery::features: an offline replay with simulated keypoints, or a caller that sends
// one image many times and extracted it once with ExtractFeatures); then decoding and extraction
// are skipped and the service only matches and solves. The pose_matcher component converts DDS samples to
// MatchQuery and MatchAnswer to MatchResult; everything that can go wrong with a request's
// contents comes back as success = false with a one-line `failure`, never as an exception.
//
// Request rules (documented in components/server/README.md):
//  - map_id empty or equal to the served map's id; otherwise rejected;
//  - node ids the map does not have are skipped (named in the debug log); when none is left the
//    request fails ("none of the N requested nodes is in map ...");
//  - an empty node list is rejected (there is no global fallback; the DDS validator already
//    drops such samples);
//  - camera: fx, fy > 0 and finite; distortion "" / plumb_bob (k3 must be 0: the camera models
//    of core::Camera have no k3) / the others only when all coefficients are 0;
//    a non-zero camera_info width/height must equal the decoded image size;
//  - precomputed features: as many keypoints as descriptor rows, descriptors N x 128 CV_8U, at
//    least one and at most features.max_num_features (what the service itself would extract),
//    keypoints finite and inside the image ([0, width] x [0, height], COLMAP pixel convention);
//    the image size is camera_info's, else the features' own (both zero: rejected; both set and
//    different: rejected).
//
// Node sources: the whole map in memory (borrowed, const, must outlive the service), or a map
// file's node shards read on demand (ShardNodeSource, owned): the file's header and index are
// read when the service is made, a node's points when a request first names it, into the
// NodeMatcher's LRU cache of per-node indices (options.matcher.cache_nodes, cache_bytes). Both
// give the same answers to the same requests (the same points in the same order per node, the
// same matching and deduplication); in shard mode a shard that cannot be read fails the request
// ("map: node 12: <the reader's error>"), and the next request naming it tries again.
//
// Threading: a MatchService owns a NodeMatcher (its index cache) and is not thread-safe; use one
// per worker thread.

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <optional>
#include <unordered_set>
#include <vector>

#include "components/core/camera.h"
#include "components/core/geometry.h"
#include "components/core/map.h"
#include "components/matcher/features.h"
#include "components/matcher/image_input.h"
#include "components/matcher/node_matcher.h"
#include "components/matcher/pose_estimator.h"
#include "components/server/shard_node_source.h"

namespace emloc::server {

// The fields of a sensor_msgs/CameraInfo the matcher uses (components/core/camera.h).
using core::RosCamera;

// A core::Camera (COLMAP conventions: pixel centre at (0.5, 0.5)) for `ros` and an image of
// width x height: PINHOLE, or OPENCV for plumb_bob with non-zero k1, k2, p1, p2. nullopt with a
// one-line *error for anything unusable.
std::optional<core::Camera> CameraFromRos(const RosCamera& ros, uint32_t image_width,
                                          uint32_t image_height, std::string* error);

struct MatchQuery {
  std::string device_id;
  uint64_t request_id = 0;
  std::string map_id;
  std::vector<uint32_t> node_ids;
  std::vector<uint8_t> image;  // JPEG or PNG bytes (unused when `features` is set)
  // Precomputed query features (matcher/features.h: keypoints in original image pixels, COLMAP
  // convention; descriptors in the extractor's RootSIFT uint8 convention). Set: no decoding, no
  // extraction (extract_ms = 0).
  std::optional<matcher::QueryFeatures> features;
  RosCamera camera;
  uint32_t min_inliers = 0;    // 0: the service's default
};

struct MatchAnswer {
  bool success = false;
  std::string failure;                // empty on success
  std::vector<uint32_t> node_ids;     // the nodes matched against (requested and in the map)
  uint32_t num_matches = 0;           // 2D-3D correspondences after deduplication
  uint32_t num_inliers = 0;
  core::Rigid3d world_from_camera;    // meaningful when success
  core::Matrix6d covariance = core::Matrix6d::Zero();  // rotation xyz [rad], centre xyz (pose_estimator.h)
  double extract_ms = 0.0;            // decode + SIFT (0 for precomputed features)
  double match_ms = 0.0;              // matching, including index builds (shard mode: and shard reads)
  double ransac_ms = 0.0;
};

// Counts over a service's life.
struct MatchServiceStats {
  uint64_t requests = 0;       // Process calls
  uint64_t successes = 0;
  uint64_t cache_hits = 0;     // requested nodes whose index was cached
  uint64_t cache_misses = 0;   // indices built (shard mode: one shard read each)
  uint64_t shard_loads = 0;    // shards read (0 in memory)
  uint64_t shard_failures = 0; // shards that could not be read (each failed its request)
};

struct MatchServiceOptions {
  // Id of the served map; requests naming another map are rejected.
  std::string map_id;
  // Query image guards (size, format, contrast).
  matcher::ImageInputOptions image;
  // SIFT on the query (max_num_features is the component's `max_features`).
  matcher::FeatureExtractorOptions features;
  // Ratio test, kd-trees, index cache.
  matcher::NodeMatcherOptions matcher;
  // RANSAC and the success rule; pose.min_inliers is the default for requests that carry 0.
  matcher::PoseEstimatorOptions pose;

  bool Check(std::string* error) const;
};

class MatchService {
 public:
  // Over the map in memory (borrowed). Throws std::invalid_argument when the options fail Check().
  MatchService(const core::Map& map, const MatchServiceOptions& options);
  // Over a map file's node shards (`shards` is owned; not null). Throws std::invalid_argument when
  // the options fail Check().
  MatchService(std::unique_ptr<ShardNodeSource> shards, const MatchServiceOptions& options);
  // Shard mode on the file at `path`: nullptr with a one-line *error when it cannot be opened.
  static std::unique_ptr<MatchService> OpenShards(const std::filesystem::path& path,
                                                  const MatchServiceOptions& options, std::string* error);

  // Never throws on request contents.
  MatchAnswer Process(const MatchQuery& query);

  // Decodes `image` (options.image guards) and extracts its features (options.features), exactly
  // as Process does for a query image. nullopt with a one-line *error for an unusable image.
  std::optional<matcher::QueryFeatures> ExtractFeatures(const std::vector<uint8_t>& image, std::string* error) const;

  const matcher::NodeMatcher& node_matcher() const { return matcher_; }
  MatchServiceStats stats() const;
  bool shard_mode() const { return shards_ != nullptr; }
  size_t num_nodes() const { return node_ids_.size(); }

 private:
  MatchServiceOptions options_;
  std::unique_ptr<ShardNodeSource> shards_;  // shard mode; before matcher_, which borrows it
  matcher::NodeMatcher matcher_;
  std::unordered_set<uint32_t> node_ids_;  // of the map
  uint64_t requests_ = 0, successes_ = 0;
};

// Precomputed query features as Process accepts them (the rules above) for an image of width x
// height (both > 0) and at most max_features features. False with a one-line *error otherwise.
bool CheckQueryFeatures(const matcher::QueryFeatures& features, uint32_t width, uint32_t height, size_t max_features,
                        std::string* error);

// A 6x6 covariance in pose_estimator order (rotation, centre) reordered to ROS's
// PoseWithCovariance order (position x y z, rotation x y z), row-major, 36 values.
void CovarianceToRos(const core::Matrix6d& covariance, double out[36]);

}  // namespace emloc::server
