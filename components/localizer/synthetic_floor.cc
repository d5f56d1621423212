#include "emloc/localizer/synthetic_floor.h"

#include <cmath>
#include <random>
#include <stdexcept>

namespace emloc::localizer {

namespace {

void AddLine(const Eigen::Vector2d& a, const Eigen::Vector2d& b, double spacing, bool skip_first,
             SyntheticFloor* floor) {
  const double length = (b - a).norm();
  const int n = std::max(1, static_cast<int>(std::round(length / spacing)));
  for (int i = skip_first ? 1 : 0; i <= n; ++i) {
    const uint32_t id = static_cast<uint32_t>(floor->node_positions_m.size());
    floor->node_positions_m.push_back(a + (b - a) * (static_cast<double>(i) / n));
    if (i > 0 && id > 0) floor->edges.emplace_back(id - 1, id);
  }
}

}  // namespace

SyntheticFloor MakeSyntheticFloor(const SyntheticFloorOptions& options) {
  if (!(options.node_spacing_m > 0.0) || options.num_aps < 1) {
    throw std::invalid_argument("MakeSyntheticFloor: need node_spacing_m > 0 and num_aps >= 1");
  }
  SyntheticFloor floor;
  floor.options = options;
  std::mt19937 rng(options.seed);
  double w = options.width_m, h = options.height_m;
  if (options.grid_rows > 0 && options.grid_cols > 0) {
    w = (options.grid_cols - 1) * options.node_spacing_m;
    h = (options.grid_rows - 1) * options.node_spacing_m;
    for (int r = 0; r < options.grid_rows; ++r) {
      for (int c = 0; c < options.grid_cols; ++c) {
        const uint32_t id = static_cast<uint32_t>(floor.node_positions_m.size());
        floor.node_positions_m.emplace_back(c * options.node_spacing_m, r * options.node_spacing_m);
        if (c > 0) floor.edges.emplace_back(id - 1, id);
        if (r > 0) floor.edges.emplace_back(id - options.grid_cols, id);
      }
    }
  } else {
    AddLine({0, 0}, {w, 0}, options.node_spacing_m, false, &floor);
    AddLine({w, 0}, {w, h}, options.node_spacing_m, true, &floor);
    AddLine({w, h}, {0, h}, options.node_spacing_m, true, &floor);
    AddLine({0, h}, {0, options.node_spacing_m}, options.node_spacing_m, true, &floor);
    floor.edges.emplace_back(static_cast<uint32_t>(floor.node_positions_m.size() - 1), 0u);
    if (options.cross_corridor) AddLine({w / 2, options.node_spacing_m}, {w / 2, h - options.node_spacing_m},
                                        options.node_spacing_m, false, &floor);
  }
  std::uniform_real_distribution<double> ux(-options.ap_margin_m, w + options.ap_margin_m);
  std::uniform_real_distribution<double> uy(-options.ap_margin_m, h + options.ap_margin_m);
  for (int i = 0; i < options.num_aps; ++i) floor.ap_positions_m.emplace_back(ux(rng), uy(rng));
  return floor;
}

sidechannel::WifiFingerprint SyntheticFloor::Observe(const Eigen::Vector2d& position_m, std::mt19937* rng) const {
  std::normal_distribution<double> noise(0.0, options.rssi_noise_db);
  sidechannel::WifiFingerprint fp;
  for (size_t i = 0; i < ap_positions_m.size(); ++i) {
    const double d = std::max(1.0, (ap_positions_m[i] - position_m).norm());
    double rssi = options.tx_power_dbm - 10.0 * options.path_loss_exponent * std::log10(d);
    if (rng) rssi += noise(*rng);
    if (rssi < options.detect_dbm) continue;
    fp.aps.push_back({static_cast<uint64_t>(i + 1), static_cast<float>(rssi), 16.0f, 1});
  }
  return fp;
}

LocalizerMap SyntheticFloor::MakeMap(const LocalizerMapOptions& map_options) const {
  std::vector<sidechannel::WifiFingerprint> wifi;
  for (const auto& p : node_positions_m) wifi.push_back(Observe(p, nullptr));
  std::vector<std::vector<float>> magnetic(node_positions_m.size());
  return LocalizerMap(node_positions_m, edges, std::move(wifi), std::move(magnetic), map_options);
}

std::vector<SyntheticStep> MakeSyntheticWalk(const std::vector<Eigen::Vector2d>& waypoints_m, double step_m,
                                             double length_sigma_m, double heading_sigma_rad, std::mt19937* rng) {
  if (waypoints_m.size() < 2 || !(step_m > 0.0)) throw std::invalid_argument("MakeSyntheticWalk: bad input");
  std::normal_distribution<double> normal(0.0, 1.0);
  std::vector<SyntheticStep> steps;
  Eigen::Vector2d pos = waypoints_m[0];
  const Eigen::Vector2d first = waypoints_m[1] - waypoints_m[0];
  double prev_heading = std::atan2(first.y(), first.x());
  int64_t stamp = 1'000'000'000'000;
  const int64_t dt = static_cast<int64_t>(1e9 / 1.8);
  for (size_t leg = 1; leg < waypoints_m.size(); ++leg) {
    while ((waypoints_m[leg] - pos).norm() > 1e-9) {
      const Eigen::Vector2d to = waypoints_m[leg] - pos;
      const double l = std::min(step_m, to.norm());
      const double heading = std::atan2(to.y(), to.x());
      pos += to.normalized() * l;
      SyntheticStep s;
      s.position_m = pos;
      s.heading_rad = heading;
      const double delta = odometry::WrapAngleRad(heading - prev_heading);
      const double nl = l + length_sigma_m * normal(*rng);
      const double nd = delta + heading_sigma_rad * normal(*rng);
      s.increment.prev_stamp_ns = stamp;
      stamp += dt;
      s.increment.stamp_ns = stamp;
      s.increment.delta_position_m = Eigen::Vector2d(nl * std::cos(nd), nl * std::sin(nd));
      s.increment.delta_heading_rad = nd;
      const double sl2 = length_sigma_m * length_sigma_m + 1e-4, sh2 = heading_sigma_rad * heading_sigma_rad + 1e-6;
      Eigen::Matrix<double, 3, 2> j;
      j << std::cos(nd), -nl * std::sin(nd), std::sin(nd), nl * std::cos(nd), 0, 1;
      s.increment.covariance = j * Eigen::Vector2d(sl2, sh2).asDiagonal() * j.transpose() + 1e-9 * Eigen::Matrix3d::Identity();
      steps.push_back(s);
      prev_heading = heading;
    }
  }
  return steps;
}

}  // namespace emloc::localizer
