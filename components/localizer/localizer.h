#pragma once

// The EM-LOC localiser (issue 5; Clark et al., Stage 2): a Rao-Blackwellised particle filter over
// the nodes of a map graph, driven by motion increments (PDR steps or robot odometry) and the
// side-channel likelihoods, and the localisation policy of the paper's Alg. 1.
//
// State. A particle is a node id n plus an EKF (mean, covariance) of the planar pose of the
// device relative to that node, x = (dx, dy, yaw): position offset from the node in metres, along
// the MAP axes (radio-graph nodes carry the identity rotation, so the node frame is the map frame
// moved to the node), and the yaw of the device's walking direction, counter-clockwise from the
// map's +x. The discrete part (which node) is sampled; the continuous part is carried in closed
// form by each particle's EKF. A 6-DoF fix (the matcher's camera pose) enters as a planar
// measurement relative to a node: FixInNodeFrame (online_localizer.h) keeps the camera centre's
// floor position, the viewing direction's yaw and their covariance block.
//
// Models.
//  - Motion: the increment (previous body frame, odometry/motion.h) is composed with each
//    particle's yaw; its covariance enters the EKF through the composition's Jacobians. Then a
//    hand-over: while a neighbour of the particle's node (graph edges plus nodes within
//    `neighbour_radius_m`) is closer to the particle's pose, the particle moves to it (its mean
//    re-expressed relative to the new node). Then the map constraint w <- w * e^(-d / s_d), d the
//    distance from the pose to its node (the paper's re-weighting), and a weak EKF pseudo-
//    measurement "the device is near its node" (sigma `attach_sigma_m`) that bounds each EKF's
//    covariance.
//  - Side channels: log w += temper * (-(D_wifi / s_wifi) - (D_mag / s_mag)) with the
//    union-normalised KL divergence and the banded DTW of components/sidechannel (likelihoods
//    exp(-D/s), raised to `temper` < 1 so one noisy scan cannot collapse the filter). A node
//    without a fingerprint takes the worst divergence among the evaluated nodes.
//  - Resampling: systematic, when N_eff = 1 / sum w^2 < resample_fraction * N. Copies of one
//    particle are spread by a draw from their EKF covariance (times `jitter_scale`) so duplicates
//    do not stay identical forever (regularised resampling).
//  - Policy (Alg. 1): when the N_eff of the last side-channel update exceeds tau_eff * N, propose
//    the k nodes holding the most weight. That N_eff is taken right after the update's
//    re-weighting, before any resampling: it says how well the observation agrees with the
//    particles. (After a resampling the weights are equal and N_eff = N whatever happened.)
//  - Fix: ApplyFix(node, pose, covariance) is one EKF measurement (H = I) for every particle of
//    that node, whose weights also take the fix's innovation likelihood.
//  - Recovery: see RecoveryOptions.
//
// Output: Estimate() gives the mixture's mean and covariance in the map frame, the top-k node
// belief, N_eff and a status (localised / coarse / lost).

#include <cstdint>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "emloc/core/horizontal_frame.h"
#include "emloc/core/map.h"
#include "emloc/odometry/motion.h"
#include "emloc/sidechannel/magnetic.h"
#include "emloc/sidechannel/radio_graph.h"
#include "emloc/sidechannel/wifi.h"

namespace emloc::localizer {

// The graph the filter runs on: node positions (map metres), neighbour lists for the hand-over
// and per-node side-channel fingerprints.
struct LocalizerMapOptions {
  double neighbour_radius_m = 2.0;  // nodes closer than this are neighbours (besides graph edges)
  int max_neighbours = 24;          // keep at most this many nearest neighbours per node
  bool Check(std::string* error) const;
};

class LocalizerMap {
 public:
  // Positions of the nodes; edges as (from, to) node index pairs (ids must be < positions.size()).
  // Throws std::invalid_argument on non-finite positions, bad edges or invalid options.
  LocalizerMap(std::vector<Eigen::Vector2d> positions_m, const std::vector<std::pair<uint32_t, uint32_t>>& edges,
               std::vector<sidechannel::WifiFingerprint> wifi, std::vector<std::vector<float>> magnetic,
               const LocalizerMapOptions& options = {});

  // From the radio-only graph (its nodes, edges and fingerprints).
  static LocalizerMap FromRadioGraph(const sidechannel::RadioGraph& graph, const LocalizerMapOptions& options = {});
  // From a camera map (localizer_map.cc): node positions = camera centres in the floor frame
  // (metres), neighbours = the map's edges (both directions) + nodes within neighbour_radius_m,
  // fingerprints = the map's node-owned core::Fingerprint entries (WiFi: mean and std -> Gaussian
  // with the variance floor of `wifi_options`; magnetic: the stored magnitudes as they are). Nodes
  // without one get empty fingerprints (see LocalizerOptions::neutral_missing_fingerprint). Node
  // index i carries map node id MapNodeId(i). Throws std::invalid_argument on an empty map.
  static LocalizerMap FromMap(const core::Map& map, const core::HorizontalFrame& frame,
                              const LocalizerMapOptions& options = {},
                              const sidechannel::WifiFingerprintOptions& wifi_options = {});

  size_t NumNodes() const { return positions_m_.size(); }
  const Eigen::Vector2d& Position(uint32_t node) const { return positions_m_[node]; }
  const std::vector<uint32_t>& Neighbours(uint32_t node) const { return neighbours_[node]; }
  const sidechannel::WifiFingerprint& Wifi(uint32_t node) const { return wifi_[node]; }
  const std::vector<float>& Magnetic(uint32_t node) const { return magnetic_[node]; }
  // The node nearest to a map position (the lowest index among equally near ones; 0 for an
  // empty map), through a uniform grid over the nodes: a few cells per call instead of every node.
  uint32_t NearestNode(const Eigen::Vector2d& position_m) const;
  // Map node id of filter node `node` (the index itself unless built by FromMap), and back
  // (nullopt for an id the map does not hold).
  uint32_t MapNodeId(uint32_t node) const { return map_node_ids_.empty() ? node : map_node_ids_[node]; }
  std::optional<uint32_t> NodeOfMapId(uint32_t map_node_id) const;

 private:
  void BuildNearestGrid();

  std::vector<uint32_t> map_node_ids_;  // empty: identity
  std::vector<Eigen::Vector2d> positions_m_;
  std::vector<std::vector<uint32_t>> neighbours_;
  std::vector<sidechannel::WifiFingerprint> wifi_;
  std::vector<std::vector<float>> magnetic_;
  // NearestNode's grid: cell (ix, iy) covers grid_origin_ + [ix, ix + 1) x [iy, iy + 1) cells of
  // grid_cell_m_, row-major in grid_.
  double grid_cell_m_ = 1.0;
  Eigen::Vector2d grid_origin_ = Eigen::Vector2d::Zero();
  int64_t grid_nx_ = 0, grid_ny_ = 0;
  std::vector<std::vector<uint32_t>> grid_;
};

// Likelihood collapse detection and re-injection (kidnapping, wrong convergence).
// Trigger: at every (check_every-th) observation with WiFi, the filter compares the mixture's WiFi log-likelihood
// log sum_i w_i exp(l_i) with the best log-likelihood over ALL nodes of the map (l = -temper D/s).
// The gap (<= ~0 when the particles sit where the scan fits best) is smoothed by an exponential
// average; when the average falls below -collapse_gap (the particles explain the scan much worse
// than some other place does) a share `inject_fraction` of the particles is replaced by particles
// drawn at the `inject_top_nodes` best nodes of that scan (weights by likelihood), and the
// average is reset. Status reports kLost while the average is below -collapse_gap.
struct RecoveryOptions {
  bool enabled = true;             // run the collapse check
  double collapse_gap = 1.5;       // nats (tempered), threshold on the smoothed gap
  double smoothing = 0.3;          // weight of the newest gap in the exponential average
  double inject_fraction = 0.5;    // share of the particles replaced on a collapse
  int check_every = 1;             // run the check on every n-th WiFi observation (it scores all nodes)
  int inject_top_nodes = 30;       // re-injected particles are drawn among this many best nodes
  bool Check(std::string* error) const;
};

struct LocalizerOptions {
  int num_particles = 2000;            // N
  uint32_t seed = 1;                   // random generator seed (init, resampling, injection)
  double init_position_sigma_m = 0.5;  // spread of a new particle around its node
  double init_yaw_sigma_rad = 0.5;     // spread around a known heading (uniform yaw without one)
  double distance_scale_m = 2.0;       // s_d of the re-weighting e^(-d / s_d) (tools/eval/eval_sidechannel.h)
  double attach_sigma_m = 3.0;         // node-attachment pseudo-measurement sigma (<= 0: off)
  double min_yaw_process_sigma_rad = 0.02;  // added to every increment's yaw variance (drift)
  double wifi_scale = 1.0;             // s_wifi (nats per AP; sidechannel calibration)
  double magnetic_scale = 2.0;         // s_mag (uT per DTW sample; sidechannel calibration)
  double temper = 0.5;                 // exponent of the side-channel likelihoods (0, 1]
  int magnetic_band = 3;               // Sakoe-Chiba half-width of the DTW
  double resample_fraction = 0.5;      // resample when N_eff < this * N
  double jitter_scale = 0.5;           // regularisation of resampled copies (times the EKF sigma)
  // Policy: propose when update_n_eff() > tau_eff * N; status localised also needs NEff() above
  // it. 0.5 by measurement (emloc_eval sidechannel, ILC site1/F3 and site2/F1, seeds 1-5; see
  // components/localizer/README.md): 0.4 left F1's hit@1 below 1.5x A2's on one seed.
  double tau_eff = 0.5;
  double proposal_separation_m = 2.0;  // proposed / top nodes lie at least this far apart (0: off)
  double localised_sigma_m = 3.0;      // status localised: position sigma (largest axis) below this
  double coarse_sigma_m = 10.0;        // status coarse below this, lost above
  double off_map_distance_m = 2.5;     // weighted mean distance to the node above this -> at most coarse
  bool neutral_missing_fingerprint = false;  // node without a fingerprint: median (true) / worst (false) of the scored nodes
  sidechannel::WifiLikelihoodOptions wifi;  // "not seen" model of the WiFi divergence (scale ignored)
  RecoveryOptions recovery;
  bool Check(std::string* error) const;
};

// The motion model on one planar state (dx, dy, yaw): x' = x + R(yaw) d, yaw' = yaw + dyaw,
// with d = (increment.x, increment.y), dyaw = increment.z in the state's body frame; the
// covariance goes through the Jacobians plus `q` (the increment's covariance, same order).
// Localizer::Predict moves every particle's EKF with it; OnlineLocalizer::AddFix carries a
// delayed fix over the motion applied since its image.
void MoveState(const Eigen::Vector3d& increment, const Eigen::Matrix3d& q, Eigen::Vector3d* mean,
               Eigen::Matrix3d* covariance);
// The `q` of MoveState for one increment: its covariance (symmetrised) plus the yaw drift
// min_yaw_process_sigma_rad^2.
Eigen::Matrix3d MotionNoise(const odometry::MotionIncrement& increment, double min_yaw_process_sigma_rad);

struct Particle {
  uint32_t node = 0;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();  // (dx, dy, yaw) relative to the node, map axes
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity();
  double weight = 0.0;  // normalised
};

// What one instant of the side channels offers; either part may be absent (an outage).
struct SideChannelObservation {
  int64_t stamp_ns = 0;
  std::optional<sidechannel::WifiFingerprint> wifi;  // empty fingerprint = absent
  std::vector<float> magnetic;                       // empty = absent (resampled |B| segment)
};

enum class LocalizerStatus { kLocalised, kCoarse, kLost };
const char* StatusName(LocalizerStatus status);  // "localised", "coarse", "lost"

// Node belief: the weight of the particles at the node and at its neighbours (LocalizerMap
// neighbour lists), so a mode spread over several nodes 1 m apart counts as one. The top nodes
// are picked greedily by that mass, each at least proposal_separation_m from those before it.
struct NodeBelief {
  uint32_t node = 0;
  double probability = 0.0;  // weight of the particles at the node and its neighbours
};

struct LocalizerEstimate {
  Eigen::Vector2d position_m = Eigen::Vector2d::Zero();  // map frame
  double yaw_rad = 0.0;                                  // circular mean
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  // of (x, y, yaw), mixture
  std::vector<NodeBelief> top_nodes;                     // most probable first
  double n_eff = 0.0;
  LocalizerStatus status = LocalizerStatus::kLost;
  double mean_node_distance_m = 0.0;  // weighted mean distance of the poses to their nodes
};

struct LocalizerStats {
  size_t predictions = 0;
  size_t updates = 0;
  size_t resamplings = 0;
  size_t handovers = 0;
  size_t recoveries = 0;  // collapse triggers
  size_t fixes = 0;
};

class Localizer {
 public:
  // Throws std::invalid_argument when options.Check() fails or the map has no node.
  Localizer(const LocalizerMap& map, const LocalizerOptions& options);

  // Uniform over the nodes; yaw ~ N(heading, init_yaw_sigma) when given, else uniform.
  void InitUniform(std::optional<double> yaw_rad = std::nullopt);
  // From a prior over the nodes (non-negative weights, one per node, not all zero).
  void InitFromPrior(const std::vector<double>& node_weights, std::optional<double> yaw_rad = std::nullopt);
  // From the side channels alone: nodes drawn by their tempered likelihood for `observation`.
  // Returns false (and initialises uniformly) when the observation holds no data.
  bool InitFromObservation(const SideChannelObservation& observation, std::optional<double> yaw_rad = std::nullopt);
  // These particles (e.g. carried over from another version of the map, CarryParticles), weights
  // normalised here. Throws std::invalid_argument when there are none, a node id is not in the
  // map, or a mean, covariance or weight is not finite (or a weight negative, or all zero).
  void SetParticles(std::vector<Particle> particles);

  // Motion update. Throws std::invalid_argument on a non-finite increment or covariance.
  void Predict(const odometry::MotionIncrement& increment);
  // Side-channel update (+ resampling, + recovery check). Throws std::invalid_argument on
  // non-finite RSSI / magnitudes. An observation without data changes nothing.
  void Update(const SideChannelObservation& observation);

  // Policy (paper Alg. 1): the k most probable nodes when update_n_eff() > tau_eff * N, else empty.
  std::vector<NodeBelief> Propose(size_t k) const;
  bool ShouldPropose() const;  // update_n_eff() > tau_eff * N
  // A 6-DoF fix from the pose matcher at `node`, already planar (FixInNodeFrame). Updates the
  // EKFs of all particles of that node. Returns false when no particle is at that node.
  // Throws std::invalid_argument on a bad node id, non-finite pose or non-PD covariance.
  bool ApplyFix(uint32_t node, const odometry::Pose2& node_from_device, const Eigen::Matrix3d& covariance);

  LocalizerEstimate Estimate(size_t top_k = 10) const;
  double NEff() const;
  const std::vector<Particle>& particles() const { return particles_; }
  const LocalizerStats& stats() const { return stats_; }
  const LocalizerOptions& options() const { return options_; }
  // Smoothed collapse gap of the recovery check (0 before the first WiFi observation).
  double collapse_gap() const { return gap_average_; }
  // Changes with every call that may change the particles (Init*, Predict, Update, ApplyFix):
  // an Estimate taken at one revision holds until the next.
  uint64_t revision() const { return revision_; }
  // N_eff after the last side-channel update's re-weighting, before its resampling (0 before
  // the first update after an Init*): the policy's confidence.
  double update_n_eff() const { return update_n_eff_; }

 private:
  Particle NewParticle(uint32_t node, std::optional<double> yaw_rad);
  void Normalise();
  void Resample();
  void HandOver(Particle* p);
  // WiFi and magnetic divergences of each node in occupied_ (the particles' unique nodes), into
  // occupied_wifi_ / occupied_mag_; the WiFi ones read from global_wifi_ when wifi_from_global.
  void ScoreOccupiedNodes(const SideChannelObservation& observation, bool wifi_from_global);
  // The collapse check on global_wifi_ (this scan against every node) and re-injection.
  void Recover(const std::vector<double>& wifi_ll_of_particle);

  const LocalizerMap& map_;
  LocalizerOptions options_;
  double update_n_eff_ = 0.0;
  std::mt19937 rng_;
  std::vector<Particle> particles_;
  uint64_t revision_ = 0;
  sidechannel::WifiIndex wifi_index_;  // all nodes: the recovery check, and a spread filter's scoring
  // Per node, its APs flattened (bssid, mean, variance, log variance, KL(missing || AP)) for the
  // particles' nodes: the same divergence as sidechannel::WifiDivergence without logarithms in
  // the inner loop (ScoreOccupiedNodes).
  struct NodeAp {
    uint32_t ap;  // dense id (index into ap_bssids_)
    float mean_dbm, inverse_variance, log_variance, missing_cost;
  };
  // The current query's distribution of one map AP; `shared` is 1 when the query heard it, else 0
  // (then the other fields are neutral finite values), so the scoring loop needs no branch.
  struct QueryAp {
    float mean_dbm = 0.0f, variance_db2 = 1.0f, log_variance = 0.0f, missing_cost = 0.0f, shared = 0.0f;
  };
  std::vector<uint64_t> ap_bssids_;  // sorted bssids of the map's APs
  std::vector<QueryAp> query_of_ap_;  // scratch: dense AP id -> the query's AP (shared = 0 when unheard)
  std::vector<NodeAp> node_aps_;
  std::vector<uint32_t> node_ap_offset_;  // node i: node_aps_[offset[i], offset[i+1])
  std::vector<double> node_missing_total_;
  size_t wifi_checks_ = 0;  // WiFi observations seen (recovery check cadence)
  std::optional<double> last_heading_rad_;  // last absolute heading of a PDR step (re-injection)
  double gap_average_ = 0.0;
  bool have_gap_ = false;
  LocalizerStats stats_;
  // Scratch.
  // Hand-over tables, compact because a spread filter reads ~2,000 nodes' lists per step and the
  // reads, not the arithmetic, are its cost: per node, (half the distance to its nearest
  // neighbour)^2 and its slice of the neighbour list; per neighbour, its offset from the node in
  // float (only to choose the closest; the particle's offset is re-expressed in double).
  struct HandoverNode {
    float skip2;
    uint32_t begin, end;  // handover_neighbours_[begin, end)
  };
  struct HandoverNeighbour {
    float dx, dy;
    uint32_t node;
  };
  std::vector<Particle> resampled_;  // Resample's output buffer, swapped with particles_
  std::vector<HandoverNode> handover_nodes_;
  std::vector<HandoverNeighbour> handover_neighbours_;
  std::vector<int32_t> node_slot_;  // node -> index into occupied_ or -1
  std::vector<uint32_t> occupied_;
  std::vector<double> occupied_wifi_, occupied_mag_;
  std::vector<double> global_wifi_;
  double global_wifi_best_ = 0.0;  // min of global_wifi_ (WifiIndex::Score)
  std::vector<uint32_t> inject_candidates_;  // Recover's scratch
  std::vector<const float*> segments_;  // the occupied nodes' magnetic segments
  std::vector<size_t> segment_lengths_;
};

}  // namespace emloc::localizer
