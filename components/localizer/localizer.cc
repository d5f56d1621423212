#include "emloc/localizer/localizer.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <unordered_map>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>

namespace emloc::localizer {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kPi = 3.14159265358979323846;

bool Fail(std::string* error, const char* what) {
  *error = what;
  return false;
}

bool AllFinite(const sidechannel::WifiFingerprint& fp) {
  for (const auto& ap : fp.aps) {
    if (!std::isfinite(ap.mean_dbm) || !std::isfinite(ap.variance_db2) || !(ap.variance_db2 > 0.0f)) return false;
  }
  return true;
}

// Regularises a covariance to symmetric positive definite.
Eigen::Matrix3d Symmetrise(const Eigen::Matrix3d& m) { return 0.5 * (m + m.transpose()); }

}  // namespace

bool LocalizerMapOptions::Check(std::string* error) const {
  if (!(neighbour_radius_m >= 0.0) || !std::isfinite(neighbour_radius_m)) {
    return Fail(error, "neighbour_radius_m must be finite and >= 0");
  }
  if (max_neighbours < 1) return Fail(error, "max_neighbours must be >= 1");
  return true;
}

LocalizerMap::LocalizerMap(std::vector<Eigen::Vector2d> positions_m,
                           const std::vector<std::pair<uint32_t, uint32_t>>& edges,
                           std::vector<sidechannel::WifiFingerprint> wifi, std::vector<std::vector<float>> magnetic,
                           const LocalizerMapOptions& options)
    : positions_m_(std::move(positions_m)), wifi_(std::move(wifi)), magnetic_(std::move(magnetic)) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("LocalizerMapOptions: " + error);
  const size_t n = positions_m_.size();
  if (wifi_.size() != n || magnetic_.size() != n) {
    throw std::invalid_argument("LocalizerMap: wifi and magnetic need one entry per node");
  }
  for (const auto& p : positions_m_) {
    if (!p.allFinite()) throw std::invalid_argument("LocalizerMap: non-finite node position");
  }
  neighbours_.assign(n, {});
  for (const auto& [a, b] : edges) {
    if (a >= n || b >= n) throw std::invalid_argument("LocalizerMap: edge names a node that does not exist");
    if (a == b) continue;
    neighbours_[a].push_back(b);
    neighbours_[b].push_back(a);
  }
  // Spatial neighbours through a uniform grid of cell size = radius.
  const double r = options.neighbour_radius_m;
  if (r > 0.0 && n > 0) {
    auto cell_of = [&](const Eigen::Vector2d& p) {
      return std::make_pair(static_cast<int64_t>(std::floor(p.x() / r)), static_cast<int64_t>(std::floor(p.y() / r)));
    };
    // Unsigned shift: shifting a negative cell index is undefined before C++20 (UBSan).
    auto key = [](int64_t cx, int64_t cy) {
      return static_cast<int64_t>((static_cast<uint64_t>(cx) << 32) ^ (static_cast<uint64_t>(cy) & 0xffffffffu));
    };
    std::unordered_map<int64_t, std::vector<uint32_t>> grid;
    for (uint32_t i = 0; i < n; ++i) {
      const auto [cx, cy] = cell_of(positions_m_[i]);
      grid[key(cx, cy)].push_back(i);
    }
    for (uint32_t i = 0; i < n; ++i) {
      const auto [cx, cy] = cell_of(positions_m_[i]);
      std::vector<std::pair<double, uint32_t>> near;
      for (int64_t dx = -1; dx <= 1; ++dx) {
        for (int64_t dy = -1; dy <= 1; ++dy) {
          auto it = grid.find(key(cx + dx, cy + dy));
          if (it == grid.end()) continue;
          for (uint32_t j : it->second) {
            const double d = (positions_m_[j] - positions_m_[i]).norm();
            if (j != i && d <= r) near.emplace_back(d, j);
          }
        }
      }
      std::sort(near.begin(), near.end());
      if (near.size() > static_cast<size_t>(options.max_neighbours)) near.resize(options.max_neighbours);
      for (const auto& [d, j] : near) neighbours_[i].push_back(j);
    }
  }
  for (auto& list : neighbours_) {
    std::sort(list.begin(), list.end());
    list.erase(std::unique(list.begin(), list.end()), list.end());
  }
  BuildNearestGrid();
}

void LocalizerMap::BuildNearestGrid() {
  if (positions_m_.empty()) return;
  Eigen::Vector2d lo = positions_m_.front(), hi = positions_m_.front();
  for (const auto& p : positions_m_) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  // About one node per cell on an evenly spread map; at most 4 cells per node.
  const Eigen::Vector2d extent = (hi - lo).cwiseMax(1e-3);
  const double n = static_cast<double>(positions_m_.size());
  grid_cell_m_ = std::max(std::sqrt(extent.x() * extent.y() / n), 1e-3);
  auto dims = [&] {
    grid_nx_ = static_cast<int64_t>(extent.x() / grid_cell_m_) + 1;
    grid_ny_ = static_cast<int64_t>(extent.y() / grid_cell_m_) + 1;
  };
  dims();
  while (static_cast<double>(grid_nx_) * static_cast<double>(grid_ny_) > 4.0 * n + 16.0) {
    grid_cell_m_ *= 1.5;
    dims();
  }
  grid_origin_ = lo;
  grid_.assign(static_cast<size_t>(grid_nx_ * grid_ny_), {});
  for (uint32_t i = 0; i < positions_m_.size(); ++i) {
    const int64_t ix = std::min<int64_t>(static_cast<int64_t>((positions_m_[i].x() - lo.x()) / grid_cell_m_), grid_nx_ - 1);
    const int64_t iy = std::min<int64_t>(static_cast<int64_t>((positions_m_[i].y() - lo.y()) / grid_cell_m_), grid_ny_ - 1);
    grid_[static_cast<size_t>(iy * grid_nx_ + ix)].push_back(i);
  }
}

LocalizerMap LocalizerMap::FromRadioGraph(const sidechannel::RadioGraph& graph, const LocalizerMapOptions& options) {
  std::vector<Eigen::Vector2d> positions;
  std::vector<sidechannel::WifiFingerprint> wifi;
  std::vector<std::vector<float>> magnetic;
  for (const auto& node : graph.nodes) {
    positions.push_back(node.position_m);
    wifi.push_back(node.wifi);
    magnetic.push_back(node.magnetic);
  }
  std::vector<std::pair<uint32_t, uint32_t>> edges;
  for (const auto& e : graph.edges) edges.emplace_back(e.from_node, e.to_node);
  return LocalizerMap(std::move(positions), edges, std::move(wifi), std::move(magnetic), options);
}

uint32_t LocalizerMap::NearestNode(const Eigen::Vector2d& position_m) const {
  uint32_t best = 0;
  double best_d = kInf;
  if (grid_.empty() || !position_m.allFinite()) return best;
  // Rings of cells around the query's cell (clamped into the grid). After ring r every node not
  // yet seen is at least r cells away, so the search stops once the best is nearer than that
  // (strictly: a node as near as the best, but with a lower index, is never skipped).
  auto clamp_cell = [](double v, int64_t n) {
    return std::clamp<int64_t>(static_cast<int64_t>(std::floor(v)), 0, n - 1);
  };
  const int64_t cx = clamp_cell((position_m.x() - grid_origin_.x()) / grid_cell_m_, grid_nx_);
  const int64_t cy = clamp_cell((position_m.y() - grid_origin_.y()) / grid_cell_m_, grid_ny_);
  auto visit = [&](int64_t ix, int64_t iy) {
    if (ix < 0 || iy < 0 || ix >= grid_nx_ || iy >= grid_ny_) return;
    for (uint32_t i : grid_[static_cast<size_t>(iy * grid_nx_ + ix)]) {
      const double d = (positions_m_[i] - position_m).squaredNorm();
      if (d < best_d || (d == best_d && i < best)) {
        best_d = d;
        best = i;
      }
    }
  };
  const int64_t max_ring = std::max(grid_nx_, grid_ny_);
  for (int64_t r = 0; r <= max_ring; ++r) {
    if (r == 0) {
      visit(cx, cy);
    } else {
      for (int64_t d = -r; d <= r; ++d) {
        visit(cx + d, cy - r);
        visit(cx + d, cy + r);
      }
      for (int64_t d = -r + 1; d <= r - 1; ++d) {
        visit(cx - r, cy + d);
        visit(cx + r, cy + d);
      }
    }
    const double reach = static_cast<double>(r) * grid_cell_m_;
    if (best_d < reach * reach) break;
  }
  return best;
}

bool RecoveryOptions::Check(std::string* error) const {
  if (!(collapse_gap > 0.0)) return Fail(error, "recovery.collapse_gap must be positive");
  if (!(smoothing > 0.0 && smoothing <= 1.0)) return Fail(error, "recovery.smoothing must be in (0, 1]");
  if (!(inject_fraction > 0.0 && inject_fraction <= 1.0)) {
    return Fail(error, "recovery.inject_fraction must be in (0, 1]");
  }
  if (inject_top_nodes < 1) return Fail(error, "recovery.inject_top_nodes must be >= 1");
  if (check_every < 1) return Fail(error, "recovery.check_every must be >= 1");
  return true;
}

bool LocalizerOptions::Check(std::string* error) const {
  if (num_particles < 1) return Fail(error, "num_particles must be >= 1");
  auto positive = [](double v) { return v > 0.0 && std::isfinite(v); };
  auto non_negative = [](double v) { return v >= 0.0 && std::isfinite(v); };
  if (!non_negative(init_position_sigma_m)) return Fail(error, "init_position_sigma_m must be >= 0");
  if (!non_negative(init_yaw_sigma_rad)) return Fail(error, "init_yaw_sigma_rad must be >= 0");
  if (!positive(distance_scale_m)) return Fail(error, "distance_scale_m must be positive");
  if (!std::isfinite(attach_sigma_m)) return Fail(error, "attach_sigma_m must be finite");
  if (!non_negative(min_yaw_process_sigma_rad)) return Fail(error, "min_yaw_process_sigma_rad must be >= 0");
  if (!positive(wifi_scale)) return Fail(error, "wifi_scale must be positive");
  if (!positive(magnetic_scale)) return Fail(error, "magnetic_scale must be positive");
  if (!(temper > 0.0 && temper <= 1.0)) return Fail(error, "temper must be in (0, 1]");
  if (magnetic_band < 0) return Fail(error, "magnetic_band must be >= 0");
  if (!(resample_fraction >= 0.0 && resample_fraction <= 1.0)) return Fail(error, "resample_fraction must be in [0, 1]");
  if (!non_negative(jitter_scale)) return Fail(error, "jitter_scale must be >= 0");
  if (!(tau_eff >= 0.0 && tau_eff <= 1.0)) return Fail(error, "tau_eff must be in [0, 1]");
  if (!non_negative(proposal_separation_m)) return Fail(error, "proposal_separation_m must be >= 0");
  if (!positive(localised_sigma_m) || !(coarse_sigma_m >= localised_sigma_m)) {
    return Fail(error, "need 0 < localised_sigma_m <= coarse_sigma_m");
  }
  if (!positive(off_map_distance_m)) return Fail(error, "off_map_distance_m must be positive");
  std::string sub;
  if (!wifi.Check(&sub)) {
    *error = "wifi: " + sub;
    return false;
  }
  return recovery.Check(error);
}

const char* StatusName(LocalizerStatus status) {
  switch (status) {
    case LocalizerStatus::kLocalised: return "localised";
    case LocalizerStatus::kCoarse: return "coarse";
    case LocalizerStatus::kLost: return "lost";
  }
  return "?";
}

namespace {

LocalizerOptions Checked(const LocalizerOptions& options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("LocalizerOptions: " + error);
  return options;
}

std::vector<sidechannel::WifiFingerprint> AllWifi(const LocalizerMap& map) {
  std::vector<sidechannel::WifiFingerprint> out;
  out.reserve(map.NumNodes());
  for (uint32_t i = 0; i < map.NumNodes(); ++i) out.push_back(map.Wifi(i));
  return out;
}

}  // namespace

Localizer::Localizer(const LocalizerMap& map, const LocalizerOptions& options)
    : map_(map),
      options_(Checked(options)),
      rng_(options.seed),
      wifi_index_(AllWifi(map), options.wifi) {
  if (map.NumNodes() == 0) throw std::invalid_argument("Localizer: the map has no node");
  node_slot_.assign(map.NumNodes(), -1);
  // Hand-over shortcut: no neighbour can be closer to a pose than its own node while the offset
  // is at most half the distance to the nearest neighbour (triangle inequality). The float square
  // is rounded down, so the shortcut can skip only a neighbour that ties with the node to within
  // float rounding.
  handover_nodes_.reserve(map.NumNodes());
  for (uint32_t i = 0; i < map.NumNodes(); ++i) {
    HandoverNode node{std::numeric_limits<float>::infinity(), static_cast<uint32_t>(handover_neighbours_.size()), 0};
    for (uint32_t m : map.Neighbours(i)) {
      const Eigen::Vector2d offset = map.Position(m) - map.Position(i);
      const double half2 = 0.25 * offset.squaredNorm();
      node.skip2 = std::min(node.skip2, std::nextafter(static_cast<float>(half2), 0.0f));
      handover_neighbours_.push_back({static_cast<float>(offset.x()), static_cast<float>(offset.y()), m});
    }
    node.end = static_cast<uint32_t>(handover_neighbours_.size());
    handover_nodes_.push_back(node);
  }
  const double mm = options_.wifi.missing_rssi_dbm, mv = options_.wifi.missing_variance_db2;
  for (uint32_t i = 0; i < map.NumNodes(); ++i) {
    for (const auto& ap : map.Wifi(i).aps) ap_bssids_.push_back(ap.bssid);
  }
  std::sort(ap_bssids_.begin(), ap_bssids_.end());
  ap_bssids_.erase(std::unique(ap_bssids_.begin(), ap_bssids_.end()), ap_bssids_.end());
  query_of_ap_.assign(ap_bssids_.size(), QueryAp{});
  node_ap_offset_.push_back(0);
  for (uint32_t i = 0; i < map.NumNodes(); ++i) {
    double total = 0.0;
    for (const auto& ap : map.Wifi(i).aps) {
      const float miss = static_cast<float>(sidechannel::GaussianKl(mm, mv, ap.mean_dbm, ap.variance_db2));
      const auto id = static_cast<uint32_t>(std::lower_bound(ap_bssids_.begin(), ap_bssids_.end(), ap.bssid) - ap_bssids_.begin());
      node_aps_.push_back({id, ap.mean_dbm, 1.0f / ap.variance_db2, std::log(ap.variance_db2), miss});
      total += miss;
    }
    node_missing_total_.push_back(total);
    node_ap_offset_.push_back(static_cast<uint32_t>(node_aps_.size()));
  }
  InitUniform();
}

Particle Localizer::NewParticle(uint32_t node, std::optional<double> yaw_rad) {
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(-kPi, kPi);
  Particle p;
  p.node = node;
  const double sp = options_.init_position_sigma_m;
  p.mean.x() = sp * normal(rng_);
  p.mean.y() = sp * normal(rng_);
  const double sy = yaw_rad ? options_.init_yaw_sigma_rad : kPi / std::sqrt(3.0);  // uniform's sigma
  p.mean.z() = yaw_rad ? odometry::WrapAngleRad(*yaw_rad + sy * normal(rng_)) : uniform(rng_);
  p.covariance = Eigen::Vector3d(std::max(sp * sp, 1e-4), std::max(sp * sp, 1e-4), std::max(sy * sy, 1e-4))
                     .asDiagonal();
  p.weight = 1.0 / options_.num_particles;
  return p;
}

void Localizer::InitUniform(std::optional<double> yaw_rad) {
  ++revision_;
  std::uniform_int_distribution<uint32_t> node(0, static_cast<uint32_t>(map_.NumNodes() - 1));
  particles_.clear();
  for (int i = 0; i < options_.num_particles; ++i) particles_.push_back(NewParticle(node(rng_), yaw_rad));
  have_gap_ = false;
  update_n_eff_ = 0.0;
  gap_average_ = 0.0;
}

void Localizer::InitFromPrior(const std::vector<double>& node_weights, std::optional<double> yaw_rad) {
  ++revision_;
  if (node_weights.size() != map_.NumNodes()) {
    throw std::invalid_argument("InitFromPrior: need one weight per node");
  }
  double sum = 0.0;
  for (double w : node_weights) {
    if (!(w >= 0.0) || !std::isfinite(w)) throw std::invalid_argument("InitFromPrior: weights must be finite, >= 0");
    sum += w;
  }
  if (!(sum > 0.0)) throw std::invalid_argument("InitFromPrior: all weights are zero");
  std::discrete_distribution<uint32_t> node(node_weights.begin(), node_weights.end());
  particles_.clear();
  for (int i = 0; i < options_.num_particles; ++i) particles_.push_back(NewParticle(node(rng_), yaw_rad));
  have_gap_ = false;
  update_n_eff_ = 0.0;
  gap_average_ = 0.0;
}

void Localizer::SetParticles(std::vector<Particle> particles) {
  if (particles.empty()) throw std::invalid_argument("SetParticles: no particle");
  double sum = 0.0;
  for (const Particle& p : particles) {
    if (p.node >= map_.NumNodes()) throw std::invalid_argument("SetParticles: node " + std::to_string(p.node) + " not in the map");
    if (!p.mean.allFinite() || !p.covariance.allFinite() || !std::isfinite(p.weight) || p.weight < 0.0) {
      throw std::invalid_argument("SetParticles: a mean, covariance or weight is not finite (or negative)");
    }
    sum += p.weight;
  }
  if (!(sum > 0.0)) throw std::invalid_argument("SetParticles: all weights are zero");
  ++revision_;
  particles_ = std::move(particles);
  for (Particle& p : particles_) p.weight /= sum;
  have_gap_ = false;
  update_n_eff_ = 0.0;
  gap_average_ = 0.0;
}

bool Localizer::InitFromObservation(const SideChannelObservation& observation, std::optional<double> yaw_rad) {
  ++revision_;
  const bool has_wifi = observation.wifi && !observation.wifi->Empty();
  if (!has_wifi && observation.magnetic.empty()) {
    InitUniform(yaw_rad);
    return false;
  }
  // Score every node (all nodes are "occupied" for this once).
  occupied_.resize(map_.NumNodes());
  std::iota(occupied_.begin(), occupied_.end(), 0u);
  for (uint32_t i = 0; i < map_.NumNodes(); ++i) node_slot_[i] = static_cast<int32_t>(i);
  ScoreOccupiedNodes(observation, /*wifi_from_global=*/false);
  std::vector<double> ll(map_.NumNodes());
  double best = -kInf;
  for (uint32_t i = 0; i < map_.NumNodes(); ++i) {
    ll[i] = -options_.temper * (occupied_wifi_[i] / options_.wifi_scale + occupied_mag_[i] / options_.magnetic_scale);
    best = std::max(best, ll[i]);
  }
  for (uint32_t i = 0; i < map_.NumNodes(); ++i) node_slot_[i] = -1;
  for (double& v : ll) v = std::exp(v - best);
  InitFromPrior(ll, yaw_rad);
  return true;
}

void Localizer::HandOver(Particle* p) {
  // Move to the neighbour closest to the pose while it is closer than the current node; bounded
  // so a long increment hops several nodes but never loops.
  for (int hop = 0; hop < 16; ++hop) {
    const HandoverNode& node = handover_nodes_[p->node];
    const float mx = static_cast<float>(p->mean.x()), my = static_cast<float>(p->mean.y());
    float best = mx * mx + my * my;
    if (best <= node.skip2) return;
    uint32_t best_node = p->node;
    for (uint32_t k = node.begin; k < node.end; ++k) {
      const HandoverNeighbour& nb = handover_neighbours_[k];
      const float ex = mx - nb.dx, ey = my - nb.dy;
      const float d = ex * ex + ey * ey;
      if (d < best) {
        best = d;
        best_node = nb.node;
      }
    }
    if (best_node == p->node) return;
    // Node frames share the map's axes: only the offset changes, the covariance does not.
    p->mean.head<2>() += map_.Position(p->node) - map_.Position(best_node);
    p->node = best_node;
    ++stats_.handovers;
  }
}

void MoveState(const Eigen::Vector3d& increment, const Eigen::Matrix3d& q, Eigen::Vector3d* mean,
               Eigen::Matrix3d* covariance) {
  // F = dx'/dx, G = dx'/d(increment).
  const double dx = increment.x(), dy = increment.y();
  const double c = std::cos(mean->z()), s = std::sin(mean->z());
  mean->x() += c * dx - s * dy;
  mean->y() += s * dx + c * dy;
  mean->z() = odometry::WrapAngleRad(mean->z() + increment.z());
  Eigen::Matrix3d f = Eigen::Matrix3d::Identity();
  f(0, 2) = -s * dx - c * dy;
  f(1, 2) = c * dx - s * dy;
  Eigen::Matrix3d g = Eigen::Matrix3d::Identity();
  g.topLeftCorner<2, 2>() << c, -s, s, c;
  *covariance = Symmetrise(f * *covariance * f.transpose() + g * q * g.transpose());
}

Eigen::Matrix3d MotionNoise(const odometry::MotionIncrement& increment, double min_yaw_process_sigma_rad) {
  Eigen::Matrix3d q = Symmetrise(increment.covariance);
  q(2, 2) += min_yaw_process_sigma_rad * min_yaw_process_sigma_rad;
  return q;
}

void Localizer::Predict(const odometry::MotionIncrement& increment) {
  ++revision_;
  if (!increment.delta_position_m.allFinite() || !std::isfinite(increment.delta_heading_rad) ||
      !increment.covariance.allFinite()) {
    throw std::invalid_argument("Predict: non-finite motion increment or covariance");
  }
  if (increment.heading_map_rad && std::isfinite(*increment.heading_map_rad)) {
    last_heading_rad_ = *increment.heading_map_rad;
  }
  ++stats_.predictions;
  const double dx = increment.delta_position_m.x(), dy = increment.delta_position_m.y();
  const Eigen::Matrix3d q = MotionNoise(increment, options_.min_yaw_process_sigma_rad);
  const double attach_var = options_.attach_sigma_m * options_.attach_sigma_m;
  const Eigen::Vector3d delta(dx, dy, increment.delta_heading_rad);
  for (Particle& p : particles_) {
    MoveState(delta, q, &p.mean, &p.covariance);
    HandOver(&p);
    // Map constraint: the paper's e^(-d) re-weighting by the distance to the node.
    const double d = p.mean.head<2>().norm();
    p.weight *= std::exp(-d / options_.distance_scale_m);
    // Node attachment: z = 0 (position of the node) observed with sigma attach; H = [I 0].
    if (options_.attach_sigma_m > 0.0) {
      const Eigen::Matrix2d s_mat = p.covariance.topLeftCorner<2, 2>() + attach_var * Eigen::Matrix2d::Identity();
      const Eigen::Matrix<double, 3, 2> k = p.covariance.leftCols<2>() * s_mat.inverse();
      const Eigen::Vector2d innovation = -p.mean.head<2>();
      p.mean += k * innovation;
      p.mean.z() = odometry::WrapAngleRad(p.mean.z());
      Eigen::Matrix<double, 2, 3> h = Eigen::Matrix<double, 2, 3>::Zero();
      h.leftCols<2>().setIdentity();
      p.covariance = Symmetrise((Eigen::Matrix3d::Identity() - k * h) * p.covariance);
    }
  }
  Normalise();
  if (NEff() < options_.resample_fraction * options_.num_particles) Resample();
}

void Localizer::ScoreOccupiedNodes(const SideChannelObservation& observation, bool wifi_from_global) {
  const bool has_wifi = observation.wifi && !observation.wifi->Empty();
  const bool has_mag = !observation.magnetic.empty();
  occupied_wifi_.assign(occupied_.size(), 0.0);
  occupied_mag_.assign(occupied_.size(), 0.0);
  // Nodes without a fingerprint (infinite divergence) take the worst finite divergence, or the
  // median one when neutral_missing_fingerprint (they neither win nor lose against the others).
  const bool neutral = options_.neutral_missing_fingerprint;
  auto fill_worst = [neutral](std::vector<double>* v) {
    double worst = -kInf;
    std::vector<double> finite;
    for (double x : *v) {
      if (!std::isfinite(x)) continue;
      worst = std::max(worst, x);
      if (neutral) finite.push_back(x);
    }
    double fill = std::isfinite(worst) ? worst : 0.0;
    if (neutral && !finite.empty()) {
      std::nth_element(finite.begin(), finite.begin() + static_cast<long>(finite.size() / 2), finite.end());
      fill = finite[finite.size() / 2];
    }
    for (double& x : *v) {
      if (!std::isfinite(x)) x = fill;
    }
  };
  if (has_wifi && wifi_from_global) {
    // Update scored every node for this scan through the index already (same divergence).
    for (size_t i = 0; i < occupied_.size(); ++i) {
      const uint32_t node = occupied_[i];
      const bool no_fingerprint = neutral && node_ap_offset_[node + 1] == node_ap_offset_[node];
      occupied_wifi_[i] = no_fingerprint ? kInf : global_wifi_[node];
    }
    fill_worst(&occupied_wifi_);
  } else if (has_wifi) {
    // D = sum over the union of APs of KL(query AP || node AP), one-sided APs against the "not
    // seen" Gaussian, divided by the union's size (wifi.h). Totals of the one-sided costs are
    // precomputed; each shared AP swaps its two one-sided terms for the two-sided one. The query's
    // APs are marked in a dense table over the map's APs, so each node costs one array read per
    // node AP.
    const auto& q = observation.wifi->aps;
    const double mm = options_.wifi.missing_rssi_dbm, mv = options_.wifi.missing_variance_db2;
    std::vector<uint32_t> marked;
    double query_missing = 0.0;
    for (const auto& ap : q) {
      const double miss = sidechannel::GaussianKl(ap.mean_dbm, ap.variance_db2, mm, mv);
      query_missing += miss;
      const auto it = std::lower_bound(ap_bssids_.begin(), ap_bssids_.end(), ap.bssid);
      if (it == ap_bssids_.end() || *it != ap.bssid) continue;
      const auto id = static_cast<uint32_t>(it - ap_bssids_.begin());
      query_of_ap_[id] = QueryAp{ap.mean_dbm, ap.variance_db2, std::log(ap.variance_db2), static_cast<float>(miss), 1.0f};
      marked.push_back(id);
    }
    for (size_t i = 0; i < occupied_.size(); ++i) {
      const uint32_t node = occupied_[i];
      double delta = 0.0;
      float shared = 0.0f;
      for (uint32_t k = node_ap_offset_[node]; k < node_ap_offset_[node + 1]; ++k) {
        const NodeAp& ap = node_aps_[k];
        const QueryAp& qa = query_of_ap_[ap.ap];
        const float d = qa.mean_dbm - ap.mean_dbm;
        const float kl = 0.5f * (ap.log_variance - qa.log_variance + (qa.variance_db2 + d * d) * ap.inverse_variance - 1.0f);
        delta += static_cast<double>(qa.shared * (kl - qa.missing_cost - ap.missing_cost));
        shared += qa.shared;
      }
      const double n_union = static_cast<double>(q.size() + (node_ap_offset_[node + 1] - node_ap_offset_[node])) - shared;
      // A node without APs has no WiFi fingerprint; under neutral_missing_fingerprint it is
      // scored as missing (filled below), not as a place where no AP is heard.
      const bool no_fingerprint = neutral && node_ap_offset_[node + 1] == node_ap_offset_[node];
      occupied_wifi_[i] = n_union > 0.0 && !no_fingerprint
                              ? (query_missing + node_missing_total_[node] + delta) / n_union
                              : kInf;
    }
    for (uint32_t id : marked) query_of_ap_[id] = QueryAp{};
    fill_worst(&occupied_wifi_);
  }
  if (has_mag) {
    segments_.resize(occupied_.size());
    segment_lengths_.resize(occupied_.size());
    for (size_t i = 0; i < occupied_.size(); ++i) {
      const std::vector<float>& seg = map_.Magnetic(occupied_[i]);
      segments_[i] = seg.data();
      segment_lengths_[i] = seg.size();
    }
    sidechannel::BandedDtwMany(observation.magnetic.data(), observation.magnetic.size(), segments_.data(),
                               segment_lengths_.data(), occupied_.size(), options_.magnetic_band, occupied_mag_.data());
    fill_worst(&occupied_mag_);
  }
}

void Localizer::Update(const SideChannelObservation& observation) {
  ++revision_;
  const bool has_wifi = observation.wifi && !observation.wifi->Empty();
  const bool has_mag = !observation.magnetic.empty();
  if (has_wifi && !AllFinite(*observation.wifi)) throw std::invalid_argument("Update: non-finite WiFi fingerprint");
  for (float m : observation.magnetic) {
    if (!std::isfinite(m)) throw std::invalid_argument("Update: non-finite magnetic segment");
  }
  if (!has_wifi && !has_mag) return;
  ++stats_.updates;
  // Unique nodes of the particles, in id order: the scorers then read the nodes' fingerprint
  // blocks in address order, which the hardware prefetcher follows (a spread filter touches
  // ~2,000 nodes' blocks per update, more than the caches hold).
  occupied_.clear();
  for (const Particle& p : particles_) {
    if (node_slot_[p.node] < 0) {
      node_slot_[p.node] = 0;
      occupied_.push_back(p.node);
    }
  }
  // Id order: a scan of the marks when the particles occupy many nodes (a spread filter: one
  // sequential pass instead of a sort), else a sort of the few.
  if (occupied_.size() * 16 >= map_.NumNodes()) {
    occupied_.clear();
    for (uint32_t n = 0; n < map_.NumNodes(); ++n) {
      if (node_slot_[n] >= 0) occupied_.push_back(n);
    }
  } else {
    std::sort(occupied_.begin(), occupied_.end());
  }
  for (size_t i = 0; i < occupied_.size(); ++i) node_slot_[occupied_[i]] = static_cast<int32_t>(i);
  // The recovery check scores the scan against every node (the inverted index touches only the
  // postings of the scan's APs); the particles' nodes then read their divergence from it instead
  // of being scored a second time.
  const bool check = has_wifi && options_.recovery.enabled && (wifi_checks_++ % options_.recovery.check_every) == 0;
  // A spread filter occupies so many nodes that the index is cheaper than scoring them one by one.
  bool global = check;
  if (has_wifi && !global) {
    size_t occupied_aps = 0;
    for (uint32_t n : occupied_) occupied_aps += node_ap_offset_[n + 1] - node_ap_offset_[n];
    global = wifi_index_.ScoreCost(*observation.wifi) < occupied_aps;
  }
  if (global) global_wifi_best_ = wifi_index_.Score(*observation.wifi, &global_wifi_);
  ScoreOccupiedNodes(observation, global);
  std::vector<double> wifi_ll(particles_.size());
  double max_ll = -kInf;
  std::vector<double> ll(particles_.size());
  for (size_t i = 0; i < particles_.size(); ++i) {
    const int32_t slot = node_slot_[particles_[i].node];
    wifi_ll[i] = -options_.temper * occupied_wifi_[slot] / options_.wifi_scale;
    ll[i] = wifi_ll[i] - options_.temper * occupied_mag_[slot] / options_.magnetic_scale;
    max_ll = std::max(max_ll, ll[i]);
  }
  for (uint32_t n : occupied_) node_slot_[n] = -1;
  for (size_t i = 0; i < particles_.size(); ++i) particles_[i].weight *= std::exp(ll[i] - max_ll);
  Normalise();
  update_n_eff_ = NEff();
  if (check) Recover(wifi_ll);
  if (NEff() < options_.resample_fraction * options_.num_particles) Resample();
}

void Localizer::Recover(const std::vector<double>& wifi_ll_of_particle) {
  // Weights here are the posterior ones; the gap uses them as the mixture over the particles.
  // (Posterior instead of prior weights makes the check slightly optimistic; documented trigger.)
  // global_wifi_ holds this scan's divergence of every node, global_wifi_best_ the smallest
  // (Update).
  const double best = global_wifi_best_;
  if (!std::isfinite(best)) return;
  const double best_ll = -options_.temper * best / options_.wifi_scale;
  double mix = 0.0;
  double max_ll = -kInf;
  for (double l : wifi_ll_of_particle) max_ll = std::max(max_ll, l);
  for (size_t i = 0; i < particles_.size(); ++i) mix += particles_[i].weight * std::exp(wifi_ll_of_particle[i] - max_ll);
  const double mixture_ll = max_ll + std::log(std::max(mix, 1e-300));
  const double gap = mixture_ll - best_ll;
  const double a = options_.recovery.smoothing;
  gap_average_ = have_gap_ ? (1.0 - a) * gap_average_ + a * gap : gap;
  have_gap_ = true;
  if (gap_average_ >= -options_.recovery.collapse_gap) return;
  ++stats_.recoveries;
  // Re-inject at the best nodes of this scan (ties broken by node id), drawn by their tempered
  // likelihood. Only nodes within kInjectMargin nats (tempered) of the best are sorted: when at
  // least `top` of them are, the best `top` are the same as in a sort of the whole map (a 10^5-
  // node map would otherwise be sorted at every re-injection); else the whole map is sorted.
  constexpr double kInjectMargin = 30.0;  // e^-30: weight no draw can pick in practice
  const double cutoff = best + kInjectMargin * options_.wifi_scale / options_.temper;
  const size_t top = std::min(global_wifi_.size(), static_cast<size_t>(options_.recovery.inject_top_nodes));
  std::vector<uint32_t>& order = inject_candidates_;
  order.clear();
  for (size_t i = 0; i < global_wifi_.size(); ++i)
    if (global_wifi_[i] <= cutoff) order.push_back(static_cast<uint32_t>(i));
  if (order.size() < top) {
    order.resize(global_wifi_.size());
    std::iota(order.begin(), order.end(), 0u);
  }
  std::partial_sort(order.begin(), order.begin() + static_cast<long>(top), order.end(), [&](uint32_t x, uint32_t y) {
    return global_wifi_[x] < global_wifi_[y] || (global_wifi_[x] == global_wifi_[y] && x < y);
  });
  std::vector<double> w(top);
  for (size_t i = 0; i < top; ++i) w[i] = std::exp(-options_.temper * (global_wifi_[order[i]] - best) / options_.wifi_scale);
  std::discrete_distribution<size_t> pick(w.begin(), w.end());
  const size_t n_inject = std::max<size_t>(1, static_cast<size_t>(options_.recovery.inject_fraction * particles_.size()));
  // Replace random particles (their weights are set to the average so the newcomers count).
  std::vector<size_t> idx(particles_.size());
  std::iota(idx.begin(), idx.end(), size_t{0});
  std::shuffle(idx.begin(), idx.end(), rng_);
  const double w_new = 1.0 / static_cast<double>(particles_.size());
  for (size_t i = 0; i < n_inject && i < idx.size(); ++i) {
    Particle p = NewParticle(order[pick(rng_)], last_heading_rad_);
    p.weight = w_new;
    particles_[idx[i]] = p;
  }
  Normalise();
  have_gap_ = false;
  gap_average_ = 0.0;
}

void Localizer::Normalise() {
  double sum = 0.0;
  for (const Particle& p : particles_) sum += p.weight;
  if (!(sum > 0.0) || !std::isfinite(sum)) {
    // Every weight underflowed: restart from equal weights (the particles keep their poses).
    for (Particle& p : particles_) p.weight = 1.0 / particles_.size();
    return;
  }
  for (Particle& p : particles_) p.weight /= sum;
}

double Localizer::NEff() const {
  double s = 0.0;
  for (const Particle& p : particles_) s += p.weight * p.weight;
  return s > 0.0 ? 1.0 / s : 0.0;
}

void Localizer::Resample() {
  ++stats_.resamplings;
  const size_t n = particles_.size();
  std::uniform_real_distribution<double> u01(0.0, 1.0 / n);
  std::normal_distribution<double> normal(0.0, 1.0);
  // The copies go to a kept buffer (2,000 particles are ~200 KB: a fresh vector each time would
  // be a fresh mmap and its page faults).
  std::vector<Particle>& out = resampled_;
  out.clear();
  out.reserve(n);
  double r = u01(rng_), c = particles_[0].weight;
  size_t i = 0;
  size_t last = n;  // index of the previous copy's source
  // Copies of one source are consecutive: its covariance's Cholesky factor is computed once.
  size_t factor_source = n;
  bool factor_ok = false;
  Eigen::Matrix3d l;
  for (size_t m = 0; m < n; ++m) {
    const double target = r + static_cast<double>(m) / n;
    while (target > c && i + 1 < n) c += particles_[++i].weight;
    Particle p = particles_[i];
    p.weight = 1.0 / n;
    if (i == last && options_.jitter_scale > 0.0) {
      // A second (third, ...) copy: draw from the EKF covariance.
      if (factor_source != i) {
        const Eigen::LLT<Eigen::Matrix3d> llt(p.covariance);
        factor_ok = llt.info() == Eigen::Success;
        if (factor_ok) l = llt.matrixL();
        factor_source = i;
      }
      if (factor_ok) {
        const Eigen::Vector3d z(normal(rng_), normal(rng_), normal(rng_));
        p.mean += options_.jitter_scale * (l * z);
        p.mean.z() = odometry::WrapAngleRad(p.mean.z());
        HandOver(&p);
      }
    }
    last = i;
    out.push_back(p);
  }
  particles_.swap(out);
}

bool Localizer::ShouldPropose() const { return update_n_eff_ > options_.tau_eff * options_.num_particles; }

std::vector<NodeBelief> Localizer::Propose(size_t k) const {
  if (!ShouldPropose()) return {};
  return Estimate(k).top_nodes;
}

bool Localizer::ApplyFix(uint32_t node, const odometry::Pose2& node_from_device, const Eigen::Matrix3d& covariance) {
  ++revision_;
  if (node >= map_.NumNodes()) throw std::invalid_argument("ApplyFix: node id out of range");
  if (!node_from_device.position_m.allFinite() || !std::isfinite(node_from_device.yaw_rad) || !covariance.allFinite()) {
    throw std::invalid_argument("ApplyFix: non-finite pose or covariance");
  }
  const Eigen::Matrix3d r = Symmetrise(covariance);
  if (Eigen::LLT<Eigen::Matrix3d>(r).info() != Eigen::Success) {
    throw std::invalid_argument("ApplyFix: covariance is not positive definite");
  }
  const Eigen::Vector3d z(node_from_device.position_m.x(), node_from_device.position_m.y(), node_from_device.yaw_rad);
  bool any = false;
  for (Particle& p : particles_) {
    if (p.node != node) continue;
    any = true;
    // z = x + v, H = I: K = P (P + R)^-1, innovation with a wrapped yaw.
    const Eigen::Matrix3d s = p.covariance + r;
    const Eigen::Matrix3d s_inv = s.inverse();
    Eigen::Vector3d innovation = z - p.mean;
    innovation.z() = odometry::WrapAngleRad(innovation.z());
    const Eigen::Matrix3d k = p.covariance * s_inv;
    p.mean += k * innovation;
    p.mean.z() = odometry::WrapAngleRad(p.mean.z());
    p.covariance = Symmetrise((Eigen::Matrix3d::Identity() - k) * p.covariance);
    // The fix's likelihood N(innovation; 0, S) reweights the node's particles.
    p.weight *= std::exp(-0.5 * innovation.dot(s_inv * innovation)) / std::sqrt(std::max(s.determinant(), 1e-300));
  }
  if (!any) return false;
  ++stats_.fixes;
  // Particles of other nodes are unchanged; renormalise over all.
  Normalise();
  for (Particle& p : particles_) {
    if (p.node == node) HandOver(&p);
  }
  return true;
}

LocalizerEstimate Localizer::Estimate(size_t top_k) const {
  LocalizerEstimate e;
  double sc = 0.0, ss = 0.0, dist = 0.0;
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const Particle& p : particles_) {
    mean += p.weight * (map_.Position(p.node) + p.mean.head<2>());
    sc += p.weight * std::cos(p.mean.z());
    ss += p.weight * std::sin(p.mean.z());
    dist += p.weight * p.mean.head<2>().norm();
  }
  e.position_m = mean;
  e.yaw_rad = std::atan2(ss, sc);
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const Particle& p : particles_) {
    Eigen::Vector3d d;
    d.head<2>() = map_.Position(p.node) + p.mean.head<2>() - mean;
    d.z() = odometry::WrapAngleRad(p.mean.z() - e.yaw_rad);
    cov += p.weight * (p.covariance + d * d.transpose());
  }
  e.covariance = cov;
  e.n_eff = NEff();
  e.mean_node_distance_m = dist;
  // Node belief: weight per node, then smoothed over each node's neighbours (NodeBelief).
  // Dense per-node scratch (a hash map cost ~25,000 lookups for a spread filter); every touched
  // entry is reset before returning, so the buffers stay zero between calls. thread_local keeps
  // the const Estimate safe to call from several threads.
  thread_local std::vector<double> own;
  thread_local std::vector<uint8_t> seen;
  own.resize(map_.NumNodes(), 0.0);
  seen.resize(map_.NumNodes(), 0);
  std::vector<uint32_t> occupied;
  occupied.reserve(particles_.size());
  for (const Particle& p : particles_) {
    own[p.node] += p.weight;
    if (!seen[p.node]) {
      seen[p.node] = 1;
      occupied.push_back(p.node);
    }
  }
  std::vector<NodeBelief> nodes;
  nodes.reserve(occupied.size());
  for (uint32_t n : occupied) {
    double mass = own[n];
    for (uint32_t m : map_.Neighbours(n)) {
      if (seen[m]) mass += own[m];
    }
    nodes.push_back({n, mass});
  }
  for (uint32_t n : occupied) {
    own[n] = 0.0;
    seen[n] = 0;
  }
  // Greedy picks in belief order. Only the head of the order is sorted at first (the picks
  // rarely reach past it); the rest is sorted only when they do, so the picks are those of a
  // full sort.
  const auto higher = [](const NodeBelief& a, const NodeBelief& b) {
    return a.probability > b.probability || (a.probability == b.probability && a.node < b.node);
  };
  const size_t head = std::min(nodes.size(), std::max<size_t>(64, 16 * top_k));
  std::partial_sort(nodes.begin(), nodes.begin() + static_cast<long>(head), nodes.end(), higher);
  std::vector<NodeBelief> picked;
  const double sep2 = options_.proposal_separation_m * options_.proposal_separation_m;
  for (size_t i = 0; i < nodes.size() && picked.size() < top_k; ++i) {
    if (i == head) std::sort(nodes.begin() + static_cast<long>(head), nodes.end(), higher);
    const NodeBelief& b = nodes[i];
    bool clear = true;
    for (const NodeBelief& q : picked) clear &= (map_.Position(q.node) - map_.Position(b.node)).squaredNorm() >= sep2;
    if (clear) picked.push_back(b);
  }
  nodes = std::move(picked);
  e.top_nodes = std::move(nodes);
  // Status from the position spread (largest axis), N_eff, distance to the map, recovery state.
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(cov.topLeftCorner<2, 2>());
  const double sigma = std::sqrt(std::max(0.0, eig.eigenvalues().maxCoeff()));
  const bool collapsing = have_gap_ && gap_average_ < -options_.recovery.collapse_gap;
  if (collapsing || sigma > options_.coarse_sigma_m) {
    e.status = LocalizerStatus::kLost;
  } else if (sigma <= options_.localised_sigma_m && e.n_eff > options_.tau_eff * options_.num_particles &&
             dist <= options_.off_map_distance_m) {
    e.status = LocalizerStatus::kLocalised;
  } else {
    e.status = LocalizerStatus::kCoarse;
  }
  return e;
}

}  // namespace emloc::localizer
