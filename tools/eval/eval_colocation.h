#pragma once

// emloc_eval colocation: co-location links across a floor's mapping paths (paper eq. 1) and
// their verification by the robust pose graph (switchable constraints), scored against ground
// truth. Real data (ILC); the fixed protocol (floor_protocol.h): only the mapping paths (sorted
// path files, index % 4 != 3) are used.
//
// Per node: position from the walk's own PDR (odometry; each trace in its own frame), WiFi and
// magnetic fingerprints from the radio graph (node placement along the walk uses the walk's
// waypoints, as a surveyor's walk provides them; ground-truth POSITIONS are used only to score).
// A link is correct when its two nodes are within 3 m by ground truth. Precision = correct /
// accepted links; recall = share of trace pairs that truly meet (two nodes within 2 m) joined by
// at least one correct accepted link. Both before (candidates passing tau) and after the pose
// graph (switch >= 0.5).
//
// tau: the sweep over -ln tau is in the JSON (`curve`) and the PNG; the default
// (CoLocationOptions::max_sequence_divergence, 4 nats) keeps the tightest few % of the
// candidates on site1/F3. No tau of the sweep reaches precision 0.95 there (0.03-0.41 after the
// pose graph):
//   emloc_eval colocation --floor ../shared/data/ilc/site1/F3 --json /tmp/coloc.json --plot /tmp/coloc.png
// relink_diagnostic: whether the optimised geometry could make the links instead. Traces joined
// by accepted links share a frame; every node pair of two joined traces within 2 m in that frame
// is scored like a link (site1/F3 at 4 nats: 1,742 pairs, precision 0.33, recall 0.13).
//
// --unsurveyed-every K: every K-th mapping path (index % K == K - 1) loses its waypoints: its
// nodes follow its own PDR track and are placed into the floor frame by its links at tau to the
// surveyed paths (PlaceUnsurveyedTraces); `placement` scores the placed nodes against the
// withheld ground truth. Links and meetings are always scored on ground truth.

#include <filesystem>
#include <ostream>
#include <string>

#include "emloc/sidechannel/colocation.h"

namespace CLI {
class App;
}

namespace emloc::eval {

struct ColocationEvalOptions {
  std::filesystem::path floor;  // ILC floor folder (DIR/path_data_files/*.txt[.gz] or the files in DIR)
  std::filesystem::path json;   // where the results are written (JSON)
  std::filesystem::path plot;   // precision / recall over the sweep (PNG; empty: none)
  int max_map_paths = 0;        // use only the first N mapping paths (0: all; else >= 2)
  // -ln tau: links with a sequence divergence below it are accepted, nats.
  double tau_divergence = sidechannel::CoLocationOptions{}.max_sequence_divergence;
  // Nodes on each side of a link's centre scored as a sequence (0: single nodes; colocation.h).
  int sequence_half_length = sidechannel::CoLocationOptions{}.sequence_half_length;
  int sweep = 8;                // thresholds in the `curve` sweep (0: none)
  double magnetic_scale = sidechannel::CoLocationOptions{}.magnetic_scale;  // s_m, uT per DTW sample
  double consensus_radius_m = 0.0;  // > 0: keep only links with pairwise consensus within this (ConsensusLinks)
  int unsurveyed_every = 0;     // every K-th mapping path without its waypoints (0: none; else >= 2)

  bool Check(std::string* error) const;
};

void BindColocationEvalOptions(CLI::App& app, ColocationEvalOptions& options);

// Writes the JSON report (links, precision, recall before / after the pose graph, the sweep) to
// options.json and the plot; a one-line summary on `out`, progress on `err`. Throws
// std::runtime_error for unreadable data or an unwritable output.
int RunColocationEval(const ColocationEvalOptions& options, std::ostream& out, std::ostream& err);

}  // namespace emloc::eval
