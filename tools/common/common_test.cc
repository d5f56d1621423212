#include <sstream>

#include <gtest/gtest.h>

#include "tools/common/cli.h"

namespace emloc::tools {
namespace {

struct EchoOptions {
  int count = 1;    // how often to print the word
  std::string word;  // what to print
  bool Check(std::string* error) const {
    if (word == "forbidden") *error = "that word is forbidden";
    return word != "forbidden";
  }
};

void BindEcho(CLI::App& app, EchoOptions& o) {
  app.add_option("--count", o.count, "how often")->check(tools::kPositive);
  app.add_option("WORD", o.word, "the word")->required();
}

int RunEcho(const EchoOptions& o, std::ostream& out, std::ostream&) {
  if (o.word == "explode") throw std::runtime_error("it exploded\non two lines");
  for (int i = 0; i < o.count; ++i) out << o.word << "\n";
  return 0;
}

struct Result {
  int code = -1;
  std::string out, err;
};

Result RunTool(const std::vector<std::string>& args) {
  CLI::App app("A test tool.", "tool");
  UseConventions(app);
  app.require_subcommand(1);
  CommandRun selected;
  AddCommand(app, "echo", "print a word", BindEcho, RunEcho, &selected);
  std::ostringstream out, err;
  Result r;
  r.code = ParseAndRun(app, args, selected, out, err);
  r.out = out.str();
  r.err = err.str();
  return r;
}

TEST(ToolCli, RunsTheSelectedCommandWithItsOptions) {
  const Result r = RunTool({"echo", "--count", "2", "hi"});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out, "hi\nhi\n");
}

TEST(ToolCli, HelpOfTheToolAndOfACommand) {
  Result r = RunTool({"--help"});
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.out.find("echo"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("print a word"), std::string::npos) << r.out;
  r = RunTool({"echo", "--help"});
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.out.find("--count"), std::string::npos) << r.out;
  EXPECT_TRUE(r.err.empty());
}

TEST(ToolCli, UsageErrorsAreOneLineAndExitTwo) {
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{}, {"frobnicate"}, {"echo"}, {"echo", "--count", "zero", "x"},
        {"echo", "--count", "-1", "x"}, {"echo", "--bogus", "x"}, {"echo", "forbidden"}}) {
    const Result r = RunTool(args);
    EXPECT_EQ(r.code, kExitUsage) << r.err;
    EXPECT_EQ(r.err.rfind("tool: error: ", 0), 0u) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_NE(r.err.find("--help)"), std::string::npos) << r.err;
  }
  const Result check = RunTool({"echo", "forbidden"});
  EXPECT_EQ(check.err, "tool: error: echo: that word is forbidden (see tool echo --help)\n");
}

TEST(ToolCli, RuntimeErrorsAreOneLineAndExitOne) {
  const Result r = RunTool({"echo", "explode"});
  EXPECT_EQ(r.code, kExitRuntimeError);
  EXPECT_EQ(r.err, "tool: error: echo: it exploded on two lines\n");
}

}  // namespace
}  // namespace emloc::tools
