#include "components/matcher/node_matcher.h"
#include "components/core/time.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include <opencv2/flann.hpp>

namespace emloc::matcher {

struct NodeMatcher::Index {
  std::vector<uint32_t> point_ids;               // row -> point id
  std::vector<Eigen::Vector3d> points_in_world;  // row -> position (empty over a map in memory: read there)
  cv::Mat descriptors;                           // rows x 128 float (FLANN keeps a pointer to it)
  std::unique_ptr<cv::flann::Index> kdtree;
  uint64_t bytes = 0;  // estimate: descriptors, ids, positions and the trees' node arrays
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

MapNodeSource::MapNodeSource(const core::Map& map) : map_(map) {
  for (size_t i = 0; i < map.nodes.size(); ++i) node_position_[map.nodes[i].node_id] = i;
  for (size_t i = 0; i < map.points.size(); ++i) point_position_[map.points[i].point_id] = i;
}

bool MapNodeSource::VisitPoints(uint32_t node_id, const PointsVisitor& visit, std::string* error) {
  const auto node = node_position_.find(node_id);
  if (node == node_position_.end()) {
    if (error) *error = "node " + std::to_string(node_id) + " is not in the map";
    return false;
  }
  const std::vector<uint32_t>& ids = map_.nodes[node->second].visible_point_ids;
  std::vector<const core::Point*> points;
  points.reserve(ids.size());
  for (uint32_t id : ids) {
    const auto it = point_position_.find(id);
    if (it != point_position_.end()) points.push_back(&map_.points[it->second]);
  }
  visit(points);
  return true;
}

const core::Point* MapNodeSource::FindPoint(uint32_t point_id) const {
  const auto it = point_position_.find(point_id);
  return it == point_position_.end() ? nullptr : &map_.points[it->second];
}

NodeMatcher::NodeMatcher(const core::Map& map, const NodeMatcherOptions& options)
    : map_(&map), map_source_(std::make_unique<MapNodeSource>(map)), source_(map_source_.get()), options_(options) {
  std::string why;
  if (!options.Check(&why)) throw std::invalid_argument("NodeMatcherOptions: " + why);
}

NodeMatcher::NodeMatcher(NodeSource* source, const NodeMatcherOptions& options)
    : source_(source), options_(options) {
  if (source == nullptr) throw std::invalid_argument("NodeMatcher: no node source");
  std::string why;
  if (!options.Check(&why)) throw std::invalid_argument("NodeMatcherOptions: " + why);
}

NodeMatcher::~NodeMatcher() = default;

std::shared_ptr<NodeMatcher::Index> NodeMatcher::BuildIndex(const std::vector<const core::Point*>& points,
                                                            bool with_positions) const {
  auto index = std::make_shared<Index>();
  const int row = static_cast<int>(points.size());
  index->point_ids.reserve(points.size());
  if (with_positions) index->points_in_world.reserve(points.size());
  index->descriptors.create(row, 128, CV_32F);
  for (int r = 0; r < row; ++r) {
    const core::Point& p = *points[static_cast<size_t>(r)];
    float* out = index->descriptors.ptr<float>(r);
    for (size_t k = 0; k < core::kSiftDescriptorSize; ++k) out[k] = p.descriptor[k];
    index->point_ids.push_back(p.point_id);
    if (with_positions) index->points_in_world.push_back(p.point_in_world);
  }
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
                 uint64_t(index->points_in_world.size()) * sizeof(Eigen::Vector3d) +
                 uint64_t(row) * options_.kdtree_trees * 32 + 256;
  return index;
}

std::shared_ptr<NodeMatcher::Index> NodeMatcher::NodeIndex(uint32_t node_id, MatchStats* stats) {
  const auto cached = cache_.find(node_id);
  if (cached != cache_.end()) {
    lru_.splice(lru_.begin(), lru_, cached->second.position);
    ++stats->cache_hits;
    ++counters_.cache_hits;
    return cached->second.index;
  }
  if (!source_->HasNode(node_id)) {
    throw std::invalid_argument("NodeMatcher: node " + std::to_string(node_id) +
                                " is not in the map");
  }
  const auto start = std::chrono::steady_clock::now();
  std::shared_ptr<Index> index;
  double load_ms = 0.0;
  std::string error;
  const bool read = source_->VisitPoints(
      node_id,
      [&](const std::vector<const core::Point*>& points) {
        load_ms = core::MsSince(start);
        index = BuildIndex(points, map_ == nullptr);
      },
      &error);
  if (!read || !index) {
    ++counters_.load_failures;
    throw NodeSourceError(read ? "node " + std::to_string(node_id) + ": the source gave no points" : error);
  }
  stats->load_ms += load_ms;
  stats->build_ms += core::MsSince(start);
  ++stats->cache_misses;
  ++counters_.cache_misses;
  lru_.push_front(node_id);
  cache_[node_id] = CacheEntry{index, lru_.begin()};
  cached_bytes_ += index->bytes;
  // Evict the least recently used nodes, never the one just built (the caller holds it anyway).
  const auto over = [&] {
    return cached_bytes_ > options_.cache_bytes || (options_.cache_nodes > 0 && lru_.size() > options_.cache_nodes);
  };
  while (over() && lru_.size() > 1) {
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
    c.point_in_world = index.points_in_world.empty() ? map_source_->FindPoint(point_id)->point_in_world
                                                     : index.points_in_world[static_cast<size_t>(first)];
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
  if (map_ == nullptr) throw std::logic_error("NodeMatcher::MatchGlobal needs the map in memory");
  if (!global_) {
    const auto start = std::chrono::steady_clock::now();
    std::vector<const core::Point*> points;
    points.reserve(map_->points.size());
    for (const core::Point& p : map_->points) points.push_back(&p);
    global_ = BuildIndex(points, false);
    s->build_ms += core::MsSince(start);
    ++s->cache_misses;
  } else {
    ++s->cache_hits;
  }
  s->nodes = map_->nodes.size();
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
