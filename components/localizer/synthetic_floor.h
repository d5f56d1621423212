#pragma once

// A synthetic floor for tests and benchmarks (SIMULATED, not real data): corridors sampled as
// graph nodes every `node_spacing_m`, access points at random places with a log-distance path
// loss, node fingerprints from that model, and walks along the corridors producing PDR-like
// motion increments (noisy step length and heading change) and noisy WiFi observations.

#include <cstdint>
#include <random>
#include <vector>

#include <Eigen/Core>

#include "emloc/localizer/localizer.h"
#include "emloc/odometry/motion.h"

namespace emloc::localizer {

struct SyntheticFloorOptions {
  double width_m = 40.0;         // the corridor loop: a rectangle width x height...
  double height_m = 20.0;
  bool cross_corridor = true;    // ...plus a corridor across its middle (x = width / 2)
  int grid_rows = 0;             // > 0: instead a full grid_rows x grid_cols lattice (benchmarks)
  int grid_cols = 0;
  double node_spacing_m = 1.0;
  int num_aps = 40;
  double ap_margin_m = 10.0;     // APs placed up to this far outside the floor's box
  double tx_power_dbm = -35.0;   // RSSI at 1 m
  double path_loss_exponent = 2.5;
  double detect_dbm = -90.0;     // weaker APs are not heard
  double rssi_noise_db = 3.0;    // per observation
  uint32_t seed = 7;
};

struct SyntheticFloor {
  std::vector<Eigen::Vector2d> node_positions_m;
  std::vector<std::pair<uint32_t, uint32_t>> edges;
  std::vector<Eigen::Vector2d> ap_positions_m;
  SyntheticFloorOptions options;
  // The map: nodes, edges, noise-free fingerprints (variance floor 16 dB^2), no magnetic data.
  LocalizerMap MakeMap(const LocalizerMapOptions& options = {}) const;
  // A noisy scan at `position_m` (rng advanced).
  sidechannel::WifiFingerprint Observe(const Eigen::Vector2d& position_m, std::mt19937* rng) const;
};

SyntheticFloor MakeSyntheticFloor(const SyntheticFloorOptions& options);

struct SyntheticStep {
  Eigen::Vector2d position_m;   // ground truth after the step
  double heading_rad = 0.0;     // true walking direction of the step
  odometry::MotionIncrement increment;  // noisy PDR-like increment (previous-step body frame)
};

// Walks through `waypoints_m` (straight legs) in steps of `step_m` (1.8 steps per second);
// increments carry length noise `length_sigma_m` and heading-change noise `heading_sigma_rad`.
std::vector<SyntheticStep> MakeSyntheticWalk(const std::vector<Eigen::Vector2d>& waypoints_m, double step_m,
                                             double length_sigma_m, double heading_sigma_rad, std::mt19937* rng);

}  // namespace emloc::localizer
