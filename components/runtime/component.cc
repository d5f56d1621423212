#include "emloc/runtime/component.h"

#include <condition_variable>
#include <exception>
#include <mutex>
#include <stdexcept>

namespace emloc::runtime {

// One periodic thread. Stop() wakes it through the condition variable, so a
// long period never delays shutdown.
class Component::Timer {
 public:
  Timer(std::chrono::nanoseconds period, std::function<void()> fn, std::string who)
      : period_(period), fn_(std::move(fn)), who_(std::move(who)),
        errors_(std::chrono::seconds(5)) {
    thread_ = std::thread([this] { Run(); });
  }

  ~Timer() { Stop(); }

  void Stop() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    cv_.notify_all();
    if (thread_.joinable()) thread_.join();
  }

 private:
  void Run() {
    auto next = std::chrono::steady_clock::now() + period_;
    std::unique_lock<std::mutex> lock(mutex_);
    while (!stop_) {
      if (cv_.wait_until(lock, next, [this] { return stop_; })) break;
      lock.unlock();
      try {
        fn_();
      } catch (const std::exception& e) {
        errors_.Log(LogLevel::kError, "timer", who_, std::string("timer callback threw: ") + e.what());
      } catch (...) {
        errors_.Log(LogLevel::kError, "timer", who_, "timer callback threw an unknown exception");
      }
      lock.lock();
      next += period_;
      const auto now = std::chrono::steady_clock::now();
      if (next < now) {
        // Skip the missed ticks instead of firing them back to back.
        const auto behind = (now - next) / period_ + 1;
        next += behind * period_;
      }
    }
  }

  const std::chrono::nanoseconds period_;
  const std::function<void()> fn_;
  const std::string who_;
  RateLimitedLog errors_;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool stop_ = false;
  std::thread thread_;
};

Component::Component(ComponentContext context)
    : context_(std::move(context)),
      log_prefix_(context_.log_prefix.empty() ? context_.name : context_.log_prefix) {
  // Parameters built by hand (tests) still name the component in their errors.
  if (context_.parameters.component().empty()) {
    context_.parameters.SetOrigin(context_.parameters.file(), context_.name);
  }
}

Component::~Component() { StopTimers(); }

Status Component::Configure() {
  return lifecycle_.Run(Transition::kConfigure, name(), [this] {
    context_.parameters.ResetUsage();
    Status status = OnConfigure();
    if (!status.ok()) return status;
    // A wrong type the component did not check, or a key it does not know.
    Status params = context_.parameters.status();
    if (params.ok()) params = context_.parameters.CheckAllUsed();
    if (params.ok()) return params;
    // Undo what OnConfigure acquired: the component stays Unconfigured.
    StopTimers();
    const Status cleanup = OnCleanup();
    if (!cleanup.ok()) LogError("cleanup after failed configure: " + cleanup.message());
    return params;
  });
}

Status Component::Activate() {
  return lifecycle_.Run(Transition::kActivate, name(), [this] {
    Status status = OnActivate();
    // A failed activation must not leave timers it started running.
    if (!status.ok()) StopTimers();
    return status;
  });
}

Status Component::Deactivate() {
  return lifecycle_.Run(Transition::kDeactivate, name(), [this] {
    StopTimers();
    return OnDeactivate();
  });
}

Status Component::Cleanup() {
  return lifecycle_.Run(Transition::kCleanup, name(), [this] { return OnCleanup(); });
}

Status Component::Shutdown() {
  // Walk down through the states first; a failure there is reported, but the
  // shutdown still happens (the teardown states are reached regardless).
  Status first_error;
  if (state() == LifecycleState::kActive) {
    Status s = Deactivate();
    if (!s.ok() && first_error.ok()) first_error = s;
  }
  if (state() == LifecycleState::kInactive) {
    Status s = Cleanup();
    if (!s.ok() && first_error.ok()) first_error = s;
  }
  Status s = lifecycle_.Run(Transition::kShutdown, name(), [this] {
    StopTimers();
    return OnShutdown();
  });
  if (!s.ok()) return s;
  return first_error;
}

std::filesystem::path Component::ResolveFile(const std::filesystem::path& file) const {
  std::error_code ec;
  if (file.is_absolute() || std::filesystem::exists(file, ec)) return file;
  const std::filesystem::path beside = std::filesystem::path(context_.parameters.file()).parent_path() / file;
  if (std::filesystem::exists(beside, ec)) return beside;
  return file;
}

Participant& Component::participant() {
  if (!context_.participant) {
    throw std::logic_error("component '" + name() + "' has no DDS participant");
  }
  return *context_.participant;
}

void Component::RequestShutdown(const std::string& reason) {
  if (context_.request_shutdown) context_.request_shutdown(reason);
}

void Component::StartTimer(std::chrono::nanoseconds period, std::function<void()> fn) {
  if (period <= std::chrono::nanoseconds::zero()) {
    throw std::invalid_argument("component '" + name() + "': timer period must be positive");
  }
  timers_.push_back(std::make_unique<Timer>(period, std::move(fn), log_prefix_));
}

void Component::StopTimers() {
  for (auto& timer : timers_) timer->Stop();
  timers_.clear();
}

}  // namespace emloc::runtime
