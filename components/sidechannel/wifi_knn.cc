#include "emloc/sidechannel/wifi_knn.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace emloc::sidechannel {

bool WifiKnnOptions::Check(std::string* error) const {
  if (k < 1) {
    *error = "k must be >= 1";
    return false;
  }
  if (!std::isfinite(missing_dbm) || max_staleness_ns < 0) {
    *error = "missing_dbm must be finite and max_staleness_ns >= 0";
    return false;
  }
  return true;
}

namespace {

// A scan's fresh readings as (BSSID, RSSI - missing): relative to the missing value, so an unheard
// AP contributes 0 to dot products; an AP heard twice keeps its strongest reading.
std::unordered_map<uint64_t, double> FreshReadings(const core::WifiScan& scan, const WifiKnnOptions& options) {
  std::unordered_map<uint64_t, double> strongest;
  for (const core::WifiObservation& o : scan.observations) {
    if (!std::isfinite(o.rssi_dbm) || scan.stamp_ns - o.last_seen_ns > options.max_staleness_ns) continue;
    const double v = static_cast<double>(o.rssi_dbm) - options.missing_dbm;
    auto [at, inserted] = strongest.emplace(o.bssid, v);
    if (!inserted) at->second = std::max(at->second, v);
  }
  return strongest;
}

}  // namespace

std::vector<std::pair<uint32_t, double>> WifiKnn::Indexed(const core::WifiScan& scan) const {
  std::vector<std::pair<uint32_t, double>> out;
  for (const auto& [bssid, v] : FreshReadings(scan, options_)) {
    const auto it = ap_index_.find(bssid);
    if (it != ap_index_.end()) out.emplace_back(it->second, v);
  }
  std::sort(out.begin(), out.end());
  return out;
}

WifiKnn::WifiKnn(const std::vector<std::pair<core::WifiScan, Eigen::Vector2d>>& references,
                 const WifiKnnOptions& options)
    : options_(options) {
  std::string error;
  if (!options_.Check(&error)) throw std::invalid_argument("WifiKnnOptions: " + error);
  for (const auto& [scan, position] : references) {
    if (!position.allFinite()) continue;
    for (const auto& [bssid, v] : FreshReadings(scan, options_)) {
      ap_index_.emplace(bssid, static_cast<uint32_t>(ap_index_.size()));
    }
    std::vector<std::pair<uint32_t, double>> r = Indexed(scan);
    if (r.empty()) continue;
    double n2 = 0.0;
    for (const auto& [ap, v] : r) n2 += v * v;
    refs_.push_back(std::move(r));
    ref_norm2_.push_back(n2);
    positions_.push_back(position);
  }
}

std::optional<Eigen::Vector2d> WifiKnn::Locate(const core::WifiScan& scan) const {
  const std::vector<std::pair<uint32_t, double>> q = Indexed(scan);
  if (q.empty() || refs_.empty()) return std::nullopt;
  double q2 = 0.0;
  for (const auto& [ap, v] : q) q2 += v * v;
  // |q - r|^2 = |q|^2 + |r|^2 - 2 q.r over the reference APs (unheard = 0 after the shift).
  std::vector<std::pair<double, size_t>> d(refs_.size());
  for (size_t i = 0; i < refs_.size(); ++i) {
    double dot = 0.0;
    const auto& r = refs_[i];
    size_t a = 0, b = 0;
    while (a < q.size() && b < r.size()) {
      if (q[a].first == r[b].first) {
        dot += q[a++].second * r[b++].second;
      } else if (q[a].first < r[b].first) {
        ++a;
      } else {
        ++b;
      }
    }
    d[i] = {q2 + ref_norm2_[i] - 2.0 * dot, i};
  }
  const size_t k = std::min<size_t>(static_cast<size_t>(options_.k), d.size());
  std::partial_sort(d.begin(), d.begin() + static_cast<long>(k), d.end());
  Eigen::Vector2d sum = Eigen::Vector2d::Zero();
  for (size_t i = 0; i < k; ++i) sum += positions_[d[i].second];
  return Eigen::Vector2d(sum / static_cast<double>(k));
}

}  // namespace emloc::sidechannel
