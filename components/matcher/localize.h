#pragma once

// One localisation attempt over a chosen set of nodes, and the node-selection baselines that choose
// them. Every strategy goes through the same matcher and pose estimator, so they differ only in the
// node ids: EM-LOC, A2 and A3 pass the nodes their rankings propose; A1 is RandomNodeIds; the
// exhaustive baseline is AllNodeIds (every node) or LocalizeGlobal (one kd-tree over all points).

#include <cstdint>
#include <random>
#include <vector>

#include "emloc/core/camera.h"
#include "emloc/core/map.h"
#include "emloc/matcher/features.h"
#include "emloc/matcher/node_matcher.h"
#include "emloc/matcher/pose_estimator.h"

namespace emloc::matcher {

struct LocalizationResult {
  PoseEstimate pose;    // pose.success: localised
  MatchStats match;
  double match_ms = 0.0;   // matching wall time (index builds + searches)
  double ransac_ms = 0.0;  // RANSAC + refinement + covariance
};

// Matches `query` against `node_ids` and estimates the pose with the map camera `camera`.
// Throws std::invalid_argument for unknown node ids or invalid options.
LocalizationResult LocalizeAgainstNodes(NodeMatcher& matcher, const QueryFeatures& query,
                                        const std::vector<uint32_t>& node_ids,
                                        const core::Camera& camera,
                                        const PoseEstimatorOptions& options);

// The same against one global index of every map point.
LocalizationResult LocalizeGlobal(NodeMatcher& matcher, const QueryFeatures& query,
                                  const core::Camera& camera, const PoseEstimatorOptions& options);

// Every node id of the map, in map order (the exhaustive baseline).
std::vector<uint32_t> AllNodeIds(const core::Map& map);

// A1: k distinct node ids drawn uniformly (all of them when k >= the node count).
std::vector<uint32_t> RandomNodeIds(const core::Map& map, size_t k, std::mt19937_64* rng);

// The k nodes whose camera centres are nearest `position_in_world` (for evaluation with a known
// position; ties by map order).
std::vector<uint32_t> NearestNodeIds(const core::Map& map, const Eigen::Vector3d& position_in_world,
                                     size_t k);

}  // namespace emloc::matcher
