#include "emloc/simulation/sensor_model.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>

#include "emloc/odometry/synthetic_walk.h"

namespace emloc::simulation {

namespace {

bool Fail(std::string* error, const std::string& what) {
  if (error) *error = what;
  return false;
}

bool Positive(double v) { return std::isfinite(v) && v > 0.0; }
bool NonNegative(double v) { return std::isfinite(v) && v >= 0.0; }

std::vector<Eigen::Vector3d> DrawFeatures(uint64_t seed, double correlation_m, int count) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0 / correlation_m);
  std::uniform_real_distribution<double> phase(0.0, 2.0 * M_PI);
  std::vector<Eigen::Vector3d> features(count);
  for (auto& f : features) {
    const double wx = normal(rng);
    const double wy = normal(rng);
    f = Eigen::Vector3d(wx, wy, phase(rng));
  }
  return features;
}

double EvaluateFeatures(const std::vector<Eigen::Vector3d>& features, const Eigen::Vector2d& p) {
  if (features.empty()) return 0.0;
  double sum = 0.0;
  for (const auto& f : features) sum += std::cos(f.x() * p.x() + f.y() * p.y() + f.z());
  return sum * std::sqrt(2.0 / features.size());
}

}  // namespace

bool SensorModel::Check(std::string* error) const {
  if (!Positive(ap_density_per_100m2)) return Fail(error, "ap_density_per_100m2 must be > 0");
  if (!std::isfinite(tx_power_dbm)) return Fail(error, "tx_power_dbm must be finite");
  if (!NonNegative(tx_power_sigma_db)) return Fail(error, "tx_power_sigma_db must be >= 0");
  if (!Positive(path_loss_exponent)) return Fail(error, "path_loss_exponent must be > 0");
  if (!NonNegative(shadowing_sigma_db)) return Fail(error, "shadowing_sigma_db must be >= 0");
  if (!Positive(shadowing_correlation_m)) return Fail(error, "shadowing_correlation_m must be > 0");
  if (!NonNegative(scan_noise_sigma_db)) return Fail(error, "scan_noise_sigma_db must be >= 0");
  if (!Positive(max_range_m) || max_range_m > 2000.0) return Fail(error, "max_range_m must be in (0, 2000]");
  if (!std::isfinite(detection_floor_dbm) || detection_floor_dbm >= tx_power_dbm) {
    return Fail(error, "detection_floor_dbm must be finite and below tx_power_dbm");
  }
  if (!Positive(scan_interval_s)) return Fail(error, "scan_interval_s must be > 0");
  if (max_aps_per_scan < 1 || max_aps_per_scan > 1024) return Fail(error, "max_aps_per_scan must be in [1, 1024]");
  if (fingerprint_scans < 1 || fingerprint_scans > 100) return Fail(error, "fingerprint_scans must be in [1, 100]");
  if (!Positive(magnetic_mean_ut)) return Fail(error, "magnetic_mean_ut must be > 0");
  if (!NonNegative(magnetic_std_ut)) return Fail(error, "magnetic_std_ut must be >= 0");
  if (!Positive(magnetic_correlation_m)) return Fail(error, "magnetic_correlation_m must be > 0");
  if (!NonNegative(magnetometer_noise_ut)) return Fail(error, "magnetometer_noise_ut must be >= 0");
  if (field_features < 1 || field_features > 4096) return Fail(error, "field_features must be in [1, 4096]");
  if (!Positive(imu_rate_hz) || imu_rate_hz > 1000.0) return Fail(error, "imu_rate_hz must be in (0, 1000]");
  if (!Positive(step_frequency_hz) || step_frequency_hz > 5.0) return Fail(error, "step_frequency_hz must be in (0, 5]");
  if (step_frequency_hz * 2.0 >= imu_rate_hz) return Fail(error, "imu_rate_hz must exceed twice step_frequency_hz");
  if (!NonNegative(vertical_amplitude_mps2)) return Fail(error, "vertical_amplitude_mps2 must be >= 0");
  if (!NonNegative(accel_noise_mps2)) return Fail(error, "accel_noise_mps2 must be >= 0");
  if (!NonNegative(gyro_noise_radps)) return Fail(error, "gyro_noise_radps must be >= 0");
  if (!NonNegative(orientation_noise_rad)) return Fail(error, "orientation_noise_rad must be >= 0");
  if (!Positive(odometry_rate_hz) || odometry_rate_hz > 1000.0) return Fail(error, "odometry_rate_hz must be in (0, 1000]");
  if (!NonNegative(odometry_translation_sigma_per_m)) return Fail(error, "odometry_translation_sigma_per_m must be >= 0");
  if (!NonNegative(odometry_rotation_sigma_per_rad)) return Fail(error, "odometry_rotation_sigma_per_rad must be >= 0");
  if (!std::isfinite(odometry_scale_error) || std::abs(odometry_scale_error) >= 0.5) {
    return Fail(error, "odometry_scale_error must be in (-0.5, 0.5)");
  }
  if (!Positive(ground_truth_rate_hz) || ground_truth_rate_hz > 1000.0) {
    return Fail(error, "ground_truth_rate_hz must be in (0, 1000]");
  }
  return true;
}

uint64_t MixSeed(uint64_t a, uint64_t b, uint64_t c) {
  auto mix = [](uint64_t z) {
    z += 0x9E3779B97F4A7C15ull;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  };
  return mix(mix(mix(a) ^ b) ^ c);
}

SmoothField::SmoothField(uint64_t seed, double correlation_m, int features) {
  if (!Positive(correlation_m)) throw std::invalid_argument("SmoothField: correlation length must be > 0");
  if (features < 1) throw std::invalid_argument("SmoothField: need at least one feature");
  features_ = DrawFeatures(seed, correlation_m, features);
}

double SmoothField::operator()(const Eigen::Vector2d& position_m) const {
  return EvaluateFeatures(features_, position_m);
}

SimulatedWorld::SimulatedWorld(const SensorModel& model, uint64_t seed) : model_(model), seed_(seed) {
  std::string error;
  if (!model.Check(&error)) throw std::invalid_argument("SensorModel: " + error);
  magnetic_ = SmoothField(MixSeed(seed, 0x6d6167), model.magnetic_correlation_m, model.field_features);
  // Strongest possible AP (+4 sigma of intercept and shadowing) at the detection floor.
  const double margin_db = model.tx_power_dbm + 4.0 * (model.tx_power_sigma_db + model.shadowing_sigma_db) -
                           model.detection_floor_dbm;
  reach_m_ = std::max(1.0, std::pow(10.0, margin_db / (10.0 * model.path_loss_exponent)));
  reach_m_ = std::min(reach_m_, model.max_range_m);
}

const std::vector<SimulatedAp>& SimulatedWorld::Tile(int64_t ix, int64_t iy) const {
  const auto key = std::make_pair(ix, iy);
  auto it = tiles_.find(key);
  if (it != tiles_.end()) return it->second;
  std::mt19937_64 rng(MixSeed(seed_, static_cast<uint64_t>(ix) * 0x100000001b3ull, static_cast<uint64_t>(iy)));
  const double expected = model_.ap_density_per_100m2 * kTileM * kTileM / 100.0;
  std::poisson_distribution<int> count(expected);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::vector<SimulatedAp> aps(count(rng));
  for (size_t k = 0; k < aps.size(); ++k) {
    SimulatedAp& ap = aps[k];
    // Locally administered, unicast: 02:xx:xx:xx:xx:xx.
    const uint64_t id = MixSeed(seed_, (static_cast<uint64_t>(ix) << 32) ^ static_cast<uint64_t>(iy & 0xffffffff), k);
    ap.bssid = (0x02ull << 40) | (id & 0xFFFFFFFFFFull);
    ap.position_m = Eigen::Vector2d((ix + unit(rng)) * kTileM, (iy + unit(rng)) * kTileM);
    ap.tx_power_dbm = model_.tx_power_dbm + model_.tx_power_sigma_db * normal(rng);
    ap.frequency_mhz = unit(rng) < 0.5 ? 2412 + 5 * static_cast<uint32_t>(unit(rng) * 12) : 5180 + 20 * static_cast<uint32_t>(unit(rng) * 8);
    ap.shadow_features = DrawFeatures(rng(), model_.shadowing_correlation_m, std::max(8, model_.field_features / 2));
  }
  return tiles_.emplace(key, std::move(aps)).first->second;
}

double SimulatedWorld::MeanRssiDbm(const SimulatedAp& ap, const Eigen::Vector2d& position_m) const {
  const double d = std::max(1.0, (position_m - ap.position_m).norm());
  return ap.tx_power_dbm - 10.0 * model_.path_loss_exponent * std::log10(d) +
         model_.shadowing_sigma_db * EvaluateFeatures(ap.shadow_features, position_m);
}

std::vector<const SimulatedAp*> SimulatedWorld::ApsNear(const Eigen::Vector2d& position_m) const {
  std::vector<const SimulatedAp*> out;
  const int64_t x0 = static_cast<int64_t>(std::floor((position_m.x() - reach_m_) / kTileM));
  const int64_t x1 = static_cast<int64_t>(std::floor((position_m.x() + reach_m_) / kTileM));
  const int64_t y0 = static_cast<int64_t>(std::floor((position_m.y() - reach_m_) / kTileM));
  const int64_t y1 = static_cast<int64_t>(std::floor((position_m.y() + reach_m_) / kTileM));
  for (int64_t ix = x0; ix <= x1; ++ix) {
    for (int64_t iy = y0; iy <= y1; ++iy) {
      for (const SimulatedAp& ap : Tile(ix, iy)) {
        if ((ap.position_m - position_m).norm() <= reach_m_) out.push_back(&ap);
      }
    }
  }
  return out;
}

std::vector<std::pair<const SimulatedAp*, double>> SimulatedWorld::Scan(const Eigen::Vector2d& position_m,
                                                                        uint64_t noise_stream) const {
  if (!position_m.allFinite()) throw std::invalid_argument("SimulatedWorld::Scan: non-finite position");
  std::mt19937_64 rng(MixSeed(seed_, 0x7363616e, noise_stream));
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<std::pair<const SimulatedAp*, double>> out;
  for (const SimulatedAp* ap : ApsNear(position_m)) {
    if ((ap->position_m - position_m).norm() > model_.max_range_m) continue;
    // One draw per AP in a fixed order (tile order), so the noise of an AP does not depend on
    // which other APs were detected.
    const double rssi = MeanRssiDbm(*ap, position_m) + model_.scan_noise_sigma_db * noise(rng);
    if (rssi >= model_.detection_floor_dbm) out.emplace_back(ap, rssi);
  }
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) {
    return a.second != b.second ? a.second > b.second : a.first->bssid < b.first->bssid;
  });
  if (out.size() > static_cast<size_t>(model_.max_aps_per_scan)) out.resize(model_.max_aps_per_scan);
  return out;
}

double SimulatedWorld::MagneticMagnitudeUt(const Eigen::Vector2d& position_m) const {
  // Floored at 1 uT so the direction stays defined for absurd std settings.
  return std::max(1.0, model_.magnetic_mean_ut + model_.magnetic_std_ut * magnetic_(position_m));
}

Eigen::Vector3d SimulatedWorld::MagneticFieldWorldUt(const Eigen::Vector2d& position_m) const {
  return odometry::SyntheticMagneticFieldWorldUt().normalized() * MagneticMagnitudeUt(position_m);
}

}  // namespace emloc::simulation
