#pragma once

// emloc_eval sidechannel: replays every test path of an ILC floor through PDR + the EM-LOC
// particle filter (components/localizer) on the radio-only graph of the floor's mapping paths,
// under the fixed protocol (components/sidechannel/floor_protocol.h), and scores the baselines
// A2 (product ranking at the instant) and A3 (SVM over WiFi features) on the same inputs.
// Real data (ILC).
//
// Per test path: PDR with the step length (alpha, b) and heading offset calibrated on the MAP
// paths (as `emloc_eval pdr` does); the magnetic query segment is resampled over PDR distance
// (no ground truth); each WiFi scan is one SideChannelObservation (the scan alone + the segment
// walked before it). The filter starts at the first scan, from that scan's tempered likelihood
// over the nodes (initialisation from a prior), yaw around the PDR heading.
// Scores (at each WiFi scan, after its update):
//  - median_error_m / p75_error_m: |mixture mean - ground truth| over covered scans, after the
//    filter first reports "localised" on that path; converge_s: median time from the path's
//    first scan to that moment (paths that never converge are counted in paths_never_converged).
//  - uncovered_localised: share of uncovered scans (after convergence) reported "localised".
//  - covariance_consistency: over covered scans after convergence, by the filter's status, the
//    share whose ground truth lies inside the 2-sigma ellipse of the published position covariance
//    (OnlineLocalizer::PositionCovariance: the mixture + sigma_floor_m^2, no fixes here), and of
//    the mixture's alone (mixture_*); Mahalanobis^2 <= 4, which a calibrated Gaussian meets at
//    1 - e^-2 = 0.865 ("calibrated").
//  - proposal_hit.emloc.k: fraction of policy decisions (covered scans whose update N_eff, before
//    resampling, exceeds tau_eff N: Localizer::ShouldPropose) where one of the k proposed nodes
//    lies within 3 m of ground truth; A2 and A3 at the same instants (proposal_hit), and A2 / A3
//    / EM-LOC over every covered scan (hit_all_scans). decision_share: decisions / covered scans
//    (the policy's match attempts per scan).
//  - kidnapping: each test path's first half spliced onto the whole next test path (another
//    part of the floor); recovery_s = walking time after the splice until the error is
//    <= 3 m at two consecutive scans (recovery_5m_s: <= 5 m, the filter's normal accuracy);
//    only splices whose filter had converged before the splice and whose second part goes
//    > 10 m away. judged_*: the splices with >= 20 s of walking after the jump (a shorter one
//    cannot show a 20 s recovery), and how many of them recovered within 20 s; per_splice lists
//    each splice's walk after the jump, the share of its scans after the jump that are covered,
//    and its recovery times (null: not recovered). Reference of what the signals allow without
//    a filter's memory: A2_recovery_5m_s, the same criterion on A2's top-1 node at each scan
//    alone; judged_A2_recovered_5m_within_20s counts the judged splices where it holds within
//    20 s, judged_both_recovered_5m_within_20s those where EM-LOC's 5 m recovery holds as well.
//  - wifi_outage: WiFi dropped for 30 s from 40 % of each path long enough (>= 30 s + 20 s after);
//    covariance growth over the outage and the error within 20 s after WiFi returns; per_path:
//    the RMS position sigma (sqrt of half the 2x2 trace) and the error at the last scan before
//    the outage and at the last scan inside it.
//  - calibration (--calibrate): the parameters fitted on the mapping walks alone (by default
//    leave-one-walk-out: each walk replayed, with filter seeds 1 and 2, on the PDR calibration,
//    radio graph and coverage of the other walks; --calibrate-folds N: walk index % N instead;
//    grids and criteria fixed for every floor), with
//    every grid value's held-out scores; the test paths then run with them. s_d, temper and
//    attach_sigma_m by the held-out p75 error (as above), tau_eff as the most decisions whose
//    hit@1 stays >= 1.5x A2's at the same scans, coarse_sigma_floor_m by the localised
//    consistency closest to 0.865.

#include <cstdint>
#include <filesystem>
#include <ostream>
#include <string>
#include <vector>

namespace CLI {
class App;
}

namespace emloc::eval {

struct SidechannelEvalOptions {
  std::filesystem::path floor;  // ILC floor folder (DIR/path_data_files/*.txt[.gz] or the files in DIR)
  std::filesystem::path json;   // where the results are written (JSON)
  std::filesystem::path plots;  // error_cdf.png and path.png are written here (empty: no plots)
  size_t max_test_paths = 0;    // use only the first N test paths (0: all)
  size_t max_map_paths = 0;     // use only the first N mapping paths (0: all)
  int particles = 2000;         // particles of the filter
  uint32_t seed = 1;            // the filter's random seed
  // Filter / baseline parameter overrides, "key=value" (keys in the --help footer); applied in
  // order.
  std::vector<std::string> settings;
  // Fit tau_eff, temper, s_d, attach_sigma_m and coarse_sigma_floor_m from the mapping walks
  // alone (see "Calibration" in eval_sidechannel.cc) before the test paths are replayed;
  // keys given by --set are kept as given.
  bool calibrate = false;
  size_t calibrate_folds = 0;  // walk index % N; 0: leave one walk out

  bool Check(std::string* error) const;
};

void BindSidechannelEvalOptions(CLI::App& app, SidechannelEvalOptions& options);

// Writes the JSON report (keys data, floor, ..., kidnapping, wifi_outage) to options.json and
// the plots to options.plots; progress on `err`. Throws std::runtime_error for unreadable data.
int RunSidechannelEval(const SidechannelEvalOptions& options, std::ostream& out, std::ostream& err);

}  // namespace emloc::eval
