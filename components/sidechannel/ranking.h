#pragma once

// Ranking of radio-graph nodes for single WiFi scans (the paper's baseline A2: rank nodes by the
// product of the side-channel likelihoods at the current instant, no temporal filter), each
// modality alone and fused, scored by the fixed ILC protocol: a scan counts when its ground truth
// is covered (within 3 m of a mapping walk); a hit at k when one of the top-k nodes lies within
// 3 m of the scan's ground-truth position.
//
// Fusion: the product of likelihoods exp(-D_w / s_w) * exp(-D_m / s_m) ranks like the sum
// D_w / s_w + D_m / s_m, so only the ratio of the two scales matters for the ranking.

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "emloc/core/statistics.h"

#include "emloc/core/sensor_trace.h"
#include "emloc/sidechannel/floor_protocol.h"
#include "emloc/sidechannel/magnetic.h"
#include "emloc/sidechannel/radio_graph.h"
#include "emloc/sidechannel/wifi.h"

namespace emloc::sidechannel {

enum Modality : int { kWifi = 0, kMagnetic = 1, kProduct = 2 };
constexpr int kNumModalities = 3;
const char* ModalityName(int modality);  // "wifi", "magnetic", "product"

struct RankingOptions {
  std::vector<int> ks = {1, 5, 10};   // hit rates reported at these k
  double hit_radius_m = 3.0;          // a node within this of the ground truth is a hit
  // The query fingerprint: scans within [stamp - window, stamp] (0: the scan alone).
  int64_t query_wifi_window_ns = 0;
  WifiFingerprintOptions wifi_fingerprint;
  WifiLikelihoodOptions wifi;  // its scale s_w
  MagneticSegmentOptions magnetic_segment;  // must match the graph's segments
  DtwOptions dtw;              // its scale s_m
  // Leave-one-path-out (calibration on the mapping paths): ignore the nodes of the graph trace
  // with the query trace's name.
  bool exclude_same_trace = false;
  // Match the query's segment against both each node's look-back and its reversed look-ahead
  // segment and keep the smaller DTW, so walks in opposite directions along a corridor match.
  // Off by default: it doubles the magnetic cost and, although magnetic alone gains (site1/F3
  // leave-one-path-out top-10 0.076 -> 0.128), the product's top-1 did not (0.341 at its best
  // scale vs 0.354), which is the calibration criterion (tools/eval/eval_ranking.h).
  bool magnetic_both_directions = false;
  bool Check(std::string* error) const;
};

struct ModalityStats {
  std::vector<size_t> hits;       // per k in RankingOptions::ks, over covered scans
  std::vector<double> top1_error_m;  // per covered scan
  std::vector<double> ms;          // scoring + ranking time per scan
};

struct RankingResult {
  size_t scans = 0;          // scans with ground truth (inside the waypoints' span)
  size_t covered = 0;        // of those, covered
  size_t no_magnetic = 0;    // covered scans without a magnetic query segment
  size_t nodes = 0;
  std::array<ModalityStats, kNumModalities> modality;
  double Coverage() const { return scans ? double(covered) / double(scans) : 0.0; }
  double HitRate(int modality, size_t k_index) const;
  double MedianError(int modality) const;  // NaN without covered scans
  double MedianMs(int modality) const;
};

// Ranks `graph`'s nodes for every WiFi scan of `queries` (progress callback optional, called
// per query trace). Throws std::invalid_argument for invalid options.
RankingResult EvaluateRanking(const RadioGraph& graph, const std::vector<core::SensorTrace>& queries,
                              const Coverage& coverage, const RankingOptions& options);

// Adds `part`'s counts and per-scan records to `total` (same RankingOptions::ks).
void Accumulate(const RankingResult& part, RankingResult* total);

// Indices of the k smallest values (ties by index), ascending; non-finite values rank last.
std::vector<uint32_t> TopK(const std::vector<double>& values, size_t k);

// a / sa + b / sb per node; a modality's non-finite entries take its largest finite value
// (no fingerprint = as unlike as the worst node), and a modality with no finite entry is
// dropped (the query has no such data).
void FuseDivergences(const std::vector<double>& a, double sa, const std::vector<double>& b, double sb,
                     std::vector<double>* fused);

using core::Median;  // components/core/statistics.h

}  // namespace emloc::sidechannel
