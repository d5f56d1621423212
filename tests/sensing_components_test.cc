// The sensing components under bad input, through the real launcher and real
// DDS: a missing, corrupt or incomplete replay configuration fails cleanly with
// one error line, and malformed DDS samples from another process are dropped and
// counted by the monitor while the good ones still arrive.

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <regex>
#include <thread>

#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/stamp.h"
#include "sensor_msgs.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc {
namespace {

namespace fs = std::filesystem;

using testing::RunCommand;

std::string Launch(const fs::path& config) {
  return (testing::BinDir() / "emloc_launch").string() + " " + config.string();
}

std::string ReplayConfig(const std::string& file, const std::string& device_line) {
  return "components:\n"
         "  replay:\n"
         "    type: sensor_replay\n" +
         device_line +
         "    parameters:\n"
         "      file: " + file + "\n"
         "      speed: 50.0\n"
         "      start_delay_ms: 0\n"
         "      shutdown_when_done: true\n"
         "      topic_prefix: emloc_bad_input_" + std::to_string(::getpid()) + "\n";
}

size_t CountLines(const std::string& text, const std::string& needle) {
  size_t count = 0;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.find(needle) != std::string::npos) ++count;
  }
  return count;
}

TEST(SensorReplayBadInputTest, MissingFileFailsWithOneErrorLine) {
  testing::TempDir dir;
  const fs::path config = dir.path() / "replay.yaml";
  std::ofstream(config) << ReplayConfig((dir.path() / "absent.txt.gz").string(), "    device_id: p\n");
  const testing::CommandResult run = RunCommand(Launch(config));
  EXPECT_EQ(run.exit_code, 1) << run.output;
  EXPECT_EQ(CountLines(run.output, "emloc_launch: error:"), 1u) << run.output;
  EXPECT_NE(run.output.find("absent.txt.gz"), std::string::npos) << run.output;
}

TEST(SensorReplayBadInputTest, CorruptGzipFailsCleanly) {
  testing::TempDir dir;
  // A real walk cut in half: the gzip stream ends early.
  const fs::path walk = testing::SourceDir() / "data/sample/ilc/site1_F3/5dda687c9191710006b5748d.txt.gz";
  const fs::path cut = dir.path() / "cut.txt.gz";
  fs::copy_file(walk, cut);
  fs::resize_file(cut, fs::file_size(walk) / 2);
  const fs::path config = dir.path() / "replay.yaml";
  std::ofstream(config) << ReplayConfig(cut.string(), "    device_id: p\n");
  const testing::CommandResult run = RunCommand(Launch(config));
  EXPECT_EQ(run.exit_code, 1) << run.output;
  EXPECT_EQ(CountLines(run.output, "emloc_launch: error:"), 1u) << run.output;
  EXPECT_NE(run.output.find("cut.txt.gz"), std::string::npos) << run.output;
}

TEST(SensorReplayBadInputTest, MissingDeviceIdIsAnError) {
  testing::TempDir dir;
  const fs::path walk = testing::SourceDir() / "data/sample/ilc/site1_F3/5dda687c9191710006b5748d.txt.gz";
  const fs::path config = dir.path() / "replay.yaml";
  std::ofstream(config) << ReplayConfig(walk.string(), "");
  const testing::CommandResult run = RunCommand(Launch(config));
  EXPECT_EQ(run.exit_code, 1) << run.output;
  EXPECT_NE(run.output.find("device_id"), std::string::npos) << run.output;
}

TEST(SensorReplayBadInputTest, InvalidSpeedNamesComponentAndOption) {
  testing::TempDir dir;
  const fs::path walk = testing::SourceDir() / "data/sample/ilc/site1_F3/5dda687c9191710006b5748d.txt.gz";
  const fs::path config = dir.path() / "replay.yaml";
  std::string text = ReplayConfig(walk.string(), "    device_id: p\n");
  text.replace(text.find("speed: 50.0"), 11, "speed: 0.0");
  std::ofstream(config) << text;
  const testing::CommandResult run = RunCommand(Launch(config));
  EXPECT_EQ(run.exit_code, 1) << run.output;
  EXPECT_EQ(CountLines(run.output, "emloc_launch: error:"), 1u) << run.output;
  EXPECT_NE(run.output.find("component 'replay'"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("speed must be"), std::string::npos) << run.output;
}

TEST(SensorReplayBadInputTest, MalformedLinesAreSkippedAndReported) {
  testing::TempDir dir;
  const fs::path walk = dir.path() / "walk.txt";
  std::ofstream(walk) << "1574569091251\tTYPE_ACCELEROMETER\t0\t0\t9.8\t2\n"
                         "1574569091271\tTYPE_ACCELEROMETER\tbroken\n"
                         "1574569091291\tTYPE_ACCELEROMETER\t0\t0\t9.8\t2\n";
  const fs::path config = dir.path() / "replay.yaml";
  std::ofstream(config) << ReplayConfig(walk.string(), "    device_id: p\n");
  const testing::CommandResult run = RunCommand(Launch(config));
  EXPECT_EQ(run.exit_code, 0) << run.output;
  EXPECT_NE(run.output.find("walk.txt:2:"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("published 2 of 2 samples"), std::string::npos) << run.output;
}

// The project's own trace format replays too (.emtrace, TRACE_FORMAT.md); a bad line is reported
// with file and line number and skipped, an image reference without its file is announced and
// skipped.
TEST(SensorReplayBadInputTest, ProjectTraceFormatReplays) {
  testing::TempDir dir;
  const fs::path walk = dir.path() / "walk.emtrace";
  std::ofstream(walk) << "emloc-trace 1\n"
                         "IMU 1000000000 0 0 9.8 0 0 0\n"
                         "MAG 1010000000 20e-6 0 40e-6\n"
                         "IMU 1020000000 0 0 not-a-number 0 0 0\n"
                         "WIFI 1030000000 aa:bb:cc:dd:ee:ff -60 2412 1030000000 office\n"
                         "IMAGE 1040000000 frame00001.jpg\n"
                         "GT 1050000000 1.5 2.5\n";
  const fs::path config = dir.path() / "replay.yaml";
  std::ofstream(config) << ReplayConfig(walk.string(), "    device_id: p\n");
  const testing::CommandResult run = RunCommand(Launch(config));
  EXPECT_EQ(run.exit_code, 0) << run.output;
  EXPECT_NE(run.output.find("walk.emtrace:4"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("1 of 1 image files are missing; they are skipped"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("published 4 of 5 samples (1 image files missing or unreadable)"), std::string::npos)
      << run.output;
}

// A monitor in a child emloc_launch; this process publishes good and malformed
// IMU samples for its device from another participant.
TEST(SensorMonitorBadSampleTest, MalformedSamplesAreDroppedAndCounted) {
  testing::TempDir dir;
  const std::string prefix = "emloc_bad_samples_" + std::to_string(::getpid());
  const fs::path config = dir.path() / "monitor.yaml";
  std::ofstream(config) << "components:\n"
                           "  monitor:\n"
                           "    type: sensor_monitor\n"
                           "    parameters:\n"
                           "      devices: [dev]\n"
                           "      report_period_ms: 0\n"
                           "      shutdown_when_idle_s: 1.0\n"
                           "      topic_prefix: " + prefix + "\n";
  const fs::path log = dir.path() / "monitor.log";
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    const std::string exe = (testing::BinDir() / "emloc_launch").string();
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, 1);
    ::dup2(fd, 2);
    execl(exe.c_str(), exe.c_str(), config.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }

  runtime::Participant participant(runtime::DomainFromEnvironment());
  runtime::Writer<sensor_msgs_msg_dds__Imu_> writer(
      participant, runtime::RosTopicName(prefix + "/dev/imu"), runtime::QosProfile::Sensor(50));
  const bool matched = writer.WaitForReaders(1, std::chrono::seconds(20));
  // Discovery is asymmetric: the writer may see the reader before the reader
  // sees the writer, and a best-effort sample sent in between is lost.
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  std::string frame = "dev/imu";
  auto make = [&](int i) {
    sensor_msgs_msg_dds__Imu_ msg{};
    msg.header.stamp = runtime::ToRosTime(1574569091251LL * 1000000 + i * 20000000LL);
    msg.header.frame_id = frame.data();
    msg.orientation.w = 1.0;
    msg.linear_acceleration.z = 9.81;
    return msg;
  };
  int good = 0;
  for (int i = 0; i < 20 && matched; ++i) {
    sensor_msgs_msg_dds__Imu_ msg = make(i);
    if (i == 5) msg.linear_acceleration.x = std::nan("");   // NaN
    if (i == 9) msg.orientation.w = 0.5;                    // not a unit quaternion
    if (i == 13) msg.header.stamp.nanosec = 2000000000u;    // nanosec out of range
    if (i != 5 && i != 9 && i != 13) ++good;
    writer.Write(msg);
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  int status = 0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  pid_t done = 0;
  while ((done = waitpid(child, &status, WNOHANG)) == 0 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  if (done == 0) {
    kill(child, SIGKILL);
    waitpid(child, &status, 0);
  }
  std::ifstream in(log);
  std::stringstream output;
  output << in.rdbuf();
  ASSERT_TRUE(matched) << output.str();
  ASSERT_NE(done, 0) << "monitor did not stop by itself\n" << output.str();
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << output.str();
  const std::string text = output.str();
  std::smatch m;
  ASSERT_TRUE(std::regex_search(text, m, std::regex("\\sdev\\s+(\\d+)"))) << text;
  EXPECT_EQ(std::stoi(m[1]), good) << output.str();
  EXPECT_NE(output.str().find("invalid samples dropped: 3"), std::string::npos) << output.str();
}

}  // namespace
}  // namespace emloc
