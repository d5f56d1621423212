#include "emloc/matcher/node_matcher.h"

#include <random>
#include <set>

#include <gtest/gtest.h>

#include "emloc/core/synthetic_map.h"
#include "emloc/matcher/localize.h"
#include "tests/testing/test_env.h"

namespace emloc::matcher {
namespace {

core::Map SmallMap() {
  core::SyntheticMapOptions options;
  options.num_nodes = 12;
  options.num_points = 3000;
  options.with_fingerprints = false;
  return core::MakeSyntheticMap(options);
}

// A query seen from `node`'s pose: its visible points projected (0.5 px noise) with descriptors
// perturbed by +-6 per byte, plus 300 random distractor features.
QueryFeatures QueryFromNode(const core::Map& map, const core::Node& node, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> jitter(-6, 6), byte(0, 80);
  std::normal_distribution<double> noise(0.0, 0.5);
  const core::Camera& camera = map.cameras.front();
  const core::Rigid3d camera_from_world = node.world_from_camera.Inverse();
  QueryFeatures q;
  std::vector<core::SiftDescriptor> rows;
  for (uint32_t id : node.visible_point_ids) {
    const core::Point* p = map.FindPoint(id);
    const auto pixel = camera.ImgFromCam(camera_from_world * p->point_in_world);
    if (!pixel) continue;
    q.keypoints.push_back(*pixel + Eigen::Vector2d(noise(rng), noise(rng)));
    core::SiftDescriptor d = p->descriptor;
    for (uint8_t& v : d) v = static_cast<uint8_t>(std::clamp(int{v} + jitter(rng), 0, 255));
    rows.push_back(d);
  }
  for (int i = 0; i < 300; ++i) {
    q.keypoints.emplace_back(640.0 * (rng() % 1000) / 1000.0, 480.0 * (rng() % 1000) / 1000.0);
    core::SiftDescriptor d;
    for (uint8_t& v : d) v = static_cast<uint8_t>(byte(rng));
    rows.push_back(d);
  }
  q.descriptors.create(static_cast<int>(rows.size()), 128, CV_8U);
  for (size_t i = 0; i < rows.size(); ++i) {
    std::copy(rows[i].begin(), rows[i].end(), q.descriptors.ptr<uint8_t>(static_cast<int>(i)));
  }
  q.image_width = 640;
  q.image_height = 480;
  return q;
}

TEST(NodeMatcherTest, MatchesTheRightPointsAndLocalises) {
  const core::Map map = SmallMap();
  const core::Node& node = map.nodes[5];
  ASSERT_GT(node.visible_point_ids.size(), 50u);
  const QueryFeatures query = QueryFromNode(map, node, ::emloc::testing::kRandomSeed);
  NodeMatcher matcher(map, {});
  MatchStats stats;
  const std::vector<Correspondence> matches = matcher.Match(query, {node.node_id}, &stats);
  EXPECT_EQ(stats.nodes, 1u);
  EXPECT_EQ(stats.cache_misses, 1u);
  const std::set<uint32_t> visible(node.visible_point_ids.begin(), node.visible_point_ids.end());
  size_t right = 0;
  for (const Correspondence& c : matches) {
    EXPECT_TRUE(visible.count(c.point_id));
    // Keypoint i < visible count was generated from visible point i.
    if (c.keypoint_index < node.visible_point_ids.size() &&
        node.visible_point_ids[c.keypoint_index] == c.point_id) {
      ++right;
    }
  }
  EXPECT_GT(right, 0.9 * node.visible_point_ids.size());
  EXPECT_LT(matches.size() - right, 0.05 * matches.size() + 3);

  const LocalizationResult result =
      LocalizeAgainstNodes(matcher, query, {node.node_id}, map.cameras.front(), {});
  ASSERT_TRUE(result.pose.success) << result.pose.failure;
  EXPECT_TRUE(core::ApproxEqual(result.pose.world_from_camera, node.world_from_camera,
                                0.5 * M_PI / 180.0, 0.05));
  EXPECT_EQ(result.match.cache_hits, 1u);  // the second call reused the index

  const LocalizationResult global = LocalizeGlobal(matcher, query, map.cameras.front(), {});
  ASSERT_TRUE(global.pose.success) << global.pose.failure;
  EXPECT_TRUE(core::ApproxEqual(global.pose.world_from_camera, node.world_from_camera,
                                0.5 * M_PI / 180.0, 0.05));
}

TEST(NodeMatcherTest, PoolsOverNodesAndDeduplicatesPointIds) {
  const core::Map map = SmallMap();
  const QueryFeatures query = QueryFromNode(map, map.nodes[5], 7);
  NodeMatcher matcher(map, {});
  MatchStats one, three;
  const auto a = matcher.Match(query, {map.nodes[5].node_id}, &one);
  const auto b = matcher.Match(
      query, {map.nodes[4].node_id, map.nodes[5].node_id, map.nodes[6].node_id, map.nodes[5].node_id},
      &three);
  EXPECT_EQ(three.nodes, 3u);
  EXPECT_GE(b.size(), a.size());
  std::set<uint32_t> ids, keypoints;
  for (const Correspondence& c : b) {
    EXPECT_TRUE(ids.insert(c.point_id).second) << c.point_id;
    EXPECT_TRUE(keypoints.insert(c.keypoint_index).second) << c.keypoint_index;
  }
  // Shared points (nodes 4 and 6 see many of node 5's points) are pooled once.
  EXPECT_LT(three.correspondences, three.ratio_accepted);
}

TEST(NodeMatcherTest, CacheStaysWithinItsMemoryBound) {
  const core::Map map = SmallMap();
  const QueryFeatures query = QueryFromNode(map, map.nodes[0], 8);
  NodeMatcherOptions options;
  options.cache_bytes = 1;  // every index exceeds it: only the latest is kept
  NodeMatcher tiny(map, options);
  MatchStats stats;
  tiny.Match(query, AllNodeIds(map), &stats);
  EXPECT_EQ(tiny.cached_nodes(), 1u);
  EXPECT_EQ(stats.cache_misses, map.nodes.size());
  NodeMatcher roomy(map, {});
  roomy.Match(query, AllNodeIds(map), &stats);
  EXPECT_EQ(roomy.cached_nodes(), map.nodes.size());
  roomy.Match(query, AllNodeIds(map), &stats);
  EXPECT_EQ(stats.cache_hits, map.nodes.size());
  EXPECT_EQ(stats.cache_misses, 0u);
}

TEST(NodeMatcherTest, EvictsTheLeastRecentlyUsedNode) {
  const core::Map map = SmallMap();
  const QueryFeatures query = QueryFromNode(map, map.nodes[0], 10);
  const uint32_t a = map.nodes[1].node_id, b = map.nodes[2].node_id, c = map.nodes[3].node_id;
  auto bytes_of = [&](uint32_t id) {
    NodeMatcher m(map, {});
    m.Match(query, {id});
    return m.cached_bytes();
  };
  NodeMatcherOptions options;
  options.cache_bytes = bytes_of(a) + std::max(bytes_of(b), bytes_of(c));
  NodeMatcher matcher(map, options);
  MatchStats stats;
  for (uint32_t id : {a, b, a, c}) matcher.Match(query, {id}, &stats);
  EXPECT_EQ(matcher.cached_nodes(), 2u);
  EXPECT_LE(matcher.cached_bytes(), options.cache_bytes);
  matcher.Match(query, {a}, &stats);  // recently used: kept
  EXPECT_EQ(stats.cache_hits, 1u);
  matcher.Match(query, {c}, &stats);  // just built: kept
  EXPECT_EQ(stats.cache_hits, 1u);
  matcher.Match(query, {b}, &stats);  // least recently used: was evicted
  EXPECT_EQ(stats.cache_misses, 1u);
}

TEST(NodeMatcherTest, RejectsUnknownNodesAndBadOptions) {
  const core::Map map = SmallMap();
  NodeMatcher matcher(map, {});
  EXPECT_THROW(matcher.Match(QueryFromNode(map, map.nodes[0], 9), {987654}), std::invalid_argument);
  NodeMatcherOptions options;
  options.ratio = 1.5;
  EXPECT_THROW(NodeMatcher(map, options), std::invalid_argument);
  // An empty query matches nothing and does not fail.
  QueryFeatures empty;
  EXPECT_TRUE(matcher.Match(empty, {map.nodes[0].node_id}).empty());
}

TEST(NodeMatcherTest, SelectionStrategies) {
  const core::Map map = SmallMap();
  std::mt19937_64 rng(::emloc::testing::kRandomSeed);
  const auto random = RandomNodeIds(map, 5, &rng);
  EXPECT_EQ(random.size(), 5u);
  EXPECT_EQ(std::set<uint32_t>(random.begin(), random.end()).size(), 5u);
  for (uint32_t id : random) EXPECT_NE(map.FindNode(id), nullptr);
  EXPECT_EQ(RandomNodeIds(map, 100, &rng).size(), map.nodes.size());
  EXPECT_EQ(AllNodeIds(map).size(), map.nodes.size());
  const auto nearest = NearestNodeIds(map, map.nodes[3].world_from_camera.translation, 3);
  ASSERT_EQ(nearest.size(), 3u);
  EXPECT_EQ(nearest[0], map.nodes[3].node_id);
}

}  // namespace
}  // namespace emloc::matcher
