#include "emloc/replay/replay.h"

#include <cmath>
#include <fstream>
#include <iterator>

#include <gtest/gtest.h>

#include "emloc/core/map_io.h"
#include "emloc/sidechannel/floor_protocol.h"
#include "tests/testing/corridor_robot.h"
#include "tests/testing/test_env.h"

namespace emloc::replay {
namespace {

namespace fs = std::filesystem;
using localizer::DeviceLocalizer;

// The demo's robot (tests/testing/corridor_robot.h): REAL images, SIMULATED side channels.
class CorridorRobot : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string error;
    testing::CorridorRobot robot;
    ASSERT_TRUE(testing::MakeCorridorRobot(dir_.path(), &robot, &error)) << error;
    map_file_ = robot.map_file;
    map_ = std::move(robot.map);
    trace_ = std::move(robot.trace);
    streams_ = std::move(robot.streams);
    device_map_ = localizer::LoadCameraMap(map_file_, testing::CorridorRobot::kMetresPerUnit, {}, &error);
    ASSERT_TRUE(device_map_) << error;
    options_.propose_k = 5;
    options_.online.fix_valid_s = 3.0;
    matcher_options_.map_id = device_map_->map_id;
    matcher_options_.features.max_num_features = 4096;
  }

  // Runs the walk once; the error of the last estimate against the walk's ground truth (metres).
  ReplayLog Run(const ReplayOptions& options, double* final_error_m, DeviceLocalizer** out = nullptr) {
    device_.emplace(*device_map_, options_);
    server::MatchService matcher(map_, matcher_options_);
    ReplayLog log = Replay(streams_, &*device_, &matcher, device_map_->map_id, options);
    const auto truth = sidechannel::InterpolateGroundTruth(trace_.waypoints, device_->online().applied_stamp_ns());
    *final_error_m = truth ? (device_->online().Estimate(1).position_m - *truth).norm() : 1e9;
    if (out) *out = &*device_;
    return log;
  }

  testing::TempDir dir_;
  fs::path map_file_;
  core::Map map_;
  core::SensorTrace trace_;
  DeviceStreams streams_;
  std::optional<localizer::DeviceMap> device_map_;
  localizer::DeviceLocalizerOptions options_;
  server::MatchServiceOptions matcher_options_;
  std::optional<DeviceLocalizer> device_;
};

TEST_F(CorridorRobot, RealImagesFixTheRobotThroughTheShippedLoop) {
  ASSERT_EQ(streams_.images.size(), 20u);
  ASSERT_GT(streams_.odometry.size(), 10u);
  ASSERT_GT(streams_.wifi.size(), 3u);
  ReplayOptions options;
  // Fixed, so that what is asserted does not depend on the host's load (a measured latency grows
  // with it, and fewer requests fit the walk); MeasuredLatencyIsTheAnswersStageTimes checks that mode.
  options.fixed_latency_s = 0.3;
  double error_m = 0.0;
  DeviceLocalizer* device = nullptr;
  const ReplayLog log = Run(options, &error_m, &device);
  ASSERT_GE(log.requests.size(), 5u);
  EXPECT_EQ(log.answers.size(), log.requests.size());
  size_t applied = 0;
  for (const auto& a : log.answers) {
    applied += a.outcome == DeviceLocalizer::MatchOutcome::kApplied;
    EXPECT_GT(a.arrival_ns, 0);
    EXPECT_GT(a.answer.extract_ms, 0.0);
  }
  for (size_t i = 0; i < log.requests.size(); ++i) {
    EXPECT_LE(log.requests[i].plan.map_node_ids.size(), 5u);
    EXPECT_GT(log.answers[i].arrival_ns, log.requests[i].sent_ns);  // answered later, on the replay clock
  }
  EXPECT_GE(applied, 3u);
  EXPECT_EQ(device->stats().successes, applied);
  EXPECT_EQ(device->Status().match_attempts, log.requests.size());
  size_t fix_poses = 0;
  for (const auto& p : log.poses) fix_poses += p.from_fix;
  EXPECT_EQ(fix_poses, applied);
  EXPECT_EQ(log.unreadable_images, 0u);
  EXPECT_LT(error_m, 1.0) << "final error " << error_m << " m";
  std::cout << "replay: " << log.requests.size() << " requests, " << applied << " fixes, " << log.poses.size()
            << " poses, final error " << error_m << " m\n";
}

// The default mode: each answer arrives at its request's replay time + the service's measured
// stage times x latency_scale + latency_overhead_s (asserted per answer; how many requests fit the
// walk depends on the host's speed, so only that some were made).
TEST_F(CorridorRobot, MeasuredLatencyIsTheAnswersStageTimes) {
  ReplayOptions options;
  options.latency_scale = 2.0;
  options.latency_overhead_s = 0.01;
  double error_m = 0.0;
  const ReplayLog log = Run(options, &error_m);
  ASSERT_GE(log.requests.size(), 1u);
  ASSERT_EQ(log.answers.size(), log.requests.size());
  for (size_t i = 0; i < log.requests.size(); ++i) {
    const server::MatchAnswer& a = log.answers[i].answer;
    EXPECT_GT(a.extract_ms, 0.0);
    const double latency_s = (a.extract_ms + a.match_ms + a.ransac_ms) * 1e-3 * 2.0 + 0.01;
    EXPECT_EQ(log.answers[i].arrival_ns - log.requests[i].sent_ns, std::llround(latency_s * 1e9)) << "request " << i;
  }
}

TEST_F(CorridorRobot, FixedLatencyGivesTheSameRunTwice) {
  ReplayOptions options;
  options.fixed_latency_s = 0.3;
  double e1 = 0.0, e2 = 0.0;
  const ReplayLog a = Run(options, &e1);
  const ReplayLog b = Run(options, &e2);
  ASSERT_EQ(a.requests.size(), b.requests.size());
  for (size_t i = 0; i < a.requests.size(); ++i) {
    EXPECT_EQ(a.requests[i].plan.map_node_ids, b.requests[i].plan.map_node_ids);
    EXPECT_EQ(a.requests[i].sent_ns, b.requests[i].sent_ns);
    EXPECT_EQ(a.answers[i].arrival_ns - a.requests[i].sent_ns, 300'000'000);
  }
  ASSERT_EQ(a.poses.size(), b.poses.size());
  for (size_t i = 0; i < a.poses.size(); ++i) {
    EXPECT_EQ(a.poses[i].stamp_ns, b.poses[i].stamp_ns);
    EXPECT_LT((a.poses[i].position - b.poses[i].position).norm(), 1e-9);
  }
  EXPECT_EQ(e1, e2);
}

TEST_F(CorridorRobot, PrecomputedFeaturesGiveTheRunOfTheirFiles) {
  ReplayOptions options;
  options.fixed_latency_s = 0.3;
  double by_file_m = 0.0, by_features_m = 0.0;
  const ReplayLog by_file = Run(options, &by_file_m);
  // The features the service would extract from each file, carried by the image instead.
  const server::MatchService extractor(map_, matcher_options_);
  for (ReplayImage& image : streams_.images) {
    std::ifstream in(image.path, std::ios::binary);
    const std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::string error;
    image.features = extractor.ExtractFeatures(bytes, &error);
    ASSERT_TRUE(image.features) << error;
    image.path = dir_.path() / "absent.jpg";  // never read
  }
  options.record_device_times = true;
  const ReplayLog by_features = Run(options, &by_features_m);
  EXPECT_EQ(by_features.unreadable_images, 0u);
  ASSERT_EQ(by_features.requests.size(), by_file.requests.size());
  ASSERT_GE(by_features.requests.size(), 5u);
  size_t successes = 0;
  for (size_t i = 0; i < by_file.requests.size(); ++i) {
    EXPECT_EQ(by_features.requests[i].plan.image_stamp_ns, by_file.requests[i].plan.image_stamp_ns);
    EXPECT_EQ(by_features.requests[i].plan.map_node_ids, by_file.requests[i].plan.map_node_ids);
    const server::MatchAnswer& a = by_features.answers[i].answer;
    EXPECT_EQ(a.extract_ms, 0.0);
    EXPECT_GT(by_file.answers[i].answer.extract_ms, 0.0);
    EXPECT_EQ(a.success, by_file.answers[i].answer.success);
    EXPECT_EQ(a.num_inliers, by_file.answers[i].answer.num_inliers);
    successes += a.success;
  }
  EXPECT_GE(successes, 3u);
  EXPECT_EQ(by_features_m, by_file_m);
  // One device time per event: every input, image and answer.
  const size_t events = streams_.odometry.size() + streams_.wifi.size() + streams_.magnetic.size() +
                        streams_.images.size() + by_features.answers.size();
  EXPECT_EQ(by_features.device_times.size(), events);
  EXPECT_TRUE(by_file.device_times.empty());  // not asked for
  double total_ms = 0.0;
  for (const auto& t : by_features.device_times) {
    EXPECT_GE(t.ms, 0.0);
    total_ms += t.ms;
  }
  EXPECT_GT(total_ms, 0.0);
}

TEST_F(CorridorRobot, MissingImagesAndNoMatcherDoNotBreakTheRun) {
  for (auto& image : streams_.images) image.path = dir_.path() / "absent.jpg";
  ReplayOptions options;
  double error_m = 0.0;
  const ReplayLog log = Run(options, &error_m);
  EXPECT_EQ(log.unreadable_images, log.requests.size());
  for (const auto& a : log.answers) {
    EXPECT_FALSE(a.answer.success);
    EXPECT_EQ(a.outcome, DeviceLocalizer::MatchOutcome::kNoPose);
  }
  // Without a matcher the images are ignored: the side channels alone.
  device_.emplace(*device_map_, options_);
  const ReplayLog alone = Replay(streams_, &*device_, nullptr, "", options);
  EXPECT_TRUE(alone.requests.empty());
  EXPECT_FALSE(alone.poses.empty());
  options.latency_scale = -1.0;
  EXPECT_THROW(Replay(streams_, &*device_, nullptr, "", options), std::invalid_argument);
}

// A recorded trace's frames: relative paths resolved against the trace's folder, absolute ones
// kept, each with the newest CameraInfo at or before it (in stamp order whatever the records'),
// a frame before any CameraInfo left out and counted.
TEST(ImagesFromTraceTest, FramesGetTheirFolderAndTheNewestCameraInfo) {
  core::SensorTrace trace;
  core::CameraInfoSample a, b;
  a.stamp_ns = 100;
  a.camera.width = 640;
  b.stamp_ns = 300;
  b.camera.width = 960;
  trace.camera_info = {b, a};
  trace.images = {{400, "images/400.jpg"}, {50, "images/50.jpg"}, {100, "/abs/100.jpg"}, {250, "images/250.jpg"}};
  size_t without = 0;
  const std::vector<ReplayImage> images = ImagesFromTrace(trace, "/sessions/robot1", &without);
  EXPECT_EQ(without, 1u);
  ASSERT_EQ(images.size(), 3u);
  EXPECT_EQ(images[0].stamp_ns, 100);
  EXPECT_EQ(images[0].path, std::filesystem::path("/abs/100.jpg"));
  EXPECT_EQ(images[0].camera.width, 640u);
  EXPECT_EQ(images[1].path, std::filesystem::path("/sessions/robot1/images/250.jpg"));
  EXPECT_EQ(images[1].camera.width, 640u);
  EXPECT_EQ(images[2].stamp_ns, 400);
  EXPECT_EQ(images[2].camera.width, 960u);
}

}  // namespace
}  // namespace emloc::replay
