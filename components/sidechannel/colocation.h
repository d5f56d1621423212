#pragma once

// Co-location links across mapping traces (Clark et al., Stage 1, eq. 1) and their robust
// verification in a pose graph.
//
// Eq. 1 links node a of one trace with node b of another where the side-channel likelihood of
// the pair is the best for a and exceeds a threshold tau. Single fingerprints are ambiguous
// (one WiFi scan ranks the right place first only about a third of the time on ILC), so the
// likelihood used here is that of a short SEQUENCE: the mean fused divergence
//   D_seq(a, b) = mean_{o = -h..h} [ D_w(a+o, b+-o) / s_w + D_m(a+o, b+-o) / s_m ]
// over 2h+1 consecutive nodes of both traces, walked in the same direction (b+o) or in opposite
// directions (b-o, the magnetic segments then compared with the other trace's reversed
// look-ahead). The likelihood is exp(-D_seq), so "likelihood > tau" is "D_seq < -ln tau".
// Per trace pair the candidates are each node's best partner; a candidate is kept when it passes
// tau, is the best within +-h nodes along the first trace (non-maximum suppression), and is
// mutually best (a is also among b's best partners in the first trace).
//
// Verification: links become switchable constraints (pose_graph.h) between the traces' node
// positions from odometry (PDR), each trace in its own frame; traces are placed initially along
// a spanning tree of the links, then jointly optimised; a link whose switch ends below
// switch_threshold is rejected. Positions in metres; divergences in nats.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "emloc/sidechannel/radio_graph.h"

namespace emloc::sidechannel {

struct CoLocationOptions {
  double wifi_scale = 1.0;       // s_w, nats per AP (as the ranking's calibration, tools/eval/eval_ranking.h)
  double magnetic_scale = 2.0;   // s_m, uT per DTW sample (same calibration)
  int dtw_band = 3;              // Sakoe-Chiba half-width for the magnetic DTW
  // h: sequences of 2h+1 nodes. 0 (single nodes) by measurement: on site1/F3 (30 mapping
  // paths, emloc_eval colocation --sequence-half-length H) the tightest ~3 % of candidates had
  // precision 0.30 / 0.28 / 0.30 at h = 0 / 1 / 3 but recall 0.12 / 0.09 / 0.05: ILC walks
  // mostly cross rather than share corridors, so longer sequences only lose meetings.
  int sequence_half_length = 0;
  // Offsets of a sequence that must have a WiFi term (the rest fall outside a trace or lack
  // data); fewer and the pair is not scored.
  int min_sequence_terms = 1;
  // -ln tau: accept when D_seq is below. 4 nats keeps the tightest few % of candidates on
  // site1/F3 (see eval_colocation.cc for the sweep).
  double max_sequence_divergence = 4.0;
  bool both_directions = true;   // also match traces walked in opposite directions
  bool Check(std::string* error) const;
};

struct CoLocationLink {
  uint32_t node_a = 0;     // RadioGraph node ids, node_a's trace index < node_b's
  uint32_t node_b = 0;
  double divergence = 0.0;  // D_seq (nats); likelihood exp(-divergence)
  bool reversed = false;    // matched walking in opposite directions
};

// Candidate links over all trace pairs, sorted by trace pair then node_a. Throws
// std::invalid_argument when options.Check() fails. Cost: one WiFi and one magnetic score of
// every node against every node (O(N^2) memory as floats: 3,000 nodes take 36 MB).
std::vector<CoLocationLink> FindCoLocationLinks(const RadioGraph& graph, const CoLocationOptions& options);

// Pairwise consensus: keeps a link when at least `min_support` other links between the same two
// traces imply, through the traces' odometry, the same offset between the traces' frames
// (within radius_m): wrong links scatter, right ones agree. Returns the kept links' indices.
std::vector<size_t> ConsensusLinks(const RadioGraph& graph, const std::vector<Eigen::Vector2d>& odometry_positions,
                                   const std::vector<CoLocationLink>& links, double radius_m, int min_support);

struct CoLocationVerifyOptions {
  double link_sigma_m = 2.0;           // 1-sigma of "the two nodes are at one place"
  double odometry_sigma_m = 0.3;       // per-edge translation sigma floor of the trace odometry
  double odometry_sigma_per_m = 0.1;   // plus this per metre of edge length (PDR ~10 %)
  double switch_prior_sigma = 1.0;     // Suenderhauf & Protzel's Xi (pose_graph.h)
  double switch_threshold = 0.5;       // a link with its switch below this is rejected
  // PoseGraphOptions::continuation_stages. 1 (the paper's single solve) by measurement: here the
  // initial placement (median link offsets) is already close and most candidate links are
  // wrong, and starting from near least squares let the wrong majority pull the walks apart.
  // site1/F3 at the default tau: precision 0.35 -> 0.41 after the pose graph with 1 stage,
  // -> 0.38 with 6 stages, and the 8-threshold sweep took 24 min instead of about 2.
  int continuation_stages = 1;
  int max_num_iterations = 100;        // per connected component
  bool Check(std::string* error) const;
};

struct CoLocationVerifyResult {
  std::vector<bool> accepted;              // per input link
  std::vector<double> switches;            // per input link, 1 when its component was not solved
  std::vector<Eigen::Vector2d> positions;  // optimised node positions (one frame per component)
  size_t components = 0;                   // connected components of traces joined by links
  size_t unusable_components = 0;          // components where Ceres' solution was unusable
};

// `odometry_positions[i]` is node i's position from its own trace's odometry (frames differ
// between traces; only differences within a trace are used). Throws std::invalid_argument for a
// size mismatch, non-finite positions or bad options.
CoLocationVerifyResult VerifyCoLocationLinks(const RadioGraph& graph,
                                             const std::vector<Eigen::Vector2d>& odometry_positions,
                                             const std::vector<CoLocationLink>& links,
                                             const CoLocationVerifyOptions& options);

struct PlacementOptions {
  CoLocationVerifyOptions verify;  // link / odometry sigmas, switch prior and threshold
  // An unsurveyed trace needs at least this many links to surveyed traces with their switch on
  // to count as placed.
  int min_accepted_links = 2;
  bool Check(std::string* error) const;
};

struct PlacementResult {
  // Per node: surveyed nodes unchanged; nodes of placed traces in the floor frame; nodes of
  // unplaced unsurveyed traces still in their track's own frame.
  std::vector<Eigen::Vector2d> positions;
  std::vector<bool> placed;    // per trace: an unsurveyed trace moved into the floor frame
  std::vector<bool> accepted;  // per input link: used for a placement with its switch on
  size_t unsurveyed_traces = 0;
  size_t placed_traces = 0;
};

// Multi-trace assembly for traces without ground truth: each unsurveyed trace (RadioNode::
// surveyed false; its nodes along its own dead-reckoning track) is placed in the floor frame by
// its co-location links to surveyed nodes. Initial offset = the median offset of those links;
// then one robust pose graph per trace: its nodes free, joined by their track displacements
// (sigma = odometry_sigma_m + odometry_sigma_per_m * length, heading held: tracks are map-
// aligned), the linked surveyed nodes held constant, and the links as switchable "same place"
// constraints (link_sigma_m). Links between two unsurveyed traces are not used. Throws
// std::invalid_argument for bad options or link node ids.
PlacementResult PlaceUnsurveyedTraces(const RadioGraph& graph, const std::vector<CoLocationLink>& links,
                                      const PlacementOptions& options);

}  // namespace emloc::sidechannel
