#include "emloc/sidechannel/ranking.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>

namespace emloc::sidechannel {

const char* ModalityName(int modality) {
  switch (modality) {
    case kWifi: return "wifi";
    case kMagnetic: return "magnetic";
    case kProduct: return "product";
  }
  return "?";
}

bool RankingOptions::Check(std::string* error) const {
  if (ks.empty()) {
    *error = "ks must not be empty";
    return false;
  }
  for (int k : ks) {
    if (k < 1) {
      *error = "every k must be >= 1";
      return false;
    }
  }
  if (!(hit_radius_m > 0.0)) {
    *error = "hit_radius_m must be positive";
    return false;
  }
  if (query_wifi_window_ns < 0) {
    *error = "query_wifi_window_ns must be >= 0";
    return false;
  }
  std::string sub;
  if (!wifi_fingerprint.Check(&sub) || !wifi.Check(&sub) || !magnetic_segment.Check(&sub) ||
      !dtw.Check(&sub)) {
    *error = sub;
    return false;
  }
  return true;
}

double RankingResult::HitRate(int m, size_t k_index) const {
  if (covered == 0 || k_index >= modality[m].hits.size()) return 0.0;
  return double(modality[m].hits[k_index]) / double(covered);
}
double RankingResult::MedianError(int m) const { return Median(modality[m].top1_error_m); }
double RankingResult::MedianMs(int m) const { return Median(modality[m].ms); }

void Accumulate(const RankingResult& part, RankingResult* total) {
  total->scans += part.scans;
  total->covered += part.covered;
  total->no_magnetic += part.no_magnetic;
  total->nodes = part.nodes;
  for (int m = 0; m < kNumModalities; ++m) {
    auto& dst = total->modality[m];
    const auto& src = part.modality[m];
    if (dst.hits.empty()) dst.hits.assign(src.hits.size(), 0);
    if (dst.hits.size() != src.hits.size()) throw std::invalid_argument("Accumulate: ks differ");
    for (size_t k = 0; k < dst.hits.size(); ++k) dst.hits[k] += src.hits[k];
    dst.top1_error_m.insert(dst.top1_error_m.end(), src.top1_error_m.begin(), src.top1_error_m.end());
    dst.ms.insert(dst.ms.end(), src.ms.begin(), src.ms.end());
  }
}

std::vector<uint32_t> TopK(const std::vector<double>& values, size_t k) {
  std::vector<uint32_t> idx(values.size());
  std::iota(idx.begin(), idx.end(), 0u);
  k = std::min(k, idx.size());
  auto less = [&](uint32_t a, uint32_t b) {
    const double va = std::isfinite(values[a]) ? values[a] : std::numeric_limits<double>::max();
    const double vb = std::isfinite(values[b]) ? values[b] : std::numeric_limits<double>::max();
    return va < vb || (va == vb && a < b);
  };
  std::partial_sort(idx.begin(), idx.begin() + static_cast<long>(k), idx.end(), less);
  idx.resize(k);
  return idx;
}

void FuseDivergences(const std::vector<double>& a, double sa, const std::vector<double>& b, double sb,
                     std::vector<double>* fused) {
  if (a.size() != b.size()) throw std::invalid_argument("FuseDivergences: size mismatch");
  auto worst = [](const std::vector<double>& v) {
    double w = -std::numeric_limits<double>::infinity();
    for (double x : v) {
      if (std::isfinite(x)) w = std::max(w, x);
    }
    return w;
  };
  const double wa = worst(a), wb = worst(b);
  fused->resize(a.size());
  for (size_t i = 0; i < a.size(); ++i) {
    double s = 0.0;
    if (std::isfinite(wa)) s += (std::isfinite(a[i]) ? a[i] : wa) / sa;
    if (std::isfinite(wb)) s += (std::isfinite(b[i]) ? b[i] : wb) / sb;
    (*fused)[i] = s;
  }
}

RankingResult EvaluateRanking(const RadioGraph& graph, const std::vector<core::SensorTrace>& queries,
                              const Coverage& coverage, const RankingOptions& options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("RankingOptions: " + error);
  using Clock = std::chrono::steady_clock;
  auto ms_since = [](Clock::time_point t0) {
    return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  };
  std::vector<WifiFingerprint> wifi_nodes;
  std::vector<std::vector<float>> mag_nodes;
  for (const RadioNode& n : graph.nodes) {
    wifi_nodes.push_back(n.wifi);
    mag_nodes.push_back(n.magnetic);
  }
  if (options.magnetic_both_directions) {
    for (const RadioNode& n : graph.nodes) mag_nodes.push_back(n.magnetic_reverse);
  }
  const size_t num_nodes = graph.nodes.size();
  const WifiIndex wifi_index(std::move(wifi_nodes), options.wifi);
  const MagneticIndex mag_index(mag_nodes, options.dtw);
  const size_t max_k = static_cast<size_t>(*std::max_element(options.ks.begin(), options.ks.end()));

  RankingResult result;
  result.nodes = graph.nodes.size();
  for (auto& m : result.modality) m.hits.assign(options.ks.size(), 0);
  std::vector<double> dw, dm, fused;
  for (const core::SensorTrace& q : queries) {
    // Nodes to ignore (leave-one-path-out): their divergences become +inf.
    std::vector<uint32_t> excluded;
    if (options.exclude_same_trace) {
      for (const RadioNode& n : graph.nodes) {
        if (graph.trace_names[n.trace_index] == q.name) excluded.push_back(n.node_id);
      }
    }
    const MagneticTrack track = MagneticTrackOverDistance(q.magnetic, q.waypoints);
    for (const core::WifiScan& scan : q.wifi) {
      const auto truth = InterpolateGroundTruth(q.waypoints, scan.stamp_ns);
      if (!truth) continue;
      ++result.scans;
      if (!coverage.Covered(*truth)) continue;
      ++result.covered;
      const WifiFingerprint fp = BuildWifiFingerprint(
          q.wifi, scan.stamp_ns - options.query_wifi_window_ns, scan.stamp_ns, options.wifi_fingerprint);
      // The segment walked before the scan; walked distance from the ground truth stands in
      // for PDR distance.
      const auto walked = WalkedDistanceAt(q.waypoints, scan.stamp_ns);
      const std::vector<float> segment =
          walked ? ExtractMagneticSegment(track, *walked, options.magnetic_segment) : std::vector<float>{};
      if (segment.empty()) ++result.no_magnetic;

      std::array<std::vector<uint32_t>, kNumModalities> top;
      std::array<double, kNumModalities> ms{};
      auto t0 = Clock::now();
      wifi_index.Score(fp, &dw);
      for (uint32_t e : excluded) dw[e] = std::numeric_limits<double>::infinity();
      const double score_w = ms_since(t0);
      t0 = Clock::now();
      top[kWifi] = TopK(dw, max_k);
      ms[kWifi] = score_w + ms_since(t0);
      t0 = Clock::now();
      mag_index.Score(segment, &dm);
      if (options.magnetic_both_directions) {
        for (size_t i = 0; i < num_nodes; ++i) dm[i] = std::min(dm[i], dm[num_nodes + i]);
        dm.resize(num_nodes);
      }
      for (uint32_t e : excluded) dm[e] = std::numeric_limits<double>::infinity();
      const double score_m = ms_since(t0);
      t0 = Clock::now();
      top[kMagnetic] = TopK(dm, max_k);
      ms[kMagnetic] = score_m + ms_since(t0);
      t0 = Clock::now();
      FuseDivergences(dw, options.wifi.scale, dm, options.dtw.scale, &fused);
      for (uint32_t e : excluded) fused[e] = std::numeric_limits<double>::infinity();
      top[kProduct] = TopK(fused, max_k);
      ms[kProduct] = score_w + score_m + ms_since(t0);

      for (int m = 0; m < kNumModalities; ++m) {
        ModalityStats& stats = result.modality[m];
        stats.ms.push_back(ms[m]);
        if (top[m].empty()) continue;
        stats.top1_error_m.push_back((graph.nodes[top[m][0]].position_m - *truth).norm());
        for (size_t ki = 0; ki < options.ks.size(); ++ki) {
          const size_t k = std::min(top[m].size(), static_cast<size_t>(options.ks[ki]));
          for (size_t r = 0; r < k; ++r) {
            if ((graph.nodes[top[m][r]].position_m - *truth).norm() <= options.hit_radius_m) {
              ++stats.hits[ki];
              break;
            }
          }
        }
      }
    }
  }
  return result;
}

}  // namespace emloc::sidechannel
