// One loop: the demo's robot (tests/testing/corridor_robot.h: REAL images, SIMULATED odometry,
// WiFi and magnetometer) runs once through the components over real Cyclone DDS (sensor_sim ->
// localizer <-> pose_matcher, in a child emloc_launch) and once through the replay driver
// (components/replay) in this process. The localizer runs on the replay clock (clock: sensor) with
// the matcher's answers applied at a fixed latency (match_latency_s), which the replay driver
// applies too; sensor_sim plays at half speed (slower under a sanitizer) so the matcher always
// answers within that latency.
// Both must ask for the same nodes for the same images, get the same answers, and publish the
// same poses (within 1 mm). Domain 80. Run twice: the localizer sends the images, or it extracts
// the features on the device and sends those (match_input: features; MatchRequest.features) while
// the replay driver's MatchService extracts from the images: the same extractor either way.

#include <chrono>
#include <fstream>
#include <mutex>
#include <thread>

#include <gtest/gtest.h>

#include "emloc/core/map_io.h"
#include "emloc/localizer/device_localizer.h"
#include "emloc/replay/replay.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/server/match_service.h"
#include "emloc.h"
#include "geometry_msgs.h"
#include "tests/testing/child_process.h"
#include "tests/testing/corridor_robot.h"
#include "tests/testing/test_env.h"

namespace emloc {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

// Under a sanitizer sensor_sim plays slower (testing::kSanitizerSlowdown): the latency is on the
// sensor clock, so each second of it gives the matcher 1 / kSimSpeed s of wall time, and the
// replay (the same latency, the same streams) is unchanged.
constexpr double kLatencyS = 1.0;  // sensor time
constexpr double kSimSpeed = 0.5 / testing::kSanitizerSlowdown;
constexpr int kDomain = 80;

struct Request {
  uint64_t id = 0;
  int64_t image_stamp_ns = 0;
  std::vector<uint32_t> nodes;
  uint32_t image_bytes = 0;
  uint32_t features = 0;  // keypoints sent instead of the image
};

struct Pose {
  int64_t stamp_ns = 0;
  Eigen::Vector3d position;
};

// What this process receives from the launch.
struct Received {
  Received(runtime::Participant& participant, const std::string& prefix) {
    const auto state = runtime::QosProfile::State(runtime::kStateDepth);
    poses_reader.emplace(participant, runtime::RosTopicName(runtime::PoseTopic(prefix, "robot1")), state,
                         [this](const geometry_msgs_msg_dds__PoseWithCovarianceStamped_& m, const dds_sample_info_t&) {
                           std::lock_guard<std::mutex> lock(mutex);
                           const auto& p = m.pose.pose.position;
                           poses.push_back({runtime::FromRosTime(m.header.stamp), Eigen::Vector3d(p.x, p.y, p.z)});
                         });
    request_reader.emplace(participant, runtime::RosTopicName(runtime::MatchRequestTopic(prefix)), state,
                           [this](const emloc_msg_dds__MatchRequest_& m, const dds_sample_info_t&) {
                             std::lock_guard<std::mutex> lock(mutex);
                             Request r;
                             r.id = m.request_id;
                             r.image_stamp_ns = runtime::FromRosTime(m.header.stamp);
                             r.nodes.assign(m.node_ids._buffer, m.node_ids._buffer + m.node_ids._length);
                             r.image_bytes = m.image.data._length;
                             r.features = m.features.keypoints._length / 2;
                             requests.push_back(r);
                           });
    result_reader.emplace(participant, runtime::RosTopicName(runtime::MatchResultTopic(prefix)), state,
                          [this](const emloc_msg_dds__MatchResult_& m, const dds_sample_info_t&) {
                            std::lock_guard<std::mutex> lock(mutex);
                            results[m.request_id] = m.success;
                          });
  }
  std::mutex mutex;
  std::vector<Pose> poses;
  std::vector<Request> requests;
  std::map<uint64_t, bool> results;
  // Last: destroyed first, so no callback runs on a half-destroyed object.
  std::optional<runtime::Reader<geometry_msgs_msg_dds__PoseWithCovarianceStamped_>> poses_reader;
  std::optional<runtime::Reader<emloc_msg_dds__MatchRequest_>> request_reader;
  std::optional<runtime::Reader<emloc_msg_dds__MatchResult_>> result_reader;
};

std::string ReadText(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

class OneLoopTest : public ::testing::TestWithParam<std::string> {};

TEST_P(OneLoopTest, ComponentsOverDdsAndTheReplayDriverAgree) {
  const std::string match_input = GetParam();
  testing::TempDir dir;
  testing::CorridorRobot robot;
  std::string error;
  ASSERT_TRUE(testing::MakeCorridorRobot(dir.path(), &robot, &error)) << error;
  const std::string prefix = "emloc_one_loop_" + std::to_string(::getpid());
  const fs::path config = dir.path() / "one_loop.yaml";
  std::ofstream(config) << "launch:\n  domain_id: " << kDomain << "\n  shutdown_timeout_s: 3\n"
                        << "components:\n"
                        << "  matcher:\n    type: pose_matcher\n    parameters:\n"
                        << "      map: " << robot.map_file.string() << "\n"
                        << "      threads: 1\n      max_features: 4096\n      topic_prefix: " << prefix << "\n"
                        << "  sim:\n    type: sensor_sim\n    device_id: robot1\n    parameters:\n"
                        << "      colmap_model: " << (robot.sample / "reference").string() << "\n"
                        << "      align_to_map: " << robot.map_file.string() << "\n"
                        << "      metres_per_unit: " << testing::CorridorRobot::kMetresPerUnit << "\n"
                        << "      kind: robot\n      walk_speed_mps: " << testing::CorridorRobot::kWalkSpeedMps << "\n"
                        << "      seed: " << testing::CorridorRobot::kSeed << "\n"
                        << "      image_dir: " << robot.sample.string() << "\n"
                        << "      images_every: " << testing::CorridorRobot::kImagesEvery << "\n"
                        << "      image_offset: " << testing::CorridorRobot::kImageOffset << "\n"
                        << "      speed: " << kSimSpeed << "\n      start_delay_ms: 3000\n      shutdown_when_done: true\n"
                        << "      topic_prefix: " << prefix << "\n"
                        << "  localizer:\n    type: localizer\n    device_id: robot1\n    parameters:\n"
                        << "      map: " << robot.map_file.string() << "\n"
                        << "      metres_per_unit: " << testing::CorridorRobot::kMetresPerUnit << "\n"
                        << "      camera: true\n      propose_k: 5\n      min_inliers: 8\n      fix_valid_s: 3.0\n"
                        << "      clock: sensor\n      match_latency_s: " << kLatencyS << "\n"
                        << "      match_input: " << match_input << "\n"
                        << "      topic_prefix: " << prefix << "\n";
  runtime::Participant participant(kDomain);
  Received got(participant, prefix);
  const fs::path log_file = dir.path() / "launch.log";
  testing::ChildProcess launch({"/bin/sh", "-c",
                                "exec " + (testing::BinDir() / "emloc_launch").string() + " " + config.string() + " > " +
                                    log_file.string() + " 2>&1"});
  const std::optional<int> code = launch.Wait(240s);
  const std::string log = ReadText(log_file);
  ASSERT_TRUE(code.has_value()) << "emloc_launch did not finish\n" << log;
  ASSERT_EQ(*code, 0) << log;
  EXPECT_NE(log.find("late answers 0"), std::string::npos) << "the matcher missed the fixed latency\n" << log;
  if (match_input == "features") {
    EXPECT_NE(log.find("features extracted on the device "), std::string::npos) << log;
  }
  std::this_thread::sleep_for(300ms);

  // The same streams through the replay driver, with the components' settings.
  const auto device_map = localizer::LoadCameraMap(robot.map_file, testing::CorridorRobot::kMetresPerUnit, {}, &error);
  ASSERT_TRUE(device_map) << error;
  localizer::DeviceLocalizerOptions options;
  options.propose_k = 5;
  options.min_inliers = 8;
  options.online.fix_valid_s = 3.0;
  localizer::DeviceLocalizer device(*device_map, options);
  const std::optional<core::Map> served = core::ReadMap(robot.map_file, &error);
  ASSERT_TRUE(served) << error;
  server::MatchServiceOptions matcher_options;
  matcher_options.map_id = device_map->map_id;
  matcher_options.features.max_num_features = 4096;
  server::MatchService matcher(*served, matcher_options);
  replay::ReplayOptions replay_options;
  replay_options.fixed_latency_s = kLatencyS;
  const replay::ReplayLog replayed = replay::Replay(robot.streams, &device, &matcher, device_map->map_id, replay_options);

  std::lock_guard<std::mutex> lock(got.mutex);
  // Requests: the same images, the same proposed nodes in the same order.
  ASSERT_GE(replayed.requests.size(), 5u);
  ASSERT_EQ(got.requests.size(), replayed.requests.size()) << log;
  size_t fixes = 0;
  for (size_t i = 0; i < got.requests.size(); ++i) {
    EXPECT_EQ(got.requests[i].image_stamp_ns, replayed.requests[i].plan.image_stamp_ns) << "request " << i;
    EXPECT_EQ(got.requests[i].nodes, replayed.requests[i].plan.map_node_ids) << "request " << i;
    if (match_input == "features") {
      EXPECT_EQ(got.requests[i].image_bytes, 0u) << "request " << i;
      EXPECT_GT(got.requests[i].features, 100u) << "request " << i;
    } else {
      EXPECT_GT(got.requests[i].image_bytes, 0u) << "request " << i;
      EXPECT_EQ(got.requests[i].features, 0u) << "request " << i;
    }
    ASSERT_TRUE(got.results.count(got.requests[i].id)) << "request " << i << " unanswered";
    EXPECT_EQ(got.results.at(got.requests[i].id), replayed.answers[i].answer.success) << "request " << i;
    fixes += replayed.answers[i].outcome == localizer::DeviceLocalizer::MatchOutcome::kApplied;
  }
  EXPECT_GE(fixes, 3u);
  // Poses: the same sequence. A fix answered after the last input is applied by the replay only.
  size_t compared = 0;
  double worst_m = 0.0;
  for (size_t i = 0; i < got.poses.size() && i < replayed.poses.size(); ++i) {
    ASSERT_EQ(got.poses[i].stamp_ns, replayed.poses[i].stamp_ns) << "pose " << i;
    worst_m = std::max(worst_m, (got.poses[i].position - replayed.poses[i].position).norm());
    ++compared;
  }
  EXPECT_GE(compared + 1, replayed.poses.size());
  EXPECT_GT(compared, 50u);
  EXPECT_LT(worst_m * testing::CorridorRobot::kMetresPerUnit, 1e-3) << "worst difference " << worst_m << " map units";
  std::cout << "one loop (" << match_input << "): " << got.requests.size() << " requests, " << fixes << " fixes, " << compared
            << " poses compared, worst difference " << worst_m * testing::CorridorRobot::kMetresPerUnit * 1e3 << " mm\n";
}

INSTANTIATE_TEST_SUITE_P(MatchInput, OneLoopTest, ::testing::Values("image", "features"));

}  // namespace
}  // namespace emloc
