#pragma once

// 2D-3D matching of a query image's SIFT descriptors against the points visible from chosen map
// nodes (paper: "Pose Estimation using 3D features"). Each node gets a FLANN kd-tree over its
// visible points' descriptors, built when the node is first asked for and kept in an LRU cache
// bounded in bytes; Lowe's ratio test filters the two nearest neighbours; correspondences are
// pooled over the nodes and deduplicated by point id and by query keypoint (the closest match is
// kept in both cases). The exhaustive
// baseline is either every node through the same path or one global kd-tree over all points.
//
// The matcher borrows the map (it must outlive the matcher) and is not thread-safe (the cache).

#include <cstdint>
#include <list>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include <Eigen/Core>

#include "components/core/map.h"
#include "components/matcher/features.h"

namespace cv::flann {
class Index;
}

namespace emloc::matcher {

struct NodeMatcherOptions {
  // Lowe's ratio test: accept when distance(1st) < ratio * distance(2nd) (L2 distances).
  double ratio = 0.8;
  // Randomised kd-trees per index (FLANN KDTreeIndexParams).
  int kdtree_trees = 4;
  // Leaves visited per search (FLANN SearchParams checks); more is slower and more exact.
  int checks = 64;
  // Memory bound of the per-node index cache (bytes); least recently used nodes are evicted.
  uint64_t cache_bytes = 512ull << 20;

  bool Check(std::string* error) const;
};

struct Correspondence {
  Eigen::Vector2d point_in_image = Eigen::Vector2d::Zero();  // pixels, COLMAP convention
  Eigen::Vector3d point_in_world = Eigen::Vector3d::Zero();  // map units
  uint32_t point_id = 0;
  uint32_t keypoint_index = 0;  // row in QueryFeatures
  float distance = 0.0f;        // L2 descriptor distance
};

struct MatchStats {
  size_t nodes = 0;            // nodes matched against
  size_t points_searched = 0;  // sum of the nodes' visible points (with repetitions)
  size_t ratio_accepted = 0;   // matches passing the ratio test, before deduplication
  size_t correspondences = 0;  // after deduplication by point id and keypoint
  size_t cache_hits = 0;
  size_t cache_misses = 0;     // indices built
  double build_ms = 0.0;       // building indices (cache misses)
  double search_ms = 0.0;      // kd-tree searches and the ratio test
};

class NodeMatcher {
 public:
  // Throws std::invalid_argument when the options fail Check().
  NodeMatcher(const core::Map& map, const NodeMatcherOptions& options);
  ~NodeMatcher();
  NodeMatcher(const NodeMatcher&) = delete;
  NodeMatcher& operator=(const NodeMatcher&) = delete;

  // Matches against the visible points of each node in `node_ids` (duplicates ignored); at most
  // one correspondence per point and per query keypoint. Throws
  // std::invalid_argument for a node id the map does not have.
  std::vector<Correspondence> Match(const QueryFeatures& query, const std::vector<uint32_t>& node_ids,
                                    MatchStats* stats = nullptr);
  // Matches against one kd-tree over every point of the map (built on first use, outside the
  // cache bound).
  std::vector<Correspondence> MatchGlobal(const QueryFeatures& query, MatchStats* stats = nullptr);

  uint64_t cached_bytes() const { return cached_bytes_; }
  size_t cached_nodes() const { return cache_.size(); }

 private:
  struct Index;
  std::shared_ptr<Index> BuildIndex(const std::vector<uint32_t>& point_ids) const;
  std::shared_ptr<Index> NodeIndex(uint32_t node_id, MatchStats* stats);
  void Search(const QueryFeatures& query, const Index& index,
              std::unordered_map<uint32_t, Correspondence>* best, MatchStats* stats) const;

  const core::Map& map_;
  NodeMatcherOptions options_;
  std::unordered_map<uint32_t, size_t> node_position_;   // node id -> index in map_.nodes
  std::unordered_map<uint32_t, size_t> point_position_;  // point id -> index in map_.points
  // LRU: front = most recently used.
  std::list<uint32_t> lru_;
  struct CacheEntry {
    std::shared_ptr<Index> index;
    std::list<uint32_t>::iterator position;
  };
  std::unordered_map<uint32_t, CacheEntry> cache_;
  uint64_t cached_bytes_ = 0;
  std::shared_ptr<Index> global_;
};

}  // namespace emloc::matcher
