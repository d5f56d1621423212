// Cross-process DDS: the peer (build/bin/emloc_dds_peer, dds_peer_main.cc)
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

#include "components/runtime/dds.h"
#include "tests/testing/test_env.h"

extern char** environ;

namespace emloc::runtime {
namespace {

using namespace std::chrono_literals;

std::string UniqueTopic(const std::string& name) {
  static std::atomic<int> counter{0};
  return RosTopicName("/emloc_test/xproc_" + name + "_" + std::to_string(::getpid()) + "_" +
                      std::to_string(counter++));
}

// A child process with its stdout on a pipe.
class ChildProcess {
 public:
  explicit ChildProcess(std::vector<std::string> args) {
    int fds[2];
    if (pipe(fds) != 0) throw std::runtime_error("pipe: " + std::string(std::strerror(errno)));
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, fds[1], STDOUT_FILENO);
    posix_spawn_file_actions_addclose(&actions, fds[0]);
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    const int rc = posix_spawn(&pid_, args[0].c_str(), &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    close(fds[1]);
    stdout_ = fds[0];
    if (rc != 0) {
      close(stdout_);
      throw std::runtime_error("posix_spawn " + args[0] + ": " + std::strerror(rc));
    }
    fcntl(stdout_, F_SETFL, fcntl(stdout_, F_GETFL) | O_NONBLOCK);
  }

  ~ChildProcess() {
    if (!exit_status_) Stop(2s);
    close(stdout_);
  }

  // True when `line` appeared on the child's stdout within the timeout.
  bool WaitForLine(const std::string& line, std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    for (;;) {
      if (output_.find(line + "\n") != std::string::npos) return true;
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
          deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0) return false;
      pollfd pfd{stdout_, POLLIN, 0};
      if (poll(&pfd, 1, static_cast<int>(std::min<int64_t>(left.count(), 100))) > 0) {
        char buffer[256];
        const ssize_t n = read(stdout_, buffer, sizeof(buffer));
        if (n == 0) return output_.find(line + "\n") != std::string::npos;  // EOF: exited
        if (n > 0) output_.append(buffer, static_cast<size_t>(n));
      }
    }
  }

  // The exit code when the child exits within the timeout (-signal if killed).
  std::optional<int> Wait(std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (!exit_status_) {
      int status = 0;
      const pid_t r = waitpid(pid_, &status, WNOHANG);
      if (r == pid_) {
        exit_status_ = WIFEXITED(status) ? WEXITSTATUS(status) : -WTERMSIG(status);
        break;
      }
      if (std::chrono::steady_clock::now() > deadline) break;
      std::this_thread::sleep_for(5ms);
    }
    return exit_status_;
  }

  // SIGTERM, then SIGKILL after `grace`; returns the exit code.
  std::optional<int> Stop(std::chrono::milliseconds grace) {
    if (exit_status_) return exit_status_;
    kill(pid_, SIGTERM);
    if (Wait(grace)) return exit_status_;
    kill(pid_, SIGKILL);
    return Wait(5s);
  }

  const std::string& output() const { return output_; }

 private:
  pid_t pid_ = -1;
  int stdout_ = -1;
  std::string output_;
  std::optional<int> exit_status_;
};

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

template <typename Item>
class Inbox {
 public:
  void Push(Item item) {
    std::lock_guard<std::mutex> lock(mutex_);
    items_.push_back(std::move(item));
    cv_.notify_all();
  }
  bool WaitFor(size_t n, std::chrono::milliseconds timeout) {
    std::unique_lock<std::mutex> lock(mutex_);
    return cv_.wait_for(lock, timeout, [&] { return items_.size() >= n; });
  }
  std::vector<Item> items() {
    std::lock_guard<std::mutex> lock(mutex_);
    return items_;
  }

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<Item> items_;
};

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
