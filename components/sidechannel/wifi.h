#pragma once

// WiFi fingerprints and their likelihood (Clark et al., Sec. "Measurement": the WiFi likelihood
// is proportional to exp(-D_KL) between the RSSI distributions of the query and of a node).
//
// A fingerprint is one Gaussian per access point (mean and variance of the RSSI in dBm over a
// time window). The divergence between two fingerprints sums the closed-form KL divergence of
// the per-AP Gaussians over the UNION of their APs:
//   - an AP seen on only one side is compared with a "not seen" Gaussian (mean
//     missing_rssi_dbm = -100 dBm, the receivers' sensitivity floor): a phone that does not hear
//     an AP is evidence that the AP is weak there, not no evidence. A weak AP missing on one side
//     therefore costs little, a strong one a lot, and dropping one-sided APs (which would let a
//     node that shares one AP with the query look perfect) is avoided. Its variance equals the
//     fingerprints' variance floor (16 dB^2), so the one-sided cost is the same whichever side
//     misses the AP: with a wide "not seen" variance (100 dB^2) KL(not seen || node AP) carries
//     a constant ~1.7 nats per node-only AP even at equal means, which punishes nodes built from
//     two scans (more APs) and cut the WiFi top-1 hit rate from 0.28 to 0.16 in the
//     leave-one-path-out calibration on site1/F3 (tools/eval/eval_ranking.h);
//   - the sum is divided by the number of APs in the union, so nodes that hear many APs are not
//     penalised just for having more terms, and divergences of different queries are comparable
//     (this keeps the likelihood scale independent of how many APs a site has).
// Units: RSSI dBm, variances dB^2, times ns.

#include <cstdint>
#include <string>
#include <vector>

#include "emloc/core/sensor_trace.h"

namespace emloc::sidechannel {

struct ApDistribution {
  uint64_t bssid = 0;       // 48-bit MAC
  float mean_dbm = 0.0f;    // mean RSSI over the window
  float variance_db2 = 0.0f;  // >= WifiFingerprintOptions::min_variance_db2
  uint32_t count = 0;       // number of fresh observations aggregated
};

// Sorted by bssid, unique bssids.
struct WifiFingerprint {
  std::vector<ApDistribution> aps;
  bool Empty() const { return aps.empty(); }
};

struct WifiFingerprintOptions {
  // An observation whose last_seen is more than this before its scan's stamp is a cached,
  // stale entry of the phone's scan list (ILC data README) and is dropped.
  int64_t max_staleness_ns = 3'000'000'000;
  // Variance floor: a single scan has no spread, and RSSI at a fixed spot fluctuates by a few
  // dB, so a zero variance would make the KL divergence explode on tiny differences.
  double min_variance_db2 = 16.0;
  // Observations weaker than this are ignored (below typical receiver sensitivity; noise).
  double min_rssi_dbm = -100.0;
  bool Check(std::string* error) const;
};

// Aggregates the fresh observations of the scans with stamp in [begin_ns, end_ns]
// (scans need not be sorted). An empty window gives an empty fingerprint.
WifiFingerprint BuildWifiFingerprint(const std::vector<core::WifiScan>& scans, int64_t begin_ns,
                                     int64_t end_ns, const WifiFingerprintOptions& options);

struct WifiLikelihoodOptions {
  // "Not seen" distribution for APs present on one side only (see the file comment).
  double missing_rssi_dbm = -100.0;
  double missing_variance_db2 = 16.0;  // = the variance floor: symmetric one-sided cost (above)
  // Likelihood = exp(-divergence / scale). Calibrated on site1/F3 (see tools/eval/eval_ranking.h).
  double scale = 1.0;
  bool Check(std::string* error) const;
};

// KL(p || q) of two 1-D Gaussians, in nats (closed form).
double GaussianKl(double mean_p, double var_p, double mean_q, double var_q);

// Union-normalised divergence D(query || node) (file comment). Two empty fingerprints give
// +inf (nothing to compare), so they never rank first.
double WifiDivergence(const WifiFingerprint& query, const WifiFingerprint& node,
                      const WifiLikelihoodOptions& options);

// exp(-WifiDivergence / scale).
double WifiLikelihood(const WifiFingerprint& query, const WifiFingerprint& node,
                      const WifiLikelihoodOptions& options);

// Batch scorer over many nodes: an inverted index bssid -> (node, distribution) so a query only
// touches the nodes that share an AP with it. For the union normalisation it precomputes, per
// node, the cost of all its APs being unseen by the query; shared APs then replace their two
// one-sided terms by the two-sided one. Results equal WifiDivergence node by node.
class WifiIndex {
 public:
  WifiIndex(std::vector<WifiFingerprint> nodes, const WifiLikelihoodOptions& options);

  size_t NumNodes() const { return node_missing_cost_.size(); }

  // divergences->at(i) = WifiDivergence(query, nodes[i]). Returns the smallest of them (+inf
  // for no nodes), found in the same pass.
  double Score(const WifiFingerprint& query, std::vector<double>* divergences) const;
  // The work of Score(query) in AP terms: the postings of the query's APs plus one per node (the
  // final pass), to choose between Score and scoring a few nodes one by one.
  size_t ScoreCost(const WifiFingerprint& query) const;

 private:
  struct Posting {
    uint32_t node;
    float mean_dbm;
    float half_inverse_variance;  // 0.5 / variance_db2
    float constant;               // 0.5 log(variance_db2) - KL(missing || node AP), precomputed
  };
  WifiLikelihoodOptions options_;
  std::vector<uint64_t> bssids_;                // sorted
  std::vector<std::vector<Posting>> postings_;  // parallel to bssids_
  std::vector<double> node_missing_cost_;       // sum over the node's APs of KL(missing || AP)
  std::vector<uint32_t> node_num_aps_;
  // Scratch per query (Score is const but not thread-safe for that reason).
  mutable std::vector<double> shared_delta_;
  mutable std::vector<uint32_t> shared_count_;
};

}  // namespace emloc::sidechannel
