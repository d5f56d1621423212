#include "emloc/runtime/launcher.h"

#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <filesystem>
#include <iostream>
#include <memory>
#include <mutex>
#include <optional>
#include <sstream>
#include <thread>

#include "emloc/runtime/dds.h"
#include "emloc/runtime/registry.h"
#include "emloc/runtime/security.h"

extern char** environ;

namespace emloc::runtime {
namespace {

using Clock = std::chrono::steady_clock;

// Set in children: the parent's pid, so a child whose parent died before
// PR_SET_PDEATHSIG took effect notices and leaves.
constexpr const char* kParentPidEnv = "EMLOC_LAUNCH_PARENT_PID";

void PrintError(const std::string& message) {
  std::cerr << "emloc_launch: error: " << message << std::endl;
}

// One lifecycle line on stdout, flushed so it interleaves sensibly with the
// components' stderr lines and the children's output.
class StepPrinter {
 public:
  explicit StepPrinter(const std::string& process)
      : prefix_(process.empty() ? "[launch] " : "[launch " + process + "] ") {}
  void operator()(const std::string& line) const { std::cout << prefix_ << line << std::endl; }

 private:
  std::string prefix_;
};

// Why the launch ends; the first request wins. Notified from the signal
// thread, timers and DDS listeners, waited on by the main thread.
class ShutdownLatch {
 public:
  void Request(const std::string& reason, int signal = 0) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (!requested_) {
        requested_ = true;
        reason_ = reason;
        signal_ = signal;
      }
      if (signal != 0) ++signals_;
    }
    cv_.notify_all();
  }

  // Wakes every waiter without requesting shutdown (e.g. a child exited).
  void Poke() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      ++pokes_;
    }
    cv_.notify_all();
  }

  // Waits until shutdown is requested, a Poke(), or the deadline.
  void WaitUntil(std::optional<Clock::time_point> deadline) {
    std::unique_lock<std::mutex> lock(mutex_);
    const uint64_t pokes = pokes_;
    auto done = [&] { return requested_ || pokes_ != pokes; };
    if (deadline) {
      cv_.wait_until(lock, *deadline, done);
    } else {
      cv_.wait(lock, done);
    }
  }

  bool requested() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return requested_;
  }
  std::string reason() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return reason_;
  }
  int signal() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return signal_;
  }
  int signals() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return signals_;
  }

 private:
  mutable std::mutex mutex_;
  std::condition_variable cv_;
  bool requested_ = false;
  std::string reason_;
  int signal_ = 0;
  int signals_ = 0;
  uint64_t pokes_ = 0;
};

// The set every thread blocks; SIGUSR1 only wakes the signal thread to stop it.
sigset_t LaunchSignals() {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGCHLD);
  sigaddset(&set, SIGUSR1);
  return set;
}

// sigwait() on a dedicated thread. SIGINT/SIGTERM request shutdown (a second
// one while shutting down exits at once), SIGCHLD pokes the latch.
class SignalThread {
 public:
  SignalThread(ShutdownLatch* latch, bool exit_on_second_signal)
      : latch_(latch), exit_on_second_(exit_on_second_signal) {
    thread_ = std::thread([this] { Run(); });
  }
  ~SignalThread() {
    stop_ = true;
    pthread_kill(thread_.native_handle(), SIGUSR1);
    thread_.join();
  }

 private:
  void Run() {
    const sigset_t set = LaunchSignals();
    while (!stop_) {
      int signo = 0;
      if (sigwait(&set, &signo) != 0) continue;
      if (signo == SIGCHLD) {
        latch_->Poke();
      } else if (signo == SIGINT || signo == SIGTERM) {
        if (latch_->requested() && exit_on_second_) {
          // The user insists: a stuck teardown must not keep the terminal.
          static const char kMsg[] = "emloc_launch: error: second signal during shutdown, exiting now\n";
          (void)!write(STDERR_FILENO, kMsg, sizeof(kMsg) - 1);
          std::_Exit(1);
        }
        latch_->Request(signo == SIGINT ? "SIGINT" : "SIGTERM", signo);
      }
    }
  }

  ShutdownLatch* latch_;
  const bool exit_on_second_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// Ends the process when teardown overruns its budget: a component that hangs
// in OnDeactivate must not keep the launch alive forever.
class TeardownWatchdog {
 public:
  TeardownWatchdog(double timeout_s, std::string who) : who_(std::move(who)) {
    const auto budget = std::chrono::duration_cast<Clock::duration>(
        std::chrono::duration<double>(timeout_s));
    thread_ = std::thread([this, budget, timeout_s] {
      std::unique_lock<std::mutex> lock(mutex_);
      if (!cv_.wait_for(lock, budget, [this] { return done_; })) {
        std::cerr << "emloc_launch: error: " << who_ << ": teardown still running after "
                  << timeout_s << " s (shutdown_timeout_s), stuck in " << step_ << "; exiting"
                  << std::endl;
        std::_Exit(1);
      }
    });
  }
  ~TeardownWatchdog() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      done_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }

  // What teardown is doing now, for the message.
  void Step(const std::string& step) {
    std::lock_guard<std::mutex> lock(mutex_);
    step_ = step;
  }

 private:
  std::string who_;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool done_ = false;
  std::string step_ = "teardown";
  std::thread thread_;
};

std::optional<Clock::time_point> DurationDeadline(double duration_s) {
  if (duration_s <= 0.0) return std::nullopt;
  return Clock::now() + std::chrono::duration_cast<Clock::duration>(
                            std::chrono::duration<double>(duration_s));
}

std::string FormatSeconds(double s) {
  std::ostringstream out;
  out << s;
  return out.str();
}

std::string Describe(const Component& c) { return c.name() + " (" + c.type() + ")"; }

// Runs the components of one process in this process.
int RunProcess(const LaunchConfig& config, const std::string& process,
               const LaunchOptions& options, const ComponentRegistry& registry) {
  const StepPrinter step(options.process);
  ShutdownLatch latch;
  SignalThread signals(&latch, /*exit_on_second_signal=*/true);

  std::vector<std::unique_ptr<Component>> components;
  std::shared_ptr<Participant> participant;
  std::string error;

  // Reverse-order teardown of whatever was started; true when all went well.
  auto teardown = [&]() {
    // A child gives up a little before its parent's SIGKILL, so the message
    // naming the stuck component is printed, once.
    TeardownWatchdog watchdog(config.shutdown_timeout_s * (options.process.empty() ? 1.0 : 0.8),
                              "process '" + process + "'");
    bool ok = true;
    for (auto it = components.rbegin(); it != components.rend(); ++it) {
      Component& c = **it;
      watchdog.Step("the teardown of " + Describe(c));
      if (c.state() == LifecycleState::kActive) {
        const Status s = c.Deactivate();
        if (s.ok()) step("deactivated " + Describe(c));
        else { ok = false; if (error.empty()) error = s.message(); }
      }
      if (c.state() == LifecycleState::kInactive) {
        const Status s = c.Cleanup();
        if (s.ok()) step("cleaned up " + Describe(c));
        else { ok = false; if (error.empty()) error = s.message(); }
      }
      const Status s = c.Shutdown();
      if (s.ok()) step("shut down " + Describe(c));
      else { ok = false; if (error.empty()) error = s.message(); }
    }
    // Components (their readers and writers) before the participant they use.
    watchdog.Step("deleting the components");
    while (!components.empty()) components.pop_back();
    watchdog.Step("deleting the DDS participant");
    participant.reset();
    return ok;
  };

  auto fail = [&](const std::string& message) {
    error = message;
    teardown();
    PrintError(message);
    return 1;
  };

  try {
    const dds_domainid_t domain =
        config.domain_id ? static_cast<dds_domainid_t>(*config.domain_id) : DDS_DOMAIN_DEFAULT;
    if (config.security_dir.empty()) {
      participant = std::make_shared<Participant>(domain);
    } else {
      std::filesystem::path dir = config.security_dir;
      if (dir.is_relative()) dir = std::filesystem::path(config.file).parent_path() / dir;
      participant = std::make_shared<Participant>(domain, SecurityConfig({dir.string(), config.security_identity}));
      Log(LogLevel::kInfo, "launch", "DDS Security on: identity '" + config.security_identity + "' from " + dir.string());
    }
  } catch (const std::exception& e) {
    return fail(config.file + ": cannot create the DDS participant: " + e.what());
  }

  for (const ComponentConfig* cc : config.ComponentsOf(process)) {
    ComponentContext context;
    context.name = cc->name;
    context.type = cc->type;
    context.device_id = cc->device_id;
    context.participant = participant;
    context.parameters = cc->parameters;
    context.log_prefix = cc->name;
    const std::string name = cc->name;
    context.request_shutdown = [&latch, name](const std::string& reason) {
      latch.Request("requested by " + name + ": " + reason);
    };
    std::string create_error;
    auto component = registry.Create(cc->type, std::move(context), &create_error);
    if (!component) return fail(config.file + ": " + create_error);
    step("created " + Describe(*component));
    components.push_back(std::move(component));
  }
  // A shutdown request during start-up (Ctrl-C while a map loads) skips the
  // remaining steps; teardown below undoes the ones done.
  for (auto& c : components) {
    if (latch.requested()) break;
    const Status s = c->Configure();
    if (!s.ok()) return fail(s.message());
    step("configured " + Describe(*c));
  }
  for (auto& c : components) {
    if (latch.requested()) break;
    const Status s = c->Activate();
    if (!s.ok()) return fail(s.message());
    step("activated " + Describe(*c));
  }
  if (!latch.requested()) {
    step("running " + std::to_string(components.size()) + " component(s); Ctrl-C to stop");
  }

  const auto deadline = DurationDeadline(options.duration_s);
  while (!latch.requested()) {
    latch.WaitUntil(deadline);
    if (deadline && Clock::now() >= *deadline) {
      latch.Request("--duration " + FormatSeconds(options.duration_s) + " s elapsed");
    }
  }
  const auto stop_begin = Clock::now();
  step("shutting down: " + latch.reason());
  const bool ok = teardown();
  const double stop_s = std::chrono::duration<double>(Clock::now() - stop_begin).count();
  if (!ok) {
    PrintError(error);
    return 1;
  }
  std::ostringstream done;
  done << "stopped in " << stop_s << " s";
  step(done.str());
  return 0;
}

struct Child {
  std::string process;
  pid_t pid = -1;
  bool running = false;
  int status = 0;  // waitpid status once reaped
  bool killed = false;
};

std::string DescribeExit(int status) {
  if (WIFEXITED(status)) return "exited with status " + std::to_string(WEXITSTATUS(status));
  if (WIFSIGNALED(status)) return std::string("killed by signal ") + strsignal(WTERMSIG(status));
  return "ended";
}

bool Failed(const Child& c) {
  return c.killed || !WIFEXITED(c.status) || WEXITSTATUS(c.status) != 0;
}

// Reaps finished children without blocking; true when one ended.
bool ReapChildren(std::vector<Child>* children, const StepPrinter& step) {
  bool any = false;
  for (Child& c : *children) {
    if (!c.running) continue;
    int status = 0;
    const pid_t r = waitpid(c.pid, &status, WNOHANG);
    if (r == c.pid) {
      c.running = false;
      c.status = status;
      any = true;
      step("process " + c.process + " (pid " + std::to_string(c.pid) + ") " + DescribeExit(status));
    }
  }
  return any;
}

bool AnyRunning(const std::vector<Child>& children) {
  for (const Child& c : children) {
    if (c.running) return true;
  }
  return false;
}

pid_t SpawnChild(const LaunchOptions& options, const std::string& process, std::string* error) {
  posix_spawnattr_t attr;
  posix_spawnattr_init(&attr);
  // The child starts with the default dispositions and the launch signals
  // already blocked, so a SIGTERM sent before its signal thread runs stays
  // pending and is handled as a shutdown request, not a kill. It runs in its
  // own process group, so a terminal's Ctrl-C reaches only the parent, which
  // forwards it once.
  sigset_t blocked = LaunchSignals();
  sigset_t defaults = LaunchSignals();
  posix_spawnattr_setsigmask(&attr, &blocked);
  posix_spawnattr_setsigdefault(&attr, &defaults);
  posix_spawnattr_setpgroup(&attr, 0);
  posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF |
                                      POSIX_SPAWN_SETPGROUP);

  std::vector<std::string> args = {"emloc_launch", options.config_path, "--process", process};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);

  const std::string parent_env = std::string(kParentPidEnv) + "=" + std::to_string(getpid());
  std::vector<std::string> env_storage;
  for (char** e = environ; e != nullptr && *e != nullptr; ++e) {
    if (std::strncmp(*e, kParentPidEnv, std::strlen(kParentPidEnv)) == 0) continue;
    env_storage.emplace_back(*e);
  }
  env_storage.push_back(parent_env);
  std::vector<char*> envp;
  for (auto& e : env_storage) envp.push_back(e.data());
  envp.push_back(nullptr);

  pid_t pid = -1;
  const int rc = posix_spawn(&pid, "/proc/self/exe", nullptr, &attr, argv.data(), envp.data());
  posix_spawnattr_destroy(&attr);
  if (rc != 0) {
    *error = "cannot start process '" + process + "': posix_spawn: " + std::strerror(rc);
    return -1;
  }
  return pid;
}

// The parent of a multi-process launch.
int RunSupervisor(const LaunchConfig& config, const LaunchOptions& options) {
  const StepPrinter step("");
  ShutdownLatch latch;
  SignalThread signals(&latch, /*exit_on_second_signal=*/false);
  std::vector<Child> children;
  std::string error;

  for (const std::string& process : config.ProcessNames()) {
    const pid_t pid = SpawnChild(options, process, &error);
    if (pid < 0) {
      latch.Request("a process could not be started");
      break;
    }
    children.push_back({process, pid, true, 0, false});
    step("started process " + process + " (pid " + std::to_string(pid) + ", " +
         std::to_string(config.ComponentsOf(process).size()) + " component(s))");
  }

  const auto deadline = DurationDeadline(options.duration_s);
  while (!latch.requested()) {
    if (ReapChildren(&children, step)) {
      // A component ended its process (RequestShutdown, or a failure): the
      // launch is one system, so the others stop too.
      for (const Child& c : children) {
        if (!c.running) {
          latch.Request("process " + c.process + " " + DescribeExit(c.status));
          break;
        }
      }
      break;
    }
    // SIGCHLD pokes the latch; the poll bounds a SIGCHLD that came just before the wait.
    const auto poll = Clock::now() + std::chrono::milliseconds(200);
    latch.WaitUntil(deadline ? std::min(*deadline, poll) : poll);
    if (deadline && Clock::now() >= *deadline) {
      latch.Request("--duration " + FormatSeconds(options.duration_s) + " s elapsed");
    }
  }

  const auto stop_begin = Clock::now();
  step("shutting down: " + latch.reason());
  const int forwarded = latch.signal() != 0 ? latch.signal() : SIGTERM;
  for (const Child& c : children) {
    if (c.running) kill(c.pid, forwarded);
  }
  const auto kill_deadline = stop_begin + std::chrono::duration_cast<Clock::duration>(
                                              std::chrono::duration<double>(config.shutdown_timeout_s));
  while (AnyRunning(children)) {
    ReapChildren(&children, step);
    if (!AnyRunning(children)) break;
    // A second Ctrl-C skips the grace period.
    const bool insist = latch.signals() >= 2;
    if (Clock::now() >= kill_deadline || insist) {
      for (Child& c : children) {
        if (!c.running) continue;
        step("killing process " + c.process + " (pid " + std::to_string(c.pid) + "): " +
             (insist ? "second signal" : "still alive after shutdown_timeout_s"));
        kill(c.pid, SIGKILL);
        c.killed = true;
      }
      for (Child& c : children) {
        if (!c.running) continue;
        int status = 0;
        if (waitpid(c.pid, &status, 0) == c.pid) c.status = status;
        c.running = false;
      }
      break;
    }
    latch.WaitUntil(std::min(kill_deadline, Clock::now() + std::chrono::milliseconds(20)));
  }

  // A child that exited non-zero printed its own error line; the parent adds
  // one only for what no child could report (spawn failure, kill, crash).
  bool failed = !error.empty();
  std::string unreported = error;
  for (const Child& c : children) {
    if (!Failed(c)) continue;
    failed = true;
    const bool reported_by_child = !c.killed && WIFEXITED(c.status);
    if (!reported_by_child && unreported.empty()) {
      unreported = "process '" + c.process + "' " +
                   (c.killed ? std::string("had to be killed") : DescribeExit(c.status));
    }
  }
  const double stop_s = std::chrono::duration<double>(Clock::now() - stop_begin).count();
  std::ostringstream done;
  done << "all processes stopped in " << stop_s << " s" << (failed ? "; the launch failed" : "");
  step(done.str());
  if (!unreported.empty()) PrintError(unreported);
  return failed ? 1 : 0;
}

}  // namespace

bool LaunchOptions::Check(std::string* error) const {
  if (list) return true;
  if (config_path.empty()) {
    *error = "no launch config given (usage: emloc_launch <launch_config.yaml>)";
    return false;
  }
  if (duration_s < 0.0) {
    *error = "--duration must be >= 0";
    return false;
  }
  return true;
}

int RunLaunch(const LaunchOptions& options, const ComponentRegistry& registry) {
  if (options.list) {
    for (const auto& type : registry.Types()) std::cout << type << "\n";
    std::cout << std::flush;
    return 0;
  }

  // Before any thread exists, so every thread (ours, Cyclone's) inherits it.
  const sigset_t set = LaunchSignals();
  pthread_sigmask(SIG_BLOCK, &set, nullptr);

  if (!options.process.empty()) {
    // A child: die with the parent, even if it is SIGKILLed.
    prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (const char* parent = std::getenv(kParentPidEnv); parent != nullptr) {
      if (std::to_string(getppid()) != parent) {
        PrintError("process '" + options.process + "': parent already gone");
        return 1;
      }
    }
  }

  LaunchConfig config;
  const Status parsed = LoadLaunchConfig(options.config_path, &registry, &config);
  if (!parsed.ok()) {
    PrintError(parsed.message());
    return 1;
  }
  if (!config.log_level.empty()) {
    LogLevel level;
    if (ParseLogLevel(config.log_level, &level)) SetMinLogLevel(level);
  }

  const std::vector<std::string> processes = config.ProcessNames();
  if (!options.process.empty()) {
    if (config.ComponentsOf(options.process).empty()) {
      std::string known;
      for (const auto& p : processes) known += (known.empty() ? "" : ", ") + p;
      PrintError(config.file + ": --process '" + options.process +
                 "': no component runs in it (processes: " + known + ")");
      return 1;
    }
    return RunProcess(config, options.process, options, registry);
  }
  if (processes.size() == 1) return RunProcess(config, processes.front(), options, registry);
  return RunSupervisor(config, options);
}

}  // namespace emloc::runtime
