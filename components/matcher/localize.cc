#include "emloc/matcher/localize.h"
#include "emloc/core/time.h"

#include <algorithm>
#include <chrono>
#include <numeric>
#include <stdexcept>

namespace emloc::matcher {

namespace {

}  // namespace

LocalizationResult LocalizeAgainstNodes(NodeMatcher& matcher, const QueryFeatures& query,
                                        const std::vector<uint32_t>& node_ids,
                                        const core::Camera& camera,
                                        const PoseEstimatorOptions& options) {
  LocalizationResult result;
  const auto start = std::chrono::steady_clock::now();
  const std::vector<Correspondence> matches = matcher.Match(query, node_ids, &result.match);
  result.match_ms = core::MsSince(start);
  result.pose = EstimatePose(matches, camera, options);
  result.ransac_ms = result.pose.ransac_ms + result.pose.refine_ms;
  return result;
}

LocalizationResult LocalizeGlobal(NodeMatcher& matcher, const QueryFeatures& query,
                                  const core::Camera& camera, const PoseEstimatorOptions& options) {
  LocalizationResult result;
  const auto start = std::chrono::steady_clock::now();
  const std::vector<Correspondence> matches = matcher.MatchGlobal(query, &result.match);
  result.match_ms = core::MsSince(start);
  result.pose = EstimatePose(matches, camera, options);
  result.ransac_ms = result.pose.ransac_ms + result.pose.refine_ms;
  return result;
}

std::vector<uint32_t> AllNodeIds(const core::Map& map) {
  std::vector<uint32_t> ids;
  ids.reserve(map.nodes.size());
  for (const core::Node& n : map.nodes) ids.push_back(n.node_id);
  return ids;
}

std::vector<uint32_t> RandomNodeIds(const core::Map& map, size_t k, std::mt19937_64* rng) {
  if (rng == nullptr) throw std::invalid_argument("RandomNodeIds: rng is null");
  std::vector<uint32_t> ids = AllNodeIds(map);
  if (k >= ids.size()) return ids;
  // Partial Fisher-Yates: the first k entries become a uniform sample without replacement.
  for (size_t i = 0; i < k; ++i) {
    std::uniform_int_distribution<size_t> pick(i, ids.size() - 1);
    std::swap(ids[i], ids[pick(*rng)]);
  }
  ids.resize(k);
  return ids;
}

std::vector<uint32_t> NearestNodeIds(const core::Map& map, const Eigen::Vector3d& position_in_world,
                                     size_t k) {
  std::vector<size_t> order(map.nodes.size());
  std::iota(order.begin(), order.end(), 0);
  std::vector<double> d(map.nodes.size());
  for (size_t i = 0; i < map.nodes.size(); ++i) {
    d[i] = (map.nodes[i].world_from_camera.translation - position_in_world).squaredNorm();
  }
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return d[a] < d[b]; });
  order.resize(std::min(k, order.size()));
  std::vector<uint32_t> ids;
  for (size_t i : order) ids.push_back(map.nodes[i].node_id);
  return ids;
}

}  // namespace emloc::matcher
