#include "emloc/localizer/product_ranking.h"

#include <cmath>
#include <limits>
#include <stdexcept>

#include "emloc/sidechannel/ranking.h"

namespace emloc::localizer {

namespace {

ProductRankingOptions Checked(const ProductRankingOptions& options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("ProductRankingOptions: " + error);
  ProductRankingOptions out = options;
  out.wifi.scale = options.wifi_scale;
  return out;
}

std::vector<sidechannel::WifiFingerprint> WifiOf(const LocalizerMap& map) {
  std::vector<sidechannel::WifiFingerprint> out;
  for (uint32_t i = 0; i < map.NumNodes(); ++i) out.push_back(map.Wifi(i));
  return out;
}

std::vector<std::vector<float>> MagneticOf(const LocalizerMap& map) {
  std::vector<std::vector<float>> out;
  for (uint32_t i = 0; i < map.NumNodes(); ++i) out.push_back(map.Magnetic(i));
  return out;
}

sidechannel::DtwOptions Dtw(const ProductRankingOptions& o) {
  sidechannel::DtwOptions d;
  d.band = o.magnetic_band;
  d.scale = o.magnetic_scale;
  return d;
}

}  // namespace

bool ProductRankingOptions::Check(std::string* error) const {
  if (!(wifi_scale > 0.0) || !std::isfinite(wifi_scale)) {
    *error = "wifi_scale must be positive";
    return false;
  }
  if (!(magnetic_scale > 0.0) || !std::isfinite(magnetic_scale)) {
    *error = "magnetic_scale must be positive";
    return false;
  }
  if (magnetic_band < 0) {
    *error = "magnetic_band must be >= 0";
    return false;
  }
  return wifi.Check(error);
}

ProductRanking::ProductRanking(const LocalizerMap& map, const ProductRankingOptions& options)
    : options_(Checked(options)),
      num_nodes_(map.NumNodes()),
      wifi_(WifiOf(map), options_.wifi),
      magnetic_(MagneticOf(map), Dtw(options_)) {}

void ProductRanking::Score(const SideChannelObservation& observation, std::vector<double>* fused) const {
  const bool has_wifi = observation.wifi && !observation.wifi->Empty();
  for (float m : observation.magnetic) {
    if (!std::isfinite(m)) throw std::invalid_argument("ProductRanking: non-finite magnetic segment");
  }
  if (has_wifi) {
    for (const auto& ap : observation.wifi->aps) {
      if (!std::isfinite(ap.mean_dbm) || !std::isfinite(ap.variance_db2)) {
        throw std::invalid_argument("ProductRanking: non-finite WiFi fingerprint");
      }
    }
  }
  std::vector<double> dw(num_nodes_, std::numeric_limits<double>::infinity());
  std::vector<double> dm(num_nodes_, std::numeric_limits<double>::infinity());
  if (has_wifi) wifi_.Score(*observation.wifi, &dw);
  if (!observation.magnetic.empty()) magnetic_.Score(observation.magnetic, &dm);
  sidechannel::FuseDivergences(dw, options_.wifi_scale, dm, options_.magnetic_scale, fused);
}

std::vector<uint32_t> ProductRanking::Rank(const SideChannelObservation& observation, size_t k) const {
  const bool has_wifi = observation.wifi && !observation.wifi->Empty();
  if (!has_wifi && observation.magnetic.empty()) return {};
  std::vector<double> fused;
  Score(observation, &fused);
  return sidechannel::TopK(fused, k);
}

}  // namespace emloc::localizer
