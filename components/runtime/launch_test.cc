// End-to-end tests of build/bin/emloc_launch with the real ping/pong
// components over Cyclone DDS: a launch that ends itself, SIGINT in single-
// and multi-process launches, and configs that must be refused.
// Every run uses its own topic (pid + counter), so concurrent ctest runs on
// the same host and domain do not talk to each other.

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <fstream>
#include <iostream>
#include <mutex>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

extern char** environ;

namespace emloc::runtime {
namespace {

using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

std::string UniqueTopic() {
  static int counter = 0;
  return "emloc_test/launch_" + std::to_string(getpid()) + "_" + std::to_string(counter++);
}

// A child process whose stdout and stderr are collected by a reader thread.
class Child {
 public:
  explicit Child(const std::vector<std::string>& args) {
    int fds[2];
    if (pipe2(fds, O_CLOEXEC) != 0) throw std::runtime_error("pipe2 failed");
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, fds[1], STDOUT_FILENO);
    posix_spawn_file_actions_adddup2(&actions, fds[1], STDERR_FILENO);
    std::vector<std::string> storage = args;
    std::vector<char*> argv;
    for (auto& a : storage) argv.push_back(a.data());
    argv.push_back(nullptr);
    const int rc = posix_spawn(&pid_, storage[0].c_str(), &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    close(fds[1]);
    if (rc != 0) {
      close(fds[0]);
      throw std::runtime_error("posix_spawn " + storage[0] + ": " + std::strerror(rc));
    }
    fd_ = fds[0];
    reader_ = std::thread([this] {
      char buf[4096];
      for (;;) {
        const ssize_t n = read(fd_, buf, sizeof(buf));
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) break;
        std::lock_guard<std::mutex> lock(mutex_);
        output_.append(buf, static_cast<size_t>(n));
      }
    });
  }

  ~Child() {
    if (!exited_) {
      kill(pid_, SIGKILL);
      waitpid(pid_, &status_, 0);
    }
    if (reader_.joinable()) reader_.join();
    close(fd_);
  }

  pid_t pid() const { return pid_; }

  std::string output() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return output_;
  }

  // Waits for the exit; false on timeout (the child is still running).
  bool WaitExit(std::chrono::milliseconds timeout) {
    const auto deadline = Clock::now() + timeout;
    while (Clock::now() < deadline) {
      const pid_t r = waitpid(pid_, &status_, WNOHANG);
      if (r == pid_) {
        exited_ = true;
        // All writers (children of the child too) are gone once the pipe closes.
        if (reader_.joinable()) reader_.join();
        return true;
      }
      std::this_thread::sleep_for(5ms);
    }
    return false;
  }

  // Waits until the output matches `pattern`; false on timeout or exit.
  bool WaitForOutput(const std::regex& pattern, std::chrono::milliseconds timeout) {
    const auto deadline = Clock::now() + timeout;
    while (Clock::now() < deadline) {
      if (std::regex_search(output(), pattern)) return true;
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        exited_ = true;
        status_ = status;
        if (reader_.joinable()) reader_.join();
        return std::regex_search(output(), pattern);
      }
      std::this_thread::sleep_for(10ms);
    }
    return false;
  }

  bool exited_normally() const { return exited_ && WIFEXITED(status_); }
  int exit_code() const { return WIFEXITED(status_) ? WEXITSTATUS(status_) : -1; }

 private:
  pid_t pid_ = -1;
  int fd_ = -1;
  int status_ = 0;
  bool exited_ = false;
  std::thread reader_;
  mutable std::mutex mutex_;
  std::string output_;
};

class LaunchTest : public ::testing::Test {
 protected:
  void SetUp() override {
    launch_ = (testing::BinDir() / "emloc_launch").string();
    if (access(launch_.c_str(), X_OK) != 0) {
      FAIL() << launch_ << " is missing: build the emloc_launch target";
    }
  }

  std::string WriteConfig(const std::string& name, const std::string& text) {
    const std::string path = (dir_.path() / name).string();
    std::ofstream out(path);
    out << text;
    return path;
  }

  // The shipped config with its topic replaced by a unique one and extra ping parameters.
  std::string ShippedConfig(const std::string& shipped, const std::string& ping_extra) {
    std::ifstream in(testing::SourceDir() / "launch_configs" / shipped);
    EXPECT_TRUE(in.good()) << shipped;
    std::stringstream text;
    text << in.rdbuf();
    std::string config = text.str();
    const std::string topic = UniqueTopic();
    config = std::regex_replace(config, std::regex("topic: \\S+"), "topic: " + topic);
    // ping's parameters come last in the shipped files: append to its block.
    config = std::regex_replace(config, std::regex("period_ms: 100"), "period_ms: 20" + ping_extra);
    return WriteConfig(shipped, config);
  }

  static int CountErrorLines(const std::string& output) {
    int n = 0;
    std::istringstream lines(output);
    std::string line;
    while (std::getline(lines, line)) {
      if (line.rfind("emloc_launch: error:", 0) == 0) ++n;
    }
    return n;
  }

  // Sends SIGINT once ping reported echoes, returns the seconds to exit.
  double InterruptAfterEchoes(Child& child) {
    const bool echoed = child.WaitForOutput(std::regex("echoed [1-9][0-9]*"), 60s);
    EXPECT_TRUE(echoed) << child.output();
    if (!echoed) return -1.0;
    const auto sent = Clock::now();
    EXPECT_EQ(kill(child.pid(), SIGINT), 0);
    const bool exited = child.WaitExit(10s);
    const double stop_s = std::chrono::duration<double>(Clock::now() - sent).count();
    EXPECT_TRUE(exited) << "still running 10 s after SIGINT\n" << child.output();
    EXPECT_TRUE(child.exited_normally());
    EXPECT_EQ(child.exit_code(), 0) << child.output();
    return stop_s;
  }

  testing::TempDir dir_;
  std::string launch_;
};

TEST_F(LaunchTest, ListsTestComponents) {
  Child child({launch_, "--list"});
  ASSERT_TRUE(child.WaitExit(30s));
  EXPECT_EQ(child.exit_code(), 0);
  EXPECT_NE(child.output().find("ping\n"), std::string::npos) << child.output();
  EXPECT_NE(child.output().find("pong\n"), std::string::npos) << child.output();
}

TEST_F(LaunchTest, PingPongWithCountEndsItself) {
  const std::string config = ShippedConfig("ping_pong.yaml", "\n      count: 5\n      report_every: 0");
  Child child({launch_, config});
  ASSERT_TRUE(child.WaitExit(60s)) << child.output();
  const std::string out = child.output();
  EXPECT_EQ(child.exit_code(), 0) << out;
  EXPECT_NE(out.find("echoed 5"), std::string::npos) << out;
  EXPECT_NE(out.find("requested by ping: 5 echoes received"), std::string::npos) << out;
  EXPECT_NE(out.find("[launch] configured ping (ping)"), std::string::npos) << out;
  EXPECT_NE(out.find("[launch] shut down pong (pong)"), std::string::npos) << out;
  // Teardown runs in reverse order of start-up.
  EXPECT_LT(out.find("shut down ping"), out.find("shut down pong")) << out;
}

// The same launch with DDS Security on (credentials from scripts/make_security.sh): the two
// components authenticate, get access to their topic (under rt/emloc/, as the permissions
// allow) and exchange encrypted samples.
TEST_F(LaunchTest, PingPongWithDdsSecurity) {
  testing::TempDir tmp;
  const auto made = testing::RunCommand("bash " + (testing::SourceDir() / "scripts/make_security.sh").string() + " " +
                                        (tmp.path() / "sec").string() + " robot1 --domain 18 2>&1");
  ASSERT_EQ(made.exit_code, 0) << made.output;
  std::string config = ShippedConfig("ping_pong.yaml", "\n      count: 5\n      report_every: 0");
  std::ifstream in(config);
  std::stringstream text;
  text << in.rdbuf();
  std::string yaml = std::regex_replace(text.str(), std::regex("topic: (\\S+)"), "topic: emloc/$1");
  yaml = std::regex_replace(yaml, std::regex("launch:\n"),
                            "launch:\n  domain_id: 18\n  security_dir: " + (tmp.path() / "sec").string() +
                                "\n  security_identity: robot1\n");
  config = WriteConfig("secure_ping_pong.yaml", yaml);
  Child child({launch_, config});
  ASSERT_TRUE(child.WaitExit(60s)) << child.output();
  const std::string out = child.output();
  EXPECT_EQ(child.exit_code(), 0) << out;
  EXPECT_NE(out.find("DDS Security on: identity 'robot1'"), std::string::npos) << out;
  EXPECT_NE(out.find("requested by ping: 5 echoes received"), std::string::npos) << out;
}

TEST_F(LaunchTest, SigintStopsSingleProcessLaunch) {
  const std::string config = ShippedConfig("ping_pong.yaml", "\n      report_every: 5");
  Child child({launch_, config});
  const double stop_s = InterruptAfterEchoes(child);
  // Reported, not asserted (STYLE.md: speed is measured, never asserted with a timer).
  std::cout << "[ measure  ] single-process SIGINT-to-exit: " << stop_s << " s" << std::endl;
  RecordProperty("sigint_to_exit_s", std::to_string(stop_s));
  EXPECT_NE(child.output().find("shutting down: SIGINT"), std::string::npos) << child.output();
  EXPECT_NE(child.output().find("shut down ping (ping)"), std::string::npos) << child.output();
}

TEST_F(LaunchTest, SigintStopsMultiProcessLaunchAndItsChildren) {
  const std::string config = ShippedConfig("ping_pong_multiprocess.yaml", "\n      report_every: 5");
  Child child({launch_, config});
  const double stop_s = InterruptAfterEchoes(child);
  std::cout << "[ measure  ] multi-process SIGINT-to-exit: " << stop_s << " s" << std::endl;
  RecordProperty("sigint_to_exit_s", std::to_string(stop_s));
  const std::string out = child.output();
  // Every child was started, stopped cleanly and is gone.
  std::regex started("started process (\\w+) \\(pid (\\d+)");
  int children = 0;
  for (auto it = std::sregex_iterator(out.begin(), out.end(), started); it != std::sregex_iterator();
       ++it) {
    ++children;
    const pid_t pid = static_cast<pid_t>(std::stol((*it)[2]));
    EXPECT_EQ(kill(pid, 0), -1) << "child " << (*it)[1] << " (pid " << pid << ") still exists";
    EXPECT_EQ(errno, ESRCH);
    EXPECT_NE(out.find("process " + (*it)[1].str() + " (pid " + (*it)[2].str() +
                       ") exited with status 0"),
              std::string::npos)
        << out;
  }
  EXPECT_EQ(children, 2) << out;
  EXPECT_NE(out.find("[launch echo] shut down pong (pong)"), std::string::npos) << out;
  EXPECT_NE(out.find("[launch main] shut down ping (ping)"), std::string::npos) << out;
}

// pong stalls in OnDeactivate far beyond shutdown_timeout_s: the launch must
// still end, report the failure, and leave no process behind.
std::string StuckConfig(const std::string& topic, bool two_processes,
                        const std::string& timeout_s = "0.5") {
  return "launch:\n  shutdown_timeout_s: " + timeout_s + "\ncomponents:\n  pong:\n    type: pong\n" +
         std::string(two_processes ? "    process: echo\n" : "") +
         "    parameters:\n      topic: " + topic +
         "\n      deactivate_delay_ms: 60000\n  ping:\n    type: ping\n    parameters:\n"
         "      topic: " + topic + "\n      period_ms: 20\n      report_every: 5\n";
}

TEST_F(LaunchTest, StuckTeardownEndsAfterShutdownTimeoutSingleProcess) {
  Child child({launch_, WriteConfig("stuck.yaml", StuckConfig(UniqueTopic(), false))});
  ASSERT_TRUE(child.WaitForOutput(std::regex("echoed [1-9][0-9]*"), 60s)) << child.output();
  const auto sent = Clock::now();
  ASSERT_EQ(kill(child.pid(), SIGINT), 0);
  ASSERT_TRUE(child.WaitExit(10s)) << "a stuck teardown kept the launch alive\n" << child.output();
  std::cout << "[ measure  ] single-process stuck teardown, SIGINT-to-exit: "
            << std::chrono::duration<double>(Clock::now() - sent).count() << " s" << std::endl;
  EXPECT_EQ(child.exit_code(), 1) << child.output();
  EXPECT_EQ(CountErrorLines(child.output()), 1) << child.output();
  EXPECT_NE(child.output().find("teardown still running"), std::string::npos) << child.output();
  EXPECT_NE(child.output().find("stuck in the teardown of pong (pong)"), std::string::npos)
      << child.output();
}

TEST_F(LaunchTest, StuckChildEndsAfterShutdownTimeout) {
  Child child({launch_, WriteConfig("stuck_mp.yaml", StuckConfig(UniqueTopic(), true, "2"))});
  ASSERT_TRUE(child.WaitForOutput(std::regex("echoed [1-9][0-9]*"), 60s)) << child.output();
  const auto sent = Clock::now();
  ASSERT_EQ(kill(child.pid(), SIGINT), 0);
  ASSERT_TRUE(child.WaitExit(10s)) << child.output();
  std::cout << "[ measure  ] multi-process stuck child, SIGINT-to-exit: "
            << std::chrono::duration<double>(Clock::now() - sent).count() << " s" << std::endl;
  const std::string out = child.output();
  EXPECT_EQ(child.exit_code(), 1) << out;
  std::smatch m;
  ASSERT_TRUE(std::regex_search(out, m, std::regex("started process echo \\(pid (\\d+)"))) << out;
  EXPECT_EQ(kill(static_cast<pid_t>(std::stol(m[1])), 0), -1) << "the stuck child survived";
  // Normally the child's watchdog fires first (at 0.8 of the budget, counted
  // from its own teardown) and names the culprit; on a loaded machine the
  // child may see the signal late and the parent's SIGKILL wins. Either way
  // the failure is reported exactly once.
  EXPECT_EQ(CountErrorLines(out), 1) << out;
  EXPECT_TRUE(out.find("stuck in the teardown of pong (pong)") != std::string::npos ||
              out.find("process 'echo' had to be killed") != std::string::npos)
      << out;
}

TEST_F(LaunchTest, FrozenChildIsKilledAfterShutdownTimeout) {
  // A SIGSTOPped child cannot run its own watchdog: only the parent's SIGKILL
  // ends it. 2 s, since ping's reliable writer lingers up to Cyclone's
  // WriterLingerDuration (1 s) for the frozen reader's acks when it is deleted.
  std::string text = StuckConfig(UniqueTopic(), true, "2");
  text = std::regex_replace(text, std::regex("\n      deactivate_delay_ms: 60000"), "");
  Child child({launch_, WriteConfig("frozen.yaml", text)});
  ASSERT_TRUE(child.WaitForOutput(std::regex("echoed [1-9][0-9]*"), 60s)) << child.output();
  std::smatch m;
  const std::string started = child.output();
  ASSERT_TRUE(std::regex_search(started, m, std::regex("started process echo \\(pid (\\d+)"))) << started;
  const pid_t echo = static_cast<pid_t>(std::stol(m[1]));
  ASSERT_EQ(kill(echo, SIGSTOP), 0);
  const auto sent = Clock::now();
  ASSERT_EQ(kill(child.pid(), SIGINT), 0);
  ASSERT_TRUE(child.WaitExit(10s)) << child.output();
  std::cout << "[ measure  ] multi-process frozen child, SIGINT-to-exit: "
            << std::chrono::duration<double>(Clock::now() - sent).count() << " s" << std::endl;
  const std::string out = child.output();
  EXPECT_EQ(child.exit_code(), 1) << out;
  EXPECT_EQ(kill(echo, 0), -1) << "the frozen child survived";
  EXPECT_NE(out.find("killing process echo"), std::string::npos) << out;
  EXPECT_NE(out.find("[launch main] shut down ping (ping)"), std::string::npos) << out;
  EXPECT_EQ(CountErrorLines(out), 1) << out;
  EXPECT_NE(out.find("process 'echo' had to be killed"), std::string::npos) << out;
}

TEST_F(LaunchTest, MultiProcessLaunchEndsWhenPingIsDone) {
  const std::string config =
      ShippedConfig("ping_pong_multiprocess.yaml", "\n      count: 5\n      report_every: 0");
  Child child({launch_, config});
  ASSERT_TRUE(child.WaitExit(60s)) << child.output();
  EXPECT_EQ(child.exit_code(), 0) << child.output();
  EXPECT_NE(child.output().find("echoed 5"), std::string::npos) << child.output();
}

TEST_F(LaunchTest, BadLaunchKeyExitsOneWithOneErrorLine) {
  const std::string config = WriteConfig(
      "bad_key.yaml", "components:\n  pong:\n    type: pong\n    proces: echo\n");
  Child child({launch_, config});
  ASSERT_TRUE(child.WaitExit(30s));
  const std::string out = child.output();
  EXPECT_EQ(child.exit_code(), 1) << out;
  EXPECT_EQ(CountErrorLines(out), 1) << out;
  EXPECT_NE(out.find("emloc_launch: error: " + config + ":4: component 'pong': key 'proces'"),
            std::string::npos)
      << out;
}

TEST_F(LaunchTest, BadParameterTearsDownAndExitsOne) {
  // pong configures first; ping then fails on its parameter, so pong is torn down.
  const std::string topic = UniqueTopic();
  const std::string config = WriteConfig(
      "bad_param.yaml", "components:\n  pong:\n    type: pong\n    parameters:\n      topic: " +
                            topic + "\n  ping:\n    type: ping\n    parameters:\n      topic: " +
                            topic + "\n      period_ms: fast\n");
  Child child({launch_, config});
  ASSERT_TRUE(child.WaitExit(30s));
  const std::string out = child.output();
  EXPECT_EQ(child.exit_code(), 1) << out;
  EXPECT_EQ(CountErrorLines(out), 1) << out;
  const std::regex error("emloc_launch: error: .*" + config +
                         ":10: component 'ping': parameter 'period_ms': .*'fast'");
  EXPECT_TRUE(std::regex_search(out, error)) << out;
  EXPECT_NE(out.find("[launch] configured pong (pong)"), std::string::npos) << out;
  EXPECT_NE(out.find("[launch] shut down pong (pong)"), std::string::npos) << out;
  EXPECT_EQ(out.find("activated"), std::string::npos) << out;
}

TEST_F(LaunchTest, BadParameterInChildProcessFailsTheMultiProcessLaunch) {
  const std::string topic = UniqueTopic();
  const std::string config = WriteConfig(
      "bad_child.yaml",
      "components:\n  pong:\n    type: pong\n    process: echo\n    parameters:\n      topic: " +
          topic + "\n  ping:\n    type: ping\n    parameters:\n      topic: " + topic +
          "\n      count: -3\n");
  Child child({launch_, config});
  ASSERT_TRUE(child.WaitExit(30s)) << child.output();
  const std::string out = child.output();
  EXPECT_EQ(child.exit_code(), 1) << out;
  // The failing child's line; the parent adds none of its own.
  EXPECT_EQ(CountErrorLines(out), 1) << out;
  EXPECT_NE(out.find(config + ":11: component 'ping': parameter 'count'"), std::string::npos) << out;
  EXPECT_NE(out.find("[launch echo] shut down pong (pong)"), std::string::npos) << out;
}

TEST_F(LaunchTest, UnknownTypeAndUnknownParameterAndBadYaml) {
  struct Case {
    std::string name, text, expected;
  };
  const std::string topic = UniqueTopic();
  const std::vector<Case> cases = {
      {"type.yaml", "components:\n  cam:\n    type: thermal_camera\n",
       ":3: component 'cam': key 'type': unknown component type 'thermal_camera'"},
      {"param.yaml",
       "components:\n  pong:\n    type: pong\n    parameters:\n      topic: " + topic +
           "\n      topik: x\n",
       ":6: component 'pong': parameter 'topik': unknown parameter"},
      {"missing.yaml", "components:\n  pong:\n    type: pong\n",
       "component 'pong': parameter 'topic': required parameter is missing"},
      {"yaml.yaml", "components:\n  pong:\n    type: pong\n    parameters: {topic: [x\n",
       "YAML syntax error"},
  };
  for (const Case& c : cases) {
    const std::string config = WriteConfig(c.name, c.text);
    Child child({launch_, config});
    ASSERT_TRUE(child.WaitExit(30s)) << c.name;
    const std::string out = child.output();
    EXPECT_EQ(child.exit_code(), 1) << c.name << "\n" << out;
    EXPECT_EQ(CountErrorLines(out), 1) << c.name << "\n" << out;
    EXPECT_NE(out.find(config), std::string::npos) << c.name << "\n" << out;
    EXPECT_NE(out.find(c.expected), std::string::npos) << c.name << "\n" << out;
  }
}

TEST_F(LaunchTest, CommandLineErrors) {
  Child unknown({launch_, "--frobnicate"});
  ASSERT_TRUE(unknown.WaitExit(30s));
  EXPECT_NE(unknown.exit_code(), 0);
  EXPECT_EQ(CountErrorLines(unknown.output()), 1) << unknown.output();

  Child missing({launch_, (dir_.path() / "nope.yaml").string()});
  ASSERT_TRUE(missing.WaitExit(30s));
  EXPECT_EQ(missing.exit_code(), 1);
  EXPECT_NE(missing.output().find("nope.yaml: cannot open"), std::string::npos) << missing.output();

  Child help({launch_, "--help"});
  ASSERT_TRUE(help.WaitExit(30s));
  EXPECT_EQ(help.exit_code(), 0);
  EXPECT_NE(help.output().find("Usage: emloc_launch"), std::string::npos) << help.output();
}

}  // namespace
}  // namespace emloc::runtime
