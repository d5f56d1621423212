#include "tools/launch/launch_cli.h"

#include <iostream>
#include <sstream>

#include <gtest/gtest.h>

#include "emloc/runtime/registry.h"

namespace emloc::runtime {
namespace {

struct Result {
  int code = -1;
  std::string out, err;
};

Result Launch(const std::vector<std::string>& args, const ComponentRegistry& registry = ComponentRegistry()) {
  std::ostringstream out, err;
  Result r;
  r.code = RunLaunchCli(args, registry, out, err);
  r.out = out.str();
  r.err = err.str();
  return r;
}

TEST(LaunchCli, HelpComesFromTheFlags) {
  const Result r = Launch({"--help"});
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.out.find("emloc_launch"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("--duration"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("--process"), std::string::npos) << r.out;
  EXPECT_TRUE(r.err.empty()) << r.err;
}

TEST(LaunchCli, UsageErrorsAreOneLineWithExitCodeTwo) {
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{"--frobnicate"}, {"a.yaml", "--duration", "-1"}, {"a.yaml", "--duration", "soon"},
        {"a.yaml", "b.yaml"}, {}}) {
    const Result r = Launch(args);
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_EQ(r.err.rfind("emloc_launch: error: ", 0), 0u) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  }
}

TEST(LaunchCli, ListPrintsTheRegisteredTypes) {
  ComponentRegistry registry;
  ASSERT_TRUE(registry.Register("zeta", [](ComponentContext) { return std::unique_ptr<Component>(); }));
  ASSERT_TRUE(registry.Register("alpha", [](ComponentContext) { return std::unique_ptr<Component>(); }));
  // RunLaunch prints the list on std::cout.
  std::ostringstream captured;
  std::streambuf* old = std::cout.rdbuf(captured.rdbuf());
  const Result r = Launch({"--list"}, registry);
  std::cout.rdbuf(old);
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(captured.str(), "alpha\nzeta\n");
}

}  // namespace
}  // namespace emloc::runtime
