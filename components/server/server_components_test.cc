// map_server, pose_matcher and camera over real Cyclone DDS (domain 51 in-process, 52 for the
// emloc_launch child): MapInfo reaches a late-joining reader (transient-local); a shard request
// returns the nodes' points; the pose matcher answers bad requests with a reason or drops
// invalid samples, and keeps serving; stale requests are superseded; two devices are served in
// turn; two pose_matchers split the devices and one takes over when the other stops; a
// pose_matcher process killed with SIGKILL serves again after a restart; the camera
// publishes a video file and an image sequence, and a missing source fails in one line.
// The map is synthetic (random descriptors), so no request here succeeds; the real-image
// success test is pose_matcher_colmap_test (label colmap).

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "emloc/core/map_io.h"
#include "emloc/core/synthetic_map.h"
#include "emloc/matcher/features.h"
#include "emloc/matcher/image_input.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/server/request_split.h"
#include "emloc/server/server_test_util.h"
#include "sensor_msgs.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc::server {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using testing::Clock;
using testing::Inbox;
using testing::MakeComponent;
using testing::RequestData;
using testing::ResultCopy;

constexpr dds_domainid_t kDomain = 51;
constexpr int kLaunchDomain = 52;

std::string UniquePrefix() {
  static int counter = 0;
  return "emloc_server_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter++);
}

core::SyntheticMapOptions SmallMap() {
  core::SyntheticMapOptions options;
  options.num_nodes = 6;
  options.num_points = 800;
  options.with_fingerprints = false;
  return options;
}

class ServerComponentsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    map_ = core::MakeSyntheticMap(SmallMap());
    map_path_ = dir_.path() / "synthetic.emloc";
    std::string error;
    ASSERT_TRUE(core::WriteMap(map_, map_path_, &error)) << error;
    participant_ = std::make_shared<runtime::Participant>(kDomain);
    prefix_ = UniquePrefix();
  }

  std::unique_ptr<runtime::Component> StartPoseMatcher(const std::string& extra = "") {
    auto matcher = MakeComponent("pose_matcher", "", participant_,
                                 "map: " + map_path_.string() + "\ntopic_prefix: " + prefix_ +
                                     "\nmax_features: 500\nsummary_period_s: 0\n" + extra);
    if (!matcher) return nullptr;
    const runtime::Status configured = matcher->Configure();
    EXPECT_TRUE(configured.ok()) << configured.message();
    EXPECT_TRUE(matcher->Activate().ok());
    return matcher;
  }

  RequestData CorridorRequest(const std::string& device, uint64_t id) const {
    RequestData r;
    r.device_id = device;
    r.request_id = id;
    r.map_id = "synthetic";
    r.node_ids = {map_.nodes[0].node_id, map_.nodes[1].node_id};
    r.image = testing::ReadBytes(::emloc::testing::SourceDir() / "data/sample/corridor_floor1/frame00001.jpg");
    r.SetPinhole(700, 700, 479.5, 269.5, 960, 540);
    return r;
  }

  ::emloc::testing::TempDir dir_;
  core::Map map_;
  fs::path map_path_;
  std::shared_ptr<runtime::Participant> participant_;
  std::string prefix_;
};

// --- map_server -------------------------------------------------------------------------------

struct MapNodeCopy {
  uint32_t node_id = 0;
  std::string requested_by;
  uint64_t request_id = 0;
  std::vector<core::Point> points;
  uint32_t camera_model_id = 0;
  double position[3] = {0, 0, 0};
};

TEST_F(ServerComponentsTest, LateJoiningReaderGetsMapInfo) {
  auto server = MakeComponent("map_server", "", participant_,
                              "map: " + map_path_.string() + "\ntopic_prefix: " + prefix_ + "\n");
  ASSERT_TRUE(server);
  const runtime::Status configured = server->Configure();
  ASSERT_TRUE(configured.ok()) << configured.message();
  ASSERT_TRUE(server->Activate().ok());
  std::this_thread::sleep_for(300ms);  // published well before anyone listens

  // A second participant (another "device") joins after the publication.
  runtime::Participant late(kDomain);
  struct InfoCopy {
    std::string map_id;
    uint64_t node_count = 0, point_count = 0;
    std::vector<uint32_t> node_ids;
    std::vector<uint32_t> visible;
  };
  Inbox<InfoCopy> inbox;
  runtime::Reader<emloc_msg_dds__MapInfo_> reader(
      late, runtime::RosTopicName(runtime::MapInfoTopic(prefix_)), runtime::QosProfile::Map(1),
      [&](const emloc_msg_dds__MapInfo_& m, const dds_sample_info_t&) {
        InfoCopy c;
        c.map_id = m.map_id;
        c.node_count = m.node_count;
        c.point_count = m.point_count;
        for (uint32_t i = 0; i < m.nodes._length; ++i) {
          c.node_ids.push_back(m.nodes._buffer[i].node_id);
          c.visible.push_back(m.nodes._buffer[i].visible_points);
        }
        inbox.Push(c);
      });
  ASSERT_TRUE(inbox.WaitForCount(1, 10s)) << "late joiner got no MapInfo";
  const InfoCopy info = inbox.items().front();
  EXPECT_EQ(info.map_id, "synthetic");
  EXPECT_EQ(info.node_count, map_.nodes.size());
  EXPECT_EQ(info.point_count, map_.points.size());
  ASSERT_EQ(info.node_ids.size(), map_.nodes.size());
  for (size_t i = 0; i < map_.nodes.size(); ++i) {
    EXPECT_EQ(info.node_ids[i], map_.nodes[i].node_id);
    EXPECT_EQ(info.visible[i], map_.nodes[i].visible_point_ids.size());
  }
  EXPECT_TRUE(server->Shutdown().ok());
}

TEST_F(ServerComponentsTest, ShardRequestReturnsTheNodesPoints) {
  auto server = MakeComponent("map_server", "", participant_,
                              "map: " + map_path_.string() + "\ntopic_prefix: " + prefix_ + "\n");
  ASSERT_TRUE(server);
  ASSERT_TRUE(server->Configure().ok());
  ASSERT_TRUE(server->Activate().ok());

  runtime::Participant device(kDomain);
  Inbox<MapNodeCopy> inbox;
  runtime::Reader<emloc_msg_dds__MapNode_> reader(
      device, runtime::RosTopicName(runtime::MapNodeTopic(prefix_)), runtime::QosProfile::State(10),
      [&](const emloc_msg_dds__MapNode_& m, const dds_sample_info_t&) {
        MapNodeCopy c;
        c.node_id = m.node_id;
        c.requested_by = m.requested_by;
        c.request_id = m.request_id;
        c.camera_model_id = m.camera_model_id;
        c.position[0] = m.world_from_camera.position.x;
        c.position[1] = m.world_from_camera.position.y;
        c.position[2] = m.world_from_camera.position.z;
        for (uint32_t i = 0; i < m.points._length; ++i) {
          core::Point p;
          p.point_id = m.points._buffer[i].point_id;
          p.point_in_world = {m.points._buffer[i].position_in_world.x,
                              m.points._buffer[i].position_in_world.y,
                              m.points._buffer[i].position_in_world.z};
          std::copy_n(m.points._buffer[i].descriptor, 128, p.descriptor.begin());
          p.track_length = m.points._buffer[i].track_length;
          c.points.push_back(p);
        }
        inbox.Push(std::move(c));
      });
  runtime::Writer<emloc_msg_dds__MapShardRequest_> writer(
      device, runtime::RosTopicName(runtime::MapShardRequestTopic(prefix_)), runtime::QosProfile::State(10));
  ASSERT_TRUE(writer.WaitForReaders(1, 10s));
  ASSERT_TRUE(reader.WaitForWriters(1, 10s));

  auto send = [&](uint64_t id, std::vector<uint32_t> ids, bool checked) {
    emloc_msg_dds__MapShardRequest_ r{};
    runtime::CopyBounded("tablet", r.device_id);
    runtime::CopyBounded("synthetic", r.map_id);
    r.request_id = id;
    r.node_ids._buffer = ids.data();
    r.node_ids._length = static_cast<uint32_t>(ids.size());
    r.node_ids._maximum = r.node_ids._length;
    return checked ? writer.WriteChecked(r) : writer.Write(r);
  };
  const uint32_t a = map_.nodes[1].node_id, b = map_.nodes[4].node_id;
  // Too many ids: refused by validation before it is written; written anyway (a foreign
  // publisher) it is dropped by the deserialiser or the server's validator.
  std::vector<uint32_t> too_many(emloc_msg_dds__kMaxRequestNodes + 1, a);
  EXPECT_FALSE(send(6, too_many, true));
  send(6, too_many, false);
  ASSERT_TRUE(send(7, {a, 999999, b, a}, true));  // one unknown id, one duplicate
  ASSERT_TRUE(inbox.WaitForCount(2, 10s));
  std::this_thread::sleep_for(300ms);  // nothing else may arrive
  const std::vector<MapNodeCopy> got = inbox.items();
  ASSERT_EQ(got.size(), 2u);
  std::set<uint32_t> seen;
  core::MapLookup lookup(map_);
  for (const MapNodeCopy& shard : got) {
    EXPECT_EQ(shard.requested_by, "tablet");
    EXPECT_EQ(shard.request_id, 7u);
    seen.insert(shard.node_id);
    const core::Node* node = map_.FindNode(shard.node_id);
    ASSERT_NE(node, nullptr);
    EXPECT_DOUBLE_EQ(shard.position[0], node->world_from_camera.translation.x());
    EXPECT_EQ(shard.camera_model_id, static_cast<uint32_t>(map_.cameras.front().model));
    ASSERT_EQ(shard.points.size(), node->visible_point_ids.size());
    for (size_t i = 0; i < shard.points.size(); ++i) {
      const core::Point* expected = map_.FindPoint(node->visible_point_ids[i]);
      ASSERT_NE(expected, nullptr);
      EXPECT_EQ(shard.points[i].point_id, expected->point_id);
      EXPECT_EQ(shard.points[i].point_in_world, expected->point_in_world);
      EXPECT_EQ(shard.points[i].descriptor, expected->descriptor);
      EXPECT_EQ(shard.points[i].track_length, expected->track_length);
    }
  }
  EXPECT_EQ(seen, (std::set<uint32_t>{a, b}));
  EXPECT_TRUE(server->Shutdown().ok());
}

TEST_F(ServerComponentsTest, MissingOrCorruptMapFailsConfigureInOneLine) {
  // Configure fails with one line naming the file.
  auto fails_naming = [&](const std::string& type, const std::string& parameters, const std::string& file) {
    auto component = MakeComponent(type, "", participant_, parameters);
    ASSERT_TRUE(component) << type;
    const runtime::Status status = component->Configure();
    EXPECT_FALSE(status.ok()) << type << " " << parameters;
    EXPECT_NE(status.message().find(file), std::string::npos) << status.message();
    EXPECT_EQ(status.message().find('\n'), std::string::npos) << status.message();
  };
  fails_naming("map_server", "map: " + (dir_.path() / "absent.emloc").string() + "\n", "absent.emloc");
  const fs::path cut = dir_.path() / "cut.emloc";
  fs::copy_file(map_path_, cut);
  fs::resize_file(cut, fs::file_size(map_path_) / 2);
  fails_naming("pose_matcher", "map: " + cut.string() + "\n", "cut.emloc");
  // Shard mode opens the file's footer and index: the cut file fails as well.
  fails_naming("pose_matcher", "map: " + cut.string() + "\nshard_cache_nodes: 4\n", "cut.emloc");
}

// --- pose_matcher -----------------------------------------------------------------------------

class Requester {
 public:
  Requester(runtime::Participant& participant, const std::string& prefix)
      : reader_(participant, runtime::RosTopicName(runtime::MatchResultTopic(prefix)),
                runtime::QosProfile::State(runtime::kStateDepth),
                [this](const emloc_msg_dds__MatchResult_& r, const dds_sample_info_t& info) {
                  results.Push(testing::Copy(r, &info));
                }),
        writer_(participant, runtime::RosTopicName(runtime::MatchRequestTopic(prefix)),
                runtime::QosProfile::State(runtime::kStateDepth)) {}

  bool WaitMatched(std::chrono::milliseconds timeout = 10s) {
    return writer_.WaitForReaders(1, timeout) && reader_.WaitForWriters(1, timeout);
  }
  bool Send(RequestData& r) { return writer_.Write(r.Sample()); }
  bool SendChecked(RequestData& r) { return writer_.WriteChecked(r.Sample()); }

  Inbox<ResultCopy> results;

 private:
  runtime::Reader<emloc_msg_dds__MatchResult_> reader_;
  runtime::Writer<emloc_msg_dds__MatchRequest_> writer_;
};

bool HasResult(Inbox<ResultCopy>& inbox, const std::string& device, uint64_t id,
               std::chrono::milliseconds timeout = 20s) {
  return inbox.WaitUntil(
      [&](const std::vector<ResultCopy>& v) { return testing::Find(v, device, id) != nullptr; }, timeout);
}

TEST_F(ServerComponentsTest, BadRequestsAreAnsweredOrDroppedAndServingContinues) {
  auto matcher = StartPoseMatcher();
  ASSERT_TRUE(matcher);
  runtime::Participant device(kDomain);
  Requester requester(device, prefix_);
  ASSERT_TRUE(requester.WaitMatched());

  // Each case from its own device, so none supersedes another.
  RequestData corrupt = CorridorRequest("corrupt", 1);
  corrupt.image.resize(corrupt.image.size() / 3);
  RequestData zero_focal = CorridorRequest("zero_focal", 1);
  zero_focal.k[0] = 0.0;
  RequestData unknown = CorridorRequest("unknown", 1);
  unknown.node_ids = {424242, 434343};
  RequestData other_map = CorridorRequest("other_map", 1);
  other_map.map_id = "another";
  RequestData nan_k = CorridorRequest("nan_k", 1);
  nan_k.k[4] = std::nan("");
  RequestData too_many = CorridorRequest("too_many", 1);
  too_many.node_ids.assign(emloc_msg_dds__kMaxRequestNodes + 1, map_.nodes[0].node_id);
  RequestData no_nodes = CorridorRequest("no_nodes", 1);
  no_nodes.node_ids.clear();

  EXPECT_FALSE(requester.SendChecked(nan_k));  // the validator refuses to write these
  EXPECT_FALSE(requester.SendChecked(too_many));
  for (RequestData* r : {&corrupt, &zero_focal, &unknown, &other_map, &nan_k, &too_many, &no_nodes}) {
    requester.Send(*r);  // written as a foreign publisher would
  }
  ASSERT_TRUE(HasResult(requester.results, "corrupt", 1));
  ASSERT_TRUE(HasResult(requester.results, "zero_focal", 1));
  ASSERT_TRUE(HasResult(requester.results, "unknown", 1));
  ASSERT_TRUE(HasResult(requester.results, "other_map", 1));
  // Still serving after all that: a well-formed request gets its (real, failing) answer.
  RequestData good = CorridorRequest("good", 1);
  ASSERT_TRUE(requester.SendChecked(good));
  ASSERT_TRUE(HasResult(requester.results, "good", 1));
  std::this_thread::sleep_for(200ms);

  const std::vector<ResultCopy> results = requester.results.items();
  auto failure = [&](const std::string& device_id) { return testing::Find(results, device_id, 1)->failure; };
  EXPECT_EQ(failure("corrupt").rfind("image: ", 0), 0u) << failure("corrupt");
  EXPECT_NE(failure("zero_focal").find("focal length"), std::string::npos) << failure("zero_focal");
  EXPECT_NE(failure("unknown").find("none of the 2 requested nodes"), std::string::npos) << failure("unknown");
  EXPECT_NE(failure("other_map").find("not served here"), std::string::npos) << failure("other_map");
  // Invalid samples (NaN, too many node ids, no node ids) are dropped without an answer.
  EXPECT_EQ(testing::Find(results, "nan_k", 1), nullptr);
  EXPECT_EQ(testing::Find(results, "too_many", 1), nullptr);
  EXPECT_EQ(testing::Find(results, "no_nodes", 1), nullptr);
  const ResultCopy* g = testing::Find(results, "good", 1);
  EXPECT_FALSE(g->success);  // random map descriptors: a real attempt that finds no pose
  EXPECT_FALSE(g->failure.empty());
  EXPECT_GT(g->extract_ms, 0.0f);
  EXPECT_EQ(g->node_ids, (std::vector<uint32_t>{map_.nodes[0].node_id, map_.nodes[1].node_id}));
  for (const ResultCopy& r : results) EXPECT_FALSE(r.success) << r.device_id;
  EXPECT_TRUE(matcher->Shutdown().ok());
}

// MatchRequest.features (issue 20): features extracted on the device with the matcher's own
// extractor get the same attempt as the image they come from, without extraction on the server;
// inconsistent, NaN, out-of-image or oversize features (and features next to an image) are
// dropped without an answer; more features than the matcher's max_features are answered with the
// reason; serving continues.
TEST_F(ServerComponentsTest, FeatureRequestsAreMatchedAndBadOnesDropped) {
  // The bundled REAL corridor map (the synthetic one matches nothing): frame 1 against nodes of
  // the walk's start.
  map_path_ = ::emloc::testing::SourceDir() / "data/sample/corridor_floor1/corridor_map.emloc";
  std::string error;
  const auto corridor = core::ReadMap(map_path_, &error);
  ASSERT_TRUE(corridor) << error;
  const std::vector<uint32_t> start_nodes = {corridor->nodes[0].node_id, corridor->nodes[1].node_id,
                                             corridor->nodes[2].node_id};
  auto matcher = StartPoseMatcher();
  ASSERT_TRUE(matcher);
  runtime::Participant device(kDomain);
  Requester requester(device, prefix_);
  ASSERT_TRUE(requester.WaitMatched());

  RequestData image = CorridorRequest("image", 1);
  image.map_id.clear();
  image.node_ids = start_nodes;
  image.SetCamera(core::ToRosCamera(corridor->cameras.front()));
  const auto gray = matcher::DecodeQueryImage(image.image, {}, &error);
  ASSERT_TRUE(gray) << error;
  matcher::FeatureExtractorOptions extractor;
  extractor.max_num_features = 500;  // the matcher's max_features (StartPoseMatcher)
  const matcher::QueryFeatures extracted = matcher::ExtractFeatures(*gray, extractor);
  ASSERT_GT(extracted.keypoints.size(), 100u);
  auto with_features = [&](const std::string& device_id, const matcher::QueryFeatures& f) {
    RequestData r = image;
    r.device_id = device_id;
    r.SetFeatures(f);
    return r;
  };
  RequestData features = with_features("features", extracted);

  RequestData uneven = with_features("uneven", extracted);
  uneven.descriptors.resize(uneven.descriptors.size() - 128);
  RequestData nan_keypoint = with_features("nan_keypoint", extracted);
  nan_keypoint.keypoints[7] = std::nanf("");
  RequestData outside = with_features("outside", extracted);
  outside.keypoints[0] = 961.0f;
  RequestData both = with_features("both", extracted);
  both.image = image.image;
  RequestData oversize = with_features("oversize", extracted);
  oversize.keypoints.assign(2 * size_t{emloc_msg_dds__kMaxQueryFeatures + 1}, 10.0f);
  oversize.descriptors.assign(128 * size_t{emloc_msg_dds__kMaxQueryFeatures + 1}, 1);
  // Valid on the wire, but more than the 500 this matcher extracts itself: answered, refused.
  matcher::FeatureExtractorOptions more_options = extractor;
  more_options.max_num_features = 1000;
  more_options.contrast_threshold = 0.01;
  const matcher::QueryFeatures more = matcher::ExtractFeatures(*gray, more_options);
  ASSERT_GT(more.keypoints.size(), 500u);
  RequestData too_many = with_features("too_many", more);

  for (RequestData* r : {&uneven, &nan_keypoint, &outside, &both, &oversize}) {
    EXPECT_FALSE(requester.SendChecked(*r)) << r->device_id;  // the validator refuses to write these
    requester.Send(*r);                                       // written as a foreign publisher would
  }
  ASSERT_TRUE(requester.SendChecked(too_many));
  ASSERT_TRUE(requester.SendChecked(image));
  ASSERT_TRUE(requester.SendChecked(features));
  ASSERT_TRUE(HasResult(requester.results, "too_many", 1));
  ASSERT_TRUE(HasResult(requester.results, "image", 1));
  ASSERT_TRUE(HasResult(requester.results, "features", 1));
  std::this_thread::sleep_for(200ms);

  const std::vector<ResultCopy> results = requester.results.items();
  for (const char* dropped : {"uneven", "nan_keypoint", "outside", "both", "oversize"}) {
    EXPECT_EQ(testing::Find(results, dropped, 1), nullptr) << dropped;
  }
  EXPECT_EQ(testing::Find(results, "too_many", 1)->failure,
            "features: " + std::to_string(more.keypoints.size()) + " keypoints (at most 500)");
  const ResultCopy* by_image = testing::Find(results, "image", 1);
  const ResultCopy* by_features = testing::Find(results, "features", 1);
  EXPECT_GT(by_image->extract_ms, 0.0f);
  EXPECT_EQ(by_features->extract_ms, 0.0f);  // nothing extracted on the server
  // The same features, so the same matches, inliers and pose against the same nodes.
  EXPECT_EQ(by_features->node_ids, by_image->node_ids);
  EXPECT_TRUE(by_image->success) << by_image->failure;
  EXPECT_TRUE(by_features->success) << by_features->failure;
  EXPECT_GT(by_image->num_inliers, 20u);
  EXPECT_EQ(by_features->num_matches, by_image->num_matches);
  EXPECT_NEAR(by_features->num_inliers, by_image->num_inliers, 2);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(by_features->position[i], by_image->position[i], 1e-3) << i;
  std::cout << "image: " << by_image->num_inliers << "/" << by_image->num_matches << " inliers, extract "
            << by_image->extract_ms << " ms; features: " << by_features->num_inliers << "/" << by_features->num_matches
            << " inliers, extract " << by_features->extract_ms << " ms\n";
  // Counted: the four that reached the matcher (Cyclone refuses to serialise the oversize one,
  // whose keypoints exceed the IDL bound) are in its summary.
  ::testing::internal::CaptureStderr();
  EXPECT_TRUE(matcher->Shutdown().ok());
  const std::string log = ::testing::internal::GetCapturedStderr();
  EXPECT_NE(log.find("0 superseded, 4 invalid dropped"), std::string::npos) << log;
}

// shard_cache_nodes > 0: the same component over the file's node shards answers a request with
// the nodes it used (random map descriptors: a real attempt that finds no pose).
TEST_F(ServerComponentsTest, ShardModeServesRequests) {
  auto matcher = StartPoseMatcher("shard_cache_nodes: 2\n");
  ASSERT_TRUE(matcher);
  runtime::Participant device(kDomain);
  Requester requester(device, prefix_);
  ASSERT_TRUE(requester.WaitMatched());
  RequestData unknown = CorridorRequest("unknown", 1);
  unknown.node_ids = {424242};
  ASSERT_TRUE(requester.SendChecked(unknown));
  ASSERT_TRUE(HasResult(requester.results, "unknown", 1));
  RequestData good = CorridorRequest("good", 1);
  good.node_ids = {map_.nodes[0].node_id, map_.nodes[1].node_id, map_.nodes[2].node_id};
  ASSERT_TRUE(requester.SendChecked(good));
  ASSERT_TRUE(HasResult(requester.results, "good", 1));
  const std::vector<ResultCopy> results = requester.results.items();
  EXPECT_NE(testing::Find(results, "unknown", 1)->failure.find("none of the 1 requested nodes"), std::string::npos);
  const ResultCopy* g = testing::Find(results, "good", 1);
  EXPECT_FALSE(g->success);
  EXPECT_EQ(g->failure.find("map: "), std::string::npos) << g->failure;  // the shards were read
  EXPECT_EQ(g->node_ids, good.node_ids);
  EXPECT_GT(g->extract_ms, 0.0f);
  EXPECT_TRUE(matcher->Shutdown().ok());
}

TEST_F(ServerComponentsTest, StaleRequestIsSupersededButStillAnswered) {
  auto matcher = StartPoseMatcher();  // max_queue_per_device 1 (default), one worker
  ASSERT_TRUE(matcher);
  runtime::Participant device(kDomain);
  Requester requester(device, prefix_);
  ASSERT_TRUE(requester.WaitMatched());
  std::vector<RequestData> requests;
  for (uint64_t id = 1; id <= 3; ++id) requests.push_back(CorridorRequest("phone", id));
  for (RequestData& r : requests) ASSERT_TRUE(requester.SendChecked(r));  // back to back
  ASSERT_TRUE(requester.results.WaitForCount(3, 30s));
  std::this_thread::sleep_for(200ms);
  const std::vector<ResultCopy> results = requester.results.items();
  ASSERT_EQ(results.size(), 3u);  // exactly one answer per request
  int superseded = 0;
  for (uint64_t id = 1; id <= 3; ++id) {
    const ResultCopy* r = testing::Find(results, "phone", id);
    ASSERT_NE(r, nullptr) << id;
    if (r->failure.rfind("superseded by request ", 0) == 0) ++superseded;
  }
  // One worker busy for a few hundred ms per request and three requests back to back: at least
  // one waits while a newer one arrives (which one depends on when the worker picks up request 1).
  EXPECT_GE(superseded, 1);
  EXPECT_LE(superseded, 2);
  // The newest is never superseded; a superseded one names the next request.
  EXPECT_EQ(testing::Find(results, "phone", 3)->failure.find("superseded"), std::string::npos);
  for (uint64_t id = 1; id <= 2; ++id) {
    const std::string& f = testing::Find(results, "phone", id)->failure;
    if (f.rfind("superseded", 0) == 0) {
      EXPECT_EQ(f, "superseded by request " + std::to_string(id + 1));
    }
  }
  EXPECT_TRUE(matcher->Shutdown().ok());
}

TEST_F(ServerComponentsTest, TwoDevicesAreServedInTurn) {
  auto matcher = StartPoseMatcher("max_queue_per_device: 8\n");
  ASSERT_TRUE(matcher);
  runtime::Participant device(kDomain);
  Requester requester(device, prefix_);
  ASSERT_TRUE(requester.WaitMatched());
  std::vector<RequestData> requests;
  for (uint64_t id = 1; id <= 6; ++id) requests.push_back(CorridorRequest("busy", id));
  requests.push_back(CorridorRequest("quiet", 1));
  for (RequestData& r : requests) ASSERT_TRUE(requester.SendChecked(r));
  ASSERT_TRUE(requester.results.WaitForCount(7, 60s));
  const std::vector<ResultCopy> results = requester.results.items();
  size_t quiet_position = results.size();
  for (size_t i = 0; i < results.size(); ++i) {
    if (results[i].device_id == "quiet") quiet_position = i;
  }
  std::ostringstream order;
  for (const ResultCopy& r : results) order << r.device_id << r.request_id << " ";
  // Round-robin: the quiet device waits for at most the busy device's request in progress and
  // one more, not for all six.
  EXPECT_LE(quiet_position, 2u) << order.str();
  for (const ResultCopy& r : results) EXPECT_EQ(r.failure.find("superseded"), std::string::npos) << order.str();
  std::cout << "answer order: " << order.str() << "\n";
  EXPECT_TRUE(matcher->Shutdown().ok());
}

// How many matchers the presence topic shows alive, polled until it is `n` (false on timeout).
bool WaitForLiveMatchers(runtime::StateReader<emloc_msg_dds__MatcherPresence_>& presence, size_t n,
                         std::chrono::milliseconds timeout = 10s) {
  const auto end = Clock::now() + timeout;
  do {
    if (presence.ReadAlive([](const emloc_msg_dds__MatcherPresence_&) {}) == n) return true;
    std::this_thread::sleep_for(20ms);
  } while (Clock::now() < end);
  return false;
}

TEST_F(ServerComponentsTest, TwoMatchersSplitTheDevicesAndOneTakesOverWhenTheOtherStops) {
  // liveliness_ms 500: each matcher re-reads the presence topic every 50 ms.
  auto a = StartPoseMatcher("matcher_id: matcher_a\nliveliness_ms: 500\n");
  auto b = StartPoseMatcher("matcher_id: matcher_b\nliveliness_ms: 500\n");
  ASSERT_TRUE(a && b);
  runtime::Participant device(kDomain);
  runtime::StateReader<emloc_msg_dds__MatcherPresence_> presence(
      device, runtime::RosTopicName(runtime::MatcherPresenceTopic(prefix_)),
      runtime::QosProfile::Presence(0ms));
  ASSERT_TRUE(WaitForLiveMatchers(presence, 2));
  std::this_thread::sleep_for(300ms);  // both matchers re-read it (every 50 ms)
  Requester requester(device, prefix_);
  ASSERT_TRUE(requester.WaitMatched());

  std::vector<std::string> devices;
  for (int i = 0; i < 8; ++i) devices.push_back("device" + std::to_string(i));
  const RequestSplit split({{"matcher_a", "synthetic", 1}, {"matcher_b", "synthetic", 1}});
  std::vector<RequestData> first;
  for (const std::string& d : devices) first.push_back(CorridorRequest(d, 1));
  for (RequestData& r : first) ASSERT_TRUE(requester.SendChecked(r));
  ASSERT_TRUE(requester.results.WaitForCount(8, 60s));
  std::this_thread::sleep_for(500ms);  // a duplicate answer would arrive by now
  std::vector<ResultCopy> results = requester.results.items();
  ASSERT_EQ(results.size(), 8u);  // one answer per request: each device had one owner
  // The devices the split gives matcher_a were all answered by one writer, matcher_b's by another.
  std::map<std::string, std::set<dds_instance_handle_t>> writers_of;
  for (const std::string& d : devices) {
    const ResultCopy* r = testing::Find(results, d, 1);
    ASSERT_NE(r, nullptr) << d;
    EXPECT_EQ(r->failure.find("superseded"), std::string::npos) << r->failure;
    writers_of[split.OwnerOf(d, "synthetic")].insert(r->writer);
  }
  ASSERT_EQ(writers_of.size(), 2u) << "eight devices, all on one matcher";
  ASSERT_EQ(writers_of["matcher_a"].size(), 1u);
  ASSERT_EQ(writers_of["matcher_b"].size(), 1u);
  const dds_instance_handle_t writer_a = *writers_of["matcher_a"].begin();
  EXPECT_NE(writer_a, *writers_of["matcher_b"].begin());

  // matcher_b stops (its presence is unregistered): matcher_a answers every device.
  EXPECT_TRUE(b->Shutdown().ok());
  ASSERT_TRUE(WaitForLiveMatchers(presence, 1));
  std::this_thread::sleep_for(300ms);
  std::vector<RequestData> second;
  for (const std::string& d : devices) second.push_back(CorridorRequest(d, 2));
  for (RequestData& r : second) ASSERT_TRUE(requester.SendChecked(r));
  ASSERT_TRUE(requester.results.WaitForCount(16, 60s));
  std::this_thread::sleep_for(500ms);
  results = requester.results.items();
  EXPECT_EQ(results.size(), 16u);  // b's kept requests were answered already: not taken over again
  for (const std::string& d : devices) {
    const ResultCopy* r = testing::Find(results, d, 2);
    ASSERT_NE(r, nullptr) << d;
    EXPECT_EQ(r->writer, writer_a) << d;
  }
  EXPECT_TRUE(a->Shutdown().ok());
}

// A pose_matcher in a child emloc_launch, killed with SIGKILL and started again.
pid_t SpawnLaunch(const fs::path& config, const fs::path& log) {
  const pid_t child = fork();
  if (child == 0) {
    const std::string exe = (::emloc::testing::BinDir() / "emloc_launch").string();
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    ::dup2(fd, 1);
    ::dup2(fd, 2);
    execl(exe.c_str(), exe.c_str(), config.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  return child;
}

std::string ReadText(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

TEST_F(ServerComponentsTest, PoseMatcherServesAgainAfterKillAndRestart) {
  const fs::path config = dir_.path() / "matcher.yaml";
  std::ofstream(config) << "launch:\n  domain_id: " << kLaunchDomain
                        << "\ncomponents:\n  matcher:\n    type: pose_matcher\n    parameters:\n"
                           "      map: " << map_path_.string() << "\n      topic_prefix: " << prefix_
                        << "\n      max_features: 500\n      summary_period_s: 0\n";
  const fs::path log = dir_.path() / "matcher.log";
  runtime::Participant device(kLaunchDomain);
  Requester requester(device, prefix_);
  RequestData request = CorridorRequest("phone", 0);

  // Sends a new request every 200 ms until one sent at or after `since` is answered.
  auto first_answer_after = [&](Clock::time_point since, std::chrono::seconds timeout) -> bool {
    const uint64_t first_id = request.request_id + 1;
    const auto deadline = Clock::now() + timeout;
    while (Clock::now() < deadline) {
      ++request.request_id;
      requester.SendChecked(request);
      const bool answered = requester.results.WaitUntil(
          [&](const std::vector<ResultCopy>& v) {
            for (const ResultCopy& r : v) {
              if (r.request_id >= first_id && r.arrived >= since) return true;
            }
            return false;
          },
          200ms);
      if (answered) return true;
    }
    return false;
  };

  pid_t child = SpawnLaunch(config, log);
  ASSERT_GT(child, 0);
  ASSERT_TRUE(first_answer_after(Clock::now(), 60s)) << ReadText(log);

  ASSERT_EQ(kill(child, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  EXPECT_TRUE(WIFSIGNALED(status));
  std::this_thread::sleep_for(500ms);

  const auto restart = Clock::now();
  child = SpawnLaunch(config, log);
  ASSERT_GT(child, 0);
  const bool back = first_answer_after(restart, std::chrono::seconds(60));
  const double seconds = std::chrono::duration<double>(Clock::now() - restart).count();
  kill(child, SIGINT);
  waitpid(child, &status, 0);
  ASSERT_TRUE(back) << ReadText(log);
  std::printf("pose_matcher restart -> first MatchResult: %.2f s (map load, DDS discovery, one request)\n",
              seconds);
}

// launch_configs/server.yaml as shipped, with the synthetic map in place of the templeRing one.
TEST_F(ServerComponentsTest, ServerLaunchConfigRuns) {
  std::string text = ReadText(::emloc::testing::SourceDir() / "launch_configs/server.yaml");
  const std::string shipped = "../build/maps/temple.emloc";
  for (size_t at; (at = text.find(shipped)) != std::string::npos;) text.replace(at, shipped.size(), map_path_.string());
  text.replace(text.find("launch:\n"), 8, "launch:\n  domain_id: " + std::to_string(kLaunchDomain) + "\n");
  const fs::path config = dir_.path() / "server.yaml";
  std::ofstream(config) << text;
  const auto run = ::emloc::testing::RunCommand((::emloc::testing::BinDir() / "emloc_launch").string() + " " +
                                                config.string() + " --duration 3 2>&1");
  EXPECT_EQ(run.exit_code, 0) << run.output;
  EXPECT_NE(run.output.find("map 'synthetic' (synthetic.emloc): 6 nodes"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("2 worker(s)"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("points load on request"), std::string::npos) << run.output;
}

// --- camera -----------------------------------------------------------------------------------

struct ImageCopy {
  std::vector<uint8_t> data;
  std::string format;
};
struct InfoCopy {
  uint32_t width = 0, height = 0;
  double k[9] = {};
};

class CameraListener {
 public:
  CameraListener(runtime::Participant& participant, const std::string& prefix, const std::string& device)
      : images_reader_(participant, runtime::RosTopicName(runtime::ImageTopic(prefix, device)),
                       runtime::QosProfile::State(runtime::kImageDepth),
                       [this](const sensor_msgs_msg_dds__CompressedImage_& m, const dds_sample_info_t&) {
                         images.Push({std::vector<uint8_t>(m.data._buffer, m.data._buffer + m.data._length),
                                      m.format});
                       }),
        info_reader_(participant, runtime::RosTopicName(runtime::CameraInfoTopic(prefix, device)),
                     runtime::QosProfile::State(runtime::kStateDepth),
                     [this](const sensor_msgs_msg_dds__CameraInfo_& m, const dds_sample_info_t&) {
                       InfoCopy c;
                       c.width = m.width;
                       c.height = m.height;
                       std::copy(m.k, m.k + 9, c.k);
                       infos.Push(c);
                     }) {}
  Inbox<ImageCopy> images;
  Inbox<InfoCopy> infos;

 private:
  runtime::Reader<sensor_msgs_msg_dds__CompressedImage_> images_reader_;
  runtime::Reader<sensor_msgs_msg_dds__CameraInfo_> info_reader_;
};

TEST_F(ServerComponentsTest, CameraPublishesAVideoFile) {
  const fs::path video = dir_.path() / "clip.avi";
  {
    cv::VideoWriter writer(video.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10.0, cv::Size(320, 240));
    ASSERT_TRUE(writer.isOpened());
    for (int i = 0; i < 5; ++i) {
      cv::Mat frame(240, 320, CV_8UC3, cv::Scalar(30, 30, 30));
      cv::circle(frame, cv::Point(40 + 50 * i, 120), 30, cv::Scalar(255, 200, 0), -1);
      writer.write(frame);
    }
  }
  CameraListener listener(*participant_, prefix_, "cam1");
  auto camera = MakeComponent("camera", "cam1", participant_,
                              "source: " + video.string() + "\nrate_hz: 20\njpeg_quality: 80\n"
                              "fx: 300\nfy: 310\ncx: 159.5\ncy: 119.5\ntopic_prefix: " + prefix_ + "\n");
  ASSERT_TRUE(camera);
  const runtime::Status configured = camera->Configure();
  ASSERT_TRUE(configured.ok()) << configured.message();
  ASSERT_TRUE(camera->Activate().ok());
  ASSERT_TRUE(listener.images.WaitForCount(5, 10s));
  std::this_thread::sleep_for(300ms);  // the file has 5 frames: no more come
  EXPECT_TRUE(camera->Shutdown().ok());
  const auto images = listener.images.items();
  EXPECT_EQ(images.size(), 5u);
  ASSERT_FALSE(images.empty());
  EXPECT_EQ(images.front().format, "jpeg");
  const cv::Mat decoded = cv::imdecode(images.back().data, cv::IMREAD_COLOR);
  ASSERT_FALSE(decoded.empty());
  EXPECT_EQ(decoded.cols, 320);
  EXPECT_EQ(decoded.rows, 240);
  // The last frame's disc is at x = 240 (blue-green on grey): the frames are the file's, in order.
  const cv::Vec3b centre = decoded.at<cv::Vec3b>(120, 240);
  EXPECT_GT(centre[0], 180) << "frame content";
  ASSERT_TRUE(listener.infos.WaitForCount(5, 5s));
  const InfoCopy info = listener.infos.items().front();
  EXPECT_EQ(info.width, 320u);
  EXPECT_DOUBLE_EQ(info.k[0], 300.0);
  EXPECT_DOUBLE_EQ(info.k[4], 310.0);
  EXPECT_DOUBLE_EQ(info.k[2], 159.5);
}

TEST_F(ServerComponentsTest, CameraReadsAnImageSequenceScaledDown) {
  CameraListener listener(*participant_, prefix_, "cam2");
  const std::string pattern = (::emloc::testing::SourceDir() / "data/sample/corridor_floor1/frame%05d.jpg").string();
  auto camera = MakeComponent("camera", "cam2", participant_,
                              "source: " + pattern + "\nrate_hz: 20\nmax_width: 480\ntopic_prefix: " + prefix_ + "\n");
  ASSERT_TRUE(camera);
  const runtime::Status configured = camera->Configure();
  ASSERT_TRUE(configured.ok()) << configured.message();
  ASSERT_TRUE(camera->Activate().ok());
  ASSERT_TRUE(listener.images.WaitForCount(3, 10s));
  ASSERT_TRUE(listener.infos.WaitForCount(3, 10s));
  EXPECT_TRUE(camera->Shutdown().ok());
  const cv::Mat decoded = cv::imdecode(listener.images.items().front().data, cv::IMREAD_COLOR);
  EXPECT_EQ(decoded.cols, 480);
  EXPECT_EQ(decoded.rows, 270);
  const cv::Mat original = cv::imread(::emloc::testing::SourceDir() / "data/sample/corridor_floor1/frame00001.jpg");
  cv::Mat scaled;
  cv::resize(original, scaled, decoded.size(), 0, 0, cv::INTER_AREA);
  EXPECT_LT(cv::norm(scaled, decoded, cv::NORM_L1) / scaled.total() / 3.0, 6.0) << "first frame of the sequence";
  // The default intrinsics (width of the 960 px source), scaled by 0.5.
  const InfoCopy info = listener.infos.items().front();
  EXPECT_EQ(info.width, 480u);
  EXPECT_DOUBLE_EQ(info.k[0], 480.0);
  EXPECT_DOUBLE_EQ(info.k[2], 239.5);
}

TEST_F(ServerComponentsTest, MissingCameraSourceFailsInOneLine) {
  for (const std::string& source : {(dir_.path() / "absent.avi").string(),
                                    (dir_.path() / "nodir/frame%05d.jpg").string(), std::string("97")}) {
    auto camera = MakeComponent("camera", "cam3", participant_, "source: " + source + "\n");
    ASSERT_TRUE(camera);
    const runtime::Status status = camera->Configure();
    EXPECT_FALSE(status.ok()) << source;
    EXPECT_NE(status.message().find("cannot open source '" + source + "'"), std::string::npos) << status.message();
    EXPECT_EQ(status.message().find('\n'), std::string::npos) << status.message();
  }
  auto no_device = MakeComponent("camera", "", participant_, "source: 0\n");
  ASSERT_TRUE(no_device);
  EXPECT_NE(no_device->Configure().message().find("needs a device_id"), std::string::npos);
}

}  // namespace
}  // namespace emloc::server
