#pragma once

// emloc_eval: the project's evaluation tool. One subcommand per experiment;
// each lives in its own eval_<name>.cc and is listed in eval_cli.cc. The CLI is
// a library so it is tested; emloc_eval_main.cc only calls RunEvalCli.
//
// Conventions for every subcommand: `--help` prints usage to `out` and returns
// 0; a usage error prints one line `emloc_eval: error: ...` to `err` and
// returns 2; a runtime error (bad data, I/O) prints one line and returns 1.
// Long work prints progress to `err`. Reports say which parts are real data and
// which simulated.

#include <ostream>
#include <string>
#include <vector>

namespace emloc::eval {

// argv without the program and subcommand names.
using EvalArgs = std::vector<std::string>;
using EvalCommandFn = int (*)(const EvalArgs& args, std::ostream& out, std::ostream& err);

struct EvalCommand {
  const char* name;     // subcommand, e.g. "ranking"
  const char* summary;  // one line for `emloc_eval --help`
  EvalCommandFn run;
};

// All subcommands, in help order.
const std::vector<EvalCommand>& EvalCommands();

int RunEvalCli(int argc, const char* const* argv, std::ostream& out, std::ostream& err);

// The same for `command_and_args` = argv without the program name (tests, callers with strings).
int RunEvalCli(const std::vector<std::string>& command_and_args, std::ostream& out, std::ostream& err);

// Runs `emloc_eval COMMAND ARGS...` with its standard output and error captured as strings (tests).
int RunEvalCommand(const std::string& command, const std::vector<std::string>& args, std::string* out,
                   std::string* err);

}  // namespace emloc::eval
