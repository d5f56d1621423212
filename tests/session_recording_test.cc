// Recording a session over real Cyclone DDS: sensor_sim walks a SIMULATED robot along a corridor
// of the bundled real frames and sensor_recorder writes what it publishes into a session folder.
//   - In one process (domain 55): every sample the simulator made is in the session's trace with
//     its exact stamp and values, every frame is there byte for byte with its camera info, and
//     summary.json counts them.
//   - In two processes (emloc_launch): the recorder is SIGKILLed half way through the walk; its
//     session reads, without a summary, and holds a prefix of the walk: each stream's first k
//     samples, exactly, up to the last flush.

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <fstream>
#include <iostream>
#include <sstream>
#include <thread>

#include <gtest/gtest.h>

#include "emloc/core/map_io.h"
#include "emloc/runtime/component.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/registry.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/runtime/topic_types.h"
#include "emloc/sensing/session_writer.h"
#include "emloc/sensing/trace_format.h"
#include "emloc/simulation/simulate.h"
#include "emloc/simulation/test_maps.h"
#include "sensor_msgs.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

constexpr dds_domainid_t kDomain = 55;
constexpr uint64_t kSeed = 5;

core::Map CorridorMap() { return simulation::testing_maps::BundledCorridorFramesMap(); }

// What sensor_sim publishes for CorridorMap (walk_speed_mps 1, robot, kSeed): the library's
// trace for the same inputs.
core::SensorTrace SimulatedTrace() {
  simulation::TrajectoryOptions options;
  options.walk_speed_mps = 1.0;
  std::string error;
  const auto trajectory = simulation::TrajectoryFromMap(CorridorMap(), options, &error);
  if (!trajectory) throw std::runtime_error(error);
  return simulation::SimulateTrace(*trajectory, simulation::SensorModel{}, kSeed, simulation::DeviceKind::kRobot);
}

std::string SimParameters(const fs::path& map, const std::string& prefix, double speed) {
  return "map: " + map.string() + "\nkind: robot\nseed: " + std::to_string(kSeed) +
         "\nspeed: " + std::to_string(speed) + "\nwalk_speed_mps: 1.0\nimage_dir: " +
         (testing::SourceDir() / "data/sample/corridor_floor1").string() +
         "\nimages_every: 2\nimage_offset: 1\nstart_delay_ms: 300\nshutdown_when_done: true\ntopic_prefix: " +
         prefix + "\n";
}

std::unique_ptr<runtime::Component> Make(const std::string& type, const std::shared_ptr<runtime::Participant>& participant,
                                         const std::string& yaml, std::atomic<bool>* done, std::string* error) {
  runtime::ComponentContext context;
  context.name = type;
  context.type = type;
  context.device_id = "robot1";
  context.participant = participant;
  if (!runtime::Parameters::FromYamlText(yaml, "test.yaml", type, &context.parameters, error)) return nullptr;
  context.request_shutdown = [done](const std::string&) { *done = true; };
  return runtime::ComponentRegistry::Global().Create(type, std::move(context), error);
}

template <typename Record>
std::vector<int64_t> Stamps(const std::vector<Record>& records) {
  std::vector<int64_t> stamps;
  for (const Record& r : records) stamps.push_back(r.stamp_ns);
  return stamps;
}

// The recorded records of one stream are the simulated stream's first n, stamp for stamp.
template <typename Record>
void ExpectPrefix(const std::vector<Record>& recorded, const std::vector<Record>& simulated, const char* what) {
  ASSERT_LE(recorded.size(), simulated.size()) << what;
  const std::vector<int64_t> got = Stamps(recorded);
  std::vector<int64_t> want = Stamps(simulated);
  want.resize(got.size());
  EXPECT_EQ(got, want) << what;
}

// The wrapped difference of two angles.
double AngleDiff(double a, double b) { return std::abs(std::remainder(a - b, 2.0 * M_PI)); }

// Runs `source` (a configured publisher component's type and parameters) and a sensor_recorder
// into `session` on one participant until the source ends the launch; the recorder then finishes
// its session.
void Record(const std::string& source_type, const std::string& source_yaml, const std::string& prefix,
            const fs::path& session) {
  auto participant = std::make_shared<runtime::Participant>(kDomain);
  std::string error;
  std::atomic<bool> source_done{false}, recorder_done{false};
  auto recorder = Make("sensor_recorder", participant,
                       "out_dir: " + session.string() + "\nflush_period_ms: 300\nreport_period_ms: 0\ntopic_prefix: " + prefix + "\n",
                       &recorder_done, &error);
  ASSERT_TRUE(recorder) << error;
  auto source = Make(source_type, participant, source_yaml, &source_done, &error);
  ASSERT_TRUE(source) << error;
  ASSERT_TRUE(recorder->Configure().ok());
  ASSERT_TRUE(recorder->Activate().ok());
  const runtime::Status configured = source->Configure();
  ASSERT_TRUE(configured.ok()) << configured.message();
  ASSERT_TRUE(source->Activate().ok());
  const auto deadline = std::chrono::steady_clock::now() + 60s;
  while (!source_done && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(20ms);
  ASSERT_TRUE(source_done) << source_type << " did not finish";
  std::this_thread::sleep_for(500ms);  // the last samples' callbacks
  ASSERT_TRUE(source->Deactivate().ok());
  const runtime::Status finished = recorder->Deactivate();
  ASSERT_TRUE(finished.ok()) << finished.message();
}

TEST(SessionRecordingTest, EverySimulatedSampleIsRecordedWithItsExactStamp) {
  testing::TempDir dir;
  const fs::path map_path = dir.path() / "corridor.emap";
  const fs::path session = dir.path() / "session";
  std::string error;
  ASSERT_TRUE(core::WriteMap(CorridorMap(), map_path, &error)) << error;
  const std::string prefix = "emloc_rec_" + std::to_string(::getpid());
  Record("sensor_sim", SimParameters(map_path, prefix, 10.0), prefix, session);
  if (HasFatalFailure()) return;

  const core::SensorTrace want = SimulatedTrace();
  core::SensorTrace got;
  ASSERT_TRUE(sensing::ReadTraceFile(session / sensing::kSessionTraceFile, &got, &error)) << error;
  EXPECT_EQ(got.stats.malformed, 0u) << (got.stats.problems.empty() ? "" : got.stats.problems[0]);
  ASSERT_GT(want.imu.size(), 500u);

  EXPECT_EQ(Stamps(got.imu), Stamps(want.imu));
  EXPECT_EQ(Stamps(got.magnetic), Stamps(want.magnetic));
  EXPECT_EQ(Stamps(got.wifi), Stamps(want.wifi));
  EXPECT_EQ(Stamps(got.odometry), Stamps(want.odometry));
  EXPECT_EQ(Stamps(got.waypoints), Stamps(want.waypoints));
  // Values: exact where DDS carries the record's own numbers, to rounding where a unit changes
  // (the magnetometer's uT travel as tesla, the yaw as a quaternion).
  for (size_t i = 0; i < std::min(got.imu.size(), want.imu.size()); ++i) {
    ASSERT_EQ(got.imu[i].linear_acceleration_mps2, want.imu[i].linear_acceleration_mps2) << i;
    ASSERT_EQ(got.imu[i].has_angular_velocity, want.imu[i].has_angular_velocity) << i;
    if (want.imu[i].has_angular_velocity) ASSERT_EQ(got.imu[i].angular_velocity_radps, want.imu[i].angular_velocity_radps) << i;
  }
  for (size_t i = 0; i < std::min(got.magnetic.size(), want.magnetic.size()); ++i) {
    ASSERT_LT((got.magnetic[i].field_ut - want.magnetic[i].field_ut).norm(), 1e-9) << i;
  }
  for (size_t i = 0; i < std::min(got.wifi.size(), want.wifi.size()); ++i) {
    ASSERT_EQ(got.wifi[i].observations.size(), want.wifi[i].observations.size()) << i;
    for (size_t j = 0; j < got.wifi[i].observations.size(); ++j) {
      const auto& a = got.wifi[i].observations[j];
      const auto& b = want.wifi[i].observations[j];
      ASSERT_EQ(a.bssid, b.bssid);
      ASSERT_EQ(a.rssi_dbm, b.rssi_dbm);
      ASSERT_EQ(a.frequency_mhz, b.frequency_mhz);
      ASSERT_EQ(a.last_seen_ns, b.last_seen_ns);
      ASSERT_EQ(a.ssid, b.ssid);
    }
  }
  const Eigen::Matrix<double, 6, 6> published = simulation::SimulatedOdometryCovariance();
  for (size_t i = 0; i < std::min(got.odometry.size(), want.odometry.size()); ++i) {
    ASSERT_EQ(got.odometry[i].position_m, want.odometry[i].position_m) << i;
    ASSERT_LT(AngleDiff(got.odometry[i].yaw_rad, want.odometry[i].yaw_rad), 1e-12) << i;
    ASSERT_EQ(got.odometry[i].covariance(0, 0), published(0, 0));
    ASSERT_EQ(got.odometry[i].covariance(2, 2), published(5, 5));
  }
  for (size_t i = 0; i < std::min(got.waypoints.size(), want.waypoints.size()); ++i) {
    ASSERT_EQ(got.waypoints[i].position_m, want.waypoints[i].position_m) << i;
  }

  // Frames 2, 4, ..., 40, byte for byte, each with its camera info.
  ASSERT_EQ(got.images.size(), 20u);
  ASSERT_EQ(got.camera_info.size(), 20u);
  for (size_t i = 0; i < got.images.size(); ++i) {
    EXPECT_EQ(got.images[i].stamp_ns, want.images[2 * i + 1].stamp_ns) << i;
    EXPECT_EQ(got.camera_info[i].stamp_ns, got.images[i].stamp_ns) << i;
    const fs::path source = testing::SourceDir() / "data/sample/corridor_floor1" / want.images[2 * i + 1].path;
    const std::string bytes = testing::ReadFile(session / got.images[i].path);
    ASSERT_FALSE(bytes.empty()) << got.images[i].path;
    EXPECT_EQ(bytes, testing::ReadFile(source)) << got.images[i].path;
  }
  EXPECT_NEAR(got.camera_info[0].camera.k[0], 700.0, 1e-9);
  EXPECT_EQ(got.camera_info[0].camera.width, 960u);
  EXPECT_EQ(got.camera_info[0].camera.distortion_model, "plumb_bob");

  std::ifstream in(session / sensing::kSessionSummaryFile);
  const core::Json summary = core::Json::parse(in);
  EXPECT_EQ(summary["device_id"], "robot1");
  EXPECT_EQ(summary["dropped"], 0);
  EXPECT_EQ(summary["invalid"], 0);
  EXPECT_EQ(summary["streams"]["imu"]["recorded"], want.imu.size());
  EXPECT_EQ(summary["streams"]["imu"]["gaps"], 0);
  EXPECT_EQ(summary["streams"]["images"]["recorded"], 20);
  EXPECT_GT(summary["simulated_samples"].get<uint64_t>(), want.imu.size());
}

// A recorded session replays as it was recorded: sensor_replay publishes its trace (odometry,
// frames and camera info included) and a second recorder writes the same records and frames.
TEST(SessionRecordingTest, ARecordedSessionReplaysAsItWasRecorded) {
  testing::TempDir dir;
  const fs::path map_path = dir.path() / "corridor.emap";
  std::string error;
  ASSERT_TRUE(core::WriteMap(CorridorMap(), map_path, &error)) << error;
  const std::string prefix = "emloc_rec_replay_" + std::to_string(::getpid());
  const fs::path first = dir.path() / "first", second = dir.path() / "second";
  Record("sensor_sim", SimParameters(map_path, prefix, 10.0), prefix, first);
  if (HasFatalFailure()) return;
  Record("sensor_replay",
         "file: " + (first / sensing::kSessionTraceFile).string() +
             "\nspeed: 10.0\nstart_delay_ms: 300\nshutdown_when_done: true\ntopic_prefix: " + prefix + "\n",
         prefix, second);
  if (HasFatalFailure()) return;
  core::SensorTrace a, b;
  ASSERT_TRUE(sensing::ReadTraceFile(first / sensing::kSessionTraceFile, &a, &error)) << error;
  ASSERT_TRUE(sensing::ReadTraceFile(second / sensing::kSessionTraceFile, &b, &error)) << error;
  ASSERT_GT(a.odometry.size(), 100u);
  EXPECT_EQ(Stamps(b.imu), Stamps(a.imu));
  EXPECT_EQ(Stamps(b.magnetic), Stamps(a.magnetic));
  EXPECT_EQ(Stamps(b.wifi), Stamps(a.wifi));
  EXPECT_EQ(Stamps(b.odometry), Stamps(a.odometry));
  EXPECT_EQ(Stamps(b.waypoints), Stamps(a.waypoints));
  EXPECT_EQ(Stamps(b.camera_info), Stamps(a.camera_info));
  ASSERT_EQ(Stamps(b.images), Stamps(a.images));
  for (size_t i = 0; i < std::min(a.odometry.size(), b.odometry.size()); ++i) {
    ASSERT_EQ(b.odometry[i].position_m, a.odometry[i].position_m) << i;
    ASSERT_LT(AngleDiff(b.odometry[i].yaw_rad, a.odometry[i].yaw_rad), 1e-12) << i;
    ASSERT_EQ(b.odometry[i].covariance, a.odometry[i].covariance) << i;
  }
  for (size_t i = 0; i < b.camera_info.size(); ++i) {
    for (int k = 0; k < 9; ++k) ASSERT_EQ(b.camera_info[i].camera.k[k], a.camera_info[i].camera.k[k]);
    ASSERT_EQ(b.camera_info[i].camera.d, a.camera_info[i].camera.d);
  }
  for (size_t i = 0; i < b.images.size(); ++i) {
    EXPECT_EQ(testing::ReadFile(second / b.images[i].path), testing::ReadFile(first / a.images[i].path)) << i;
  }
}

// Malformed samples (a NaN, a quaternion that is not unit, an out-of-range nanosec field) are
// dropped by the runtime's validation before the recorder and counted as invalid in its
// summary; the good ones are all in the trace.
TEST(SessionRecordingTest, MalformedSamplesAreCountedInvalidAndKeptOut) {
  testing::TempDir dir;
  const fs::path session = dir.path() / "session";
  const std::string prefix = "emloc_rec_bad_" + std::to_string(::getpid());
  auto participant = std::make_shared<runtime::Participant>(kDomain);
  std::string error;
  std::atomic<bool> done{false};
  auto recorder = Make("sensor_recorder", participant,
                       "out_dir: " + session.string() + "\nreport_period_ms: 0\ntopic_prefix: " + prefix + "\n", &done,
                       &error);
  ASSERT_TRUE(recorder) << error;
  ASSERT_TRUE(recorder->Configure().ok());
  ASSERT_TRUE(recorder->Activate().ok());
  runtime::Writer<sensor_msgs_msg_dds__Imu_> writer(*participant, runtime::RosTopicName(runtime::ImuTopic(prefix, "robot1")),
                                                    runtime::QosProfile::Sensor(50));
  ASSERT_TRUE(writer.WaitForReaders(1, std::chrono::seconds(20)));
  std::string frame = "robot1/imu";
  size_t good = 0;
  for (int i = 0; i < 20; ++i) {
    sensor_msgs_msg_dds__Imu_ msg{};
    msg.header.stamp = runtime::ToRosTime(1'700'000'000'000'000'000 + i * 20'000'000LL);
    msg.header.frame_id = frame.data();
    msg.orientation.w = 1.0;
    msg.linear_acceleration.z = 9.81;
    if (i == 5) msg.linear_acceleration.x = std::nan("");
    if (i == 9) msg.orientation.w = 0.5;
    if (i == 13) msg.header.stamp.nanosec = 2000000000u;
    good += i != 5 && i != 9 && i != 13;
    writer.Write(msg);
    std::this_thread::sleep_for(5ms);
  }
  std::this_thread::sleep_for(500ms);
  const runtime::Status finished = recorder->Deactivate();
  ASSERT_TRUE(finished.ok()) << finished.message();
  core::SensorTrace got;
  ASSERT_TRUE(sensing::ReadTraceFile(session / sensing::kSessionTraceFile, &got, &error)) << error;
  EXPECT_EQ(got.imu.size(), good);
  EXPECT_EQ(got.stats.malformed, 0u);
  for (const core::ImuSample& s : got.imu) EXPECT_TRUE(s.linear_acceleration_mps2.allFinite());
  std::ifstream in(session / sensing::kSessionSummaryFile);
  const core::Json summary = core::Json::parse(in);
  EXPECT_EQ(summary["streams"]["imu"]["recorded"], good);
  EXPECT_EQ(summary["streams"]["imu"]["invalid"], 3);
  EXPECT_EQ(summary["invalid"], 3);
}

TEST(SessionRecordingTest, ARecorderKilledMidWalkLeavesAReadablePrefix) {
  testing::TempDir dir;
  const fs::path map_path = dir.path() / "corridor.emap";
  const fs::path session = dir.path() / "session";
  std::string error;
  ASSERT_TRUE(core::WriteMap(CorridorMap(), map_path, &error)) << error;
  const std::string prefix = "emloc_rec_kill_" + std::to_string(::getpid());
  const fs::path recorder_config = dir.path() / "recorder.yaml";
  std::ofstream(recorder_config) << "components:\n  recorder:\n    type: sensor_recorder\n    device_id: robot1\n"
                                    "    parameters:\n      out_dir: " << session.string()
                                 << "\n      flush_period_ms: 250\n      report_period_ms: 0\n      topic_prefix: " << prefix << "\n";
  std::string sim_parameters;
  {
    std::istringstream lines(SimParameters(map_path, prefix, 2.0));
    for (std::string line; std::getline(lines, line);) sim_parameters += "      " + line + "\n";
  }
  const fs::path sim_config = dir.path() / "sim.yaml";
  // shutdown_timeout_s: the simulator's reliable writers still wait for acknowledgements from the
  // killed recorder's readers until their lease ends, so its teardown takes longer than 2 s.
  std::ofstream(sim_config) << "launch:\n  shutdown_timeout_s: 30\ncomponents:\n  sim:\n    type: sensor_sim\n    device_id: robot1\n    parameters:\n"
                            << sim_parameters;

  testing::ChildProcess recorder({(testing::BinDir() / "emloc_launch").string(), recorder_config.string()}, true);
  ASSERT_TRUE(testing::WaitForOutput(recorder, "recording device 'robot1'", 0, 20s)) << recorder.output();
  testing::LaunchProcess sim(testing::BinDir() / "emloc_launch", sim_config, dir.path() / "sim.log");
  // The walk takes about 8 s at speed 2: kill the recorder once it has flushed some of it.
  const fs::path trace_path = session / sensing::kSessionTraceFile;
  const auto deadline = std::chrono::steady_clock::now() + 30s;
  while (std::chrono::steady_clock::now() < deadline &&
         (!fs::exists(trace_path) || fs::file_size(trace_path) < 60'000)) {
    std::this_thread::sleep_for(50ms);
  }
  std::this_thread::sleep_for(1s);
  recorder.Signal(SIGKILL);
  ASSERT_EQ(recorder.Wait(5s), std::optional<int>(-SIGKILL));
  const std::optional<int> sim_exit = sim.Wait(60s);
  ASSERT_EQ(sim_exit, std::optional<int>(0)) << sim.Log();

  core::SensorTrace got;
  ASSERT_TRUE(sensing::ReadTraceFile(trace_path, &got, &error)) << error;
  EXPECT_FALSE(fs::exists(session / sensing::kSessionSummaryFile));
  EXPECT_LE(got.stats.malformed, 1u);  // at most a last line cut by the kill
  const core::SensorTrace want = SimulatedTrace();
  EXPECT_GT(got.imu.size(), 50u);
  EXPECT_LT(got.imu.size(), want.imu.size()) << "the recorder was killed after the walk";
  ExpectPrefix(got.imu, want.imu, "imu");
  ExpectPrefix(got.magnetic, want.magnetic, "magnetic");
  ExpectPrefix(got.wifi, want.wifi, "wifi");
  ExpectPrefix(got.odometry, want.odometry, "odometry");
  ExpectPrefix(got.waypoints, want.waypoints, "ground truth");
  // Every frame the trace names is whole (written before its record).
  for (const core::ImageRef& image : got.images) {
    const std::string bytes = testing::ReadFile(session / image.path);
    EXPECT_GT(bytes.size(), 1000u) << image.path;
    EXPECT_EQ(static_cast<uint8_t>(bytes[0]), 0xff) << image.path;
    EXPECT_EQ(static_cast<uint8_t>(bytes[bytes.size() - 2]), 0xff) << image.path;  // JPEG's end marker
    EXPECT_EQ(static_cast<uint8_t>(bytes[bytes.size() - 1]), 0xd9) << image.path;
  }
  std::cout << "killed recorder's session: " << got.imu.size() << " of " << want.imu.size() << " IMU, "
            << got.wifi.size() << " of " << want.wifi.size() << " scans, " << got.images.size() << " of 20 frames\n";
}

}  // namespace
}  // namespace emloc
