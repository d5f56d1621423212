#include "emloc/simulation/calibration.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <unordered_map>

#include "emloc/core/statistics.h"
#include "emloc/odometry/pdr.h"
#include "emloc/sidechannel/floor_protocol.h"
#include "emloc/sidechannel/magnetic.h"

namespace emloc::simulation {

namespace {

bool Fail(std::string* error, const std::string& what) {
  if (error) *error = what;
  return false;
}

bool Fresh(const core::WifiObservation& o, int64_t scan_ns, int64_t max_staleness_ns) {
  return o.last_seen_ns == 0 || scan_ns - o.last_seen_ns <= max_staleness_ns;
}

double RobustSigma(std::vector<double> values) {
  if (values.empty()) return std::nan("");
  const double median = core::Median(values);
  for (double& v : values) v = std::abs(v - median);
  return 1.4826 * core::Median(values);
}

double NormalCdf(double x) { return 0.5 * std::erfc(-x / std::sqrt(2.0)); }

}  // namespace

bool CalibrationOptions::Check(std::string* error) const {
  if (max_staleness_ns <= 0) return Fail(error, "max_staleness_ns must be > 0");
  if (!std::isfinite(static_radius_m) || static_radius_m <= 0.0) return Fail(error, "static_radius_m must be > 0");
  if (min_observations_per_ap < 3) return Fail(error, "min_observations_per_ap must be >= 3");
  if (!std::isfinite(resample_spacing_m) || resample_spacing_m <= 0.0) return Fail(error, "resample_spacing_m must be > 0");
  if (!std::isfinite(max_correlation_lag_m) || max_correlation_lag_m <= resample_spacing_m) {
    return Fail(error, "max_correlation_lag_m must exceed resample_spacing_m");
  }
  return true;
}

double ExpectedApsPerScan(const SensorModel& model) {
  const double sigma = std::sqrt(model.tx_power_sigma_db * model.tx_power_sigma_db +
                                 model.shadowing_sigma_db * model.shadowing_sigma_db +
                                 model.scan_noise_sigma_db * model.scan_noise_sigma_db);
  const double density_per_m2 = model.ap_density_per_100m2 / 100.0;
  double expected = 0.0;
  const double step = 0.25;
  for (double d = 0.5 * step; d < model.max_range_m; d += step) {
    const double mean = model.tx_power_dbm - 10.0 * model.path_loss_exponent * std::log10(std::max(1.0, d));
    const double p = sigma > 0.0 ? NormalCdf((mean - model.detection_floor_dbm) / sigma)
                                 : (mean >= model.detection_floor_dbm ? 1.0 : 0.0);
    if (p < 1e-9 && mean < model.detection_floor_dbm) break;
    expected += p * 2.0 * M_PI * d * step * density_per_m2;
  }
  return expected;
}

bool CalibrateSensorModel(const std::vector<core::SensorTrace>& traces, const CalibrationOptions& options,
                          CalibrationResult* result, std::string* error) {
  if (!options.Check(error)) return false;
  CalibrationResult r;
  r.traces = traces.size();

  // --- WiFi: counts, intervals, noise pairs, observations with positions ---
  std::vector<double> aps_per_scan, intervals, noise_diffs;
  struct Obs {
    Eigen::Vector2d position;
    double rssi;
  };
  std::unordered_map<uint64_t, std::vector<Obs>> per_ap;
  for (const core::SensorTrace& t : traces) {
    std::vector<core::WifiScan> scans = t.wifi;
    std::sort(scans.begin(), scans.end(), [](const auto& a, const auto& b) { return a.stamp_ns < b.stamp_ns; });
    bool have_prev = false;
    Eigen::Vector2d prev_pos = Eigen::Vector2d::Zero();
    std::unordered_map<uint64_t, std::pair<double, int64_t>> prev_fresh;  // bssid -> (rssi, last_seen)
    for (size_t i = 0; i < scans.size(); ++i) {
      const core::WifiScan& scan = scans[i];
      ++r.scans;
      if (i > 0) intervals.push_back((scan.stamp_ns - scans[i - 1].stamp_ns) * 1e-9);
      std::optional<Eigen::Vector2d> pos;
      if (!t.waypoints.empty()) pos = sidechannel::InterpolateGroundTruth(t.waypoints, scan.stamp_ns);
      std::unordered_map<uint64_t, std::pair<double, int64_t>> fresh;
      for (const core::WifiObservation& o : scan.observations) {
        if (!Fresh(o, scan.stamp_ns, options.max_staleness_ns) || !std::isfinite(o.rssi_dbm)) continue;
        fresh[o.bssid] = {o.rssi_dbm, o.last_seen_ns};
        if (pos) per_ap[o.bssid].push_back({*pos, o.rssi_dbm});
      }
      aps_per_scan.push_back(static_cast<double>(fresh.size()));
      if (pos && have_prev && (*pos - prev_pos).norm() <= options.static_radius_m) {
        for (const auto& [bssid, value] : fresh) {
          auto it = prev_fresh.find(bssid);
          // A repeated last_seen is the same measurement cached twice, not a new one.
          if (it == prev_fresh.end() || (value.second != 0 && it->second.second == value.second)) continue;
          noise_diffs.push_back(value.first - it->second.first);
        }
      }
      have_prev = pos.has_value();
      if (pos) prev_pos = *pos;
      prev_fresh = std::move(fresh);
    }
  }
  if (aps_per_scan.empty()) return Fail(error, "no WiFi scans in the traces");
  r.aps_per_scan_median = core::Median(aps_per_scan);
  r.aps_per_scan_p95 = core::Quantile(aps_per_scan, 0.95);
  if (intervals.empty()) return Fail(error, "fewer than two WiFi scans per trace: no scan interval");
  r.scan_interval_s_median = core::Median(intervals);
  if (noise_diffs.size() < 30) {
    return Fail(error, "only " + std::to_string(noise_diffs.size()) +
                           " AP pairs in consecutive nearly static scans: cannot estimate the per-scan noise");
  }
  r.scan_noise_pairs = noise_diffs.size();
  r.scan_noise_sigma_db = RobustSigma(noise_diffs) / std::sqrt(2.0);

  // --- path loss: per-AP intercept, shared exponent ---
  struct ApFit {
    double mean_x = 0.0, mean_y = 0.0;
    std::vector<std::pair<double, double>> xy;
  };
  std::vector<ApFit> fits;
  std::vector<double> ranges;
  for (auto& [bssid, obs] : per_ap) {
    if (obs.size() < options.min_observations_per_ap) continue;
    const auto strongest =
        std::max_element(obs.begin(), obs.end(), [](const Obs& a, const Obs& b) { return a.rssi < b.rssi; });
    const Eigen::Vector2d ap_pos = strongest->position;
    ApFit fit;
    for (const Obs& o : obs) {
      const double d = (o.position - ap_pos).norm();
      ranges.push_back(d);
      if (d < 1.0) continue;
      fit.xy.emplace_back(-10.0 * std::log10(d), o.rssi);
    }
    if (fit.xy.size() < options.min_observations_per_ap / 2) continue;
    for (const auto& [x, y] : fit.xy) {
      fit.mean_x += x;
      fit.mean_y += y;
    }
    fit.mean_x /= fit.xy.size();
    fit.mean_y /= fit.xy.size();
    fits.push_back(std::move(fit));
  }
  double sxy = 0.0, sxx = 0.0;
  for (const ApFit& f : fits) {
    for (const auto& [x, y] : f.xy) {
      sxy += (x - f.mean_x) * (y - f.mean_y);
      sxx += (x - f.mean_x) * (x - f.mean_x);
      ++r.fitted_observations;
    }
  }
  if (fits.size() < 3 || sxx <= 0.0) return Fail(error, "too few APs with enough positioned observations for the path-loss fit");
  r.fitted_aps = fits.size();
  r.path_loss_exponent = sxy / sxx;
  std::vector<double> intercepts, residuals;
  for (const ApFit& f : fits) {
    const double p0 = f.mean_y - r.path_loss_exponent * f.mean_x;
    intercepts.push_back(p0);
    for (const auto& [x, y] : f.xy) residuals.push_back(y - (p0 + r.path_loss_exponent * x));
  }
  r.tx_power_dbm_median = core::Median(intercepts);
  r.max_range_m = core::Quantile(ranges, 0.95);
  double sq = 0.0;
  for (double v : intercepts) sq += (v - r.tx_power_dbm_median) * (v - r.tx_power_dbm_median);
  r.tx_power_sigma_db = std::sqrt(sq / intercepts.size());
  sq = 0.0;
  for (double v : residuals) sq += v * v;
  r.fit_residual_sigma_db = std::sqrt(sq / residuals.size());
  r.shadowing_sigma_db = std::sqrt(std::max(0.0, r.fit_residual_sigma_db * r.fit_residual_sigma_db -
                                                     r.scan_noise_sigma_db * r.scan_noise_sigma_db));

  // --- magnetic magnitude ---
  std::vector<double> walk_means, all_mags;
  double within_sq = 0.0;
  size_t within_n = 0;
  std::vector<double> acf_num, acf_den_terms;
  const size_t max_lag = static_cast<size_t>(std::floor(options.max_correlation_lag_m / options.resample_spacing_m));
  acf_num.assign(max_lag + 1, 0.0);
  std::vector<double> acf_count(max_lag + 1, 0.0);
  for (const core::SensorTrace& t : traces) {
    std::vector<double> mags;
    for (const auto& m : t.magnetic) {
      if (m.field_ut.allFinite()) mags.push_back(m.field_ut.norm());
    }
    if (mags.size() < 10) continue;
    double mean = 0.0;
    for (double m : mags) mean += m;
    mean /= mags.size();
    walk_means.push_back(mean);
    for (double m : mags) {
      within_sq += (m - mean) * (m - mean);
      all_mags.push_back(m);
    }
    within_n += mags.size();
    if (t.waypoints.size() < 2) continue;
    const sidechannel::MagneticTrack track = sidechannel::MagneticTrackOverDistance(t.magnetic, t.waypoints);
    if (track.axis.empty()) continue;
    const size_t bins = static_cast<size_t>(std::floor(track.axis.back() / options.resample_spacing_m)) + 1;
    std::vector<double> sum(bins, 0.0), count(bins, 0.0);
    for (size_t i = 0; i < track.axis.size(); ++i) {
      const size_t b = std::min(bins - 1, static_cast<size_t>(track.axis[i] / options.resample_spacing_m));
      sum[b] += track.magnitude_ut[i];
      count[b] += 1.0;
    }
    std::vector<double> series;
    std::vector<bool> valid;
    double smean = 0.0, sn = 0.0;
    for (size_t b = 0; b < bins; ++b) {
      valid.push_back(count[b] > 0.0);
      series.push_back(count[b] > 0.0 ? sum[b] / count[b] : 0.0);
      if (count[b] > 0.0) {
        smean += series.back();
        sn += 1.0;
      }
    }
    if (sn < 2.0) continue;
    smean /= sn;
    for (size_t lag = 0; lag <= max_lag; ++lag) {
      for (size_t b = 0; b + lag < bins; ++b) {
        if (!valid[b] || !valid[b + lag]) continue;
        acf_num[lag] += (series[b] - smean) * (series[b + lag] - smean);
        acf_count[lag] += 1.0;
      }
    }
  }
  if (walk_means.empty()) return Fail(error, "no magnetometer samples in the traces");
  r.magnetic_samples = all_mags.size();
  r.magnetic_mean_ut = core::Median(walk_means);
  r.magnetic_std_ut = std::sqrt(within_sq / within_n);
  {
    double m = 0.0;
    for (double v : all_mags) m += v;
    m /= all_mags.size();
    double s = 0.0;
    for (double v : all_mags) s += (v - m) * (v - m);
    r.magnetic_std_total_ut = std::sqrt(s / all_mags.size());
  }
  if (acf_count[0] <= 0.0 || acf_num[0] <= 0.0) return Fail(error, "no magnetometer samples within the waypoints' span");
  const double c0 = acf_num[0] / acf_count[0];
  const double threshold = std::exp(-0.5);
  double prev = 1.0;
  r.magnetic_correlation_m = std::nan("");
  for (size_t lag = 1; lag <= max_lag; ++lag) {
    if (acf_count[lag] <= 0.0) break;
    const double c = acf_num[lag] / acf_count[lag] / c0;
    if (c < threshold) {
      const double u = (prev - threshold) / (prev - c);
      r.magnetic_correlation_m = (lag - 1 + u) * options.resample_spacing_m;
      break;
    }
    prev = c;
  }
  if (!std::isfinite(r.magnetic_correlation_m)) {
    return Fail(error, "magnetic autocorrelation never fell below exp(-1/2) within the maximum lag");
  }

  // --- steps ---
  std::vector<double> freqs;
  const odometry::PdrOptions pdr;
  for (const core::SensorTrace& t : traces) {
    for (const odometry::PdrStep& s : odometry::RunPdr(t, pdr)) {
      if (!s.event.first_of_walk) freqs.push_back(s.event.frequency_hz);
    }
  }
  if (freqs.empty()) return Fail(error, "no steps detected in the traces");
  r.steps = freqs.size();
  r.step_frequency_hz_median = core::Median(freqs);

  // --- the model ---
  SensorModel& m = r.model;
  m.tx_power_dbm = r.tx_power_dbm_median;
  m.tx_power_sigma_db = r.tx_power_sigma_db;
  m.path_loss_exponent = r.path_loss_exponent;
  m.shadowing_sigma_db = r.shadowing_sigma_db;
  m.scan_noise_sigma_db = r.scan_noise_sigma_db;
  m.scan_interval_s = r.scan_interval_s_median;
  m.max_aps_per_scan = std::clamp(static_cast<int>(std::lround(r.aps_per_scan_p95)), 1, 1024);
  m.magnetic_mean_ut = r.magnetic_mean_ut;
  m.magnetic_std_ut = r.magnetic_std_ut;
  m.magnetic_correlation_m = r.magnetic_correlation_m;
  m.step_frequency_hz = r.step_frequency_hz_median;
  m.max_range_m = r.max_range_m;
  m.ap_density_per_100m2 = 1.0;
  const double per_unit_density = ExpectedApsPerScan(m);
  if (!(per_unit_density > 0.0)) return Fail(error, "the fitted path-loss model detects no AP at all");
  m.ap_density_per_100m2 = r.aps_per_scan_median / per_unit_density;
  r.ap_density_per_100m2 = m.ap_density_per_100m2;
  if (!m.Check(error)) return false;
  *result = r;
  return true;
}

}  // namespace emloc::simulation
