#pragma once

// The component base class, after ROS 2 composition (a node class constructed
// from a context and registered by type name, see registry.h) and ROS 2 / nav2
// lifecycle nodes (see lifecycle.h for the states and the failure rules).
//
// A component is a thin adapter: it converts topics, validates samples and
// calls its library. The constructor only stores the context; heavy work
// (reading parameters, opening files, creating readers and writers) belongs in
// OnConfigure, starting timers in OnActivate.
//
//   class Ping : public Component {
//    public:
//     using Component::Component;
//    protected:
//     Status OnConfigure() override { ... parameters().Require("topic", &topic) ... }
//     Status OnActivate() override { StartTimer(period, [this] { Publish(); }); ... }
//   };
//   EMLOC_REGISTER_COMPONENT(Ping, "ping")
//
// Threading: the lifecycle methods are called from one thread (the launcher's);
// OnXxx callbacks run on it. Timer callbacks run on component-owned threads and
// DDS callbacks on Cyclone's listener threads, so state they share with the
// lifecycle callbacks needs its own synchronisation. Timers are stopped (and
// their threads joined) before OnDeactivate and OnShutdown run, so those may
// release what the timers used.
//
// Ownership: the Participant is shared by all components of a process and
// outlives them. The launcher calls Shutdown() before destroying a component;
// the destructor stops timers but cannot call OnShutdown (virtual dispatch is
// gone by then).

#include <chrono>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "emloc/runtime/lifecycle.h"
#include "emloc/runtime/log.h"
#include "emloc/runtime/parameters.h"

namespace emloc::runtime {

class Participant;

// What a component is constructed from; filled by the launcher from the launch
// config, or by a test by hand.
struct ComponentContext {
  // Instance name: the key of the component's block in the launch config.
  std::string name;
  // Registered type name (`type:` in the launch config).
  std::string type;
  // Device the component serves (`device_id:`); empty when not device-specific.
  std::string device_id;
  // The process's DDS participant, shared by all its components; may be null in
  // tests of components that use no DDS.
  std::shared_ptr<Participant> participant;
  // The component's `parameters:` block.
  Parameters parameters;
  // Ends the whole launch (e.g. a replay at the end of its file). Must be cheap
  // and thread-safe: it is called from timers and DDS listeners. May be empty.
  std::function<void(const std::string& reason)> request_shutdown;
  // Prefix of the component's log lines; the instance name when empty.
  std::string log_prefix;
};

class Component {
 public:
  explicit Component(ComponentContext context);
  virtual ~Component();

  Component(const Component&) = delete;
  Component& operator=(const Component&) = delete;

  // Lifecycle transitions: each checks that it is valid in the current state,
  // runs the callback and returns its status (see lifecycle.h).
  // Configure additionally fails when the component left a parameter error or
  // an unknown parameter key; it then calls OnCleanup to undo OnConfigure.
  // Shutdown from Active or Inactive first runs Deactivate / Cleanup, so every
  // component sees the same teardown order whatever state it was in.
  Status Configure();
  Status Activate();
  Status Deactivate();
  Status Cleanup();
  Status Shutdown();

  LifecycleState state() const { return lifecycle_.state(); }
  const std::string& name() const { return context_.name; }
  const std::string& type() const { return context_.type; }
  const std::string& device_id() const { return context_.device_id; }

 protected:
  virtual Status OnConfigure() { return Status::Ok(); }
  virtual Status OnActivate() { return Status::Ok(); }
  virtual Status OnDeactivate() { return Status::Ok(); }
  virtual Status OnCleanup() { return Status::Ok(); }
  virtual Status OnShutdown() { return Status::Ok(); }

  // The shared participant; throws std::logic_error when the context has none.
  Participant& participant();
  const std::shared_ptr<Participant>& participant_ptr() const { return context_.participant; }
  Parameters& parameters() { return context_.parameters; }
  const ComponentContext& context() const { return context_; }

  // A file named by a parameter: as given when absolute or found from the working directory,
  // else beside the launch file (context().parameters.file()); unchanged when neither exists.
  std::filesystem::path ResolveFile(const std::filesystem::path& file) const;

  // Asks the launcher to end the launch; safe from any thread.
  void RequestShutdown(const std::string& reason);

  void LogDebug(const std::string& msg) const { Log(LogLevel::kDebug, log_prefix_, msg); }
  void LogInfo(const std::string& msg) const { Log(LogLevel::kInfo, log_prefix_, msg); }
  void LogWarn(const std::string& msg) const { Log(LogLevel::kWarn, log_prefix_, msg); }
  void LogError(const std::string& msg) const { Log(LogLevel::kError, log_prefix_, msg); }

  // Runs `fn` every `period` on a new component-owned thread, at a fixed rate
  // (a late tick is not made up by a burst: missed periods are skipped).
  // Exceptions from `fn` are caught and logged (rate-limited); the timer keeps
  // running. Timers are stopped in Deactivate and Shutdown; start them in
  // OnActivate. Must not be called from a timer callback.
  void StartTimer(std::chrono::nanoseconds period, std::function<void()> fn);

  // Stops and joins every timer; a tick in progress finishes first. Must not be
  // called from a timer callback. Called by Deactivate/Shutdown/the destructor.
  void StopTimers();

 private:
  class Timer;

  ComponentContext context_;
  std::string log_prefix_;
  LifecycleStateMachine lifecycle_;
  std::vector<std::unique_ptr<Timer>> timers_;
};

}  // namespace emloc::runtime
