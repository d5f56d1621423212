// Cross-process DDS: the peer (build/bin/emloc_dds_peer, tools/dds_peer/dds_peer_main.cc)
// is a separate process found through EMLOC_BIN_DIR. Every wait is bounded and
// the child is always reaped (SIGTERM, then SIGKILL).

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "emloc/runtime/dds.h"
#include "tests/testing/child_process.h"
#include "tests/testing/inbox.h"
#include "tests/testing/test_env.h"


namespace emloc::runtime {
namespace {

using namespace std::chrono_literals;

std::string UniqueTopic(const std::string& name) {
  static std::atomic<int> counter{0};
  return RosTopicName("/emloc_test/xproc_" + name + "_" + std::to_string(::getpid()) + "_" +
                      std::to_string(counter++));
}

using emloc::testing::ChildProcess;
using emloc::testing::Inbox;

// build/bin/emloc_dds_peer: from EMLOC_BIN_DIR (ctest), else next to
// build/bin/tests/<this test> when run by hand.
std::string PeerPath() {
  const char* env = std::getenv("EMLOC_BIN_DIR");
  const std::filesystem::path bin =
      env != nullptr && *env != '\0'
          ? emloc::testing::BinDir()
          : std::filesystem::read_symlink("/proc/self/exe").parent_path().parent_path();
  return (bin / "emloc_dds_peer").string();
}


class DdsTwoProcessTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (access(PeerPath().c_str(), X_OK) != 0) {
      GTEST_FAIL() << "peer executable not found: " << PeerPath() << " (set EMLOC_BIN_DIR)";
    }
  }
};

TEST_F(DdsTwoProcessTest, PeerPublishesTypedPose) {
  using PoseStamped = geometry_msgs_msg_dds__PoseWithCovarianceStamped_;
  const std::string topic = UniqueTopic("pose");
  Participant participant(DomainFromEnvironment());
  struct Got {
    PoseStamped pose;
    std::string frame_id;
  };
  Inbox<Got> inbox;
  Reader<PoseStamped> reader(participant, topic, QosProfile::State(),
                             [&](const PoseStamped& s, const dds_sample_info_t&) {
                               Got got{s, s.header.frame_id ? s.header.frame_id : ""};
                               got.pose.header.frame_id = nullptr;
                               inbox.Push(got);
                             });
  ChildProcess peer({PeerPath(), "pose", topic, "1.5", "-2.25", "3", "0.3", "10000"});
  ASSERT_TRUE(inbox.WaitFor(1, 15s)) << "peer output: " << peer.output();
  const Got got = inbox.items().at(0);
  EXPECT_EQ(got.frame_id, "map");
  EXPECT_EQ(got.pose.header.stamp.sec, 1234);
  EXPECT_EQ(got.pose.header.stamp.nanosec, 5678u);
  EXPECT_EQ(got.pose.pose.pose.position.x, 1.5);
  EXPECT_EQ(got.pose.pose.pose.position.y, -2.25);
  EXPECT_EQ(got.pose.pose.pose.position.z, 3.0);
  EXPECT_DOUBLE_EQ(got.pose.pose.pose.orientation.z, std::sin(0.15));
  EXPECT_DOUBLE_EQ(got.pose.pose.pose.orientation.w, std::cos(0.15));
  for (int i = 0; i < 6; ++i) EXPECT_DOUBLE_EQ(got.pose.pose.covariance[i * 6 + i], 0.01 * (i + 1));
  // The peer exits 0 once the sample is acknowledged.
  EXPECT_EQ(peer.Wait(15s), std::optional<int>(0)) << peer.output();
  EXPECT_EQ(reader.stats().invalid, 0u);
}

struct MapInfoCopy {
  std::string map_id;
  uint64_t node_count;
  uint64_t point_count;
};

Reader<emloc_msg_dds__MapInfo_> MakeMapReader(Participant& participant, const std::string& topic,
                                              const QosProfile& qos, Inbox<MapInfoCopy>& inbox) {
  return Reader<emloc_msg_dds__MapInfo_>(
      participant, topic, qos, [&inbox](const emloc_msg_dds__MapInfo_& info, const dds_sample_info_t&) {
        inbox.Push({info.map_id, info.node_count, info.point_count});
      });
}

TEST_F(DdsTwoProcessTest, LateJoinerGetsTransientLocalMapInfo) {
  const std::string topic = UniqueTopic("map_info");
  ChildProcess peer({PeerPath(), "map", topic, "ilc", "42", "60000"});
  ASSERT_TRUE(peer.WaitForLine("published", 15s)) << "peer output: " << peer.output();
  // Only now does this process join.
  Participant participant(DomainFromEnvironment());
  Inbox<MapInfoCopy> inbox;
  auto reader = MakeMapReader(participant, topic, QosProfile::Map(), inbox);
  ASSERT_TRUE(inbox.WaitFor(1, 15s));
  const MapInfoCopy got = inbox.items().at(0);
  EXPECT_EQ(got.map_id, "ilc");
  EXPECT_EQ(got.node_count, 42u);
  EXPECT_EQ(got.point_count, 42000u);
  EXPECT_EQ(peer.Stop(5s), std::optional<int>(0));
}

TEST_F(DdsTwoProcessTest, VolatileLateJoinerGetsNoHistory) {
  // The control for the test above: the same writer, a volatile (state) reader.
  const std::string topic = UniqueTopic("map_info_volatile");
  ChildProcess peer({PeerPath(), "map", topic, "ilc", "42", "60000"});
  ASSERT_TRUE(peer.WaitForLine("published", 15s)) << "peer output: " << peer.output();
  Participant participant(DomainFromEnvironment());
  Inbox<MapInfoCopy> inbox;
  auto reader = MakeMapReader(participant, topic, QosProfile::State(1), inbox);
  ASSERT_TRUE(reader.WaitForWriters(1, 15s));
  EXPECT_FALSE(inbox.WaitFor(1, 500ms));
  EXPECT_EQ(reader.stats().received, 0u);
  EXPECT_EQ(peer.Stop(5s), std::optional<int>(0));
}

}  // namespace
}  // namespace emloc::runtime
