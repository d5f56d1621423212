// The sensor_sim component over real DDS (domain 41, in-process): every simulated stream
// arrives with the counts of the trace the library simulates for the same inputs, marked
// simulated; the real bundled corridor frames arrive as decodable JPEG with CameraInfo; with
// loop the walk goes back and forth with increasing stamps. Bad configurations fail Configure
// with a clear message.

#include <algorithm>
#include <atomic>
#include <cmath>
#include <chrono>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "emloc/core/map_io.h"
#include "emloc/runtime/component.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/registry.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/runtime/topic_types.h"
#include "emloc/simulation/simulate.h"
#include "emloc/simulation/test_maps.h"
#include "emloc.h"
#include "geometry_msgs.h"
#include "nav_msgs.h"
#include "sensor_msgs.h"
#include "tests/testing/test_env.h"

namespace emloc::simulation {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

constexpr dds_domainid_t kDomain = 41;

core::Map CorridorMap() { return testing_maps::BundledCorridorFramesMap(); }

struct Received {
  std::mutex mutex;
  size_t imu = 0, magnetic = 0, wifi = 0, odom = 0, images = 0, decoded = 0, camera_info = 0, ground_truth = 0;
  size_t not_marked = 0;   // frame_id without "simulated"
  size_t wifi_readings = 0;
  double wifi_rssi_sum = 0.0;
  double fx = 0.0;
};

bool Marked(const char* frame_id) { return frame_id != nullptr && std::string(frame_id).find("simulated") != std::string::npos; }

std::unique_ptr<runtime::Component> MakeSim(const std::shared_ptr<runtime::Participant>& participant,
                                            const std::string& yaml, std::atomic<bool>* done, std::string* error) {
  runtime::ComponentContext context;
  context.name = "sim";
  context.type = "sensor_sim";
  context.device_id = "dev";
  context.participant = participant;
  if (!runtime::Parameters::FromYamlText(yaml, "test.yaml", "sim", &context.parameters, error)) return nullptr;
  context.request_shutdown = [done](const std::string&) { *done = true; };
  return runtime::ComponentRegistry::Global().Create("sensor_sim", std::move(context), error);
}

TEST(SensorSimComponentTest, PublishesEverySimulatedStreamAndTheRealFrames) {
  testing::TempDir dir;
  const fs::path map_path = dir.path() / "corridor.emap";
  std::string error;
  const core::Map map = CorridorMap();
  ASSERT_TRUE(core::WriteMap(map, map_path, &error)) << error;
  const fs::path images = testing::SourceDir() / "data/sample/corridor_floor1";
  ASSERT_TRUE(fs::exists(images / "frame00040.jpg"));

  auto participant = std::make_shared<runtime::Participant>(kDomain);
  const std::string prefix = "emloc_sim_test_" + std::to_string(::getpid());
  Received got;
  runtime::Reader<sensor_msgs_msg_dds__Imu_> imu(
      *participant, runtime::RosTopicName(runtime::ImuTopic(prefix, "dev")), runtime::QosProfile::Sensor(runtime::kSensorDepth),
      [&](const sensor_msgs_msg_dds__Imu_& m, const dds_sample_info_t&) {
        std::lock_guard<std::mutex> lock(got.mutex);
        ++got.imu;
        got.not_marked += !Marked(m.header.frame_id);
      });
  runtime::Reader<sensor_msgs_msg_dds__MagneticField_> mag(
      *participant, runtime::RosTopicName(runtime::MagneticTopic(prefix, "dev")), runtime::QosProfile::Sensor(runtime::kSensorDepth),
      [&](const sensor_msgs_msg_dds__MagneticField_& m, const dds_sample_info_t&) {
        std::lock_guard<std::mutex> lock(got.mutex);
        ++got.magnetic;
        got.not_marked += !Marked(m.header.frame_id);
      });
  runtime::Reader<emloc_msg_dds__WifiScan_> wifi(
      *participant, runtime::RosTopicName(runtime::WifiTopic(prefix)), runtime::QosProfile::State(runtime::kWifiDepth),
      [&](const emloc_msg_dds__WifiScan_& m, const dds_sample_info_t&) {
        std::lock_guard<std::mutex> lock(got.mutex);
        ++got.wifi;
        got.wifi_readings += m.readings._length;
        for (uint32_t i = 0; i < m.readings._length; ++i) got.wifi_rssi_sum += m.readings._buffer[i].rssi_dbm;
        got.not_marked += !Marked(m.header.frame_id);
      });
  runtime::Reader<nav_msgs_msg_dds__Odometry_> odom(
      *participant, runtime::RosTopicName(runtime::OdometryTopic(prefix, "dev")), runtime::QosProfile::State(runtime::kStateDepth),
      [&](const nav_msgs_msg_dds__Odometry_& m, const dds_sample_info_t&) {
        std::lock_guard<std::mutex> lock(got.mutex);
        ++got.odom;
        got.not_marked += !Marked(m.header.frame_id);
      });
  runtime::Reader<sensor_msgs_msg_dds__CompressedImage_> image(
      *participant, runtime::RosTopicName(runtime::ImageTopic(prefix, "dev")), runtime::QosProfile::State(runtime::kImageDepth),
      [&](const sensor_msgs_msg_dds__CompressedImage_& m, const dds_sample_info_t&) {
        const std::vector<uint8_t> bytes(m.data._buffer, m.data._buffer + m.data._length);
        const cv::Mat decoded = cv::imdecode(bytes, cv::IMREAD_COLOR);
        std::lock_guard<std::mutex> lock(got.mutex);
        ++got.images;
        got.decoded += !decoded.empty() && decoded.cols == 960 && decoded.rows == 540 && std::string(m.format) == "jpeg";
        got.not_marked += !Marked(m.header.frame_id);
      });
  runtime::Reader<sensor_msgs_msg_dds__CameraInfo_> info(
      *participant, runtime::RosTopicName(runtime::CameraInfoTopic(prefix, "dev")), runtime::QosProfile::State(runtime::kStateDepth),
      [&](const sensor_msgs_msg_dds__CameraInfo_& m, const dds_sample_info_t&) {
        std::lock_guard<std::mutex> lock(got.mutex);
        ++got.camera_info;
        got.fx = m.k[0];
        got.not_marked += !Marked(m.header.frame_id);
      });
  runtime::Reader<geometry_msgs_msg_dds__PoseWithCovarianceStamped_> gt(
      *participant, runtime::RosTopicName(runtime::GroundTruthTopic(prefix, "dev")), runtime::QosProfile::State(runtime::kStateDepth),
      [&](const geometry_msgs_msg_dds__PoseWithCovarianceStamped_& m, const dds_sample_info_t&) {
        std::lock_guard<std::mutex> lock(got.mutex);
        ++got.ground_truth;
        got.not_marked += !Marked(m.header.frame_id);
      });

  std::atomic<bool> done{false};
  const std::string yaml = "map: " + map_path.string() + "\nkind: robot\nseed: 5\nnoise_seed: 9\nspeed: 20.0\n"
                           "walk_speed_mps: 1.0\nimage_dir: " + images.string() +
                           "\nimages_every: 2\nimage_offset: 1\nstart_delay_ms: 200\nshutdown_when_done: true\n"
                           "topic_prefix: " + prefix + "\n";
  auto sim = MakeSim(participant, yaml, &done, &error);
  ASSERT_TRUE(sim) << error;
  ASSERT_TRUE(sim->Configure().ok());
  ASSERT_TRUE(sim->Activate().ok());
  const auto deadline = std::chrono::steady_clock::now() + 30s;
  while (!done && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(20ms);
  ASSERT_TRUE(done) << "sensor_sim did not finish";
  std::this_thread::sleep_for(200ms);  // the last samples' callbacks
  ASSERT_TRUE(sim->Deactivate().ok());

  // The trace the library simulates for the same inputs.
  TrajectoryOptions options;
  options.walk_speed_mps = 1.0;
  const auto trajectory = TrajectoryFromMap(map, options, &error);
  ASSERT_TRUE(trajectory) << error;
  // World seed 5 (its APs and fields), the sensors' noise of seed 9 (noise_seed).
  const core::SensorTrace trace = SimulateTrace(*trajectory, SimulatedWorld(SensorModel{}, 5), 9, DeviceKind::kRobot);
  const core::SensorTrace seed5 = SimulateTrace(*trajectory, SensorModel{}, 5, DeviceKind::kRobot);
  std::lock_guard<std::mutex> lock(got.mutex);
  EXPECT_EQ(got.imu, trace.imu.size());
  EXPECT_EQ(got.magnetic, trace.magnetic.size());
  EXPECT_EQ(got.wifi, trace.wifi.size());
  EXPECT_EQ(got.odom, trace.odometry.size());
  EXPECT_EQ(got.ground_truth, trace.waypoints.size());
  EXPECT_EQ(got.images, 20u);  // frames 2, 4, ..., 40
  EXPECT_EQ(got.decoded, 20u);
  EXPECT_EQ(got.camera_info, 20u);
  EXPECT_NEAR(got.fx, 700.0, 1e-9);
  size_t readings = 0;
  for (const auto& s : trace.wifi) readings += s.observations.size();
  EXPECT_EQ(got.wifi_readings, readings);
  double rssi_sum = 0.0, seed5_sum = 0.0;
  for (const auto& scan : trace.wifi) {
    for (const auto& o : scan.observations) rssi_sum += o.rssi_dbm;
  }
  for (const auto& scan : seed5.wifi) {
    for (const auto& o : scan.observations) seed5_sum += o.rssi_dbm;
  }
  EXPECT_NEAR(got.wifi_rssi_sum, rssi_sum, 1e-3);
  EXPECT_GT(std::abs(got.wifi_rssi_sum - seed5_sum), 1.0);  // other noise than seed 5's
  EXPECT_GT(got.imu, 500u);
  EXPECT_EQ(got.not_marked, 0u);
}

// loop: true keeps walking the corridor back and forth; what arrives has strictly increasing
// stamps across laps, more frames than one lap holds, and ground truth that turns around at the
// corridor's end instead of jumping back to its start.
TEST(SensorSimComponentTest, LoopWalksBackAndForthWithIncreasingStamps) {
  testing::TempDir dir;
  const fs::path map_path = dir.path() / "corridor.emap";
  std::string error;
  ASSERT_TRUE(core::WriteMap(CorridorMap(), map_path, &error)) << error;
  auto participant = std::make_shared<runtime::Participant>(kDomain);
  const std::string prefix = "emloc_sim_loop_" + std::to_string(::getpid());
  std::mutex mutex;
  std::vector<int64_t> gt_stamps, image_stamps;
  std::vector<Eigen::Vector2d> gt_xy;
  runtime::Reader<geometry_msgs_msg_dds__PoseWithCovarianceStamped_> gt(
      *participant, runtime::RosTopicName(runtime::GroundTruthTopic(prefix, "dev")), runtime::QosProfile::State(runtime::kStateDepth),
      [&](const geometry_msgs_msg_dds__PoseWithCovarianceStamped_& m, const dds_sample_info_t&) {
        std::lock_guard<std::mutex> lock(mutex);
        gt_stamps.push_back(runtime::FromRosTime(m.header.stamp));
        gt_xy.emplace_back(m.pose.pose.position.x, m.pose.pose.position.y);
      });
  runtime::Reader<sensor_msgs_msg_dds__CompressedImage_> image(
      *participant, runtime::RosTopicName(runtime::ImageTopic(prefix, "dev")), runtime::QosProfile::State(runtime::kImageDepth),
      [&](const sensor_msgs_msg_dds__CompressedImage_& m, const dds_sample_info_t&) {
        std::lock_guard<std::mutex> lock(mutex);
        image_stamps.push_back(runtime::FromRosTime(m.header.stamp));
      });
  std::atomic<bool> done{false};
  const std::string yaml = "map: " + map_path.string() + "\nkind: robot\nspeed: 40.0\nwalk_speed_mps: 1.0\nloop: true\n"
                           "image_dir: " + (testing::SourceDir() / "data/sample/corridor_floor1").string() +
                           "\nimages_every: 2\nimage_offset: 1\nstart_delay_ms: 200\ntopic_prefix: " + prefix + "\n";
  auto sim = MakeSim(participant, yaml, &done, &error);
  ASSERT_TRUE(sim) << error;
  ASSERT_TRUE(sim->Configure().ok());
  ASSERT_TRUE(sim->Activate().ok());
  // One lap is 15.6 m at 1 m/s, 0.4 s at speed 40: about three laps.
  std::this_thread::sleep_for(1500ms);
  ASSERT_TRUE(sim->Deactivate().ok());
  EXPECT_FALSE(done) << "a looping simulation never finishes";

  std::lock_guard<std::mutex> lock(mutex);
  EXPECT_GT(image_stamps.size(), 40u);  // 20 frames per lap
  EXPECT_TRUE(std::is_sorted(image_stamps.begin(), image_stamps.end()) &&
              std::adjacent_find(image_stamps.begin(), image_stamps.end()) == image_stamps.end());
  EXPECT_TRUE(std::is_sorted(gt_stamps.begin(), gt_stamps.end()) &&
              std::adjacent_find(gt_stamps.begin(), gt_stamps.end()) == gt_stamps.end());
  // Progress along the straight corridor = distance from the first ground truth: it reaches the
  // far end (15.6 m), then comes back without a jump (10 Hz at 1 m/s: 0.1 m between samples).
  ASSERT_GT(gt_xy.size(), 10u);
  std::vector<double> progress_m;
  for (const Eigen::Vector2d& p : gt_xy) progress_m.push_back((p - gt_xy.front()).norm());
  const auto far = std::max_element(progress_m.begin(), progress_m.end());
  EXPECT_NEAR(*far, 15.6, 0.2);
  ASSERT_LT(far - progress_m.begin() + 5, static_cast<long>(progress_m.size())) << "no lap after the first";
  EXPECT_LT(*(far + 5), *far - 0.2);
  for (size_t i = 1; i < gt_xy.size(); ++i) ASSERT_LT((gt_xy[i] - gt_xy[i - 1]).norm(), 0.25) << i;
}

// The real corridor reference model (COLMAP, 500 frames, arbitrary scale) cut to the 40 frames
// bundled with the project: a person walking it, its real frames published.
TEST(SensorSimComponentTest, WalksTheRealCorridorReferenceWithTheBundledFrames) {
  EMLOC_REQUIRE_SHARED_DATA("corridor/floor1_reference/sparse");
  auto participant = std::make_shared<runtime::Participant>(kDomain);
  const std::string prefix = "emloc_sim_ref_" + std::to_string(::getpid());
  std::atomic<size_t> images{0}, decoded{0}, imu{0};
  runtime::Reader<sensor_msgs_msg_dds__CompressedImage_> image(
      *participant, runtime::RosTopicName(runtime::ImageTopic(prefix, "dev")), runtime::QosProfile::State(runtime::kImageDepth),
      [&](const sensor_msgs_msg_dds__CompressedImage_& m, const dds_sample_info_t&) {
        const std::vector<uint8_t> bytes(m.data._buffer, m.data._buffer + m.data._length);
        ++images;
        decoded += !cv::imdecode(bytes, cv::IMREAD_GRAYSCALE).empty();
      });
  runtime::Reader<sensor_msgs_msg_dds__Imu_> imu_reader(
      *participant, runtime::RosTopicName(runtime::ImuTopic(prefix, "dev")), runtime::QosProfile::Sensor(runtime::kSensorDepth),
      [&](const sensor_msgs_msg_dds__Imu_&, const dds_sample_info_t&) { ++imu; });
  std::atomic<bool> done{false};
  std::string error;
  const std::string yaml = "colmap_model: " + (testing::SharedDataDir() / "corridor/floor1_reference/sparse").string() +
                           "\nmetres_per_unit: 1.0\nmax_poses: 40\nspeed: 50.0\nstart_delay_ms: 100\n"
                           "shutdown_when_done: true\nground_truth: false\nimage_dir: " +
                           (testing::SourceDir() / "data/sample/corridor_floor1").string() + "\ntopic_prefix: " + prefix + "\n";
  auto sim = MakeSim(participant, yaml, &done, &error);
  ASSERT_TRUE(sim) << error;
  const runtime::Status configured = sim->Configure();
  ASSERT_TRUE(configured.ok()) << configured.message();
  ASSERT_TRUE(sim->Activate().ok());
  const auto deadline = std::chrono::steady_clock::now() + 30s;
  while (!done && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(20ms);
  ASSERT_TRUE(done);
  std::this_thread::sleep_for(200ms);
  ASSERT_TRUE(sim->Deactivate().ok());
  EXPECT_EQ(images.load(), 40u);
  EXPECT_EQ(decoded.load(), 40u);
  EXPECT_GT(imu.load(), 10u);
}

TEST(SensorSimComponentTest, BadConfigurationsFailWithAClearMessage) {
  auto participant = std::make_shared<runtime::Participant>(kDomain);
  std::atomic<bool> done{false};
  std::string error;
  struct Case {
    std::string yaml, needle;
  };
  const std::vector<Case> cases = {
      {"speed: 2.0\n", "exactly one of map and colmap_model"},
      {"map: /nonexistent.emap\nkind: drone\n", "kind must be person or robot"},
      {"map: /nonexistent.emap\nspeed: 0.0\n", "speed must be"},
      {"map: /nonexistent.emap\nimages_every: 2\nimage_offset: 2\n", "image_offset"},
      {"colmap_model: /nonexistent/model\nmetres_per_unit: -1.0\n", "metres_per_unit"},
      {"map: /nonexistent.emap\n", "nonexistent.emap"},
      {"colmap_model: /nonexistent/model\nmetres_per_unit: 1.0\n", "nonexistent"},
      {"map: /nonexistent.emap\nmax_poses: -1\n", "max_poses"},
      {"map: /nonexistent.emap\nloop: true\nshutdown_when_done: true\n", "loop never finishes"},
  };
  for (const Case& c : cases) {
    auto sim = MakeSim(participant, c.yaml, &done, &error);
    ASSERT_TRUE(sim) << error;
    const runtime::Status status = sim->Configure();
    EXPECT_FALSE(status.ok()) << c.yaml;
    EXPECT_NE(status.message().find(c.needle), std::string::npos) << c.yaml << " -> " << status.message();
  }
}

}  // namespace
}  // namespace emloc::simulation
