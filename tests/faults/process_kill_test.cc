// Fault drills of the live system (issue: hardened): the demo's robot (sensor_sim: REAL corridor
// frames, SIMULATED odometry and WiFi) with its localiser, the map_server, the pose_matcher and a
// monitor, each group in its own emloc_launch process, over real DDS on private topics. One
// process is SIGKILLed while the robot is localised, the others must keep running, and after the
// restart of the killed one the robot must be localised again. Times from the restart are
// printed, never asserted (the target is 5 s).
// The localiser has no map file: it reads the map the map_server serves (map_source: server).
//   - the device's localizer process: while it is down the monitor reports the robot "silent";
//     restarted, it reads the map from the server again and the robot is localised again (within
//     one map unit);
//   - the map_server process: the robot stays localised while it is down (the localiser holds the
//     map it read), and the restarted server announces the map again;
//   - the localizer started before any map_server: it says it waits for the map, and once the
//     server starts it reads the map and the robot is localised;
//   - a new version of the map file (every tenth node gone) replaces the old one during the run:
//     the map_server serves it, the pose_matcher loads it, the localiser switches to it and
//     carries its particles over, and robot1's status is never lost.
// (The pose_matcher's drill is tests/matcher_restart_test.cc.)

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <cstdio>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <unordered_set>
#include <vector>

#include "emloc/core/map_io.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

class ProcessKillTest : public ::testing::Test {
 protected:
  // The processes: "devices" (sensor_sim + monitor), "localizer", "map", "matcher".
  void SetUp() override {
    const fs::path source = testing::SourceDir();
    map_ = dir_.path() / "corridor_sim.emloc";
    const testing::CommandResult sim = testing::WriteDemoRobotMap(map_);
    ASSERT_EQ(sim.exit_code, 0) << sim.output;
    prefix_ = "emloc_kill_test_" + std::to_string(::getpid()) + "_" +
              ::testing::UnitTest::GetInstance()->current_test_info()->name();
    const std::string& prefix = prefix_;
    const std::string sample = (source / "data/sample/corridor_floor1").string();
    config_ = dir_.path() / "kill.yaml";
    std::ofstream(config_) << "launch:\n  shutdown_timeout_s: 3\ncomponents:\n"
                           << "  map_server: {type: map_server, process: map, parameters: {map: " << map_.string()
                           << ", topic_prefix: " << prefix << "}}\n"
                           << "  pose_matcher: {type: pose_matcher, process: matcher, parameters: {map: "
                           << map_.string() << ", threads: 1, topic_prefix: " << prefix << "}}\n"
                           << "  robot1_sim:\n    type: sensor_sim\n    device_id: robot1\n    process: devices\n"
                           << "    parameters: {colmap_model: " << sample << "/reference, align_to_map: "
                           << map_.string() << ", metres_per_unit: 5.0, kind: robot, walk_speed_mps: 0.2, seed: 7,"
                           << " image_dir: " << sample << ", images_every: 2, image_offset: 1,"
                           << " ground_truth_frame: world, start_delay_ms: 2000, topic_prefix: " << prefix << "}\n"
                           << "  robot1_localizer:\n    type: localizer\n    device_id: robot1\n    process: localizer\n"
                           << "    parameters: {map_source: server, map_id: corridor_sim, metres_per_unit: 5.0, camera: true,"
                           << " propose_k: 5, fix_valid_s: 2.0, match_timeout_s: 1.5, status_period_ms: 250, topic_prefix: " << prefix
                           << "}\n"
                           << "  monitor:\n    type: localization_monitor\n    process: devices\n"
                           << "    parameters: {devices: [robot1], metres_per_unit: 5.0, report_period_ms: 250,"
                           << " topic_prefix: " << prefix << "}\n";
    if (::testing::UnitTest::GetInstance()->current_test_info()->name() ==
        std::string("TheLocalizerStartsBeforeTheMapServer")) {
      return;  // the test starts them itself
    }
    for (const char* process : {"map", "matcher", "localizer", "devices"}) Start(process);
  }

  void Start(const std::string& process) {
    processes_[process] = std::make_unique<testing::ChildProcess>(
        std::vector<std::string>{(testing::BinDir() / "emloc_launch").string(), config_.string(), "--process",
                                 process},
        true);
  }

  std::string Outputs() {
    std::string all;
    for (auto& [name, p] : processes_) all += "\n--- " + name + "\n" + p->output();
    return all;
  }

  // Every process but `except` still runs.
  void ExpectOthersRunning(const std::string& except) {
    for (auto& [name, p] : processes_) {
      if (name == except) continue;
      EXPECT_FALSE(p->Wait(0ms)) << name << " exited" << Outputs();
    }
  }

  void TearDown() override {
    for (auto& [name, p] : processes_) p->Stop(3s);
  }

  testing::ChildProcess& devices() { return *processes_.at("devices"); }

  testing::TempDir dir_;
  std::string prefix_;
  fs::path map_, config_;
  std::map<std::string, std::unique_ptr<testing::ChildProcess>> processes_;
};

TEST_F(ProcessKillTest, TheDevicesLocalizerIsKilledAndRestarted) {
  const auto localized = testing::WaitForOutput(devices(), "robot1 localized (", 0, 60s);
  ASSERT_TRUE(localized) << Outputs();
  processes_.at("localizer")->Signal(SIGKILL);
  ASSERT_TRUE(processes_.at("localizer")->Wait(5s));
  // The monitor goes on reporting, and says the robot's poses stopped.
  const size_t killed_at = devices().output().size();
  const auto silent = testing::WaitForOutput(devices(), "robot1 silent (", killed_at, 10s);
  ASSERT_TRUE(silent) << Outputs();
  ExpectOthersRunning("localizer");

  const auto restarted = Clock::now();
  const size_t restart_at = std::max(*silent, devices().output().size());
  Start("localizer");
  ASSERT_TRUE(testing::WaitForOutput(*processes_.at("localizer"), "map 'corridor_sim'", 0, 30s)) << Outputs();
  const auto again = testing::WaitForOutput(devices(), "robot1 localized (", restart_at, 60s);
  ASSERT_TRUE(again) << Outputs();
  const double back_s = std::chrono::duration<double>(Clock::now() - restarted).count();
  ExpectOthersRunning("");
  // Its estimate is sound again: the monitor's error of that report is finite and small.
  const std::string report = devices().output().substr(*again, 200);
  const size_t err = report.find("err ");
  ASSERT_NE(err, std::string::npos) << report;
  const double error_m = std::atof(report.c_str() + err + 4);
  EXPECT_LT(error_m, 5.0) << report << Outputs();  // within one map unit (5 m)
  std::printf("localizer process SIGKILLed while robot1 was localized; the others kept running; restarted, robot1 "
              "was localized again after %.2f s (error %.2f m)\n",
              back_s, error_m);
}

TEST_F(ProcessKillTest, TheLocalizerStartsBeforeTheMapServer) {
  Start("localizer");
  Start("devices");
  Start("matcher");
  // No server yet: the localizer waits, and its status says so.
  ASSERT_TRUE(testing::WaitForOutput(*processes_.at("localizer"), "read once active", 0, 30s)) << Outputs();
  std::this_thread::sleep_for(3s);
  EXPECT_EQ(devices().output().find("robot1 localized ("), std::string::npos) << Outputs();
  const auto started = Clock::now();
  Start("map");
  const auto loaded = testing::WaitForOutput(*processes_.at("localizer"), " from the map_server: ", 0, 30s);
  ASSERT_TRUE(loaded) << Outputs();
  const double read_s = std::chrono::duration<double>(Clock::now() - started).count();
  ASSERT_TRUE(testing::WaitForOutput(devices(), "robot1 localized (", 0, 60s)) << Outputs();
  ExpectOthersRunning("");
  std::printf("localizer started 3 s before the map_server: it read the served map %.2f s after the server's "
              "start, and robot1 was localized\n",
              read_s);
}

TEST_F(ProcessKillTest, ANewMapVersionDuringTheRunKeepsTheRobotLocalized) {
  runtime::Participant participant(runtime::DomainFromEnvironment());
  std::mutex mutex;
  struct StatusAt {
    Clock::time_point arrived;
    int64_t stamp_ns;  // the device's sensor time
    uint8_t status;
  };
  std::vector<StatusAt> statuses;
  runtime::Reader<emloc_msg_dds__LocalizationStatus_> status_reader(
      participant, runtime::RosTopicName(runtime::StatusTopic(prefix_)), runtime::QosProfile::State(runtime::kStateDepth),
      [&](const emloc_msg_dds__LocalizationStatus_& m, const dds_sample_info_t&) {
        if (std::string(m.device_id) != "robot1") return;
        std::lock_guard<std::mutex> lock(mutex);
        statuses.push_back({Clock::now(), runtime::FromRosTime(m.header.stamp), m.status});
      });
  ASSERT_TRUE(testing::WaitForOutput(devices(), "robot1 localized (", 0, 60s)) << Outputs();
  std::this_thread::sleep_for(6s);  // a stretch of normal running to compare with

  // The next version: every tenth node (with its edges and fingerprints) gone; written atomically
  // over the served file, as `emloc_map` writes maps.
  std::string error;
  std::optional<core::Map> map = core::ReadMap(map_, &error);
  ASSERT_TRUE(map) << error;
  const size_t nodes_before = map->nodes.size();
  std::unordered_set<uint32_t> gone;
  for (size_t i = 5; i < map->nodes.size(); i += 10) gone.insert(map->nodes[i].node_id);
  ASSERT_EQ(core::RemoveNodes(&*map, gone), gone.size());
  ASSERT_TRUE(map->Validate(&error)) << error;
  const size_t server_at = processes_.at("map")->output().size();
  const size_t matcher_at = processes_.at("matcher")->output().size();
  const size_t localizer_at = processes_.at("localizer")->output().size();
  const size_t devices_at = devices().output().size();
  const auto replaced = Clock::now();
  ASSERT_TRUE(core::WriteMap(*map, map_, &error)) << error;

  ASSERT_TRUE(testing::WaitForOutput(*processes_.at("map"), "new version of map 'corridor_sim'", server_at, 15s))
      << Outputs();
  ASSERT_TRUE(testing::WaitForOutput(*processes_.at("matcher"), "new map file for 'corridor_sim'", matcher_at, 15s))
      << Outputs();
  const auto switched = testing::WaitForOutput(*processes_.at("localizer"), "switched to map version ", localizer_at, 15s);
  ASSERT_TRUE(switched) << Outputs();
  const double switch_s = std::chrono::duration<double>(Clock::now() - replaced).count();
  const std::string line = processes_.at("localizer")->output().substr(*switched, 200);
  EXPECT_NE(line.find(std::to_string(nodes_before - gone.size()) + " nodes"), std::string::npos) << line;
  // Localised again on the new version: a fix after the switch.
  const size_t after_switch = devices().output().size();
  ASSERT_TRUE(testing::WaitForOutput(devices(), "robot1 localized (", std::max(after_switch, devices_at), 30s))
      << Outputs();
  std::this_thread::sleep_for(2s);
  ExpectOthersRunning("");
  // The longest stretch of sensor time robot1 reported `lost`, before and after the replacement
  // (from its first localised report on).
  size_t total = 0;
  double longest_lost_before_s = 0.0, longest_lost_after_s = 0.0;
  std::string timeline;
  {
    std::lock_guard<std::mutex> lock(mutex);
    bool localized_once = false;
    std::optional<int64_t> lost_since;
    for (const StatusAt& s : statuses) {
      const bool after = s.arrived >= replaced;
      char entry[32];
      std::snprintf(entry, sizeof(entry), " %+.2f:%u", std::chrono::duration<double>(s.arrived - replaced).count(),
                    s.status);
      timeline += entry;
      if (after) ++total;
      localized_once |= s.status == emloc_msg_dds__kStatusLocalized;
      if (!localized_once) continue;
      if (s.status == emloc_msg_dds__kStatusLost) {
        if (!lost_since) lost_since = s.stamp_ns;
        double& longest = after ? longest_lost_after_s : longest_lost_before_s;
        longest = std::max(longest, static_cast<double>(s.stamp_ns - *lost_since) * 1e-9);
      } else {
        lost_since.reset();
      }
    }
  }
  std::printf("robot1 statuses (s from the replacement : 0 lost, 1 coarse, 2 localized):%s\n", timeline.c_str());
  std::printf("longest lost stretch of robot1 (sensor time): %.2f s before the replacement, %.2f s after\n",
              longest_lost_before_s, longest_lost_after_s);
  EXPECT_GT(total, 10u);
  // The bound: never lost for more than 2 s (of the device's sensor time) after a switch.
  EXPECT_LE(longest_lost_after_s, 2.0) << timeline;
  std::printf("map replaced by a version without %zu of its %zu nodes: the localizer switched %.2f s later "
              "(%s); localized again on the new version\n",
              gone.size(), nodes_before, switch_s, line.substr(0, line.find('\n')).c_str());
}

TEST_F(ProcessKillTest, TheMapServerIsKilledAndRestarted) {
  const auto localized = testing::WaitForOutput(devices(), "robot1 localized (", 0, 60s);
  ASSERT_TRUE(localized) << Outputs();
  processes_.at("map")->Signal(SIGKILL);
  ASSERT_TRUE(processes_.at("map")->Wait(5s));
  // The localiser holds the map it read and the matcher has its own file: still localised.
  const size_t killed_at = devices().output().size();
  const auto still = testing::WaitForOutput(devices(), "robot1 localized (", killed_at, 15s);
  ASSERT_TRUE(still) << Outputs();
  ExpectOthersRunning("map");

  const auto restarted = Clock::now();
  Start("map");
  ASSERT_TRUE(testing::WaitForOutput(*processes_.at("map"), "map 'corridor_sim'", 0, 30s)) << Outputs();
  const double back_s = std::chrono::duration<double>(Clock::now() - restarted).count();
  const auto after = testing::WaitForOutput(devices(), "robot1 localized (", devices().output().size(), 15s);
  EXPECT_TRUE(after) << Outputs();
  ExpectOthersRunning("");
  std::printf("map_server process SIGKILLed: robot1 stayed localized, the others kept running; restarted, it "
              "announced the map after %.2f s\n",
              back_s);
}

}  // namespace
}  // namespace emloc
