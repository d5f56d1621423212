#include "emloc/sidechannel/wifi.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace emloc::sidechannel {

bool WifiFingerprintOptions::Check(std::string* error) const {
  if (max_staleness_ns < 0) {
    *error = "max_staleness_ns must be >= 0";
    return false;
  }
  if (!(min_variance_db2 > 0.0) || !std::isfinite(min_variance_db2)) {
    *error = "min_variance_db2 must be positive and finite";
    return false;
  }
  if (!std::isfinite(min_rssi_dbm)) {
    *error = "min_rssi_dbm must be finite";
    return false;
  }
  return true;
}

bool WifiLikelihoodOptions::Check(std::string* error) const {
  if (!std::isfinite(missing_rssi_dbm)) {
    *error = "missing_rssi_dbm must be finite";
    return false;
  }
  if (!(missing_variance_db2 > 0.0) || !std::isfinite(missing_variance_db2)) {
    *error = "missing_variance_db2 must be positive and finite";
    return false;
  }
  if (!(scale > 0.0) || !std::isfinite(scale)) {
    *error = "scale must be positive and finite";
    return false;
  }
  return true;
}

namespace {

template <typename Options>
void CheckOrThrow(const Options& options, const char* name) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument(std::string(name) + ": " + error);
}

}  // namespace

WifiFingerprint BuildWifiFingerprint(const std::vector<core::WifiScan>& scans, int64_t begin_ns,
                                     int64_t end_ns, const WifiFingerprintOptions& options) {
  CheckOrThrow(options, "WifiFingerprintOptions");
  struct Acc {
    uint64_t bssid;
    double rssi;
  };
  std::vector<Acc> values;
  for (const core::WifiScan& scan : scans) {
    if (scan.stamp_ns < begin_ns || scan.stamp_ns > end_ns) continue;
    for (const core::WifiObservation& o : scan.observations) {
      if (!std::isfinite(o.rssi_dbm) || o.rssi_dbm < options.min_rssi_dbm) continue;
      if (o.last_seen_ns < scan.stamp_ns - options.max_staleness_ns) continue;
      values.push_back({o.bssid, o.rssi_dbm});
    }
  }
  std::sort(values.begin(), values.end(),
            [](const Acc& a, const Acc& b) { return a.bssid < b.bssid; });
  WifiFingerprint fp;
  for (size_t i = 0; i < values.size();) {
    size_t j = i;
    double sum = 0.0;
    while (j < values.size() && values[j].bssid == values[i].bssid) sum += values[j++].rssi;
    const double n = static_cast<double>(j - i);
    const double mean = sum / n;
    double ss = 0.0;
    for (size_t k = i; k < j; ++k) ss += (values[k].rssi - mean) * (values[k].rssi - mean);
    ApDistribution ap;
    ap.bssid = values[i].bssid;
    ap.mean_dbm = static_cast<float>(mean);
    ap.variance_db2 = static_cast<float>(std::max(options.min_variance_db2, ss / n));
    ap.count = static_cast<uint32_t>(j - i);
    fp.aps.push_back(ap);
    i = j;
  }
  return fp;
}

double GaussianKl(double mean_p, double var_p, double mean_q, double var_q) {
  // KL(N(mp, vp) || N(mq, vq)) = 1/2 [ln(vq/vp) + (vp + (mp - mq)^2) / vq - 1].
  const double d = mean_p - mean_q;
  return 0.5 * (std::log(var_q / var_p) + (var_p + d * d) / var_q - 1.0);
}

double WifiDivergence(const WifiFingerprint& query, const WifiFingerprint& node,
                      const WifiLikelihoodOptions& options) {
  CheckOrThrow(options, "WifiLikelihoodOptions");
  const double mm = options.missing_rssi_dbm;
  const double mv = options.missing_variance_db2;
  double sum = 0.0;
  size_t n_union = 0;
  size_t i = 0, j = 0;
  const auto& q = query.aps;
  const auto& p = node.aps;
  while (i < q.size() || j < p.size()) {
    if (j == p.size() || (i < q.size() && q[i].bssid < p[j].bssid)) {
      sum += GaussianKl(q[i].mean_dbm, q[i].variance_db2, mm, mv);
      ++i;
    } else if (i == q.size() || p[j].bssid < q[i].bssid) {
      sum += GaussianKl(mm, mv, p[j].mean_dbm, p[j].variance_db2);
      ++j;
    } else {
      sum += GaussianKl(q[i].mean_dbm, q[i].variance_db2, p[j].mean_dbm, p[j].variance_db2);
      ++i;
      ++j;
    }
    ++n_union;
  }
  if (n_union == 0) return std::numeric_limits<double>::infinity();
  return sum / static_cast<double>(n_union);
}

double WifiLikelihood(const WifiFingerprint& query, const WifiFingerprint& node,
                      const WifiLikelihoodOptions& options) {
  return std::exp(-WifiDivergence(query, node, options) / options.scale);
}

WifiIndex::WifiIndex(std::vector<WifiFingerprint> nodes, const WifiLikelihoodOptions& options)
    : options_(options) {
  CheckOrThrow(options, "WifiLikelihoodOptions");
  std::vector<std::pair<uint64_t, Posting>> all;
  node_missing_cost_.assign(nodes.size(), 0.0);
  node_num_aps_.assign(nodes.size(), 0);
  for (size_t n = 0; n < nodes.size(); ++n) {
    for (const ApDistribution& ap : nodes[n].aps) {
      // Rounded to float once so the node total and the posting agree exactly.
      const float miss = static_cast<float>(GaussianKl(
          options.missing_rssi_dbm, options.missing_variance_db2, ap.mean_dbm, ap.variance_db2));
      all.push_back({ap.bssid, Posting{static_cast<uint32_t>(n), ap.mean_dbm, static_cast<float>(0.5 / ap.variance_db2), static_cast<float>(0.5 * std::log(ap.variance_db2) - miss)}});
      node_missing_cost_[n] += miss;
      ++node_num_aps_[n];
    }
  }
  std::stable_sort(all.begin(), all.end(),
                   [](const auto& a, const auto& b) { return a.first < b.first; });
  for (const auto& [bssid, posting] : all) {
    if (bssids_.empty() || bssids_.back() != bssid) {
      bssids_.push_back(bssid);
      postings_.emplace_back();
    }
    postings_.back().push_back(posting);
  }
  shared_delta_.assign(nodes.size(), 0.0);
  shared_count_.assign(nodes.size(), 0);
}

size_t WifiIndex::ScoreCost(const WifiFingerprint& query) const {
  size_t cost = NumNodes();
  for (const ApDistribution& q : query.aps) {
    const auto it = std::lower_bound(bssids_.begin(), bssids_.end(), q.bssid);
    if (it != bssids_.end() && *it == q.bssid) cost += postings_[static_cast<size_t>(it - bssids_.begin())].size();
  }
  return cost;
}

double WifiIndex::Score(const WifiFingerprint& query, std::vector<double>* divergences) const {
  const size_t n = NumNodes();
  const double mm = options_.missing_rssi_dbm;
  const double mv = options_.missing_variance_db2;
  double query_missing = 0.0;
  // Branch-free accumulation over the postings of the query's APs; one sequential pass over all
  // nodes afterwards reads and clears the sums (cheaper than tracking the touched nodes).
  for (const ApDistribution& q : query.aps) {
    const double q_miss = GaussianKl(q.mean_dbm, q.variance_db2, mm, mv);
    query_missing += q_miss;
    const auto it = std::lower_bound(bssids_.begin(), bssids_.end(), q.bssid);
    if (it == bssids_.end() || *it != q.bssid) continue;
    // Two-sided KL in place of the two one-sided terms counted in the totals.
    const float q_const = static_cast<float>(-0.5 * std::log(static_cast<double>(q.variance_db2)) - 0.5 - q_miss);
    const float q_mean = q.mean_dbm, q_var = q.variance_db2;
    for (const Posting& p : postings_[static_cast<size_t>(it - bssids_.begin())]) {
      const float d = q_mean - p.mean_dbm;
      shared_delta_[p.node] += static_cast<double>(p.constant + q_const + p.half_inverse_variance * (q_var + d * d));
      ++shared_count_[p.node];
    }
  }
  divergences->resize(n);
  const double nq = static_cast<double>(query.aps.size());
  double best = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < n; ++i) {
    const double n_union = nq + node_num_aps_[i] - shared_count_[i];
    const double d = n_union > 0 ? (query_missing + node_missing_cost_[i] + shared_delta_[i]) / n_union
                                 : std::numeric_limits<double>::infinity();
    (*divergences)[i] = d;
    best = d < best ? d : best;
    shared_delta_[i] = 0.0;
    shared_count_[i] = 0;
  }
  return best;
}

}  // namespace emloc::sidechannel
