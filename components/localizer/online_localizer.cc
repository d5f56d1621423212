#include "emloc/localizer/online_localizer.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

namespace emloc::localizer {

namespace {

constexpr double kNsPerS = 1e9;

bool Refuse(std::string* why, const std::string& text) {
  if (why) *why = text;
  return false;
}

}  // namespace

bool OnlineLocalizerOptions::Check(std::string* error) const {
  std::string sub;
  if (!filter.Check(&sub)) return Refuse(error, "filter: " + sub);
  if (!wifi.Check(&sub)) return Refuse(error, "wifi: " + sub);
  if (!magnetic.Check(&sub)) return Refuse(error, "magnetic: " + sub);
  if (!(std::isfinite(max_scan_wait_s) && max_scan_wait_s >= 0.0)) return Refuse(error, "max_scan_wait_s must be >= 0");
  if (!(std::isfinite(fix_valid_s) && fix_valid_s >= 0.0)) return Refuse(error, "fix_valid_s must be >= 0");
  if (!(std::isfinite(max_fix_delay_s) && max_fix_delay_s >= 0.0)) return Refuse(error, "max_fix_delay_s must be >= 0");
  if (!(std::isfinite(coarse_sigma_floor_m) && coarse_sigma_floor_m >= 0.0)) {
    return Refuse(error, "coarse_sigma_floor_m must be >= 0");
  }
  if (max_scan_readings < 1) return Refuse(error, "max_scan_readings must be >= 1");
  if (max_pending < 1) return Refuse(error, "max_pending must be >= 1");
  if (error) error->clear();
  return true;
}

const char* DeviceStatusName(DeviceStatus status) {
  switch (status) {
    case DeviceStatus::kLost: return "lost";
    case DeviceStatus::kCoarse: return "coarse";
    case DeviceStatus::kLocalized: return "localized";
  }
  return "?";
}

OnlineLocalizer::OnlineLocalizer(const LocalizerMap& map, const OnlineLocalizerOptions& options)
    : map_(map), options_(options), filter_(map, options.filter) {
  std::string error;
  if (!options_.Check(&error)) throw std::invalid_argument("OnlineLocalizerOptions: " + error);
}

bool OnlineLocalizer::Accept(int64_t stamp_ns, std::string* why) {
  if (stamp_ns <= 0) {
    ++stats_.rejected;
    return Refuse(why, "stamp " + std::to_string(stamp_ns) + " ns is not positive");
  }
  const auto wait_ns = static_cast<int64_t>(options_.max_scan_wait_s * kNsPerS);
  if (newest_ns_ > 0 && stamp_ns < newest_ns_ - wait_ns) {
    ++stats_.rejected;
    return Refuse(why, "stamp " + std::to_string((newest_ns_ - stamp_ns) / 1000000) + " ms older than the newest input");
  }
  return true;
}

bool OnlineLocalizer::AddMotion(const odometry::MotionIncrement& increment, std::string* why) {
  if (!increment.delta_position_m.allFinite() || !std::isfinite(increment.delta_heading_rad) ||
      !increment.covariance.allFinite() || (increment.heading_map_rad && !std::isfinite(*increment.heading_map_rad))) {
    ++stats_.rejected;
    return Refuse(why, "motion increment with non-finite values");
  }
  if (!Accept(increment.stamp_ns, why)) return false;
  if (!walk_t_.empty() && increment.stamp_ns < walk_t_.back()) {
    ++stats_.rejected;
    return Refuse(why, "motion increment older than the previous one");
  }
  ++stats_.motions;
  walk_t_.push_back(increment.stamp_ns);
  walk_d_.push_back((walk_d_.empty() ? 0.0 : walk_d_.back()) + increment.delta_position_m.norm());
  Pending p;
  p.stamp_ns = increment.stamp_ns;
  p.increment = increment;
  Enqueue(std::move(p));
  return true;
}

bool OnlineLocalizer::AddWifiScan(const core::WifiScan& scan, std::string* why) {
  if (scan.observations.empty()) {
    ++stats_.rejected;
    return Refuse(why, "WiFi scan without readings");
  }
  if (scan.observations.size() > options_.max_scan_readings) {
    ++stats_.rejected;
    return Refuse(why, "WiFi scan with " + std::to_string(scan.observations.size()) + " readings (at most " +
                           std::to_string(options_.max_scan_readings) + ")");
  }
  for (const auto& o : scan.observations) {
    if (!std::isfinite(o.rssi_dbm)) {
      ++stats_.rejected;
      return Refuse(why, "WiFi scan with a non-finite RSSI");
    }
  }
  if (!Accept(scan.stamp_ns, why)) return false;
  ++stats_.scans;
  Pending p;
  p.stamp_ns = scan.stamp_ns;
  p.is_scan = true;
  p.wifi = sidechannel::BuildWifiFingerprint({scan}, scan.stamp_ns, scan.stamp_ns, options_.wifi);
  Enqueue(std::move(p));
  return true;
}

bool OnlineLocalizer::AddScanWithoutWifi(int64_t stamp_ns, std::string* why) {
  if (!Accept(stamp_ns, why)) return false;
  ++stats_.scans;
  Pending p;
  p.stamp_ns = stamp_ns;
  p.is_scan = true;
  Enqueue(std::move(p));
  return true;
}

bool OnlineLocalizer::AddMagnetic(const core::MagneticSample& sample, std::string* why) {
  if (!sample.field_ut.allFinite()) {
    ++stats_.rejected;
    return Refuse(why, "magnetometer sample with non-finite values");
  }
  if (!Accept(sample.stamp_ns, why)) return false;
  ++stats_.magnetic;
  const auto magnitude = static_cast<float>(sample.field_ut.norm());
  const auto at = std::upper_bound(unplaced_.begin(), unplaced_.end(), sample.stamp_ns,
                                   [](int64_t s, const auto& u) { return s < u.first; });
  unplaced_.insert(at, {sample.stamp_ns, magnitude});
  newest_ns_ = std::max(newest_ns_, sample.stamp_ns);
  Release(false);
  return true;
}

bool OnlineLocalizer::AddFix(int64_t stamp_ns, uint32_t node, const PlanarFix& fix, std::string* why) {
  if (node >= map_.NumNodes()) {
    ++stats_.rejected;
    return Refuse(why, "fix at node " + std::to_string(node) + " (the map has " + std::to_string(map_.NumNodes()) + ")");
  }
  if (!fix.node_from_device.position_m.allFinite() || !std::isfinite(fix.node_from_device.yaw_rad) ||
      !fix.covariance.allFinite()) {
    ++stats_.rejected;
    return Refuse(why, "fix with non-finite values");
  }
  if (!started_) {
    ++stats_.rejected;
    return Refuse(why, "fix before the filter started");
  }
  if (double(applied_stamp_ns_ - stamp_ns) > options_.max_fix_delay_s * kNsPerS) {
    ++stats_.rejected;
    char text[160];
    std::snprintf(text, sizeof(text), "fix %.1f s older than the newest applied input (max_fix_delay_s %.1f)",
                  double(applied_stamp_ns_ - stamp_ns) / kNsPerS, options_.max_fix_delay_s);
    return Refuse(why, text);
  }
  // Carry the fix (node frame = map axes) over the motion applied after its image.
  Eigen::Vector3d state(fix.node_from_device.position_m.x(), fix.node_from_device.position_m.y(),
                        fix.node_from_device.yaw_rad);
  Eigen::Matrix3d covariance = fix.covariance;  // MoveState and ApplyFix symmetrise it
  size_t carried = 0;
  for (const odometry::MotionIncrement& inc : applied_motion_) {
    if (inc.stamp_ns <= stamp_ns) continue;
    double share = 1.0;
    if (inc.prev_stamp_ns > 0 && inc.prev_stamp_ns < stamp_ns && inc.stamp_ns > inc.prev_stamp_ns) {
      share = double(inc.stamp_ns - stamp_ns) / double(inc.stamp_ns - inc.prev_stamp_ns);
    }
    MoveState(share * Eigen::Vector3d(inc.delta_position_m.x(), inc.delta_position_m.y(), inc.delta_heading_rad),
              share * MotionNoise(inc, options_.filter.min_yaw_process_sigma_rad), &state, &covariance);
    ++carried;
  }
  // The first with particles, nearest first, among the node nearest the carried pose, the given
  // node and their neighbours, takes the fix.
  const Eigen::Vector2d at = map_.Position(node) + state.head<2>();
  std::vector<std::pair<double, uint32_t>> candidates;
  for (const uint32_t around : {map_.NearestNode(at), node}) {
    candidates.emplace_back((map_.Position(around) - at).norm(), around);
    for (uint32_t n : map_.Neighbours(around)) candidates.emplace_back((map_.Position(n) - at).norm(), n);
  }
  std::sort(candidates.begin(), candidates.end());
  candidates.erase(std::unique(candidates.begin(), candidates.end()), candidates.end());
  std::optional<uint32_t> applied;
  try {
    for (const auto& [distance, n] : candidates) {
      odometry::Pose2 pose;
      pose.position_m = at - map_.Position(n);
      pose.yaw_rad = state.z();
      if (filter_.ApplyFix(n, pose, covariance)) {
        applied = n;
        break;
      }
    }
  } catch (const std::invalid_argument& e) {
    ++stats_.rejected;
    return Refuse(why, std::string("fix refused by the filter: ") + e.what());
  }
  if (!applied) {
    ++stats_.fixes_without_particles;
    return Refuse(why, "no particle at node " + std::to_string(node) + " or its neighbours");
  }
  ++stats_.fixes_applied;
  stats_.fix_motions_carried = carried;
  stats_.last_fix_node = *applied;
  last_fix_ns_ = std::max(last_fix_ns_.value_or(stamp_ns), stamp_ns);
  return true;
}

void OnlineLocalizer::Flush() { Release(true); }

LocalizerEstimate OnlineLocalizer::Estimate(size_t top_k) const {
  if (!cache_revision_ || *cache_revision_ != filter_.revision() || top_k > cache_top_k_) {
    cache_top_k_ = std::max(top_k, kCachedTopK);
    cache_ = filter_.Estimate(cache_top_k_);
    cache_revision_ = filter_.revision();
  }
  LocalizerEstimate e = cache_;
  if (e.top_nodes.size() > top_k) e.top_nodes.resize(top_k);
  return e;
}

std::vector<NodeBelief> OnlineLocalizer::Propose(size_t k) const {
  if (!started_ || !filter_.ShouldPropose()) return {};
  return Estimate(k).top_nodes;
}

bool OnlineLocalizer::FixValid(int64_t now_ns) const {
  return last_fix_ns_ && double(now_ns - *last_fix_ns_) <= options_.fix_valid_s * kNsPerS;
}

Eigen::Matrix3d OnlineLocalizer::PositionCovariance(const LocalizerEstimate& estimate, int64_t now_ns) const {
  Eigen::Matrix3d c = estimate.covariance;
  if (!FixValid(now_ns)) {
    const double floor2 = options_.coarse_sigma_floor_m * options_.coarse_sigma_floor_m;
    c(0, 0) += floor2;
    c(1, 1) += floor2;
  }
  return c;
}

DeviceStatus OnlineLocalizer::Status(int64_t now_ns) const {
  if (FixValid(now_ns)) return DeviceStatus::kLocalized;
  if (!started_) return DeviceStatus::kLost;
  if (Estimate(1).status == LocalizerStatus::kLost) return DeviceStatus::kLost;
  return DeviceStatus::kCoarse;
}

void OnlineLocalizer::Enqueue(Pending p) {
  newest_ns_ = std::max(newest_ns_, p.stamp_ns);
  // Stamp order; at equal stamps motion first (the offline replay's order).
  auto key = [](const Pending& x) { return std::make_pair(x.stamp_ns, x.is_scan ? 1 : 0); };
  const auto at = std::upper_bound(pending_.begin(), pending_.end(), p,
                                   [&](const Pending& a, const Pending& b) { return key(a) < key(b); });
  pending_.insert(at, std::move(p));
  Release(false);
}

double OnlineLocalizer::WalkedAt(int64_t stamp_ns) const {
  if (walk_t_.empty() || stamp_ns <= walk_t_.front()) return 0.0;
  if (stamp_ns >= walk_t_.back()) return walk_d_.back();
  const size_t i = static_cast<size_t>(std::upper_bound(walk_t_.begin(), walk_t_.end(), stamp_ns) - walk_t_.begin());
  const double f = double(stamp_ns - walk_t_[i - 1]) / double(std::max<int64_t>(1, walk_t_[i] - walk_t_[i - 1]));
  return walk_d_[i - 1] + f * (walk_d_[i] - walk_d_[i - 1]);
}

void OnlineLocalizer::PlaceMagnetic() {
  // A sample's walked distance is final once an increment at or after its stamp is known.
  size_t n = 0;
  while (n < unplaced_.size() && !walk_t_.empty() && unplaced_[n].first <= walk_t_.back()) ++n;
  for (size_t i = 0; i < n; ++i) {
    const double axis = WalkedAt(unplaced_[i].first);
    const auto at = std::upper_bound(track_.axis.begin(), track_.axis.end(), axis);
    const auto offset = at - track_.axis.begin();
    track_.axis.insert(at, axis);
    track_.magnitude_ut.insert(track_.magnitude_ut.begin() + offset, unplaced_[i].second);
  }
  unplaced_.erase(unplaced_.begin(), unplaced_.begin() + static_cast<long>(n));
}

void OnlineLocalizer::Release(bool flush) {
  PlaceMagnetic();
  if (flush) {
    // Nothing more will come: the rest take the newest walked distance.
    for (const auto& [stamp, magnitude] : unplaced_) {
      track_.axis.push_back(WalkedAt(stamp));
      track_.magnitude_ut.push_back(magnitude);
    }
    unplaced_.clear();
  }
  const auto wait_ns = static_cast<int64_t>(options_.max_scan_wait_s * kNsPerS);
  const double half_spacing = 0.5 * options_.magnetic.spacing;
  while (!pending_.empty()) {
    const Pending& head = pending_.front();
    if (head.is_scan && !flush && options_.use_magnetic && pending_.size() <= options_.max_pending) {
      const bool passed = !walk_d_.empty() && walk_d_.back() > WalkedAt(head.stamp_ns) + half_spacing;
      const bool waited = newest_ns_ - head.stamp_ns > wait_ns;
      if (!passed && !waited) break;
    }
    const Pending p = std::move(pending_.front());
    pending_.pop_front();
    Apply(p);
  }
  if (options_.trim_history) TrimHistory();
}

void OnlineLocalizer::TrimHistory() {
  // WalkedAt is asked only for stamps of queued inputs and of inputs still to come, which Accept
  // takes no older than max_scan_wait_s before the newest; a scan's segment reaches back one
  // segment length (and half a spacing for the box filter) from the distance walked at its stamp.
  // One entry below each bound stays, so every interpolation and nearest-sample lookup, and the
  // segment's clip at the track's start, read what they read with the whole history.
  if (walk_t_.empty()) return;
  int64_t oldest_ns = newest_ns_ - static_cast<int64_t>(options_.max_scan_wait_s * kNsPerS);
  if (!pending_.empty()) oldest_ns = std::min(oldest_ns, pending_.front().stamp_ns);
  if (!unplaced_.empty()) oldest_ns = std::min(oldest_ns, unplaced_.front().first);
  // Erased in batches of at least half the history: amortised constant time per input.
  const auto worth_erasing = [](size_t n, size_t size) { return n >= 1024 && 2 * n >= size; };
  if (!track_.axis.empty()) {
    const double oldest_axis = WalkedAt(oldest_ns) - options_.magnetic.length - options_.magnetic.spacing;
    const auto below = std::lower_bound(track_.axis.begin(), track_.axis.end(), oldest_axis);
    const size_t n = below == track_.axis.begin() ? 0 : static_cast<size_t>(below - track_.axis.begin()) - 1;
    if (worth_erasing(n, track_.axis.size())) {
      track_.axis.erase(track_.axis.begin(), track_.axis.begin() + static_cast<long>(n));
      track_.magnitude_ut.erase(track_.magnitude_ut.begin(), track_.magnitude_ut.begin() + static_cast<long>(n));
    }
  }
  const auto below = std::lower_bound(walk_t_.begin(), walk_t_.end(), oldest_ns);
  const size_t n = below == walk_t_.begin() ? 0 : static_cast<size_t>(below - walk_t_.begin()) - 1;
  if (worth_erasing(n, walk_t_.size())) {
    walk_t_.erase(walk_t_.begin(), walk_t_.begin() + static_cast<long>(n));
    walk_d_.erase(walk_d_.begin(), walk_d_.begin() + static_cast<long>(n));
  }
}

void OnlineLocalizer::Apply(const Pending& p) {
  applied_stamp_ns_ = std::max(applied_stamp_ns_, p.stamp_ns);
  if (!p.is_scan) {
    if (p.increment.heading_map_rad) heading_rad_ = p.increment.heading_map_rad;
    if (started_) {
      filter_.Predict(p.increment);
      applied_motion_.push_back(p.increment);
      const int64_t keep_ns = static_cast<int64_t>(options_.max_fix_delay_s * kNsPerS);
      while (!applied_motion_.empty() && applied_motion_.front().stamp_ns < applied_stamp_ns_ - keep_ns) {
        applied_motion_.pop_front();
      }
    }
    return;
  }
  SideChannelObservation obs;
  obs.stamp_ns = p.stamp_ns;
  obs.wifi = p.wifi;
  if (options_.use_magnetic && !track_.axis.empty()) {
    obs.magnetic = sidechannel::ExtractMagneticSegment(track_, WalkedAt(p.stamp_ns), options_.magnetic);
  }
  if (!started_) {
    if (!filter_.InitFromObservation(obs, heading_rad_)) return;
    started_ = true;
  } else {
    filter_.Update(obs);
  }
  ++stats_.observations;
  if (hook_) hook_(obs, filter_);
}

void OnlineLocalizer::Seed(std::vector<Particle> particles, int64_t applied_stamp_ns,
                           std::optional<int64_t> last_fix_ns) {
  filter_.SetParticles(std::move(particles));
  started_ = true;
  applied_stamp_ns_ = std::max(applied_stamp_ns_, applied_stamp_ns);
  last_fix_ns_ = last_fix_ns;
}

}  // namespace emloc::localizer
