// MatchService and FairRequestQueue without DDS: the request rules (rejections with a reason,
// never an exception), the ROS -> COLMAP camera conversion, and the queue's per-device bound and
// round-robin order.

#include "components/server/match_service.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <iterator>
#include <set>
#include <thread>

#include "components/core/map_io.h"
#include "components/core/synthetic_map.h"
#include "components/server/request_queue.h"
#include "tests/testing/test_env.h"

namespace emloc::server {
namespace {

std::vector<uint8_t> ReadBytes(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<uint8_t>(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

std::vector<uint8_t> CorridorFrame() {
  return ReadBytes(testing::SourceDir() / "data/sample/corridor_floor1/frame00001.jpg");
}

RosCamera Pinhole(double f, uint32_t w, uint32_t h) {
  RosCamera c;
  c.width = w;
  c.height = h;
  c.k[0] = f;
  c.k[4] = f;
  c.k[2] = (w - 1) / 2.0;
  c.k[5] = (h - 1) / 2.0;
  c.distortion_model = "plumb_bob";
  c.d = {0, 0, 0, 0, 0};
  return c;
}

TEST(CameraFromRosTest, PinholeMovesThePrincipalPointToColmapsConvention) {
  std::string error;
  const auto camera = CameraFromRos(Pinhole(500, 960, 540), 960, 540, &error);
  ASSERT_TRUE(camera) << error;
  EXPECT_EQ(camera->model, core::CameraModelId::kPinhole);
  ASSERT_EQ(camera->params.size(), 4u);
  EXPECT_DOUBLE_EQ(camera->params[2], 479.5 + 0.5);
  EXPECT_DOUBLE_EQ(camera->params[3], 269.5 + 0.5);
}

TEST(CameraFromRosTest, PlumbBobBecomesOpenCvModel) {
  RosCamera ros = Pinhole(500, 640, 480);
  ros.d = {-0.1, 0.01, 0.001, -0.002, 0.0};
  std::string error;
  const auto camera = CameraFromRos(ros, 640, 480, &error);
  ASSERT_TRUE(camera) << error;
  EXPECT_EQ(camera->model, core::CameraModelId::kOpenCv);
  EXPECT_DOUBLE_EQ(camera->params[4], -0.1);
  EXPECT_DOUBLE_EQ(camera->params[7], -0.002);
}

TEST(CameraFromRosTest, UnusableCamerasAreRejectedWithAReason) {
  std::string error;
  RosCamera zero = Pinhole(0, 640, 480);
  EXPECT_FALSE(CameraFromRos(zero, 640, 480, &error));
  EXPECT_NE(error.find("focal length"), std::string::npos) << error;
  RosCamera nan = Pinhole(500, 640, 480);
  nan.k[2] = std::nan("");
  EXPECT_FALSE(CameraFromRos(nan, 640, 480, &error));
  EXPECT_NE(error.find("not finite"), std::string::npos) << error;
  EXPECT_FALSE(CameraFromRos(Pinhole(500, 640, 480), 320, 240, &error));
  EXPECT_NE(error.find("differs from the image"), std::string::npos) << error;
  RosCamera k3 = Pinhole(500, 640, 480);
  k3.d[4] = 0.2;
  EXPECT_FALSE(CameraFromRos(k3, 640, 480, &error));
  EXPECT_NE(error.find("k3"), std::string::npos) << error;
  RosCamera fisheye = Pinhole(500, 640, 480);
  fisheye.distortion_model = "equidistant";
  fisheye.d = {0.1, 0, 0, 0};
  EXPECT_FALSE(CameraFromRos(fisheye, 640, 480, &error));
  EXPECT_NE(error.find("equidistant"), std::string::npos) << error;
}

TEST(CameraFromRosTest, ZeroSizeMeansTheImageSize) {
  RosCamera ros = Pinhole(500, 0, 0);
  std::string error;
  const auto camera = CameraFromRos(ros, 800, 600, &error);
  ASSERT_TRUE(camera) << error;
  EXPECT_EQ(camera->width, 800u);
  EXPECT_EQ(camera->height, 600u);
}

class MatchServiceTest : public ::testing::Test {
 protected:
  MatchServiceTest() : map_(core::MakeSyntheticMap(Options())), service_(map_, ServiceOptions()) {}

  static core::SyntheticMapOptions Options() {
    core::SyntheticMapOptions options;
    options.num_nodes = 6;
    options.num_points = 600;
    options.with_fingerprints = false;
    return options;
  }
  static MatchServiceOptions ServiceOptions() {
    MatchServiceOptions options;
    options.map_id = "synthetic";
    options.features.max_num_features = 500;
    return options;
  }
  MatchQuery Query() const {
    MatchQuery q;
    q.device_id = "phone";
    q.request_id = 1;
    q.map_id = "synthetic";
    q.node_ids = {map_.nodes[0].node_id, map_.nodes[1].node_id};
    q.image = CorridorFrame();
    q.camera = Pinhole(700, 960, 540);
    return q;
  }

  core::Map map_;
  MatchService service_;
};

TEST_F(MatchServiceTest, CorruptJpegFailsWithAReason) {
  MatchQuery q = Query();
  q.image.resize(q.image.size() / 2);  // truncated: no end-of-image marker
  const MatchAnswer a = service_.Process(q);
  EXPECT_FALSE(a.success);
  EXPECT_EQ(a.failure.rfind("image: ", 0), 0u) << a.failure;
  q.image.assign(1000, 0x42);  // not an image at all
  const MatchAnswer b = service_.Process(q);
  EXPECT_FALSE(b.success);
  EXPECT_EQ(b.failure.rfind("image: ", 0), 0u) << b.failure;
}

TEST_F(MatchServiceTest, UnknownNodesAreSkippedAndAllUnknownFails) {
  MatchQuery q = Query();
  q.node_ids = {777777, 888888};
  const MatchAnswer a = service_.Process(q);
  EXPECT_FALSE(a.success);
  EXPECT_NE(a.failure.find("none of the 2 requested nodes"), std::string::npos) << a.failure;
  q.node_ids = {777777, map_.nodes[2].node_id, map_.nodes[2].node_id};
  const MatchAnswer b = service_.Process(q);
  EXPECT_EQ(b.node_ids, std::vector<uint32_t>{map_.nodes[2].node_id});
  // Random descriptors do not match a real image: a real attempt that fails in matching/RANSAC.
  EXPECT_FALSE(b.success);
  EXPECT_EQ(b.failure.find("image"), std::string::npos) << b.failure;
  EXPECT_GT(b.extract_ms, 0.0);
}

TEST_F(MatchServiceTest, OtherMapEmptyNodesAndBadCameraFail) {
  MatchQuery q = Query();
  q.map_id = "elsewhere";
  EXPECT_NE(service_.Process(q).failure.find("not served here"), std::string::npos);
  q = Query();
  q.node_ids.clear();
  EXPECT_NE(service_.Process(q).failure.find("no node ids"), std::string::npos);
  q = Query();
  q.camera.k[0] = 0.0;
  const MatchAnswer a = service_.Process(q);
  EXPECT_FALSE(a.success);
  EXPECT_NE(a.failure.find("focal length"), std::string::npos) << a.failure;
}

// The bundled corridor map and its REAL frame 2 (the map holds the odd frames): a query that
// localises, by image or by the features extracted from it.
class CorridorQueryTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto dir = testing::SourceDir() / "data/sample/corridor_floor1";
    std::string error;
    std::optional<core::Map> map = core::ReadMap(dir / "corridor_map.emloc", &error);
    ASSERT_TRUE(map) << error;
    map_ = std::move(*map);
    MatchServiceOptions options;
    options.map_id = "corridor";
    service_.emplace(map_, options);
    query_.request_id = 7;
    query_.map_id = "corridor";
    for (const core::Node& n : map_.nodes) {
      const std::string name = std::filesystem::path(n.image_name).filename().string();
      if (name == "frame00001.jpg" || name == "frame00003.jpg") query_.node_ids.push_back(n.node_id);
    }
    ASSERT_EQ(query_.node_ids.size(), 2u);
    query_.image = ReadBytes(dir / "frame00002.jpg");
    query_.camera = core::ToRosCamera(map_.cameras.front());
    query_.min_inliers = 8;
  }

  // The query with `features` instead of its image.
  MatchQuery WithFeatures(const matcher::QueryFeatures& features) const {
    MatchQuery q = query_;
    q.image.clear();
    q.features = features;
    return q;
  }

  core::Map map_;
  std::optional<MatchService> service_;
  MatchQuery query_;
};

TEST_F(CorridorQueryTest, GivenFeaturesGiveThePoseOfTheirImage) {
  const MatchAnswer by_image = service_->Process(query_);
  ASSERT_TRUE(by_image.success) << by_image.failure;
  EXPECT_GE(by_image.num_inliers, 8u);
  EXPECT_GT(by_image.extract_ms, 0.0);
  std::string error;
  const std::optional<matcher::QueryFeatures> features = service_->ExtractFeatures(query_.image, &error);
  ASSERT_TRUE(features) << error;
  ASSERT_GT(features->keypoints.size(), 100u);
  const MatchAnswer by_features = service_->Process(WithFeatures(*features));
  ASSERT_TRUE(by_features.success) << by_features.failure;
  EXPECT_EQ(by_features.extract_ms, 0.0);
  EXPECT_EQ(by_features.node_ids, by_image.node_ids);
  EXPECT_EQ(by_features.num_matches, by_image.num_matches);
  EXPECT_EQ(by_features.num_inliers, by_image.num_inliers);
  EXPECT_LT((by_features.world_from_camera.translation - by_image.world_from_camera.translation).norm(), 1e-9);
  EXPECT_LT(by_features.world_from_camera.rotation.angularDistance(by_image.world_from_camera.rotation), 1e-9);
  // camera_info without a size takes the features' own.
  MatchQuery sizeless = WithFeatures(*features);
  sizeless.camera.width = sizeless.camera.height = 0;
  EXPECT_TRUE(service_->Process(sizeless).success);
}

TEST_F(CorridorQueryTest, BadFeaturesAreRefusedWithOneLine) {
  std::string error;
  const std::optional<matcher::QueryFeatures> good = service_->ExtractFeatures(query_.image, &error);
  ASSERT_TRUE(good) << error;
  struct Case {
    std::string says;
    std::function<void(matcher::QueryFeatures*, MatchQuery*)> spoil;
  };
  const std::vector<Case> cases = {
      {"descriptors", [](matcher::QueryFeatures* f, MatchQuery*) { f->keypoints.pop_back(); }},
      {"not 8-bit", [](matcher::QueryFeatures* f, MatchQuery*) { f->descriptors.convertTo(f->descriptors, CV_32F); }},
      {"descriptors", [](matcher::QueryFeatures* f, MatchQuery*) { f->descriptors = f->descriptors.colRange(0, 64).clone(); }},
      {"not finite", [](matcher::QueryFeatures* f, MatchQuery*) { f->keypoints[3].x() = std::nan(""); }},
      {"outside", [](matcher::QueryFeatures* f, MatchQuery*) { f->keypoints[5].y() = f->image_height + 10.0; }},
      {"outside", [](matcher::QueryFeatures* f, MatchQuery*) { f->keypoints[0].x() = -1.0; }},
      {"no keypoints", [](matcher::QueryFeatures* f, MatchQuery*) { *f = matcher::QueryFeatures{}; }},
      {"at most 4096", [](matcher::QueryFeatures* f, MatchQuery*) {
         while (f->keypoints.size() <= 4096) {
           f->keypoints.push_back(f->keypoints.front());
           f->descriptors.push_back(f->descriptors.row(0).clone());
         }
       }},
      {"differs from the features' image", [](matcher::QueryFeatures* f, MatchQuery*) { f->image_width /= 2; }},
      {"image size unknown", [](matcher::QueryFeatures* f, MatchQuery* q) {
         f->image_width = f->image_height = 0;
         q->camera.width = q->camera.height = 0;
       }},
      {"focal length", [](matcher::QueryFeatures*, MatchQuery* q) { q->camera.k[0] = 0.0; }},
  };
  for (const Case& c : cases) {
    matcher::QueryFeatures f = *good;
    MatchQuery q = query_;
    c.spoil(&f, &q);
    q.image.clear();
    q.features = f;
    MatchAnswer a;
    EXPECT_NO_THROW(a = service_->Process(q)) << c.says;
    EXPECT_FALSE(a.success) << c.says;
    EXPECT_NE(a.failure.find(c.says), std::string::npos) << c.says << ": " << a.failure;
    EXPECT_EQ(a.failure.find('\n'), std::string::npos) << a.failure;
    EXPECT_EQ(a.extract_ms, 0.0);
  }
}

// Shard mode: the same requests against the bundled corridor map (REAL frames and map) in memory
// and through its node shards give the same answers, with a cache of 4 nodes so that nodes are
// evicted and read again.
TEST_F(CorridorQueryTest, ShardModeGivesTheAnswersOfTheMapInMemory) {
  const auto dir = testing::SourceDir() / "data/sample/corridor_floor1";
  MatchServiceOptions options;
  options.map_id = "corridor";
  options.matcher.cache_nodes = 4;
  std::string error;
  std::unique_ptr<MatchService> shards = MatchService::OpenShards(dir / "corridor_map.emloc", options, &error);
  ASSERT_TRUE(shards) << error;
  EXPECT_TRUE(shards->shard_mode());
  EXPECT_EQ(shards->num_nodes(), map_.nodes.size());
  MatchServiceOptions unbounded = options;  // in memory: every index stays cached
  unbounded.matcher.cache_nodes = 0;
  MatchService memory(map_, unbounded);

  // Per query frame (even frames; the map holds the odd ones): its two neighbours, the neighbours
  // among others, and a spread of 10 nodes across the map.
  const auto node_of = [&](int frame) {
    char name[32];
    std::snprintf(name, sizeof name, "frame%05d.jpg", frame);
    for (const core::Node& n : map_.nodes) {
      if (std::filesystem::path(n.image_name).filename() == name) return n.node_id;
    }
    ADD_FAILURE() << name << " is not in the map";
    return uint32_t{0};
  };
  std::vector<uint32_t> spread;
  for (size_t i = 0; i < map_.nodes.size(); i += map_.nodes.size() / 10) spread.push_back(map_.nodes[i].node_id);
  std::set<uint32_t> distinct;
  size_t successes = 0, compared = 0;
  for (const int frame : {2, 10, 24, 38}) {
    char name[32];
    std::snprintf(name, sizeof name, "frame%05d.jpg", frame);
    const std::optional<matcher::QueryFeatures> features = memory.ExtractFeatures(ReadBytes(dir / name), &error);
    ASSERT_TRUE(features) << name << ": " << error;
    const uint32_t before = node_of(frame - 1), after = node_of(frame + 1);
    std::vector<uint32_t> with_spread = spread;
    with_spread.push_back(after);
    const std::vector<std::vector<uint32_t>> node_sets = {
        {before, after}, {spread[3], before, spread[1], after, spread[7]}, with_spread};
    for (const std::vector<uint32_t>& nodes : node_sets) {
      distinct.insert(nodes.begin(), nodes.end());
      MatchQuery q = WithFeatures(*features);
      q.node_ids = nodes;
      const MatchAnswer a = memory.Process(q);
      const MatchAnswer b = shards->Process(q);
      ++compared;
      EXPECT_EQ(a.success, b.success) << name << ": " << a.failure << " / " << b.failure;
      EXPECT_EQ(a.failure, b.failure) << name;
      EXPECT_EQ(a.node_ids, b.node_ids) << name;
      EXPECT_EQ(a.num_matches, b.num_matches) << name;
      EXPECT_EQ(a.num_inliers, b.num_inliers) << name;
      if (!a.success || !b.success) continue;
      ++successes;
      EXPECT_LT((a.world_from_camera.translation - b.world_from_camera.translation).norm(), 1e-9) << name;
      EXPECT_LT(a.world_from_camera.rotation.angularDistance(b.world_from_camera.rotation), 1e-9) << name;
      EXPECT_LT((a.covariance - b.covariance).cwiseAbs().maxCoeff(), 1e-9) << name;
    }
  }
  EXPECT_GE(successes, 4u) << "of " << compared;  // the frames localise against their neighbours
  const MatchServiceStats in_memory = memory.stats(), sharded = shards->stats();
  EXPECT_EQ(sharded.requests, compared);
  EXPECT_EQ(sharded.successes, in_memory.successes);
  EXPECT_EQ(in_memory.shard_loads, 0u);
  EXPECT_EQ(sharded.shard_failures, 0u);
  // Every index built in shard mode read one shard; the 4-node cache evicts, so it reads more
  // than the in-memory service (unbounded cache) builds, and still hits for repeated nodes.
  EXPECT_EQ(sharded.shard_loads, sharded.cache_misses);
  EXPECT_GT(sharded.shard_loads, in_memory.cache_misses);
  EXPECT_EQ(in_memory.cache_misses, distinct.size());
  EXPECT_GT(sharded.cache_hits, 0u);
  EXPECT_LE(shards->node_matcher().cached_nodes(), 4u);
}

// A map file whose point data is damaged still opens (header, index and footer are intact), and
// a request naming a node whose shard cannot be read fails with one line; a truncated file does
// not open at all.
TEST_F(CorridorQueryTest, CorruptShardsFailTheRequestWithOneLine) {
  const auto dir = testing::SourceDir() / "data/sample/corridor_floor1";
  testing::TempDir tmp;
  std::vector<uint8_t> bytes = ReadBytes(dir / "corridor_map.emloc");
  ASSERT_GT(bytes.size(), 100000u);
  MatchServiceOptions options;
  options.map_id = "corridor";

  std::vector<uint8_t> truncated(bytes.begin(), bytes.begin() + static_cast<long>(bytes.size() / 2));
  const auto truncated_path = tmp.path() / "truncated.emloc";
  std::ofstream(truncated_path, std::ios::binary).write(reinterpret_cast<const char*>(truncated.data()),
                                                        static_cast<std::streamsize>(truncated.size()));
  std::string error;
  EXPECT_FALSE(MatchService::OpenShards(truncated_path, options, &error));
  EXPECT_FALSE(error.empty());
  EXPECT_EQ(error.find('\n'), std::string::npos) << error;

  // Flip bytes in some node chunks (the file: header, one point block to ~50 %, node chunks to
  // ~97 %, edges, index, footer).
  for (size_t i = bytes.size() * 6 / 10; i < bytes.size() * 7 / 10; i += 4096) bytes[i] ^= 0x5a;
  const auto corrupt_path = tmp.path() / "corrupt.emloc";
  std::ofstream(corrupt_path, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()),
                                                      static_cast<std::streamsize>(bytes.size()));
  std::unique_ptr<MatchService> shards = MatchService::OpenShards(corrupt_path, options, &error);
  ASSERT_TRUE(shards) << error;
  std::optional<matcher::QueryFeatures> features = shards->ExtractFeatures(query_.image, &error);
  ASSERT_TRUE(features) << error;
  size_t failed = 0, asked = 0;
  for (size_t i = 0; i < map_.nodes.size(); i += 5) {  // every 5th node: each read parses the point block
    ++asked;
    MatchQuery q = WithFeatures(*features);
    q.node_ids = {map_.nodes[i].node_id};
    MatchAnswer a;
    ASSERT_NO_THROW(a = shards->Process(q));
    if (a.failure.rfind("map: node ", 0) != 0) continue;
    ++failed;
    EXPECT_FALSE(a.success);
    EXPECT_NE(a.failure.find("corrupt.emloc"), std::string::npos) << a.failure;
    EXPECT_EQ(a.failure.find('\n'), std::string::npos) << a.failure;
  }
  EXPECT_GT(failed, 0u);
  EXPECT_LT(failed, asked);
  EXPECT_EQ(shards->stats().shard_failures, failed);
  EXPECT_EQ(shards->node_matcher().cached_nodes(), asked - failed);
}

TEST(CovarianceToRosTest, PositionBlockComesFirst) {
  core::Matrix6d cov = core::Matrix6d::Zero();
  for (int i = 0; i < 6; ++i) cov(i, i) = i + 1;  // rotation 1 2 3, centre 4 5 6
  cov(0, 3) = cov(3, 0) = 0.5;                    // rot x - centre x
  double ros[36];
  CovarianceToRos(cov, ros);
  EXPECT_EQ(ros[0], 4);
  EXPECT_EQ(ros[7], 5);
  EXPECT_EQ(ros[14], 6);
  EXPECT_EQ(ros[21], 1);
  EXPECT_EQ(ros[35], 3);
  EXPECT_EQ(ros[0 * 6 + 3], 0.5);  // position x - rotation x
  EXPECT_EQ(ros[3 * 6 + 0], 0.5);
}

TEST(FairRequestQueueTest, NewestRequestOfADeviceWins) {
  FairRequestQueue<int> queue(1);
  EXPECT_TRUE(queue.Push("a", 1).empty());
  const std::vector<int> displaced = queue.Push("a", 2);
  EXPECT_EQ(displaced, std::vector<int>{1});
  EXPECT_EQ(queue.size(), 1u);
  EXPECT_EQ(queue.Pop(), 2);
}

TEST(FairRequestQueueTest, DevicesAreServedRoundRobin) {
  FairRequestQueue<std::string> queue(4);
  for (const char* r : {"a1", "a2", "a3", "a4"}) EXPECT_TRUE(queue.Push("a", r).empty());
  EXPECT_TRUE(queue.Push("b", "b1").empty());
  EXPECT_TRUE(queue.Push("c", "c1").empty());
  EXPECT_TRUE(queue.Push("b", "b2").empty());
  std::vector<std::string> order;
  while (queue.size() > 0) order.push_back(*queue.Pop());
  EXPECT_EQ(order, (std::vector<std::string>{"a1", "b1", "c1", "a2", "b2", "a3", "a4"}));
}

TEST(FairRequestQueueTest, CloseWakesWaitersAndReturnsThePending) {
  FairRequestQueue<int> queue(2);
  std::optional<int> popped = 5;
  std::thread waiter([&] { popped = queue.Pop(); });
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  EXPECT_TRUE(queue.Close().empty());
  waiter.join();
  EXPECT_FALSE(popped.has_value());
  EXPECT_EQ(queue.Push("a", 3), std::vector<int>{3});  // closed: handed back
  EXPECT_THROW(FairRequestQueue<int>(0), std::invalid_argument);
}

}  // namespace
}  // namespace emloc::server
