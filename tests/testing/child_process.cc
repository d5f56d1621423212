#include "tests/testing/child_process.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <sstream>
#include <fstream>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <thread>

extern char** environ;

namespace emloc::testing {

using namespace std::chrono_literals;

ChildProcess::ChildProcess(std::vector<std::string> args, bool merge_stderr) {
  if (args.empty()) throw std::invalid_argument("ChildProcess: no program");
  int fds[2];
  if (pipe(fds) != 0) throw std::runtime_error("pipe: " + std::string(std::strerror(errno)));
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, fds[1], STDOUT_FILENO);
  if (merge_stderr) posix_spawn_file_actions_adddup2(&actions, fds[1], STDERR_FILENO);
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

ChildProcess::~ChildProcess() {
  if (!exit_status_) Stop(2s);
  close(stdout_);
}

bool ChildProcess::ReadSome(std::chrono::milliseconds timeout) {
  if (eof_) return false;
  pollfd pfd{stdout_, POLLIN, 0};
  if (poll(&pfd, 1, static_cast<int>(timeout.count())) > 0) {
    char buffer[4096];
    const ssize_t n = read(stdout_, buffer, sizeof(buffer));
    if (n == 0) {
      eof_ = true;
      return false;
    }
    if (n > 0) output_.append(buffer, static_cast<size_t>(n));
  }
  return true;
}

bool ChildProcess::WaitForLine(const std::string& line, std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    if (output_.rfind(line + "\n", 0) == 0 || output_.find("\n" + line + "\n") != std::string::npos) {
      return true;
    }
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) return false;
    if (!ReadSome(std::min<std::chrono::milliseconds>(left, 100ms))) {
      return output_.find(line + "\n") != std::string::npos;
    }
  }
}

void ChildProcess::DrainOutput(std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline && ReadSome(50ms)) {
  }
}

std::optional<int> ChildProcess::Wait(std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!exit_status_) {
    ReadSome(0ms);  // keep the pipe from filling up while waiting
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

void ChildProcess::Signal(int signal) {
  if (!exit_status_) kill(pid_, signal);
}

std::optional<int> ChildProcess::Stop(std::chrono::milliseconds grace) {
  if (exit_status_) return exit_status_;
  kill(pid_, SIGTERM);
  if (Wait(grace)) return exit_status_;
  kill(pid_, SIGKILL);
  return Wait(5s);
}

CommandResult RunCommand(const std::string& command) {
  CommandResult result;
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  if (pipe == nullptr) return result;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), pipe)) > 0) result.output.append(buf.data(), n);
  const int status = pclose(pipe);
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return result;
}

std::optional<size_t> WaitForOutput(ChildProcess& child, const std::string& needle, size_t from,
                                    std::chrono::milliseconds timeout) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (true) {
    const size_t at = child.output().find(needle, from);
    if (at != std::string::npos) return at + needle.size();
    if (std::chrono::steady_clock::now() > end) return std::nullopt;
    child.DrainOutput(std::chrono::milliseconds(100));
  }
}

LaunchProcess::LaunchProcess(const std::filesystem::path& emloc_launch, const std::filesystem::path& config,
                             const std::filesystem::path& log)
    : log_(log),
      child_({"/bin/sh", "-c", "exec " + emloc_launch.string() + " " + config.string() + " > " + log.string() + " 2>&1"}) {}

std::optional<int> LaunchProcess::Stop() {
  child_.Signal(SIGINT);
  if (auto code = child_.Wait(std::chrono::seconds(10))) return code;
  return child_.Stop(std::chrono::seconds(2));
}

std::string LaunchProcess::Log() const { return ReadFile(log_); }

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream bytes;
  bytes << in.rdbuf();
  return bytes.str();
}

}  // namespace emloc::testing
