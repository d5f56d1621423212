#include "components/matcher/node_matcher.h"
#include "components/core/time.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include <opencv2/flann.hpp>

namespace emloc::matcher {

namespace {

}  // namespace

struct NodeMatcher::Index {
  std::vector<uint32_t> point_ids;  // row -> point id
  cv::Mat descriptors;              // rows x 128 float (FLANN keeps a pointer to it)
  std::unique_ptr<cv::flann::Index> kdtree;
  uint64_t bytes = 0;               // estimate: descriptors, ids and the trees' node arrays
};

bool NodeMatcherOptions::Check(std::string* error) const {
  auto fail = [&](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (!(ratio > 0.0 && ratio <= 1.0)) return fail("ratio must be in (0, 1]");
  if (kdtree_trees < 1) return fail("kdtree_trees must be >= 1");
  if (checks < 1) return fail("checks must be >= 1");
  if (cache_bytes < 1) return fail("cache_bytes must be >= 1");
  return true;
}

NodeMatcher::NodeMatcher(const core::Map& map, const NodeMatcherOptions& options)
    : map_(map), options_(options) {
  std::string why;
  if (!options.Check(&why)) throw std::invalid_argument("NodeMatcherOptions: " + why);
  for (size_t i = 0; i < map.nodes.size(); ++i) node_position_[map.nodes[i].node_id] = i;
  for (size_t i = 0; i < map.points.size(); ++i) point_position_[map.points[i].point_id] = i;
}

NodeMatcher::~NodeMatcher() = default;

std::shared_ptr<NodeMatcher::Index> NodeMatcher::BuildIndex(
    const std::vector<uint32_t>& point_ids) const {
  auto index = std::make_shared<Index>();
  index->point_ids.reserve(point_ids.size());
  index->descriptors.create(static_cast<int>(point_ids.size()), 128, CV_32F);
  int row = 0;
  for (uint32_t id : point_ids) {
    const auto it = point_position_.find(id);
    if (it == point_position_.end()) continue;  // a validated map has none
    const core::SiftDescriptor& d = map_.points[it->second].descriptor;
    float* out = index->descriptors.ptr<float>(row++);
    for (size_t k = 0; k < core::kSiftDescriptorSize; ++k) out[k] = d[k];
    index->point_ids.push_back(id);
  }
  index->descriptors = index->descriptors.rowRange(0, row);
  if (row >= 2) {
    // The randomised kd-trees draw from the thread's cv::theRNG(): seeded from the points, so a
    // node's index (and every match against it) is the same in any process and after any other
    // use of that generator; the caller's generator state is restored.
    uint64_t seed = 1469598103934665603ull;  // FNV-1a over the point ids
    for (uint32_t id : index->point_ids) seed = (seed ^ id) * 1099511628211ull;
    const cv::RNG caller_rng = cv::theRNG();
    cv::theRNG() = cv::RNG(seed);
    index->kdtree = std::make_unique<cv::flann::Index>(
        index->descriptors, cv::flann::KDTreeIndexParams(options_.kdtree_trees),
        cvflann::FLANN_DIST_L2);
    cv::theRNG() = caller_rng;
  }
  index->bytes = uint64_t(row) * (128 * sizeof(float) + sizeof(uint32_t)) +
                 uint64_t(row) * options_.kdtree_trees * 32 + 256;
  return index;
}

std::shared_ptr<NodeMatcher::Index> NodeMatcher::NodeIndex(uint32_t node_id, MatchStats* stats) {
  const auto cached = cache_.find(node_id);
  if (cached != cache_.end()) {
    lru_.splice(lru_.begin(), lru_, cached->second.position);
    ++stats->cache_hits;
    return cached->second.index;
  }
  const auto node = node_position_.find(node_id);
  if (node == node_position_.end()) {
    throw std::invalid_argument("NodeMatcher: node " + std::to_string(node_id) +
                                " is not in the map");
  }
  const auto start = std::chrono::steady_clock::now();
  std::shared_ptr<Index> index = BuildIndex(map_.nodes[node->second].visible_point_ids);
  stats->build_ms += core::MsSince(start);
  ++stats->cache_misses;
  lru_.push_front(node_id);
  cache_[node_id] = CacheEntry{index, lru_.begin()};
  cached_bytes_ += index->bytes;
  // Evict the least recently used nodes, never the one just built (the caller holds it anyway).
  while (cached_bytes_ > options_.cache_bytes && lru_.size() > 1) {
    const uint32_t victim = lru_.back();
    lru_.pop_back();
    cached_bytes_ -= cache_[victim].index->bytes;
    cache_.erase(victim);
  }
  return index;
}

void NodeMatcher::Search(const QueryFeatures& query, const Index& index,
                         std::unordered_map<uint32_t, Correspondence>* best,
                         MatchStats* stats) const {
  if (!index.kdtree || query.descriptors.rows == 0) return;
  const auto start = std::chrono::steady_clock::now();
  cv::Mat query_float;
  query.descriptors.convertTo(query_float, CV_32F);
  cv::Mat indices(query_float.rows, 2, CV_32S);
  cv::Mat dists(query_float.rows, 2, CV_32F);
  index.kdtree->knnSearch(query_float, indices, dists, 2, cv::flann::SearchParams(options_.checks));
  const float ratio2 = static_cast<float>(options_.ratio * options_.ratio);  // FLANN: squared L2
  for (int i = 0; i < query_float.rows; ++i) {
    const int first = indices.at<int>(i, 0);
    const int second = indices.at<int>(i, 1);
    if (first < 0 || second < 0) continue;
    const float d1 = dists.at<float>(i, 0);
    const float d2 = dists.at<float>(i, 1);
    if (!(d1 < ratio2 * d2)) continue;
    ++stats->ratio_accepted;
    const uint32_t point_id = index.point_ids[first];
    const float distance = std::sqrt(d1);
    auto [it, inserted] = best->try_emplace(point_id);
    if (!inserted && it->second.distance <= distance) continue;
    Correspondence& c = it->second;
    c.point_id = point_id;
    c.keypoint_index = static_cast<uint32_t>(i);
    c.point_in_image = query.keypoints[i];
    c.point_in_world = map_.points[point_position_.at(point_id)].point_in_world;
    c.distance = distance;
  }
  stats->points_searched += index.point_ids.size();
  stats->search_ms += core::MsSince(start);
}

std::vector<Correspondence> NodeMatcher::Match(const QueryFeatures& query,
                                               const std::vector<uint32_t>& node_ids,
                                               MatchStats* stats) {
  MatchStats local;
  MatchStats* s = stats ? stats : &local;
  *s = MatchStats{};
  std::unordered_map<uint32_t, Correspondence> best;
  std::unordered_map<uint32_t, bool> seen;
  for (uint32_t node_id : node_ids) {
    if (!seen.emplace(node_id, true).second) continue;
    const std::shared_ptr<Index> index = NodeIndex(node_id, s);
    ++s->nodes;
    Search(query, *index, &best, s);
  }
  // A keypoint images one point: over several nodes it may have passed the ratio test against a
  // different point in each (a small node index has no close second neighbour), so keep only its
  // closest point. Without this, pooling over many nodes buries the right matches in outliers.
  std::unordered_map<uint32_t, const Correspondence*> per_keypoint;
  for (const auto& [id, c] : best) {
    auto [it, inserted] = per_keypoint.try_emplace(c.keypoint_index, &c);
    if (!inserted && c.distance < it->second->distance) it->second = &c;
  }
  std::vector<Correspondence> out;
  out.reserve(per_keypoint.size());
  for (const auto& [k, c] : per_keypoint) out.push_back(*c);
  std::sort(out.begin(), out.end(),
            [](const Correspondence& a, const Correspondence& b) { return a.point_id < b.point_id; });
  s->correspondences = out.size();
  return out;
}

std::vector<Correspondence> NodeMatcher::MatchGlobal(const QueryFeatures& query, MatchStats* stats) {
  MatchStats local;
  MatchStats* s = stats ? stats : &local;
  *s = MatchStats{};
  if (!global_) {
    const auto start = std::chrono::steady_clock::now();
    std::vector<uint32_t> ids;
    ids.reserve(map_.points.size());
    for (const core::Point& p : map_.points) ids.push_back(p.point_id);
    global_ = BuildIndex(ids);
    s->build_ms += core::MsSince(start);
    ++s->cache_misses;
  } else {
    ++s->cache_hits;
  }
  s->nodes = map_.nodes.size();
  std::unordered_map<uint32_t, Correspondence> best;
  Search(query, *global_, &best, s);
  std::vector<Correspondence> out;
  out.reserve(best.size());
  for (auto& [id, c] : best) out.push_back(c);
  std::sort(out.begin(), out.end(),
            [](const Correspondence& a, const Correspondence& b) { return a.point_id < b.point_id; });
  s->correspondences = out.size();
  return out;
}

}  // namespace emloc::matcher
