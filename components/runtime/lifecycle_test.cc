#include "emloc/runtime/lifecycle.h"

#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "emloc/runtime/component.h"
#include "tests/testing/test_env.h"

namespace emloc::runtime {
namespace {

using S = LifecycleState;
using T = Transition;

TEST(LifecycleTest, TargetStatesFollowTheRos2Machine) {
  S to;
  EXPECT_TRUE(TargetState(S::kUnconfigured, T::kConfigure, &to));
  EXPECT_EQ(to, S::kInactive);
  EXPECT_TRUE(TargetState(S::kInactive, T::kActivate, &to));
  EXPECT_EQ(to, S::kActive);
  EXPECT_TRUE(TargetState(S::kActive, T::kDeactivate, &to));
  EXPECT_EQ(to, S::kInactive);
  EXPECT_TRUE(TargetState(S::kInactive, T::kCleanup, &to));
  EXPECT_EQ(to, S::kUnconfigured);
  for (S from : {S::kUnconfigured, S::kInactive, S::kActive}) {
    EXPECT_TRUE(TargetState(from, T::kShutdown, &to));
    EXPECT_EQ(to, S::kFinalized);
  }
}

TEST(LifecycleTest, InvalidTransitionsAreRefused) {
  const std::vector<std::pair<S, T>> invalid = {
      {S::kUnconfigured, T::kActivate}, {S::kUnconfigured, T::kDeactivate},
      {S::kUnconfigured, T::kCleanup},  {S::kInactive, T::kConfigure},
      {S::kInactive, T::kDeactivate},   {S::kActive, T::kConfigure},
      {S::kActive, T::kActivate},       {S::kActive, T::kCleanup},
      {S::kFinalized, T::kConfigure},   {S::kFinalized, T::kActivate},
      {S::kFinalized, T::kDeactivate},  {S::kFinalized, T::kCleanup},
      {S::kFinalized, T::kShutdown}};
  for (const auto& [from, transition] : invalid) {
    S to = S::kActive;
    EXPECT_FALSE(TargetState(from, transition, &to))
        << ToString(transition) << " from " << ToString(from);
  }
}

TEST(LifecycleTest, StateMachineRefusesInvalidTransitionWithoutCallingBack) {
  LifecycleStateMachine machine;
  bool called = false;
  const Status s = machine.Run(T::kActivate, "cam", [&] {
    called = true;
    return Status::Ok();
  });
  EXPECT_FALSE(s.ok());
  EXPECT_FALSE(called);
  EXPECT_NE(s.message().find("cam"), std::string::npos);
  EXPECT_NE(s.message().find("activate"), std::string::npos);
  EXPECT_NE(s.message().find("unconfigured"), std::string::npos);
  EXPECT_EQ(machine.state(), S::kUnconfigured);
}

TEST(LifecycleTest, FailureRulesLeaveDefinedStates) {
  EXPECT_EQ(StateAfterFailure(S::kUnconfigured, T::kConfigure), S::kUnconfigured);
  EXPECT_EQ(StateAfterFailure(S::kInactive, T::kActivate), S::kInactive);
  EXPECT_EQ(StateAfterFailure(S::kActive, T::kDeactivate), S::kInactive);
  EXPECT_EQ(StateAfterFailure(S::kInactive, T::kCleanup), S::kUnconfigured);
  EXPECT_EQ(StateAfterFailure(S::kActive, T::kShutdown), S::kFinalized);
}

TEST(LifecycleTest, ExceptionInCallbackBecomesError) {
  LifecycleStateMachine machine;
  const Status s = machine.Run(T::kConfigure, "x", []() -> Status {
    throw std::runtime_error("disk on fire");
  });
  EXPECT_FALSE(s.ok());
  EXPECT_NE(s.message().find("disk on fire"), std::string::npos);
  EXPECT_EQ(machine.state(), S::kUnconfigured);
}

// A component that records its callbacks and fails where told.
class Recorder : public Component {
 public:
  Recorder(ComponentContext context, std::vector<std::string>* calls)
      : Component(std::move(context)), calls_(calls) {}
  std::string fail_in;

 protected:
  Status OnConfigure() override { return Record("configure"); }
  Status OnActivate() override { return Record("activate"); }
  Status OnDeactivate() override { return Record("deactivate"); }
  Status OnCleanup() override { return Record("cleanup"); }
  Status OnShutdown() override { return Record("shutdown"); }

 private:
  Status Record(const std::string& what) {
    calls_->push_back(what);
    return what == fail_in ? Status::Error(what + " broke") : Status::Ok();
  }
  std::vector<std::string>* calls_;
};

ComponentContext Context(const std::string& name) {
  ComponentContext context;
  context.name = name;
  context.type = "recorder";
  return context;
}

TEST(LifecycleTest, ComponentRunsFullCycle) {
  std::vector<std::string> calls;
  Recorder c(Context("rec"), &calls);
  EXPECT_EQ(c.state(), S::kUnconfigured);
  ASSERT_TRUE(c.Configure().ok());
  EXPECT_EQ(c.state(), S::kInactive);
  ASSERT_TRUE(c.Activate().ok());
  EXPECT_EQ(c.state(), S::kActive);
  EXPECT_FALSE(c.Configure().ok());  // invalid while active
  EXPECT_EQ(c.state(), S::kActive);
  ASSERT_TRUE(c.Deactivate().ok());
  ASSERT_TRUE(c.Cleanup().ok());
  EXPECT_EQ(c.state(), S::kUnconfigured);
  // Reconfigurable after cleanup.
  ASSERT_TRUE(c.Configure().ok());
  ASSERT_TRUE(c.Shutdown().ok());
  EXPECT_EQ(c.state(), S::kFinalized);
  EXPECT_FALSE(c.Activate().ok());
  const std::vector<std::string> expected = {"configure", "activate", "deactivate", "cleanup",
                                             "configure", "cleanup", "shutdown"};
  EXPECT_EQ(calls, expected);
}

TEST(LifecycleTest, ErrorInOnConfigureStaysUnconfigured) {
  std::vector<std::string> calls;
  Recorder c(Context("broken"), &calls);
  c.fail_in = "configure";
  const Status s = c.Configure();
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("broken"), std::string::npos);
  EXPECT_NE(s.message().find("configure broke"), std::string::npos);
  EXPECT_EQ(c.state(), S::kUnconfigured);
  EXPECT_FALSE(c.Activate().ok());
  // Shutdown from Unconfigured skips deactivate and cleanup.
  ASSERT_TRUE(c.Shutdown().ok());
  EXPECT_EQ(c.state(), S::kFinalized);
  const std::vector<std::string> expected = {"configure", "shutdown"};
  EXPECT_EQ(calls, expected);
}

TEST(LifecycleTest, ShutdownFromActiveWalksDown) {
  std::vector<std::string> calls;
  Recorder c(Context("rec"), &calls);
  ASSERT_TRUE(c.Configure().ok());
  ASSERT_TRUE(c.Activate().ok());
  c.fail_in = "deactivate";
  const Status s = c.Shutdown();
  EXPECT_FALSE(s.ok());  // the deactivate error is reported...
  EXPECT_EQ(c.state(), S::kFinalized);  // ...but the shutdown still happened
  const std::vector<std::string> expected = {"configure", "activate", "deactivate", "cleanup",
                                             "shutdown"};
  EXPECT_EQ(calls, expected);
}

TEST(LifecycleTest, ErrorInOnActivateStaysInactive) {
  std::vector<std::string> calls;
  Recorder c(Context("rec"), &calls);
  ASSERT_TRUE(c.Configure().ok());
  c.fail_in = "activate";
  EXPECT_FALSE(c.Activate().ok());
  EXPECT_EQ(c.state(), S::kInactive);
  c.fail_in.clear();
  EXPECT_TRUE(c.Activate().ok());
  EXPECT_EQ(c.state(), S::kActive);
}

}  // namespace
}  // namespace emloc::runtime
