#include "tools/eval/eval_cli.h"

#include <sstream>

#include "tools/common/cli.h"
#include "tools/eval/eval_bowcal.h"
#include "tools/eval/eval_colocation.h"
#include "tools/eval/eval_mapping.h"
#include "tools/eval/eval_pdr.h"
#include "tools/eval/eval_policy.h"
#include "tools/eval/eval_ranking.h"
#include "tools/eval/eval_scale.h"
#include "tools/eval/eval_reference.h"
#include "tools/eval/eval_session.h"
#include "tools/eval/eval_sidechannel.h"
#include "tools/eval/eval_simcal.h"
#include "tools/eval/eval_visual.h"

namespace emloc::eval {

int RunEvalCli(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  CLI::App app("The EM-LOC evaluation experiments. Every report says which inputs are real and which "
               "simulated.",
               "emloc_eval");
  tools::UseConventions(app);
  app.require_subcommand(1);
  tools::CommandRun selected;
  tools::AddCommand(app, "mapping", "image-only map building vs Middlebury ground truth (7-DoF aligned)",
                    BindMappingEvalOptions, RunMappingEval, &selected);
  tools::AddCommand(app, "pdr", "calibrate PDR (step length, heading offset) on map paths, score test paths",
                    BindPdrEvalOptions, RunPdrEval, &selected);
  tools::AddCommand(app, "ranking", "rank radio-graph nodes per WiFi scan by WiFi, magnetic, product (A2)",
                    BindRankingEvalOptions, RunRankingEval, &selected);
  tools::AddCommand(app, "colocation", "co-location links across mapping paths, verified by the robust pose graph",
                    BindColocationEvalOptions, RunColocationEval, &selected);
  tools::AddCommand(app, "sidechannel", "replay test paths through PDR + the EM-LOC filter; score vs A2, A3",
                    BindSidechannelEvalOptions, RunSidechannelEval, &selected);
  tools::AddCommand(app, "visual", "pose matcher on real images: k = 1, exhaustive, negatives, vs COLMAP",
                    BindVisualEvalOptions, RunVisualEval, &selected);
  tools::AddCommand(app, "simcal", "calibrate the sensor simulator (WiFi, magnetic, steps) on a real ILC floor",
                    BindSimcalEvalOptions, RunSimcalEval, &selected);
  tools::AddCommand(app, "bowcal",
                    "calibrate the image side channel (bag of words, FAB-MAP-style) on an ordered walk",
                    BindBowcalEvalOptions, RunBowcalEval, &selected);
  tools::AddCommand(app, "policy",
                    "the paper's experiment: EM-LOC vs A1/A2/A3/exhaustive at k = 1/5/10 (synthetic building)",
                    BindPolicyEvalOptions, RunPolicyEval, &selected);
  tools::AddCommand(app, "scale", "time per frame and memory vs map size, EM-LOC (lazy) vs exhaustive (synthetic)",
                    BindScaleEvalOptions, RunScaleEval, &selected);
  tools::AddCommand(app, "session",
                    "a map built from a recorded session vs the session's ground truth: scale error, "
                    "placement of the measured fingerprints",
                    BindSessionEvalOptions, RunSessionEval, &selected);
  tools::AddCommand(app, "reference",
                    "a map's cameras vs a reference reconstruction of the same images, robustly aligned: inliers, "
                    "outliers, every camera's error / extent",
                    BindReferenceEvalOptions, RunReferenceEval, &selected);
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
