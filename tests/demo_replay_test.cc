// End to end over real DDS: emloc_launch runs the sensing config (three real ILC
// walks replayed as three devices, plus a monitor) in one process; the monitor's
// final table must account for every sample of the files, and the launch must
// end by itself when the devices fall idle.

#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <map>
#include <regex>
#include <sstream>

#include "emloc/sensing/ilc_reader.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc {
namespace {

namespace fs = std::filesystem;

using testing::RunCommand;

TEST(DemoReplayTest, MonitorReceivesEverySampleOfTheBundledWalks) {
  const fs::path source = testing::SourceDir();
  const fs::path sample = source / "data/sample/ilc/site1_F3";
  // The same demo config at 8x, on topics private to this test run.
  testing::TempDir dir;
  const std::string prefix = "emloc_test_" + std::to_string(::getpid());
  std::ifstream in(source / "launch_configs/sensing.yaml");
  std::stringstream text;
  text << in.rdbuf();
  std::string config = text.str();
  config = std::regex_replace(config, std::regex("speed: 4.0"), "speed: 8.0\n      topic_prefix: " + prefix);
  config = std::regex_replace(config, std::regex("shutdown_when_idle_s: 1.5"),
                              "shutdown_when_idle_s: 1.5\n      topic_prefix: " + prefix);
  config = std::regex_replace(config, std::regex("\\.\\./data/sample"), (source / "data/sample").string());
  const fs::path config_path = dir.path() / "sensing.yaml";
  std::ofstream(config_path) << config;

  const testing::CommandResult run = RunCommand((testing::BinDir() / "emloc_launch").string() + " " + config_path.string());
  ASSERT_EQ(run.exit_code, 0) << run.output;

  // Expected counts straight from the files.
  const std::map<std::string, std::string> files = {
      {"phone1", "5dda68dcc5b77e0006b177e1.txt.gz"},
      {"phone2", "5dda687c9191710006b5748d.txt.gz"},
      {"phone3", "5ddba028c5b77e0006b179f6.txt.gz"}};
  for (const auto& [device, file] : files) {
    core::SensorTrace trace;
    std::string error;
    ASSERT_TRUE(sensing::ReadIlcPathFile(sample / file, &trace, &error)) << error;
    // Table row: device imu imu_hz mag |B| wifi APs/scan gt
    const std::regex row("\\s" + device +
                         "\\s+(\\d+)\\s+([0-9.]+)\\s+(\\d+)\\s+([0-9.]+)\\s+(\\d+)\\s+([0-9.]+)\\s+(\\d+)");
    std::smatch m;
    ASSERT_TRUE(std::regex_search(run.output, m, row)) << device << "\n" << run.output;
    // WiFi and ground truth are reliable streams: every sample arrives.
    EXPECT_EQ(std::stoul(m[5]), trace.wifi.size()) << device;
    EXPECT_EQ(std::stoul(m[7]), trace.waypoints.size()) << device;
    // IMU and magnetometer are best-effort sensor streams: on loopback in one
    // process nearly all arrive; allow a small loss on a loaded 2-core machine.
    EXPECT_GE(std::stoul(m[1]), trace.imu.size() * 95 / 100) << device;
    EXPECT_LE(std::stoul(m[1]), trace.imu.size()) << device;
    EXPECT_GE(std::stoul(m[3]), trace.magnetic.size() * 95 / 100) << device;
    // A phone's magnetometer in a building reads roughly Earth's field (25-65 uT).
    EXPECT_GT(std::stod(m[4]), 15.0) << device;
    EXPECT_LT(std::stod(m[4]), 120.0) << device;
  }
  EXPECT_NE(run.output.find("invalid samples dropped: 0"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("idle"), std::string::npos) << run.output;
}

}  // namespace
}  // namespace emloc
