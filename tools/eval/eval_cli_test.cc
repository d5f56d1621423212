#include "tools/eval/eval_cli.h"
#include <sstream>

#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace emloc::eval {
namespace {

TEST(EvalCli, HelpListsEveryCommand) {
  std::string out, err;
  std::ostringstream o, e;
  ASSERT_EQ(RunEvalCli(std::vector<std::string>{"--help"}, o, e), 0) << e.str();
  for (const char* command : {"mapping", "pdr", "ranking", "colocation", "sidechannel", "visual", "simcal",
                              "bowcal", "policy", "scale"}) {
    EXPECT_NE(o.str().find(command), std::string::npos) << command << "\n" << o.str();
  }
}

TEST(EvalCli, UnknownOrMissingCommandIsAUsageError) {
  std::ostringstream o, e;
  EXPECT_EQ(RunEvalCli(std::vector<std::string>{"frobnicate"}, o, e), 2);
  EXPECT_EQ(e.str().rfind("emloc_eval: error: ", 0), 0u) << e.str();
  std::ostringstream o2, e2;
  EXPECT_EQ(RunEvalCli(std::vector<std::string>{}, o2, e2), 2);
  EXPECT_EQ(e2.str().rfind("emloc_eval: error: ", 0), 0u) << e2.str();
}

TEST(EvalCli, CommandHelpComesFromItsFlags) {
  std::string out, err;
  EXPECT_EQ(RunEvalCommand("pdr", {"--help"}, &out, &err), 0) << err;
  EXPECT_NE(out.find("--floor"), std::string::npos) << out;
  EXPECT_NE(out.find("--max-paths"), std::string::npos) << out;
}

}  // namespace
}  // namespace emloc::eval
