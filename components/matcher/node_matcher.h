#pragma once

// 2D-3D matching of a query image's SIFT descriptors against the points visible from chosen map
// nodes (paper: "Pose Estimation using 3D features"). Each node gets a FLANN kd-tree over its
// visible points' descriptors, built when the node is first asked for and kept in an LRU cache
// bounded in bytes; Lowe's ratio test filters the two nearest neighbours; correspondences are
// pooled over the nodes and deduplicated by point id and by query keypoint (the closest match is
// kept in both cases). The exhaustive
// baseline is either every node through the same path or one global kd-tree over all points.
//
// A node's points come from a NodeSource: the map in memory (MapNodeSource, what the constructor
// taking a core::Map uses), or a source that reads them on demand (server::ShardNodeSource: the
// node shards of a map file), so a device-scale server never holds the whole visual map. The
// index of a node is built from the same points in the same order either way, so the matches do
// not depend on the source. A cached index holds everything matching needs (descriptors, point
// ids and positions); the source is only asked again after the node was evicted.
//
// The matcher borrows the map or the source (it must outlive the matcher) and is not thread-safe
// (the cache).

#include <cstdint>
#include <functional>
#include <list>
#include <memory>
#include <stdexcept>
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
  // Also at most this many nodes in the cache (0: no bound but the bytes). A matcher over map
  // shards bounds its cache in nodes, as a device that fetches shards does.
  uint32_t cache_nodes = 0;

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
  size_t cache_misses = 0;     // indices built (each reads its node from the source)
  double load_ms = 0.0;        // reading the missed nodes' points from the source
  double build_ms = 0.0;       // building indices (cache misses), load_ms included
  double search_ms = 0.0;      // kd-tree searches and the ratio test
};

// Counts over a matcher's life (every Match / MatchGlobal call, failed ones included).
struct NodeMatcherCounters {
  uint64_t cache_hits = 0;
  uint64_t cache_misses = 0;   // nodes read from the source and indexed
  uint64_t load_failures = 0;  // nodes the source could not give (nothing cached)
};

// Where a NodeMatcher reads a node's visible points.
class NodeSource {
 public:
  virtual ~NodeSource() = default;
  virtual bool HasNode(uint32_t node_id) const = 0;
  // The visible points of node `node_id`, in its visible_point_ids order, all at once (so the
  // index is sized once): calls `visit` one time; the points are valid during the call only.
  // False with a one-line *error (and no call) when they cannot be read (an unreadable or corrupt
  // file).
  using PointsVisitor = std::function<void(const std::vector<const core::Point*>&)>;
  virtual bool VisitPoints(uint32_t node_id, const PointsVisitor& visit, std::string* error) = 0;
};

// The map in memory. Borrows the map (it must outlive the source).
class MapNodeSource : public NodeSource {
 public:
  explicit MapNodeSource(const core::Map& map);
  bool HasNode(uint32_t node_id) const override { return node_position_.count(node_id) > 0; }
  // Visible point ids the map does not have are skipped (a validated map has none).
  bool VisitPoints(uint32_t node_id, const PointsVisitor& visit, std::string* error) override;
  // The map's point `point_id`, nullptr when absent.
  const core::Point* FindPoint(uint32_t point_id) const;

 private:
  const core::Map& map_;
  std::unordered_map<uint32_t, size_t> node_position_;   // node id -> index in map_.nodes
  std::unordered_map<uint32_t, size_t> point_position_;  // point id -> index in map_.points
};

// A NodeSource failed to give a node's points (NodeSource::VisitPoints returned false); what()
// is its one-line error.
class NodeSourceError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class NodeMatcher {
 public:
  // Over the map in memory (a MapNodeSource). Throws std::invalid_argument when the options fail
  // Check().
  NodeMatcher(const core::Map& map, const NodeMatcherOptions& options);
  // Over `source` (borrowed; not null). MatchGlobal is not available (it needs every point).
  NodeMatcher(NodeSource* source, const NodeMatcherOptions& options);
  ~NodeMatcher();
  NodeMatcher(const NodeMatcher&) = delete;
  NodeMatcher& operator=(const NodeMatcher&) = delete;

  // Matches against the visible points of each node in `node_ids` (duplicates ignored); at most
  // one correspondence per point and per query keypoint. Throws
  // std::invalid_argument for a node id the source does not have, NodeSourceError when the source
  // cannot give a node's points.
  std::vector<Correspondence> Match(const QueryFeatures& query, const std::vector<uint32_t>& node_ids,
                                    MatchStats* stats = nullptr);
  // Matches against one kd-tree over every point of the map (built on first use, outside the
  // cache bound). Throws std::logic_error for a matcher over a NodeSource.
  std::vector<Correspondence> MatchGlobal(const QueryFeatures& query, MatchStats* stats = nullptr);

  uint64_t cached_bytes() const { return cached_bytes_; }
  size_t cached_nodes() const { return cache_.size(); }
  const NodeMatcherCounters& counters() const { return counters_; }

 private:
  struct Index;
  // An index over `points` (positions kept when `with_positions`; over a map in memory they are
  // read from the map): descriptors, kd-trees seeded by the point ids, byte estimate.
  std::shared_ptr<Index> BuildIndex(const std::vector<const core::Point*>& points, bool with_positions) const;
  std::shared_ptr<Index> NodeIndex(uint32_t node_id, MatchStats* stats);
  void Search(const QueryFeatures& query, const Index& index,
              std::unordered_map<uint32_t, Correspondence>* best, MatchStats* stats) const;

  const core::Map* map_ = nullptr;             // the in-memory map (MatchGlobal), or none
  std::unique_ptr<MapNodeSource> map_source_;  // its source
  NodeSource* source_ = nullptr;
  NodeMatcherOptions options_;
  NodeMatcherCounters counters_;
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
