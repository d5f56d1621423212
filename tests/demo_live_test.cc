// End to end over real DDS: the demo's live localisation config (launch_configs/demo.yaml) in one
// emloc_launch process, on topics private to this test run: map_server + pose_matcher, a robot
// with real corridor images and simulated odometry / WiFi (sensor_sim, map fingerprints from
// emloc_map simulate-sidechannels with the same seed), and a phone replaying a real ILC walk on a
// radio map of real walks. The monitors' summaries must show 6-DoF fixes for the robot with a
// small error against the reference poses, and coarse positions for the phone.

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <regex>
#include <sstream>

#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc {
namespace {

namespace fs = std::filesystem;

// A sanitizer makes the matcher several times slower (under ASan on a loaded machine the robot got
// 2 successful fixes against the 3 asked for below): there both walks play at half the demo's
// speed, so the robot's 20 images get as many answers as in the demo; the checks are unchanged.
constexpr bool kSanitized = testing::kSanitizerSlowdown > 1.0;

TEST(DemoLiveTest, RobotGetsSixDofFixesAndPhoneCoarsePositions) {
  const fs::path source = testing::SourceDir();
  testing::TempDir dir;
  const fs::path map = dir.path() / "corridor_sim.emloc";
  const testing::CommandResult sim = testing::WriteDemoRobotMap(map);
  ASSERT_EQ(sim.exit_code, 0) << sim.output;
  const fs::path radio = dir.path() / "site1_F3_map.emloc";
  const testing::CommandResult radio_map = testing::WriteDemoPhoneMap(radio);
  ASSERT_EQ(radio_map.exit_code, 0) << radio_map.output;

  std::ifstream in(source / "launch_configs/demo.yaml");
  std::stringstream text;
  text << in.rdbuf();
  std::string config = text.str();
  const std::string prefix = "emloc_demo_test_" + std::to_string(::getpid());
  config = std::regex_replace(config, std::regex("\\.\\./build/demo/corridor_sim\\.emloc"), map.string());
  config = std::regex_replace(config, std::regex("\\.\\./build/demo/site1_F3_map\\.emloc"), radio.string());
  ASSERT_EQ(config.find("../build/"), std::string::npos) << config;
  ASSERT_EQ(config.find("floor:"), std::string::npos) << "a localizer builds its own map";
  config = std::regex_replace(config, std::regex("\\.\\./data/sample"), (source / "data/sample").string());
  config = std::regex_replace(config, std::regex("    parameters:\n"), "    parameters:\n      topic_prefix: " + prefix + "\n");
  config = std::regex_replace(config, std::regex("devices: \\[robot1\\]"),
                              "devices: [robot1]\n      summary_json: " + (dir.path() / "robot.json").string());
  config = std::regex_replace(config, std::regex("devices: \\[phone1\\]"),
                              "devices: [phone1]\n      summary_json: " + (dir.path() / "phone.json").string());
  // The live views on ephemeral ports: the demo's fixed ones may be taken on a shared machine.
  config = std::regex_replace(config, std::regex("http_port: [0-9]+"), "http_port: 0");
  ASSERT_NE(config.find("http_port: 0"), std::string::npos);
  if (kSanitized) {
    config = std::regex_replace(config, std::regex("      kind: robot\n"), "      kind: robot\n      speed: 0.5\n");
    config = std::regex_replace(config, std::regex("      speed: 2\\.0\n"), "      speed: 1.0\n");
    ASSERT_NE(config.find("speed: 0.5"), std::string::npos) << config;
    ASSERT_NE(config.find("speed: 1.0"), std::string::npos) << config;
  }
  const fs::path config_path = dir.path() / "demo.yaml";
  std::ofstream(config_path) << config;

  const testing::CommandResult run =
      testing::RunCommand((testing::BinDir() / "emloc_launch").string() + " " + config_path.string());
  ASSERT_EQ(run.exit_code, 0) << run.output;
  // Neither localiser has a map file: each read the map its map_server serves, over DDS.
  for (const std::string read : {"[robot1_localizer] map 'corridor_sim' version ", "[phone1_localizer] map 'site1_F3_map' version "}) {
    const size_t at = run.output.find(read);
    ASSERT_NE(at, std::string::npos) << read << "\n" << run.output;
    const size_t after_version = run.output.find(' ', at + read.size());
    EXPECT_EQ(run.output.substr(after_version, 21), " from the map_server:") << run.output;
  }
  EXPECT_NE(run.output.find("map 'site1_F3_map' of the map_server: radio map, 388 nodes"), std::string::npos) << run.output;
  const std::string robot = testing::ReadFile(dir.path() / "robot.json");
  const std::string phone = testing::ReadFile(dir.path() / "phone.json");
  ASSERT_FALSE(robot.empty()) << run.output;
  ASSERT_FALSE(phone.empty()) << run.output;
  std::printf("robot1 summary: %s\nphone1 summary: %s\n", robot.c_str(), phone.c_str());

  // The robot: the real images arrive (20 even frames), the matcher answers every request, some
  // fixes succeed, and localised poses are close to the reference (assumed 5 m per map unit; the
  // map's own accuracy on this walk is ~0.03 units, issue 6).
  EXPECT_EQ(testing::JsonNumber(robot, "images"), 20.0) << robot;
  EXPECT_GE(testing::JsonNumber(robot, "successes"), 3.0) << robot;
  EXPECT_EQ(testing::JsonNumber(robot, "requests"), testing::JsonNumber(robot, "results")) << robot;
  EXPECT_GT(testing::JsonNumber(robot, "poses_localized"), 0.0) << robot;
  EXPECT_LT(testing::JsonNumber(robot, "median_error_localized_m"), 0.5) << robot;
  EXPECT_EQ(testing::JsonNumber(robot, "invalid_samples"), 0.0) << robot;
  // The phone: coarse positions on real radio, no camera.
  EXPECT_GT(testing::JsonNumber(phone, "poses"), 10.0) << phone;
  EXPECT_EQ(testing::JsonNumber(phone, "poses_localized"), 0.0) << phone;
  EXPECT_LT(testing::JsonNumber(phone, "median_error_coarse_m"), 10.0) << phone;
  EXPECT_EQ(testing::JsonNumber(phone, "invalid_samples"), 0.0) << phone;
}

}  // namespace
}  // namespace emloc
