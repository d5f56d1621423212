#include "components/eval/eval_cli.h"

#include <exception>
#include <iomanip>
#include <sstream>

namespace emloc::eval {

// Each subcommand's entry point, defined in its eval_<name>.cc.
// (Add one declaration and one table row per subcommand.)
int RunMappingEval(const EvalArgs& args, std::ostream& out, std::ostream& err);
int RunPdrEval(const EvalArgs& args, std::ostream& out, std::ostream& err);
int RunRankingEval(const EvalArgs& args, std::ostream& out, std::ostream& err);
int RunColocationEval(const EvalArgs& args, std::ostream& out, std::ostream& err);
int RunSidechannelEval(const EvalArgs& args, std::ostream& out, std::ostream& err);
int RunVisualEval(const EvalArgs& args, std::ostream& out, std::ostream& err);
int RunSimcalEval(const EvalArgs& args, std::ostream& out, std::ostream& err);
int RunPolicyEval(const EvalArgs& args, std::ostream& out, std::ostream& err);
int RunScaleEval(const EvalArgs& args, std::ostream& out, std::ostream& err);
int RunBowcalEval(const EvalArgs& args, std::ostream& out, std::ostream& err);

const std::vector<EvalCommand>& EvalCommands() {
  static const std::vector<EvalCommand> commands = {
      {"mapping", "image-only map building vs Middlebury ground truth (7-DoF aligned)", RunMappingEval},
      {"pdr", "calibrate PDR (step length, heading offset) on map paths, score test paths", RunPdrEval},
      {"ranking", "rank radio-graph nodes per WiFi scan by WiFi, magnetic, product (A2)", RunRankingEval},
      {"colocation", "co-location links across mapping paths, verified by the robust pose graph", RunColocationEval},
      {"sidechannel", "replay test paths through PDR + the EM-LOC filter; score vs A2, A3", RunSidechannelEval},
      {"visual", "pose matcher on real images: k = 1, exhaustive, negatives, vs COLMAP", RunVisualEval},
      {"simcal", "calibrate the sensor simulator (WiFi, magnetic, steps) on a real ILC floor", RunSimcalEval},
      {"bowcal", "calibrate the image side channel (bag of words, FAB-MAP-style) on an ordered walk", RunBowcalEval},
      {"policy", "the paper's experiment: EM-LOC vs A1/A2/A3/exhaustive at k = 1/5/10 (synthetic building)", RunPolicyEval},
      {"scale", "time per frame and memory vs map size, EM-LOC (lazy) vs exhaustive (synthetic)", RunScaleEval},
  };
  return commands;
}

namespace {

void PrintUsage(std::ostream& out) {
  out << "usage: emloc_eval <command> [options]   (emloc_eval <command> --help for its options)\n\n"
         "commands:\n";
  for (const EvalCommand& c : EvalCommands()) {
    out << "  " << std::left << std::setw(14) << c.name << c.summary << "\n";
  }
}

}  // namespace

int RunEvalCli(int argc, const char* const* argv, std::ostream& out, std::ostream& err) {
  if (argc < 2) {
    PrintUsage(err);
    return 2;
  }
  const std::string name = argv[1];
  if (name == "-h" || name == "--help" || name == "help") {
    PrintUsage(out);
    return 0;
  }
  for (const EvalCommand& c : EvalCommands()) {
    if (name != c.name) continue;
    EvalArgs args(argv + 2, argv + argc);
    try {
      return c.run(args, out, err);
    } catch (const std::exception& e) {
      err << "emloc_eval: error: " << name << ": " << e.what() << "\n";
      return 1;
    }
  }
  err << "emloc_eval: error: unknown command '" << name << "' (see emloc_eval --help)\n";
  return 2;
}

int RunEvalCli(const std::vector<std::string>& command_and_args, std::ostream& out, std::ostream& err) {
  std::vector<const char*> argv = {"emloc_eval"};
  for (const std::string& a : command_and_args) argv.push_back(a.c_str());
  return RunEvalCli(static_cast<int>(argv.size()), argv.data(), out, err);
}

int RunEvalCommand(const std::string& command, const std::vector<std::string>& args, std::string* out,
                   std::string* err) {
  std::vector<std::string> command_and_args = {command};
  command_and_args.insert(command_and_args.end(), args.begin(), args.end());
  std::ostringstream o, e;
  const int rc = RunEvalCli(command_and_args, o, e);
  *out = o.str();
  *err = e.str();
  return rc;
}

}  // namespace emloc::eval
