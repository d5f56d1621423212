#pragma once

// The component lifecycle, after ROS 2 managed nodes (design "Node lifecycle")
// and nav2's lifecycle nodes:
//
//   Unconfigured --Configure--> Inactive --Activate--> Active
//   Active --Deactivate--> Inactive --Cleanup--> Unconfigured
//   Unconfigured / Inactive / Active --Shutdown--> Finalized
//
// Any other transition is refused with an error and leaves the state alone.
// When the callback of a transition fails (returns an error or throws):
//   - Configure and Activate stay in their source state: nothing was started,
//     so the caller may fix the cause and retry, or tear down from there.
//   - Deactivate, Cleanup and Shutdown still reach their target state: a
//     teardown cannot be undone, and the launcher must be able to continue
//     tearing down every other component after one failed.

#include <functional>
#include <mutex>
#include <string>

namespace emloc::runtime {

// Result of a lifecycle callback or a configuration step: ok, or an error with
// a message meant for the user (it names file, component and key where known).
class Status {
 public:
  Status() = default;
  static Status Ok() { return Status(); }
  static Status Error(std::string message) { return Status(std::move(message), false); }

  bool ok() const { return ok_; }
  const std::string& message() const { return message_; }

 private:
  Status(std::string message, bool ok) : ok_(ok), message_(std::move(message)) {}

  bool ok_ = true;
  std::string message_;
};

enum class LifecycleState { kUnconfigured, kInactive, kActive, kFinalized };
enum class Transition { kConfigure, kActivate, kDeactivate, kCleanup, kShutdown };

const char* ToString(LifecycleState state);
const char* ToString(Transition transition);

// Where `transition` leads from `from`; false when the transition is invalid there.
bool TargetState(LifecycleState from, Transition transition, LifecycleState* to);

// The state after `transition` from `from` failed in its callback (see above).
LifecycleState StateAfterFailure(LifecycleState from, Transition transition);

// A thread-safe lifecycle state machine. Run() checks the transition, calls the
// callback (exceptions become errors) and moves to the resulting state.
// Transitions are serialised: a second Run() waits for the first to finish.
class LifecycleStateMachine {
 public:
  LifecycleState state() const;

  // `who` names the component in error messages.
  Status Run(Transition transition, const std::string& who,
             const std::function<Status()>& callback);

 private:
  mutable std::mutex state_mutex_;
  std::mutex transition_mutex_;
  LifecycleState state_ = LifecycleState::kUnconfigured;
};

}  // namespace emloc::runtime
