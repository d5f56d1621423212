// The live localiser over real DDS (Cyclone), in a child emloc_launch:
//  - wearable: sensor_replay of a real ILC walk (bundled sample, fast) + pdr + localizer in one
//    process; this process subscribes to the device's pose and status and scores the poses
//    against the walk's ground truth (printed; bounded loosely).
//  - robot: this process publishes the walk's real WiFi scans plus nav_msgs/Odometry, images and
//    camera_info; the odometry is DERIVED FROM THE GROUND TRUTH (a test double for a robot's
//    wheel odometry), the images are real corridor frames that only serve as payload. A TEST
//    DOUBLE of the pose matcher (FakeMatcher below; the real pose_matcher component is separate)
//    answers each MatchRequest with a pose from the ground truth at the image's stamp: the status
//    must become localized, and after the double stops answering, return to coarse while poses
//    keep coming.
// Domain ids 61-64 (this module's range is 60-69).

#include <atomic>
#include <chrono>
#include <cmath>
#include <fstream>
#include <limits>
#include <mutex>
#include <regex>
#include <thread>

#include <gtest/gtest.h>

#include "emloc/core/map_io.h"
#include "emloc/core/statistics.h"
#include "emloc/core/synthetic_map.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/sensing/ilc_reader.h"
#include "emloc/sidechannel/floor_protocol.h"
#include "emloc.h"
#include "geometry_msgs.h"
#include "nav_msgs.h"
#include "sensor_msgs.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

constexpr const char* kTestWalk = "5ddba028c5b77e0006b179f6.txt.gz";
constexpr int64_t kNsPerS = 1'000'000'000;

fs::path SampleFloor() { return testing::SourceDir() / "data/sample/ilc/site1_F3"; }
// The full floor: the three bundled walks lie in three separate parts of site1/F3 (up to ~90 m
// apart), so a map of two of them does not cover the third; the localiser maps with the
// floor's other mapping paths instead (the replayed walk held out by exclude_walks).
fs::path FullFloor() { return testing::SharedDataDir() / "ilc/site1/F3"; }

int64_t walk_start_ns();

core::SensorTrace ReadWalk() {
  core::SensorTrace trace;
  std::string error;
  EXPECT_TRUE(sensing::ReadIlcPathFile(SampleFloor() / kTestWalk, &trace, &error)) << error;
  return trace;
}

int64_t walk_start_ns() {
  static const int64_t start = ReadWalk().StartNs();
  return start;
}


struct PoseSample {
  int64_t stamp_ns;
  Eigen::Vector2d xy;
  double var_x, var_y;  // published covariance diagonal
};

// The device's pose and status topics as this process receives them.
struct Collected {
  Collected(runtime::Participant& participant, const std::string& prefix, const std::string& device) {
    const auto state = runtime::QosProfile::State(runtime::kStateDepth);
    pose_reader.emplace(participant, runtime::RosTopicName(runtime::PoseTopic(prefix, device)), state,
                        [this](const geometry_msgs_msg_dds__PoseWithCovarianceStamped_& m, const dds_sample_info_t&) {
                          std::lock_guard<std::mutex> lock(mutex);
                          poses.push_back({runtime::FromRosTime(m.header.stamp),
                                           Eigen::Vector2d(m.pose.pose.position.x, m.pose.pose.position.y),
                                           m.pose.covariance[0], m.pose.covariance[7]});
                        });
    status_reader.emplace(participant, runtime::RosTopicName(runtime::StatusTopic(prefix)), state,
                          [this, device](const emloc_msg_dds__LocalizationStatus_& m, const dds_sample_info_t&) {
                            if (device != m.device_id) return;
                            std::lock_guard<std::mutex> lock(mutex);
                            statuses.emplace_back(static_cast<int64_t>(poses.size()), m.status);
                            last_attempts = m.match_attempts;
                            last_successes = m.match_successes;
                          });
    belief_reader.emplace(participant, runtime::RosTopicName(runtime::NodeBeliefTopic(prefix)), state,
                          [this, device](const emloc_msg_dds__NodeBelief_& m, const dds_sample_info_t&) {
                            if (device != m.device_id) return;
                            std::lock_guard<std::mutex> lock(mutex);
                            beliefs.push_back({m.n_eff, m.policy_n_eff, m.particle_count});
                          });
  }
  std::mutex mutex;
  std::vector<PoseSample> poses;
  std::vector<std::pair<int64_t, int>> statuses;  // (poses received before it, status)
  uint32_t last_attempts = 0, last_successes = 0;
  struct Belief {
    float n_eff, policy_n_eff;
    uint32_t particle_count;
  };
  std::vector<Belief> beliefs;
  // Last members: destroyed first, so no callback runs on a half-destroyed object.
  std::optional<runtime::Reader<geometry_msgs_msg_dds__PoseWithCovarianceStamped_>> pose_reader;
  std::optional<runtime::Reader<emloc_msg_dds__LocalizationStatus_>> status_reader;
  std::optional<runtime::Reader<emloc_msg_dds__NodeBelief_>> belief_reader;
};

// Errors of the poses after `settle_s` of the walk against the interpolated ground truth.
std::vector<double> Errors(const std::vector<PoseSample>& poses, const core::SensorTrace& walk, double settle_s) {
  std::vector<double> errors;
  const int64_t t0 = walk.StartNs();
  for (const auto& p : poses) {
    if (double(p.stamp_ns - t0) / kNsPerS < settle_s) continue;
    const auto truth = sidechannel::InterpolateGroundTruth(walk.waypoints, p.stamp_ns);
    if (truth) errors.push_back((p.xy - *truth).norm());
  }
  return errors;
}

TEST(LiveLocalizerTest, WearableReplayPdrLocalizerOverDds) {
  EMLOC_REQUIRE_SHARED_DATA("ilc/site1/F3/path_data_files");
  testing::TempDir dir;
  const std::string prefix = "emloc_live_wear_" + std::to_string(::getpid());
  const fs::path floor = SampleFloor();
  const std::string others =
      "[" + (floor / "5dda687c9191710006b5748d.txt.gz").string() + ", " + (floor / "5dda68dcc5b77e0006b177e1.txt.gz").string() + "]";
  const fs::path config = dir.path() / "wearable.yaml";
  std::ofstream(config) << "launch:\n  domain_id: 61\n  shutdown_timeout_s: 2\n"
                           "components:\n"
                           "  replay:\n    type: sensor_replay\n    device_id: phone\n    parameters:\n"
                           "      file: " << (floor / kTestWalk).string() << "\n"
                           "      speed: 8.0\n      start_delay_ms: 1500\n      shutdown_when_done: true\n"
                           "      topic_prefix: " << prefix << "\n"
                           "  pdr:\n    type: pdr\n    device_id: phone\n    parameters:\n"
                           "      calibration_walks: " << others << "\n"
                           "      topic_prefix: " << prefix << "\n"
                           "  localizer:\n    type: localizer\n    device_id: phone\n    parameters:\n"
                           "      floor: " << FullFloor().string() << "\n"
                           "      exclude_walks: [" << kTestWalk << "]\n"
                           "      status_period_ms: 100\n"
                           "      topic_prefix: " << prefix << "\n";
  runtime::Participant participant(61);
  Collected got(participant, prefix, "phone");
  runtime::Writer<sensor_msgs_msg_dds__Imu_> imu(participant, runtime::RosTopicName(runtime::ImuTopic(prefix, "phone")),
                                                 runtime::QosProfile::Sensor(runtime::kSensorDepth));
  testing::LaunchProcess launch(testing::BinDir() / "emloc_launch", config, dir.path() / "launch.log");
  if (imu.WaitForReaders(1, 30s)) {
    std::this_thread::sleep_for(300ms);  // asymmetric discovery
    sensor_msgs_msg_dds__Imu_ bad{};  // NaN acceleration: dropped by validation, pdr keeps running
    std::string imu_frame = "phone/imu";
    bad.header.frame_id = imu_frame.data();
    bad.header.stamp = runtime::ToRosTime(walk_start_ns());
    bad.orientation.w = 1.0;
    bad.linear_acceleration.z = std::nan("");
    imu.Write(bad);
  }
  const std::optional<int> code = launch.Wait(120s);
  const std::string log = launch.Log();
  ASSERT_TRUE(code.has_value()) << "emloc_launch did not finish\n" << log;
  EXPECT_EQ(*code, 0) << log;
  std::this_thread::sleep_for(200ms);
  std::lock_guard<std::mutex> lock(got.mutex);
  ASSERT_GT(got.poses.size(), 20u) << log;
  ASSERT_FALSE(got.statuses.empty()) << log;
  // Without a matcher the device is never "localized"; it reports coarse positions.
  bool coarse = false;
  for (const auto& [index, status] : got.statuses) {
    EXPECT_NE(status, emloc_msg_dds__kStatusLocalized);
    coarse |= status == emloc_msg_dds__kStatusCoarse;
  }
  EXPECT_TRUE(coarse) << log;
  const core::SensorTrace walk = ReadWalk();
  const std::vector<double> errors = Errors(got.poses, walk, 10.0);
  ASSERT_GT(errors.size(), 10u) << log;
  const double median = core::Median(errors);
  std::printf("live wearable (real ILC walk %s, held out of the map of site1/F3's other mapping paths): %zu poses, %zu after 10 s, "
              "median error %.2f m, max %.2f m\n",
              kTestWalk, got.poses.size(), errors.size(), median, *std::max_element(errors.begin(), errors.end()));
  EXPECT_LT(median, 8.0) << log;
  // Without fixes every published pose carries the side channels' error floor (2.5 m, floor
  // metres = map units here) on top of the particle spread.
  double min_var = std::numeric_limits<double>::infinity();
  for (const auto& p : got.poses) min_var = std::min({min_var, p.var_x, p.var_y});
  EXPECT_GE(min_var, 2.5 * 2.5 - 1e-9);
  // The beliefs carry both N_effs: the policy's (the update's, before its resampling) is below
  // the current weights' one whenever that update resampled, which a real walk does.
  ASSERT_GT(got.beliefs.size(), 10u) << log;
  size_t policy_below = 0, policy_set = 0;
  for (const auto& b : got.beliefs) {
    EXPECT_GE(b.policy_n_eff, 0.0f);
    EXPECT_LE(b.policy_n_eff, b.particle_count * 1.0001f);
    policy_set += b.policy_n_eff > 0.0f;
    policy_below += b.policy_n_eff < 0.5f * b.n_eff;
  }
  EXPECT_GT(policy_set, 0u) << log;
  EXPECT_GT(policy_below, 0u) << log;
  std::printf("beliefs: %zu, with a policy N_eff %zu, policy N_eff below half the current one %zu\n", got.beliefs.size(),
              policy_set, policy_below);
  EXPECT_NE(log.find("phone/imu': linear_acceleration"), std::string::npos) << log;  // the NaN sample, dropped
  EXPECT_NE(log.find("published"), std::string::npos) << log;
}

// The shipped launch_configs/wearable.yaml (bundled data only, so it runs on a fresh clone), with
// its map (emloc_map radio, as scripts/demo.sh writes it) in a scratch folder: map_server + replay +
// pdr + localizer + monitor configure, the phone reads the radio map from the map_server, and all
// run for 6 s and stop cleanly. Domain 64.
TEST(LiveLocalizerTest, ShippedWearableConfigRuns) {
  testing::TempDir dir;
  const fs::path map = dir.path() / "site1_F3_map.emloc";
  const testing::CommandResult made = testing::WriteDemoPhoneMap(map);
  ASSERT_EQ(made.exit_code, 0) << made.output;
  std::string config = testing::ReadFile(testing::SourceDir() / "launch_configs/wearable.yaml");
  ASSERT_NE(config.find("../build/demo/site1_F3_map.emloc"), std::string::npos) << config;
  config = std::regex_replace(config, std::regex("\\.\\./build/demo/site1_F3_map\\.emloc"), map.string());
  config = std::regex_replace(config, std::regex("\\.\\./data/sample"), (testing::SourceDir() / "data/sample").string());
  const fs::path config_path = dir.path() / "wearable.yaml";
  std::ofstream(config_path) << config;
  const std::string cmd = "CYCLONEDDS_URI='<CycloneDDS><Domain Id=\"64\"/></CycloneDDS>' " +
                          (testing::BinDir() / "emloc_launch").string() + " " + config_path.string() + " --duration 6 2>&1";
  const testing::CommandResult run = testing::RunCommand(cmd);
  EXPECT_EQ(run.exit_code, 0) << run.output;
  EXPECT_NE(run.output.find("calibrated on 3 walks"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("[phone1_localizer] map 'site1_F3_map' version "), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("map 'site1_F3_map' of the map_server: radio map, 388 nodes"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("[phone1_localizer] steps/odometry"), std::string::npos) << run.output;
  EXPECT_EQ(run.output.find("steps/odometry 0,"), std::string::npos) << "no step reached the filter\n" << run.output;
  EXPECT_EQ(run.output.find("[error]"), std::string::npos) << run.output;
  EXPECT_EQ(run.output.find("emloc_launch: error"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("[monitor] final summary"), std::string::npos) << run.output;
}

// `map:` mode: an .emap (a SIMULATED corridor map, core/synthetic_map.h, with node fingerprints,
// world z up, metres) and WiFi scans that repeat node 25's fingerprint: the device's pose, lifted
// into the map's world frame, converges on node 25's camera centre. Domain 63.
TEST(LiveLocalizerTest, CameraMapModePublishesWorldPoses) {
  testing::TempDir dir;
  core::SyntheticMapOptions mo;
  mo.num_nodes = 40;
  mo.num_points = 200;
  mo.node_spacing_m = 1.0;
  const core::Map map = core::MakeSyntheticMap(mo);
  std::string error;
  ASSERT_TRUE(core::WriteMap(map, dir.path() / "corridor.emap", &error)) << error;
  const std::string prefix = "emloc_live_map_" + std::to_string(::getpid());
  const fs::path config = dir.path() / "map.yaml";
  std::ofstream(config) << "launch:\n  domain_id: 63\n  shutdown_timeout_s: 2\n"
                           "components:\n"
                           "  localizer:\n    type: localizer\n    device_id: cam\n    parameters:\n"
                           "      map: corridor.emap\n      metres_per_unit: 1.0\n      use_magnetic: false\n"
                           "      num_particles: 500\n      topic_prefix: " << prefix << "\n";
  runtime::Participant participant(63);
  Collected got(participant, prefix, "cam");
  runtime::Writer<emloc_msg_dds__WifiScan_> wifi(participant, runtime::RosTopicName(runtime::WifiTopic(prefix)),
                                                 runtime::QosProfile::State(runtime::kWifiDepth));
  testing::LaunchProcess launch(testing::BinDir() / "emloc_launch", config, dir.path() / "launch.log");
  ASSERT_TRUE(wifi.WaitForReaders(1, 30s)) << launch.Log();
  std::this_thread::sleep_for(500ms);
  const uint32_t target = 25;
  std::vector<emloc_msg_dds__WifiReading_> readings;
  for (const auto& f : map.fingerprints) {
    if (f.owner != core::FingerprintOwner::kNode || f.owner_id != target) continue;
    for (const auto& m : f.wifi) {
      emloc_msg_dds__WifiReading_ r{};
      r.bssid = m.mac;
      r.rssi_dbm = m.mean_rssi_dbm;
      readings.push_back(r);
    }
  }
  ASSERT_FALSE(readings.empty());
  std::string frame = "cam/wifi";
  for (int i = 0; i < 8; ++i) {
    const int64_t t = 1'700'000'000LL * kNsPerS + i * kNsPerS;
    for (auto& r : readings) r.last_seen_ns = t;
    emloc_msg_dds__WifiScan_ msg{};
    runtime::CopyBounded(std::string("cam"), msg.device_id);
    msg.header.stamp = runtime::ToRosTime(t);
    msg.header.frame_id = frame.data();
    msg.readings._buffer = readings.data();
    msg.readings._length = msg.readings._maximum = static_cast<uint32_t>(readings.size());
    wifi.Write(msg);
    std::this_thread::sleep_for(50ms);
  }
  std::this_thread::sleep_for(500ms);
  launch.Stop();
  const std::string log = launch.Log();
  std::lock_guard<std::mutex> lock(got.mutex);
  ASSERT_GE(got.poses.size(), 4u) << log;
  // World frame = the map's (metres here); the node's camera centre is world_from_camera.translation.
  const Eigen::Vector3d centre = map.nodes[target].world_from_camera.translation;
  const Eigen::Vector2d last = got.poses.back().xy;
  std::printf("live camera-map mode: %zu poses, last at (%.2f, %.2f), node %u's camera centre (%.2f, %.2f)\n",
              got.poses.size(), last.x(), last.y(), target, centre.x(), centre.y());
  EXPECT_LT((last - centre.head<2>()).norm(), 2.0) << log;
}

// TEST DOUBLE of the pose matcher: answers MatchRequests of `device` with the ground-truth pose at
// the request's image stamp (camera at the walker's position looking along the walk), while
// `answering` is true.
class FakeMatcher {
 public:
  FakeMatcher(runtime::Participant& participant, const std::string& prefix, const core::SensorTrace& walk)
      : walk_(walk),
        writer_(participant, runtime::RosTopicName(runtime::MatchResultTopic(prefix)),
                runtime::QosProfile::State(runtime::kStateDepth)) {
    runtime::ReaderOptions own;
    own.dispatch = runtime::Dispatch::kOwnThread;  // the callback publishes
    reader_.emplace(participant, runtime::RosTopicName(runtime::MatchRequestTopic(prefix)),
                    runtime::QosProfile::State(runtime::kStateDepth),
                    [this](const emloc_msg_dds__MatchRequest_& m, const dds_sample_info_t&) { OnRequest(m); }, own);
  }
  std::atomic<bool> answering{true};
  std::atomic<int> requests{0}, answers{0};
  const runtime::Writer<emloc_msg_dds__MatchResult_>& writer() const { return writer_; }
  // Sends a result for a request id the localiser never asked for.
  void SendUnknown(const std::string& device) {
    emloc_msg_dds__MatchResult_ r{};
    runtime::CopyBounded(device, r.device_id);
    r.request_id = 999999;
    r.success = true;
    r.world_from_camera.pose.orientation.w = 1.0;
    writer_.Write(r);
  }

 private:
  void OnRequest(const emloc_msg_dds__MatchRequest_& m) {
    ++requests;
    if (!answering) return;
    const int64_t stamp = runtime::FromRosTime(m.header.stamp);
    const auto at = sidechannel::InterpolateGroundTruth(walk_.waypoints, stamp);
    const auto ahead = sidechannel::InterpolateGroundTruth(walk_.waypoints, stamp + kNsPerS);
    const auto behind = sidechannel::InterpolateGroundTruth(walk_.waypoints, stamp - kNsPerS);
    if (!at) return;
    const Eigen::Vector2d dir = (ahead ? *ahead : *at) - (behind ? *behind : *at);
    const double h = dir.norm() > 1e-6 ? std::atan2(dir.y(), dir.x()) : 0.0;
    Eigen::Matrix3d r;  // columns: camera x (right), y (down), z (forward) in the floor/world frame
    r.col(0) = Eigen::Vector3d(std::sin(h), -std::cos(h), 0.0);
    r.col(1) = Eigen::Vector3d(0.0, 0.0, -1.0);
    r.col(2) = Eigen::Vector3d(std::cos(h), std::sin(h), 0.0);
    const Eigen::Quaterniond q(r);
    emloc_msg_dds__MatchResult_ out{};
    out.header = m.header;
    std::string frame = "map";
    out.header.frame_id = frame.data();
    runtime::CopyBounded(std::string(m.device_id), out.device_id);
    out.request_id = m.request_id;
    out.success = true;
    out.num_matches = 200;
    out.num_inliers = 120;
    out.node_ids = m.node_ids;
    out.world_from_camera.pose.position = {at->x(), at->y(), 0.0};
    out.world_from_camera.pose.orientation = {q.x(), q.y(), q.z(), q.w()};
    const double var[6] = {0.04, 0.04, 0.04, 0.001, 0.001, 0.001};  // ROS order x y z rx ry rz
    for (int i = 0; i < 6; ++i) out.world_from_camera.covariance[i * 7] = var[i];
    if (writer_.Write(out)) ++answers;
  }

  const core::SensorTrace& walk_;
  runtime::Writer<emloc_msg_dds__MatchResult_> writer_;
  std::optional<runtime::Reader<emloc_msg_dds__MatchRequest_>> reader_;
};

TEST(LiveLocalizerTest, RobotOdometryAndAFakeMatcherOverDds) {
  EMLOC_REQUIRE_SHARED_DATA("ilc/site1/F3/path_data_files");
  testing::TempDir dir;
  const std::string prefix = "emloc_live_robot_" + std::to_string(::getpid());
  const std::string device = "robot";
  const fs::path config = dir.path() / "robot.yaml";
  std::ofstream(config) << "launch:\n  domain_id: 62\n  shutdown_timeout_s: 2\n"
                           "components:\n"
                           "  localizer:\n    type: localizer\n    device_id: " << device << "\n    parameters:\n"
                           "      floor: " << FullFloor().string() << "\n"
                           "      exclude_walks: [" << kTestWalk << "]\n"
                           "      camera: true\n      fix_valid_s: 3.0\n      match_timeout_s: 1.0\n"
                           "      odom_heading_offset_deg: 0.0\n      use_magnetic: false\n"
                           "      status_period_ms: 50\n"
                           "      topic_prefix: " << prefix << "\n";
  const core::SensorTrace walk = ReadWalk();
  ASSERT_GE(walk.waypoints.size(), 2u);
  runtime::Participant participant(62);
  Collected got(participant, prefix, device);
  FakeMatcher matcher(participant, prefix, walk);
  const auto state = runtime::QosProfile::State(runtime::kStateDepth);
  runtime::Writer<nav_msgs_msg_dds__Odometry_> odom(participant, runtime::RosTopicName(runtime::OdometryTopic(prefix, device)), state);
  runtime::Writer<emloc_msg_dds__WifiScan_> wifi(participant, runtime::RosTopicName(runtime::WifiTopic(prefix)),
                                                 runtime::QosProfile::State(runtime::kWifiDepth));
  runtime::Writer<sensor_msgs_msg_dds__CompressedImage_> image(
      participant, runtime::RosTopicName(runtime::ImageTopic(prefix, device)), runtime::QosProfile::State(runtime::kImageDepth));
  runtime::Writer<sensor_msgs_msg_dds__CameraInfo_> info(participant, runtime::RosTopicName(runtime::CameraInfoTopic(prefix, device)), state);

  testing::LaunchProcess launch(testing::BinDir() / "emloc_launch", config, dir.path() / "launch.log");
  ASSERT_TRUE(odom.WaitForReaders(1, 30s)) << launch.Log();
  ASSERT_TRUE(wifi.WaitForReaders(1, 10s)) << launch.Log();
  ASSERT_TRUE(image.WaitForReaders(1, 10s)) << launch.Log();
  ASSERT_TRUE(info.WaitForReaders(1, 10s)) << launch.Log();
  ASSERT_TRUE(matcher.writer().WaitForReaders(1, 10s)) << launch.Log();
  std::this_thread::sleep_for(500ms);  // asymmetric discovery

  const std::string jpeg = testing::ReadFile(testing::SourceDir() / "data/sample/corridor_floor1/frame00001.jpg");
  ASSERT_FALSE(jpeg.empty());
  std::string frame = device + "/camera", format = "jpeg", model = "plumb_bob";
  sensor_msgs_msg_dds__CameraInfo_ ci{};
  ci.header.frame_id = frame.data();
  ci.width = 960;
  ci.height = 540;
  ci.distortion_model = model.data();
  const double k[9] = {700, 0, 480, 0, 700, 270, 0, 0, 1};
  std::copy(k, k + 9, ci.k);
  ci.r[0] = ci.r[4] = ci.r[8] = 1.0;
  double distortion[5] = {0, 0, 0, 0, 0};
  ci.d._buffer = distortion;
  ci.d._length = ci.d._maximum = 5;
  info.Write(ci);

  // Sensor time: the walk from its first to its last waypoint, 10 Hz odometry, 2 Hz images, the
  // real scans at their stamps; 60 % of the walk with the matcher answering, then without.
  const int64_t t0 = walk.waypoints.front().stamp_ns, t1 = walk.waypoints.back().stamp_ns;
  const int64_t stop_answering = t0 + (t1 - t0) * 6 / 10;
  size_t scan = 0, poses_when_stopped = 0;
  matcher.SendUnknown(device);  // an answer to nothing: ignored by the localizer
  {
    emloc_msg_dds__WifiScan_ empty{};  // a scan without readings: refused by the localizer
    runtime::CopyBounded(device, empty.device_id);
    empty.header.stamp = runtime::ToRosTime(t0);
    empty.header.frame_id = frame.data();
    wifi.Write(empty);
  }
  for (int64_t t = t0; t <= t1; t += kNsPerS / 10) {
    while (scan < walk.wifi.size() && walk.wifi[scan].stamp_ns <= t) {
      const auto& s = walk.wifi[scan++];
      std::vector<emloc_msg_dds__WifiReading_> readings(std::min<size_t>(s.observations.size(), 1024));
      for (size_t i = 0; i < readings.size(); ++i) {
        readings[i].bssid = s.observations[i].bssid;
        readings[i].rssi_dbm = s.observations[i].rssi_dbm;
        readings[i].frequency_mhz = s.observations[i].frequency_mhz;
        readings[i].last_seen_ns = s.observations[i].last_seen_ns;
      }
      emloc_msg_dds__WifiScan_ msg{};
      runtime::CopyBounded(device, msg.device_id);
      msg.header.stamp = runtime::ToRosTime(s.stamp_ns);
      msg.header.frame_id = frame.data();
      msg.readings._buffer = readings.data();
      msg.readings._length = msg.readings._maximum = static_cast<uint32_t>(readings.size());
      wifi.Write(msg);
    }
    // Odometry derived from the ground truth (test double): odom frame = floor frame.
    const Eigen::Vector2d p = *sidechannel::InterpolateGroundTruth(walk.waypoints, t);
    const Eigen::Vector2d q = *sidechannel::InterpolateGroundTruth(walk.waypoints, std::min(t + kNsPerS / 2, t1));
    const Eigen::Vector2d b = *sidechannel::InterpolateGroundTruth(walk.waypoints, std::max(t - kNsPerS / 2, t0));
    const double yaw = (q - b).norm() > 1e-6 ? std::atan2((q - b).y(), (q - b).x()) : 0.0;
    nav_msgs_msg_dds__Odometry_ o{};
    o.header.stamp = runtime::ToRosTime(t);
    std::string odom_frame = "odom", base = device + "/base";
    o.header.frame_id = odom_frame.data();
    o.child_frame_id = base.data();
    o.pose.pose.position = {p.x(), p.y(), 0.0};
    o.pose.pose.orientation = {0.0, 0.0, std::sin(yaw / 2), std::cos(yaw / 2)};
    if (t == t0 + kNsPerS) {  // one malformed message: NaN position (dropped by validation)
      o.pose.pose.position.x = std::nan("");
    }
    odom.Write(o);
    if ((t - t0) % (kNsPerS / 2) == 0) {
      sensor_msgs_msg_dds__CompressedImage_ img{};
      img.header.stamp = runtime::ToRosTime(t);
      img.header.frame_id = frame.data();
      img.format = format.data();
      img.data._buffer = reinterpret_cast<uint8_t*>(const_cast<char*>(jpeg.data()));
      img.data._length = img.data._maximum = static_cast<uint32_t>(jpeg.size());
      image.Write(img);
    }
    if (t >= stop_answering && matcher.answering) {
      matcher.answering = false;
      std::lock_guard<std::mutex> lock(got.mutex);
      poses_when_stopped = got.poses.size();
    }
    std::this_thread::sleep_for(15ms);
  }
  std::this_thread::sleep_for(500ms);
  const std::optional<int> code = launch.Stop();
  const std::string log = launch.Log();
  EXPECT_EQ(code.value_or(-1), 0) << log;
  std::lock_guard<std::mutex> lock(got.mutex);
  ASSERT_GT(got.poses.size(), 50u) << log;
  ASSERT_FALSE(got.statuses.empty()) << log;
  bool localized = false;
  for (const auto& [index, status] : got.statuses) localized |= status == emloc_msg_dds__kStatusLocalized;
  EXPECT_TRUE(localized) << "requests " << matcher.requests << ", answers " << matcher.answers << "\n" << log;
  EXPECT_GT(matcher.answers.load(), 0);
  EXPECT_GT(got.last_attempts, 0u);
  EXPECT_GT(got.last_successes, 0u);
  EXPECT_LE(got.last_successes, got.last_attempts);
  // After the double stopped answering: poses keep coming, the status ends coarse.
  EXPECT_GT(got.poses.size(), poses_when_stopped + 20) << log;
  EXPECT_EQ(got.statuses.back().second, emloc_msg_dds__kStatusCoarse) << log;
  const std::vector<double> errors = Errors(got.poses, walk, 5.0);
  ASSERT_GT(errors.size(), 10u);
  const double median = core::Median(errors);
  // After the last answer: odometry increments (+ WiFi) alone carry the position.
  const std::vector<PoseSample> after(got.poses.begin() + static_cast<long>(poses_when_stopped), got.poses.end());
  const std::vector<double> after_errors = Errors(after, walk, 0.0);
  ASSERT_GT(after_errors.size(), 10u);
  std::printf("live robot (odometry from ground truth, real WiFi, fake matcher for 60%% of the walk): %zu poses, "
              "requests %d, answers %d, median error %.2f m; %zu poses after the answers stopped, median error %.2f m\n",
              got.poses.size(), matcher.requests.load(), matcher.answers.load(), median, after_errors.size(),
              core::Median(after_errors));
  EXPECT_LT(median, 5.0) << log;
  EXPECT_LT(core::Median(after_errors), 5.0) << log;
  EXPECT_NE(log.find("request 999999 is not outstanding"), std::string::npos) << log;
  EXPECT_NE(log.find("WiFi scan without readings"), std::string::npos) << log;
  EXPECT_NE(log.find("robot/odom': pose.pose.position.x: not finite"), std::string::npos) << log;
}

}  // namespace
}  // namespace emloc
