// The live system when the pose matcher dies (issue 7): a robot (sensor_sim: REAL corridor frames
// 2, 4, ..., 40, SIMULATED odometry and WiFi) with its localiser and a monitor run in one
// emloc_launch process; map_server + pose_matcher in another. Once the robot is localised, the
// server process is killed with SIGKILL: the robot must keep publishing coarse side-channel
// positions; after the server restarts it must be localised again. The time from the restart to
// the first localised report is printed (the target is 5 s; a test never asserts a time).

#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <optional>

#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

TEST(MatcherRestartTest, DevicesStayCoarseWhileTheMatcherIsDownAndRecoverAfterItsRestart) {
  const fs::path source = testing::SourceDir();
  testing::TempDir dir;
  const fs::path map = dir.path() / "corridor_sim.emloc";
  const testing::CommandResult sim = testing::WriteDemoRobotMap(map);
  ASSERT_EQ(sim.exit_code, 0) << sim.output;
  const std::string prefix = "emloc_restart_test_" + std::to_string(::getpid());
  const std::string sample = (source / "data/sample/corridor_floor1").string();
  const fs::path config = dir.path() / "restart.yaml";
  std::ofstream(config) << "launch:\n  shutdown_timeout_s: 3\ncomponents:\n"
                        << "  map_server: {type: map_server, process: server, parameters: {map: " << map.string()
                        << ", topic_prefix: " << prefix << "}}\n"
                        << "  pose_matcher: {type: pose_matcher, process: server, parameters: {map: " << map.string()
                        << ", threads: 1, topic_prefix: " << prefix << "}}\n"
                        << "  robot1_sim:\n    type: sensor_sim\n    device_id: robot1\n    process: devices\n"
                        << "    parameters: {colmap_model: " << sample << "/reference, align_to_map: " << map.string()
                        << ", metres_per_unit: 5.0, kind: robot, walk_speed_mps: 0.3, seed: 7, image_dir: " << sample
                        << ", images_every: 2, image_offset: 1, ground_truth_frame: world, start_delay_ms: 2000,"
                        << " topic_prefix: " << prefix << "}\n"
                        << "  robot1_localizer:\n    type: localizer\n    device_id: robot1\n    process: devices\n"
                        << "    parameters: {map: " << map.string() << ", metres_per_unit: 5.0, camera: true,"
                        << " propose_k: 5, fix_valid_s: 2.0, match_timeout_s: 1.5, topic_prefix: " << prefix << "}\n"
                        << "  monitor:\n    type: localization_monitor\n    process: devices\n"
                        << "    parameters: {devices: [robot1], metres_per_unit: 5.0, report_period_ms: 250,"
                        << " topic_prefix: " << prefix << "}\n";
  const std::string launch = (testing::BinDir() / "emloc_launch").string();

  testing::ChildProcess devices({launch, config.string(), "--process", "devices"}, true);
  auto server = std::make_unique<testing::ChildProcess>(
      std::vector<std::string>{launch, config.string(), "--process", "server"}, true);

  const auto localized = testing::WaitForOutput(devices, "robot1 localized (", 0, 60s);
  ASSERT_TRUE(localized) << devices.output() << "\n--- server\n" << server->output();

  // SIGKILL: no clean shutdown, as a crash.
  server->Signal(SIGKILL);
  server->Wait(5s);
  const auto coarse = testing::WaitForOutput(devices, "robot1 coarse (", *localized, 30s);
  ASSERT_TRUE(coarse) << devices.output();
  // Coarse side-channel positions keep coming while the matcher is down: two more coarse reports
  // with a finite position.
  const auto coarse2 = testing::WaitForOutput(devices, "robot1 coarse (", *coarse, 10s);
  ASSERT_TRUE(coarse2) << devices.output();
  EXPECT_NE(devices.output().substr(*coarse, 4), "nan,") << devices.output();

  const auto restarted = Clock::now();
  server = std::make_unique<testing::ChildProcess>(
      std::vector<std::string>{launch, config.string(), "--process", "server"}, true);
  const auto again = testing::WaitForOutput(devices, "robot1 localized (", *coarse2, 60s);
  ASSERT_TRUE(again) << devices.output() << "\n--- server\n" << server->output();
  const double back_s = std::chrono::duration<double>(Clock::now() - restarted).count();
  std::printf("pose_matcher killed while robot1 was localized; robot1 went coarse and kept publishing; after the "
              "restart it was localized again within %.2f s (the monitor reports every 0.25 s)\n",
              back_s);
  server->Stop(3s);
  devices.Stop(3s);
}

}  // namespace
}  // namespace emloc
