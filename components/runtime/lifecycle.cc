#include "emloc/runtime/lifecycle.h"

#include <exception>

namespace emloc::runtime {

const char* ToString(LifecycleState state) {
  switch (state) {
    case LifecycleState::kUnconfigured: return "unconfigured";
    case LifecycleState::kInactive: return "inactive";
    case LifecycleState::kActive: return "active";
    case LifecycleState::kFinalized: return "finalized";
  }
  return "unknown";
}

const char* ToString(Transition transition) {
  switch (transition) {
    case Transition::kConfigure: return "configure";
    case Transition::kActivate: return "activate";
    case Transition::kDeactivate: return "deactivate";
    case Transition::kCleanup: return "cleanup";
    case Transition::kShutdown: return "shutdown";
  }
  return "unknown";
}

bool TargetState(LifecycleState from, Transition transition, LifecycleState* to) {
  using S = LifecycleState;
  using T = Transition;
  S target = from;
  bool valid = false;
  switch (transition) {
    case T::kConfigure: valid = from == S::kUnconfigured; target = S::kInactive; break;
    case T::kActivate: valid = from == S::kInactive; target = S::kActive; break;
    case T::kDeactivate: valid = from == S::kActive; target = S::kInactive; break;
    case T::kCleanup: valid = from == S::kInactive; target = S::kUnconfigured; break;
    case T::kShutdown: valid = from != S::kFinalized; target = S::kFinalized; break;
  }
  if (valid && to != nullptr) *to = target;
  return valid;
}

LifecycleState StateAfterFailure(LifecycleState from, Transition transition) {
  switch (transition) {
    case Transition::kConfigure:
    case Transition::kActivate:
      return from;
    case Transition::kDeactivate:
    case Transition::kCleanup:
    case Transition::kShutdown: {
      LifecycleState to = from;
      TargetState(from, transition, &to);
      return to;
    }
  }
  return from;
}

LifecycleState LifecycleStateMachine::state() const {
  std::lock_guard<std::mutex> lock(state_mutex_);
  return state_;
}

Status LifecycleStateMachine::Run(Transition transition, const std::string& who,
                                  const std::function<Status()>& callback) {
  std::lock_guard<std::mutex> transition_lock(transition_mutex_);
  const LifecycleState from = state();
  LifecycleState to = from;
  if (!TargetState(from, transition, &to)) {
    return Status::Error("component '" + who + "': invalid transition '" +
                         ToString(transition) + "' in state '" + ToString(from) + "'");
  }
  Status status;
  try {
    status = callback ? callback() : Status::Ok();
  } catch (const std::exception& e) {
    status = Status::Error(e.what());
  } catch (...) {
    status = Status::Error("unknown exception");
  }
  const LifecycleState next = status.ok() ? to : StateAfterFailure(from, transition);
  {
    std::lock_guard<std::mutex> lock(state_mutex_);
    state_ = next;
  }
  if (!status.ok()) {
    // Parameter errors already name the component (with file and key first).
    const std::string named = "component '" + who + "'";
    if (status.message().find(named) != std::string::npos) {
      return Status::Error(status.message() + " (" + ToString(transition) + " failed)");
    }
    return Status::Error(named + ": " + ToString(transition) + " failed: " + status.message());
  }
  return status;
}

}  // namespace emloc::runtime
