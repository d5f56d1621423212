#pragma once

// Child processes for tests and benchmarks: spawn a program with its stdout on a
// pipe, wait for a line, wait for the exit with a bound, and always reap it
// (SIGTERM, then SIGKILL). No gtest dependency, so benchmarks use it too.

#include <sys/types.h>

#include <chrono>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace emloc::testing {

class ChildProcess {
 public:
  // Spawns args[0] with args; stderr too goes to the pipe when merge_stderr.
  // Throws std::runtime_error when the program cannot be started.
  explicit ChildProcess(std::vector<std::string> args, bool merge_stderr = false);
  // Stops the child (SIGTERM, 2 s, SIGKILL) if it is still running.
  ~ChildProcess();
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;

  // True when `line` (a whole line) appeared on the child's output within the timeout.
  bool WaitForLine(const std::string& line, std::chrono::milliseconds timeout);
  // Reads what the child wrote until it closes its output or the timeout expires.
  void DrainOutput(std::chrono::milliseconds timeout);
  // The exit code when the child exits within the timeout (-signal if killed).
  std::optional<int> Wait(std::chrono::milliseconds timeout);
  // Sends `signal` to the child.
  void Signal(int signal);
  // SIGTERM, then SIGKILL after `grace`; returns the exit code.
  std::optional<int> Stop(std::chrono::milliseconds grace);

  pid_t pid() const { return pid_; }
  const std::string& output() const { return output_; }

 private:
  // Appends what is readable within `timeout`; false at end of output.
  bool ReadSome(std::chrono::milliseconds timeout);

  pid_t pid_ = -1;
  int stdout_ = -1;
  bool eof_ = false;
  std::string output_;
  std::optional<int> exit_status_;
};

// Reads the child's output until `needle` appears at or after `from` or the timeout passes;
// returns the position just after it.
std::optional<size_t> WaitForOutput(ChildProcess& child, const std::string& needle, size_t from,
                                    std::chrono::milliseconds timeout);

// emloc_launch CONFIG as a child with its stdout and stderr in LOG (a pipe nobody reads could
// fill up and block it). Stopped like ChildProcess when it goes out of scope.
class LaunchProcess {
 public:
  LaunchProcess(const std::filesystem::path& emloc_launch, const std::filesystem::path& config,
                const std::filesystem::path& log);
  bool Running() { return !child_.Wait(std::chrono::milliseconds(0)).has_value(); }
  std::optional<int> Wait(std::chrono::milliseconds timeout) { return child_.Wait(timeout); }
  // SIGINT (the launcher's clean shutdown), 10 s, then SIGTERM / SIGKILL; the exit code.
  std::optional<int> Stop();
  // Everything the launch has written so far.
  std::string Log() const;

 private:
  std::filesystem::path log_;
  ChildProcess child_;
};

// The whole file as bytes; empty when it cannot be read (test_env.h declares it too).
std::string ReadFile(const std::filesystem::path& path);

struct CommandResult {
  int exit_code = -1;   // -1 when the command did not exit normally
  std::string output;   // stdout and stderr together
};

// Runs a shell command to completion, capturing stdout and stderr.
CommandResult RunCommand(const std::string& command);

}  // namespace emloc::testing
