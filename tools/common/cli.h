#pragma once

// The command-line conventions of every EM-LOC tool (emloc_eval, emloc_map, emloc_launch,
// emloc_dds_peer), on CLI11 (which also writes each `--help`):
// - a subcommand is an options struct with defaults, one-line comments and `Check(std::string*)`,
//   a `Bind...(CLI::App&, Options&)` that binds its flags, and a `Run...(const Options&, out, err)`
//   that returns the exit code (COLMAP's exe/ with OptionManager, here with CLI11);
// - `--help` prints to `out` and exits 0;
// - a usage error (CLI11's parse errors, a failed Check()) is one line on `err`:
//   `<program>: error: [<command>: ]<what> (see <program> [<command>] --help)`, exit code 2;
// - a runtime error (bad data, I/O) is one line `<program>: error: [<command>: ]<what>`, exit 1.

#include <CLI/CLI.hpp>

#include <functional>
#include <memory>
#include <ostream>
#include <stdexcept>
#include <string>
#include <vector>

namespace emloc::tools {

constexpr int kExitSuccess = 0;
constexpr int kExitRuntimeError = 1;
constexpr int kExitUsage = 2;

// Thrown by a command for a usage error found after parsing (a failed Check(), an argument that
// contradicts another); ParseAndRun turns it into the one-line usage error and exit code 2.
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// What a parsed command line runs: the selected command with its options filled in.
using CommandRun = std::function<int(std::ostream& out, std::ostream& err)>;

// Binds the flags of `bind(app, options)` on `app` itself (a tool without subcommands, or a
// subcommand made by the caller). When parsing reaches `app`, *selected becomes:
// options.Check() (a UsageError when false), then run(options, out, err). `bind` is any callable
// (CLI::App&, Options&); `run` any callable (const Options&, std::ostream&, std::ostream&) -> int.
// The options live as long as `app`.
template <typename Options, typename Bind, typename Run>
void SetCommand(CLI::App& app, Bind bind, Run run, CommandRun* selected) {
  auto options = std::make_shared<Options>();
  bind(app, *options);
  app.callback([options, run, selected] {
    *selected = [options, run](std::ostream& out, std::ostream& err) {
      std::string error;
      if (!options->Check(&error)) throw UsageError(error);
      return run(*options, out, err);
    };
  });
}

// Adds subcommand `name` (`summary`: its line in the parent's --help) and binds it as SetCommand
// does.
template <typename Options, typename Bind, typename Run>
CLI::App* AddCommand(CLI::App& app, const std::string& name, const std::string& summary, Bind bind, Run run,
                     CommandRun* selected) {
  CLI::App* sub = app.add_subcommand(name, summary);
  SetCommand<Options>(*sub, bind, run, selected);
  return sub;
}

// The same for plain functions, with Options deduced.
template <typename Options>
CLI::App* AddCommand(CLI::App& app, const std::string& name, const std::string& summary,
                     void (*bind)(CLI::App&, Options&),
                     int (*run)(const Options&, std::ostream&, std::ostream&), CommandRun* selected) {
  return AddCommand<Options, decltype(bind), decltype(run)>(app, name, summary, bind, run, selected);
}

// Gives a tool's root app the project's conventions (help flag text, column width); subcommands
// added afterwards inherit them.
void UseConventions(CLI::App& app);

// Parses `args` (argv without the program name) into `app` and runs what the parse selected (see
// the conventions above). Never throws.
int ParseAndRun(CLI::App& app, const std::vector<std::string>& args, const CommandRun& selected,
                std::ostream& out, std::ostream& err);

// argv[1..argc) as strings.
std::vector<std::string> Args(int argc, const char* const* argv);

// `text` with every line break replaced by a space (errors are one line).
std::string OneLine(std::string text);

// CLI11 validators shared by the tools.
// A number > 0 (tools::kPositive says "not a positive number"; this names the value).
extern const CLI::Validator kPositive;
// A number >= 0.
extern const CLI::Validator kNonNegative;

}  // namespace emloc::tools
