#include "tools/common/cli.h"

#include <algorithm>
#include <cmath>
#include <exception>

namespace emloc::tools {

namespace {

// The deepest subcommand the parse reached ("pdr" in `emloc_eval pdr ...`), as "a b" for nested
// ones; empty for the root.
std::string SelectedPath(const CLI::App& app) {
  std::string path;
  const CLI::App* at = &app;
  while (true) {
    const std::vector<CLI::App*> subs = at->get_subcommands();
    if (subs.empty()) break;
    at = subs.front();
    path += (path.empty() ? "" : " ") + at->get_name();
  }
  return path;
}

CLI::Validator NumberAtLeast(double min, bool strict, const std::string& what) {
  return CLI::Validator(
      [min, strict, what](std::string& text) -> std::string {
        double value = 0.0;
        if (!CLI::detail::lexical_cast(text, value) || !std::isfinite(value) ||
            (strict ? value <= min : value < min)) {
          return "must be " + what + ", got '" + text + "'";
        }
        return {};
      },
      what);
}

}  // namespace

const CLI::Validator kPositive = NumberAtLeast(0.0, true, "a number > 0");
const CLI::Validator kNonNegative = NumberAtLeast(0.0, false, "a number >= 0");

void UseConventions(CLI::App& app) {
  app.set_help_flag("-h,--help", "print this help and exit");
  app.get_formatter()->column_width(30);
}

std::string OneLine(std::string text) {
  std::replace(text.begin(), text.end(), '\n', ' ');
  std::replace(text.begin(), text.end(), '\r', ' ');
  return text;
}

std::vector<std::string> Args(int argc, const char* const* argv) {
  std::vector<std::string> args;
  for (int i = 1; i < argc; ++i) args.emplace_back(argv[i]);
  return args;
}

int ParseAndRun(CLI::App& app, const std::vector<std::string>& args, const CommandRun& selected,
                std::ostream& out, std::ostream& err) {
  const std::string program = app.get_name();
  auto prefix = [&](const std::string& command) {
    return program + ": error: " + (command.empty() ? "" : command + ": ");
  };
  auto hint = [&](const std::string& command) {
    return " (see " + program + (command.empty() ? "" : " " + command) + " --help)";
  };
  std::string command;
  // Nicer words than CLI11's for the two commonest slips with a tool of subcommands.
  const std::vector<CLI::App*> commands = app.get_subcommands([](CLI::App*) { return true; });
  if (!commands.empty() && app.get_require_subcommand_min() > 0) {
    if (args.empty()) {
      err << prefix("") << "missing command" << hint("") << "\n";
      return kExitUsage;
    }
    const std::string& first = args.front();
    const bool known = std::any_of(commands.begin(), commands.end(),
                                   [&](const CLI::App* c) { return c->check_name(first); });
    if (!first.empty() && first[0] != '-' && !known) {
      err << prefix("") << "unknown command '" << first << "'" << hint("") << "\n";
      return kExitUsage;
    }
  }
  try {
    std::vector<std::string> reversed(args.rbegin(), args.rend());  // CLI11 parses from the back
    app.parse(reversed);
  } catch (const CLI::CallForHelp&) {
    out << app.help();
    return kExitSuccess;
  } catch (const CLI::CallForAllHelp&) {
    out << app.help("", CLI::AppFormatMode::All);
    return kExitSuccess;
  } catch (const CLI::ParseError& e) {
    command = SelectedPath(app);
    err << prefix(command) << OneLine(e.what()) << hint(command) << "\n";
    return kExitUsage;
  } catch (const std::exception& e) {
    command = SelectedPath(app);
    err << prefix(command) << OneLine(e.what()) << "\n";
    return kExitRuntimeError;
  }
  command = SelectedPath(app);
  if (!selected) {
    err << prefix(command) << "nothing to run" << hint(command) << "\n";
    return kExitUsage;
  }
  try {
    return selected(out, err);
  } catch (const UsageError& e) {
    err << prefix(command) << OneLine(e.what()) << hint(command) << "\n";
    return kExitUsage;
  } catch (const std::exception& e) {
    err << prefix(command) << OneLine(e.what()) << "\n";
    return kExitRuntimeError;
  } catch (...) {
    err << prefix(command) << "unknown exception\n";
    return kExitRuntimeError;
  }
}

}  // namespace emloc::tools
