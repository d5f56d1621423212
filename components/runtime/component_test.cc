#include "emloc/runtime/component.h"

#include <atomic>
#include <chrono>
#include <stdexcept>
#include <thread>

#include <gtest/gtest.h>

#include "emloc/runtime/registry.h"
#include "tests/testing/test_env.h"

namespace emloc::runtime {
namespace {

using namespace std::chrono_literals;

class Ticker : public Component {
 public:
  using Component::Component;
  std::atomic<int> ticks{0};
  bool throw_in_tick = false;
  int64_t period_ms = 5;

 protected:
  Status OnConfigure() override {
    parameters().Get("period_ms", &period_ms);
    return Status::Ok();
  }
  Status OnActivate() override {
    StartTimer(std::chrono::milliseconds(period_ms), [this] {
      ++ticks;
      if (throw_in_tick) throw std::runtime_error("tick failed");
    });
    return Status::Ok();
  }
};

ComponentContext Context(const std::string& name) {
  ComponentContext context;
  context.name = name;
  context.type = "ticker";
  return context;
}

TEST(ComponentTest, TimerRunsWhileActiveOnly) {
  Ticker t(Context("t"));
  ASSERT_TRUE(t.Configure().ok());
  ASSERT_TRUE(t.Activate().ok());
  const auto until = std::chrono::steady_clock::now() + 5s;
  while (t.ticks < 3 && std::chrono::steady_clock::now() < until) std::this_thread::sleep_for(1ms);
  EXPECT_GE(t.ticks, 3);
  ASSERT_TRUE(t.Deactivate().ok());
  const int after_stop = t.ticks;
  std::this_thread::sleep_for(30ms);
  EXPECT_EQ(t.ticks, after_stop);
  ASSERT_TRUE(t.Shutdown().ok());
}

TEST(ComponentTest, TimerSurvivesThrowingCallback) {
  Ticker t(Context("t"));
  t.throw_in_tick = true;
  ASSERT_TRUE(t.Configure().ok());
  ASSERT_TRUE(t.Activate().ok());
  const auto until = std::chrono::steady_clock::now() + 5s;
  while (t.ticks < 3 && std::chrono::steady_clock::now() < until) std::this_thread::sleep_for(1ms);
  EXPECT_GE(t.ticks, 3);
  ASSERT_TRUE(t.Shutdown().ok());
}

TEST(ComponentTest, LongTimerPeriodDoesNotDelayDeactivate) {
  ComponentContext context = Context("slow");
  context.parameters.SetScalar("period_ms", "60000");
  Ticker t(std::move(context));
  ASSERT_TRUE(t.Configure().ok());
  ASSERT_TRUE(t.Activate().ok());
  const auto start = std::chrono::steady_clock::now();
  ASSERT_TRUE(t.Deactivate().ok());
  // Not a timing assertion: a broken stop would block for the whole minute.
  EXPECT_LT(std::chrono::steady_clock::now() - start, 30s);
  EXPECT_EQ(t.ticks, 0);
}

TEST(ComponentTest, UnknownParameterFailsConfigure) {
  ComponentContext context = Context("tick1");
  context.parameters.SetOrigin("demo.yaml", "tick1");
  context.parameters.SetScalar("perod_ms", "10");
  Ticker t(std::move(context));
  const Status s = t.Configure();
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("demo.yaml"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("tick1"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("perod_ms"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("period_ms"), std::string::npos) << "hint lists known keys: " << s.message();
  EXPECT_EQ(t.state(), LifecycleState::kUnconfigured);
}

TEST(ComponentTest, WrongParameterTypeFailsConfigureEvenIfUnchecked) {
  ComponentContext context = Context("tick2");
  context.parameters.SetScalar("period_ms", "fast");
  Ticker t(std::move(context));
  const Status s = t.Configure();
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("'period_ms'"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("'fast'"), std::string::npos) << s.message();
}

TEST(ComponentTest, ConfigureCanBeRetriedAfterAParameterError) {
  ComponentContext context = Context("tick3");
  context.parameters.SetScalar("period_ms", "fast");
  Ticker t(std::move(context));
  ASSERT_FALSE(t.Configure().ok());
  EXPECT_EQ(t.state(), LifecycleState::kUnconfigured);
  // Still the same parameters, so the same single error, not an accumulation.
  const Status again = t.Configure();
  ASSERT_FALSE(again.ok());
  EXPECT_EQ(again.message().find("more"), std::string::npos) << again.message();
}

TEST(ComponentTest, RequestShutdownReachesTheLauncherCallback) {
  std::string reason;
  ComponentContext context = Context("t");
  context.request_shutdown = [&](const std::string& r) { reason = r; };
  class Quitter : public Component {
   public:
    using Component::Component;
    void Quit() { RequestShutdown("done"); }
  } q(std::move(context));
  q.Quit();
  EXPECT_EQ(reason, "done");
}

TEST(ComponentTest, ParticipantWithoutOneThrowsLogicError) {
  class NeedsDds : public Component {
   public:
    using Component::Component;

   protected:
    Status OnConfigure() override {
      (void)participant();
      return Status::Ok();
    }
  } c(Context("dds"));
  const Status s = c.Configure();
  EXPECT_FALSE(s.ok());
  EXPECT_NE(s.message().find("participant"), std::string::npos);
}

TEST(RegistryTest, RegisterCreateAndList) {
  ComponentRegistry registry;
  EXPECT_TRUE(registry.Register("ticker", [](ComponentContext c) {
    return std::make_unique<Ticker>(std::move(c));
  }));
  EXPECT_FALSE(registry.Register("ticker", [](ComponentContext c) {
    return std::make_unique<Ticker>(std::move(c));
  }));
  EXPECT_TRUE(registry.Has("ticker"));
  EXPECT_EQ(registry.Types(), std::vector<std::string>{"ticker"});
  std::string error;
  auto c = registry.Create("ticker", Context("t"), &error);
  ASSERT_NE(c, nullptr) << error;
  EXPECT_EQ(c->name(), "t");
  EXPECT_EQ(registry.Create("nope", Context("n"), &error), nullptr);
  EXPECT_NE(error.find("nope"), std::string::npos);
}

TEST(RegistryTest, FactoryExceptionBecomesError) {
  ComponentRegistry registry;
  registry.Register("bad", [](ComponentContext) -> std::unique_ptr<Component> {
    throw std::runtime_error("no camera");
  });
  std::string error;
  EXPECT_EQ(registry.Create("bad", Context("cam"), &error), nullptr);
  EXPECT_NE(error.find("cam"), std::string::npos);
  EXPECT_NE(error.find("no camera"), std::string::npos);
}

}  // namespace
}  // namespace emloc::runtime
