#pragma once

// Static WiFi k-nearest-neighbour positioning, the reference every indoor-positioning comparison
// starts from (RADAR, Bahl and Padmanabhan 2000): a query scan is placed at the mean position of
// the k reference scans whose RSSI vectors are nearest in Euclidean distance. No filter, no
// motion, no memory; the baseline EM-LOC's side channels must beat.
//
// RSSI vectors span the APs of the reference scans (a query's other APs are ignored); an AP a scan
// did not hear counts as `missing_dbm`; readings whose AP was last seen more than
// `max_staleness_ns` before the scan are dropped (phones report cached entries); an AP heard twice
// in one scan keeps its strongest reading. Positions are floor metres.

#include <cstdint>
#include <optional>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "emloc/core/sensor_trace.h"

namespace emloc::sidechannel {

struct WifiKnnOptions {
  int k = 5;                              // neighbours averaged
  double missing_dbm = -100.0;            // RSSI of an AP a scan did not hear
  int64_t max_staleness_ns = 3'000'000'000;  // older cached readings are dropped
  bool Check(std::string* error) const;
};

class WifiKnn {
 public:
  // Reference scans at known positions (e.g. the mapping walks' scans at their interpolated
  // ground truth). Throws std::invalid_argument when options.Check() fails.
  WifiKnn(const std::vector<std::pair<core::WifiScan, Eigen::Vector2d>>& references, const WifiKnnOptions& options);

  // The mean position of the k nearest references; nullopt without references or when the scan
  // has no fresh reading of a reference AP.
  std::optional<Eigen::Vector2d> Locate(const core::WifiScan& scan) const;

  size_t NumReferences() const { return positions_.size(); }
  size_t NumAps() const { return ap_index_.size(); }

 private:
  // A scan's fresh readings of known APs as (AP index, RSSI - missing), sorted by AP index.
  std::vector<std::pair<uint32_t, double>> Indexed(const core::WifiScan& scan) const;

  WifiKnnOptions options_;
  std::unordered_map<uint64_t, uint32_t> ap_index_;            // BSSID -> index
  std::vector<std::vector<std::pair<uint32_t, double>>> refs_;  // per reference
  std::vector<double> ref_norm2_;                               // per reference: sum of squares
  std::vector<Eigen::Vector2d> positions_;
};

}  // namespace emloc::sidechannel
