// Interop: EM-LOC's pose output (a Cyclone DDS writer of geometry_msgs/PoseWithCovarianceStamped
// on a ROS 2 topic name) is received and decoded by a subscriber built on another DDS
// implementation, Fast DDS (emloc_fastdds_pose_echo, a separate process). Real participants on
// loopback, no mocks.
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <regex>
#include <string>
#include <thread>

#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "geometry_msgs.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc {
namespace {

using PoseStamped = geometry_msgs_msg_dds__PoseWithCovarianceStamped_;
using namespace std::chrono_literals;

PoseStamped MakePose(int i) {
  PoseStamped pose{};
  pose.header.stamp.sec = 1700000000 + i;
  pose.header.stamp.nanosec = 123456789u;
  pose.header.frame_id = const_cast<char*>("map");
  pose.pose.pose.position.x = 12.25 + i;
  pose.pose.pose.position.y = -3.5;
  pose.pose.pose.position.z = 1.0 / 3.0;
  // A 30 degree yaw.
  pose.pose.pose.orientation.x = 0.0;
  pose.pose.pose.orientation.y = 0.0;
  pose.pose.pose.orientation.z = std::sin(M_PI / 12);
  pose.pose.pose.orientation.w = std::cos(M_PI / 12);
  for (int k = 0; k < 36; ++k) pose.pose.covariance[k] = 0.0;
  pose.pose.covariance[0] = 0.04;
  pose.pose.covariance[35] = 0.0025;
  return pose;
}

TEST(FastDdsInteropTest, AFastDdsSubscriberDecodesThePoseTopic) {
  const std::string topic = runtime::RosTopicName("/emloc/interop" + std::to_string(::getpid()) + "/pose");
  testing::ChildProcess echo({(testing::BinDir() / "emloc_fastdds_pose_echo").string(), "--topic", topic,
                              "--count", "3", "--timeout-s", "30"},
                             /*merge_stderr=*/true);
  ASSERT_TRUE(echo.WaitForLine("ready", 15s)) << echo.output();

  runtime::Participant participant;
  runtime::Writer<PoseStamped> writer(participant, topic, runtime::QosProfile::State());
  ASSERT_TRUE(writer.WaitForReaders(1, 20s)) << "the Fast DDS reader was not discovered\n" << echo.output();
  ASSERT_TRUE(echo.WaitForLine("matched", 20s)) << echo.output();
  for (int i = 0; i < 3; ++i) {
    ASSERT_TRUE(writer.Write(MakePose(i)));
    std::this_thread::sleep_for(50ms);
  }
  const auto code = echo.Wait(30s);
  ASSERT_TRUE(code.has_value()) << echo.output();
  EXPECT_EQ(*code, 0) << echo.output();

  // Every field decoded exactly (17 significant digits).
  const std::regex line(
      "pose sec=([0-9]+) nanosec=([0-9]+) frame=(\\S*) position=(\\S+),(\\S+),(\\S+) "
      "orientation=(\\S+),(\\S+),(\\S+),(\\S+) cov0=(\\S+) cov35=(\\S+)");
  int seen = 0;
  const std::string& out = echo.output();
  for (auto it = std::sregex_iterator(out.begin(), out.end(), line); it != std::sregex_iterator(); ++it, ++seen) {
    const auto& m = *it;
    const PoseStamped want = MakePose(seen);
    EXPECT_EQ(std::stoi(m[1]), want.header.stamp.sec);
    EXPECT_EQ(std::stoul(m[2]), want.header.stamp.nanosec);
    EXPECT_EQ(m[3], "map");
    EXPECT_EQ(std::stod(m[4]), want.pose.pose.position.x);
    EXPECT_EQ(std::stod(m[5]), want.pose.pose.position.y);
    EXPECT_EQ(std::stod(m[6]), want.pose.pose.position.z);
    EXPECT_EQ(std::stod(m[9]), want.pose.pose.orientation.z);
    EXPECT_EQ(std::stod(m[10]), want.pose.pose.orientation.w);
    EXPECT_EQ(std::stod(m[11]), 0.04);
    EXPECT_EQ(std::stod(m[12]), 0.0025);
  }
  EXPECT_EQ(seen, 3) << out;
}

TEST(FastDdsInteropTest, TheEchoToolRejectsBadOptions) {
  const auto r = testing::RunCommand((testing::BinDir() / "emloc_fastdds_pose_echo").string() + " --count 2 2>&1");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("--topic is required"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace emloc
