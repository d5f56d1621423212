#include "tools/eval/eval_cli.h"

#include <sstream>

#include "tools/common/cli.h"
#include "tools/eval/eval_pdr.h"
#include "tools/eval/eval_policy.h"
#include "tools/eval/eval_scale.h"
#include "tools/eval/eval_util.h"

namespace emloc::eval {

// The subcommands whose flags are still read by their own loop (LegacyCommand below).
int RunMappingEval(const EvalArgs& args, std::ostream& out, std::ostream& err);
int RunRankingEval(const EvalArgs& args, std::ostream& out, std::ostream& err);
int RunColocationEval(const EvalArgs& args, std::ostream& out, std::ostream& err);
int RunSidechannelEval(const EvalArgs& args, std::ostream& out, std::ostream& err);
int RunVisualEval(const EvalArgs& args, std::ostream& out, std::ostream& err);
int RunSimcalEval(const EvalArgs& args, std::ostream& out, std::ostream& err);
int RunBowcalEval(const EvalArgs& args, std::ostream& out, std::ostream& err);

namespace {

using LegacyRun = int (*)(const EvalArgs&, std::ostream&, std::ostream&);

// A subcommand that parses its own arguments: CLI11 hands it everything after its name.
void LegacyCommand(CLI::App& app, const std::string& name, const std::string& summary, LegacyRun run,
                   tools::CommandRun* selected) {
  CLI::App* sub = app.add_subcommand(name, summary);
  sub->set_help_flag();  // its own --help
  sub->prefix_command();
  sub->callback([sub, run, selected] {
    const EvalArgs args = sub->remaining();
    *selected = [args, run](std::ostream& out, std::ostream& err) { return run(args, out, err); };
  });
}

}  // namespace

int RunEvalCli(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  CLI::App app("The EM-LOC evaluation experiments. Every report says which inputs are real and which "
               "simulated.",
               "emloc_eval");
  tools::UseConventions(app);
  app.require_subcommand(1);
  tools::CommandRun selected;
  LegacyCommand(app, "mapping", "image-only map building vs Middlebury ground truth (7-DoF aligned)",
                RunMappingEval, &selected);
  tools::AddCommand(app, "pdr", "calibrate PDR (step length, heading offset) on map paths, score test paths",
                    BindPdrEvalOptions, RunPdrEval, &selected);
  LegacyCommand(app, "ranking", "rank radio-graph nodes per WiFi scan by WiFi, magnetic, product (A2)",
                RunRankingEval, &selected);
  LegacyCommand(app, "colocation", "co-location links across mapping paths, verified by the robust pose graph",
                RunColocationEval, &selected);
  LegacyCommand(app, "sidechannel", "replay test paths through PDR + the EM-LOC filter; score vs A2, A3",
                RunSidechannelEval, &selected);
  LegacyCommand(app, "visual", "pose matcher on real images: k = 1, exhaustive, negatives, vs COLMAP",
                RunVisualEval, &selected);
  LegacyCommand(app, "simcal", "calibrate the sensor simulator (WiFi, magnetic, steps) on a real ILC floor",
                RunSimcalEval, &selected);
  LegacyCommand(app, "bowcal",
                "calibrate the image side channel (bag of words, FAB-MAP-style) on an ordered walk",
                RunBowcalEval, &selected);
  tools::AddCommand(app, "policy",
                    "the paper's experiment: EM-LOC vs A1/A2/A3/exhaustive at k = 1/5/10 (synthetic building)",
                    BindPolicyEvalOptions, RunPolicyEval, &selected);
  tools::AddCommand(app, "scale", "time per frame and memory vs map size, EM-LOC (lazy) vs exhaustive (synthetic)",
                    BindScaleEvalOptions, RunScaleEval, &selected);
  return tools::ParseAndRun(app, args, selected, out, err);
}

int RunEvalCli(int argc, const char* const* argv, std::ostream& out, std::ostream& err) {
  return RunEvalCli(tools::Args(argc, argv), out, err);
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
