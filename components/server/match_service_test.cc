// MatchService and FairRequestQueue without DDS: the request rules (rejections with a reason,
// never an exception), the ROS -> COLMAP camera conversion, and the queue's per-device bound and
// round-robin order.

#include "components/server/match_service.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <functional>
#include <iterator>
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
