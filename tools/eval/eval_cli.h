#pragma once

// emloc_eval: the project's evaluation tool. One subcommand per experiment; each is an options
// struct with Check(), a Bind function for its flags and a Run function, in eval_<name>.h/.cc, and
// is listed in eval_cli.cc. The CLI is a library so it is tested; emloc_eval_main.cc only calls
// RunEvalCli.
//
// Conventions (tools/common/cli.h): `--help` prints the usage (written by CLI11) to `out` and
// returns 0; a usage error prints one line `emloc_eval: error: <command>: ...` to `err` and
// returns 2; a runtime error (bad data, I/O) prints one line and returns 1. Long work prints
// progress to `err`. Reports say which parts are real data and which simulated.

#include <ostream>
#include <string>
#include <vector>

namespace emloc::eval {

// Runs emloc_eval on `args` = argv without the program name.
int RunEvalCli(const std::vector<std::string>& args, std::ostream& out, std::ostream& err);
int RunEvalCli(int argc, const char* const* argv, std::ostream& out, std::ostream& err);

// Runs `emloc_eval COMMAND ARGS...` with its standard output and error captured as strings (tests).
int RunEvalCommand(const std::string& command, const std::vector<std::string>& args, std::string* out,
                   std::string* err);

}  // namespace emloc::eval
