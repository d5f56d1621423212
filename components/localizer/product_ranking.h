#pragma once

// Baseline A2 (Clark et al.): rank the map's nodes by the product of the side-channel
// likelihoods at the current instant, no temporal filter. Same inputs and scales as the
// localiser (one SideChannelObservation), built on the sidechannel module's batch scorers and
// fusion (components/sidechannel/ranking.h), so A2 here ranks exactly as `emloc_eval ranking`.

#include <cstdint>
#include <string>
#include <vector>

#include "emloc/localizer/localizer.h"
#include "emloc/sidechannel/magnetic.h"
#include "emloc/sidechannel/wifi.h"

namespace emloc::localizer {

struct ProductRankingOptions {
  double wifi_scale = 1.0;      // s_wifi, as LocalizerOptions
  double magnetic_scale = 2.0;  // s_mag, as LocalizerOptions
  int magnetic_band = 3;        // DTW band, as LocalizerOptions
  sidechannel::WifiLikelihoodOptions wifi;  // "not seen" model (its scale is replaced by wifi_scale)
  bool Check(std::string* error) const;
};

class ProductRanking {
 public:
  // Throws std::invalid_argument when options.Check() fails.
  ProductRanking(const LocalizerMap& map, const ProductRankingOptions& options);
  // The k best nodes (best first); empty when the observation holds no data.
  // Throws std::invalid_argument on non-finite data.
  std::vector<uint32_t> Rank(const SideChannelObservation& observation, size_t k) const;
  // Fused divergence per node (smaller = more likely), as used by Rank.
  void Score(const SideChannelObservation& observation, std::vector<double>* fused) const;

 private:
  ProductRankingOptions options_;
  size_t num_nodes_;
  sidechannel::WifiIndex wifi_;
  sidechannel::MagneticIndex magnetic_;
};

}  // namespace emloc::localizer
