#include "emloc/mapping/session_fingerprints.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <stdexcept>
#include <unordered_map>
#include <unordered_set>
#include <utility>

#include <Eigen/Geometry>

namespace emloc::mapping {

namespace {

bool Fail(std::string* error, const std::string& what) {
  if (error) *error = what;
  return false;
}

// A frame of the trajectory, sorted by stamp.
struct TrajectoryFrame {
  uint32_t node_id = 0;
  int64_t stamp_ns = 0;
  Eigen::Vector3d centre_in_world = Eigen::Vector3d::Zero();
  Eigen::Vector2d position_m = Eigen::Vector2d::Zero();  // floor
  double distance_m = 0.0;                               // along the walk
  size_t stretch = 0;  // index of the registered stretch (frames between holes) it belongs to
  // The hole to the next frame bridged along the odometry (file comment, step 2): floor position
  // = position_m + bridge_rotation_scale * (odometry(t) - bridge_origin).
  bool bridged = false;
  Eigen::Matrix2d bridge_rotation_scale = Eigen::Matrix2d::Identity();
  Eigen::Vector2d bridge_origin = Eigen::Vector2d::Zero();
  double bridge_scale = 1.0;
  double bridge_length_origin = 0.0;  // the odometry's path length at this frame
};

// The session's wheel odometry as a 2D path over time (positions in its own frame), for bridging
// holes; empty when the trace has none or its stamps do not strictly increase.
class OdometryPath {
 public:
  explicit OdometryPath(const std::vector<core::OdometrySample>& odometry) {
    for (const core::OdometrySample& o : odometry) {
      if (!o.position_m.allFinite() || (!stamps_.empty() && o.stamp_ns <= stamps_.back())) {
        stamps_.clear();
        return;
      }
      length_.push_back(positions_.empty() ? 0.0 : length_.back() + (o.position_m - positions_.back()).norm());
      stamps_.push_back(o.stamp_ns);
      positions_.push_back(o.position_m);
    }
  }
  bool Covers(int64_t a, int64_t b) const { return !stamps_.empty() && a >= stamps_.front() && b <= stamps_.back(); }
  // Linear between samples; `t` within the path's span.
  Eigen::Vector2d PositionAt(int64_t t) const { return Lerp(t, positions_); }
  double LengthAt(int64_t t) const { return Lerp(t, length_); }

 private:
  template <typename T>
  T Lerp(int64_t t, const std::vector<T>& values) const {
    const auto it = std::lower_bound(stamps_.begin(), stamps_.end(), t);
    const size_t j = static_cast<size_t>(it - stamps_.begin());
    if (j == 0 || (j < stamps_.size() && stamps_[j] == t)) return values[std::min(j, values.size() - 1)];
    if (j >= stamps_.size()) return values.back();
    const double u = static_cast<double>(t - stamps_[j - 1]) / static_cast<double>(stamps_[j] - stamps_[j - 1]);
    return values[j - 1] + u * (values[j] - values[j - 1]);
  }
  std::vector<int64_t> stamps_;
  std::vector<Eigen::Vector2d> positions_;
  std::vector<double> length_;
};

// The frames sorted by stamp with their centres; nullopt with *error for bad data.
std::optional<std::vector<TrajectoryFrame>> SortedFrames(const core::Map& map, const std::vector<NodeStamp>& frames,
                                                         std::string* error) {
  if (frames.empty()) {
    Fail(error, "no registered frames given");
    return std::nullopt;
  }
  std::unordered_map<uint32_t, const core::Node*> node_of_id;
  for (const core::Node& n : map.nodes) node_of_id.emplace(n.node_id, &n);
  std::unordered_set<uint32_t> seen;
  std::vector<TrajectoryFrame> out;
  out.reserve(frames.size());
  for (const NodeStamp& f : frames) {
    const std::string name = "node " + std::to_string(f.node_id);
    const auto it = node_of_id.find(f.node_id);
    if (it == node_of_id.end()) {
      Fail(error, name + ": not in the map");
      return std::nullopt;
    }
    if (!seen.insert(f.node_id).second) {
      Fail(error, name + ": given twice");
      return std::nullopt;
    }
    if (f.stamp_ns <= 0) {
      Fail(error, name + ": no stamp (" + std::to_string(f.stamp_ns) + ")");
      return std::nullopt;
    }
    if (!it->second->world_from_camera.AllFinite()) {
      Fail(error, name + ": pose is not finite (NaN or Inf)");
      return std::nullopt;
    }
    TrajectoryFrame t;
    t.node_id = f.node_id;
    t.stamp_ns = f.stamp_ns;
    t.centre_in_world = it->second->world_from_camera.translation;
    out.push_back(t);
  }
  std::sort(out.begin(), out.end(),
            [](const TrajectoryFrame& a, const TrajectoryFrame& b) { return a.stamp_ns < b.stamp_ns; });
  for (size_t i = 1; i < out.size(); ++i) {
    if (out[i].stamp_ns == out[i - 1].stamp_ns) {
      Fail(error, "nodes " + std::to_string(out[i - 1].node_id) + " and " + std::to_string(out[i].node_id) +
                      ": the same stamp " + std::to_string(out[i].stamp_ns));
      return std::nullopt;
    }
  }
  return out;
}

bool FrameIsFinite(const core::HorizontalFrame& frame) {
  return frame.floor_from_world_rotation.allFinite() && frame.origin_in_world.allFinite() &&
         std::isfinite(frame.metres_per_unit) && frame.metres_per_unit > 0.0;
}

template <typename T, typename Stamp>
bool StrictlyIncreasing(const std::vector<T>& items, Stamp stamp, const char* what, std::string* error) {
  for (size_t k = 1; k < items.size(); ++k) {
    if (stamp(items[k]) <= stamp(items[k - 1])) {
      return Fail(error, std::string(what) + " " + std::to_string(k) + ": stamp " + std::to_string(stamp(items[k])) +
                             (stamp(items[k]) == stamp(items[k - 1]) ? " repeats the previous one"
                                                                      : " is before the previous one"));
    }
  }
  return true;
}

// A walker's dead-reckoned track: the cumulative PDR step displacements at the steps' stamps, as
// odometry samples (the PDR's own frame; a hole's end fit takes its offset, rotation and scale out).
std::vector<core::OdometrySample> PdrTrack(const core::SensorTrace& trace, const odometry::PdrOptions& pdr) {
  std::vector<core::OdometrySample> track;
  Eigen::Vector2d position = Eigen::Vector2d::Zero();
  for (const odometry::PdrStep& step : odometry::RunPdr(trace, pdr)) {
    position += step.displacement_map_m;
    core::OdometrySample o;
    o.stamp_ns = step.increment.stamp_ns;
    o.position_m = position;
    track.push_back(o);
  }
  return track;
}

// Where a stamp lies on the trajectory.
struct Placement {
  enum class Kind { kPlaced, kOutsideSpan, kInHole } kind = Kind::kOutsideSpan;
  Eigen::Vector2d position_m = Eigen::Vector2d::Zero();
  double distance_m = 0.0;
  size_t stretch = 0;
  bool bridged = false;
};

Placement Place(const std::vector<TrajectoryFrame>& frames, int64_t stamp_ns, int64_t max_gap_ns,
                const OdometryPath& odometry) {
  Placement p;
  if (stamp_ns < frames.front().stamp_ns || stamp_ns > frames.back().stamp_ns) return p;
  // j: the first frame after the stamp; i = j - 1 has t_i <= t < t_j (or t = t_last).
  const auto it = std::upper_bound(frames.begin(), frames.end(), stamp_ns,
                                   [](int64_t t, const TrajectoryFrame& f) { return t < f.stamp_ns; });
  const size_t i = static_cast<size_t>(it - frames.begin()) - 1;
  const TrajectoryFrame& a = frames[i];
  if (stamp_ns == a.stamp_ns) {
    p.kind = Placement::Kind::kPlaced;
    p.position_m = a.position_m;
    p.distance_m = a.distance_m;
    p.stretch = a.stretch;
    return p;
  }
  const TrajectoryFrame& b = frames[i + 1];  // exists: stamp < last stamp here
  if (a.bridged) {
    p.kind = Placement::Kind::kPlaced;
    p.bridged = true;
    p.position_m = a.position_m + a.bridge_rotation_scale * (odometry.PositionAt(stamp_ns) - a.bridge_origin);
    p.distance_m = a.distance_m + a.bridge_scale * (odometry.LengthAt(stamp_ns) - a.bridge_length_origin);
    p.stretch = a.stretch;
    return p;
  }
  if (b.stamp_ns - a.stamp_ns > max_gap_ns) {
    p.kind = Placement::Kind::kInHole;
    return p;
  }
  const double u = static_cast<double>(stamp_ns - a.stamp_ns) / static_cast<double>(b.stamp_ns - a.stamp_ns);
  p.kind = Placement::Kind::kPlaced;
  p.position_m = a.position_m + u * (b.position_m - a.position_m);
  p.distance_m = a.distance_m + u * (b.distance_m - a.distance_m);
  p.stretch = a.stretch;
  return p;
}

}  // namespace

std::optional<int64_t> StampFromImageName(const std::string& image_name) {
  const std::string stem = std::filesystem::path(image_name).stem().string();
  if (stem.empty() || !std::all_of(stem.begin(), stem.end(), [](char c) { return c >= '0' && c <= '9'; })) {
    return std::nullopt;
  }
  int64_t value = 0;
  const auto [end, ec] = std::from_chars(stem.data(), stem.data() + stem.size(), value);
  if (ec != std::errc() || end != stem.data() + stem.size() || value <= 0) return std::nullopt;
  return value;
}

bool NodeStampsFromImageNames(const std::vector<core::Node>& nodes, std::vector<NodeStamp>* stamps,
                              std::string* error) {
  std::vector<NodeStamp> out;
  out.reserve(nodes.size());
  for (const core::Node& n : nodes) {
    const std::optional<int64_t> stamp = StampFromImageName(n.image_name);
    if (!stamp) {
      return Fail(error, "node " + std::to_string(n.node_id) + ": image name '" + n.image_name +
                             "' is not <stamp_ns>.<ext>");
    }
    out.push_back({n.node_id, *stamp});
  }
  *stamps = std::move(out);
  return true;
}

std::optional<std::vector<StampedCameraCentre>> SessionCameraCentres(const core::Map& map,
                                                                     const std::vector<NodeStamp>& frames,
                                                                     std::string* error) {
  const auto sorted = SortedFrames(map, frames, error);
  if (!sorted) return std::nullopt;
  std::vector<StampedCameraCentre> out;
  out.reserve(sorted->size());
  for (const TrajectoryFrame& f : *sorted) out.push_back({f.stamp_ns, f.centre_in_world});
  return out;
}

bool SessionFingerprintOptions::Check(std::string* error) const {
  if (!(max_interpolation_gap_s > 0.0) || !std::isfinite(max_interpolation_gap_s) || max_interpolation_gap_s > 1e9) {
    return Fail(error, "max_interpolation_gap_s must be positive and finite");
  }
  if (!(max_bridged_gap_s >= 0.0) || !std::isfinite(max_bridged_gap_s) || max_bridged_gap_s > 1e9) {
    return Fail(error, "max_bridged_gap_s must be >= 0 and finite");
  }
  if (!(bridge_length_tolerance >= 0.0) || !std::isfinite(bridge_length_tolerance)) {
    return Fail(error, "bridge_length_tolerance must be >= 0 and finite");
  }
  if (!(attach_radius_m >= 0.0) || !std::isfinite(attach_radius_m)) {
    return Fail(error, "attach_radius_m must be >= 0 and finite");
  }
  if (!(max_attach_distance_m >= attach_radius_m) || !std::isfinite(max_attach_distance_m)) {
    return Fail(error, "max_attach_distance_m must be finite and >= attach_radius_m");
  }
  std::string why;
  if (!wifi.Check(&why)) return Fail(error, "wifi: " + why);
  if (!magnetic.Check(&why)) return Fail(error, "magnetic: " + why);
  return true;
}

core::FingerprintSettings SessionFingerprintOptions::Settings() const {
  return core::FingerprintSettings{wifi.max_staleness_ns,
                                   wifi.min_variance_db2,
                                   wifi.min_rssi_dbm,
                                   magnetic.length,
                                   magnetic.spacing,
                                   static_cast<uint32_t>(magnetic.min_samples),
                                   magnetic.subtract_mean};
}

std::optional<SessionFingerprints> FingerprintsFromSession(const core::Map& map, const core::HorizontalFrame& frame,
                                                           const std::vector<NodeStamp>& frames,
                                                           const core::SensorTrace& trace,
                                                           const SessionFingerprintOptions& options,
                                                           std::string* error) {
  std::string why;
  if (!options.Check(&why)) throw std::invalid_argument("SessionFingerprintOptions: " + why);
  if (!FrameIsFinite(frame)) {
    Fail(error, "floor frame: not finite, or metres_per_unit not positive");
    return std::nullopt;
  }
  std::optional<std::vector<TrajectoryFrame>> sorted = SortedFrames(map, frames, error);
  if (!sorted) return std::nullopt;
  if (!StrictlyIncreasing(trace.wifi, [](const core::WifiScan& s) { return s.stamp_ns; }, "WiFi scan", error) ||
      !StrictlyIncreasing(trace.magnetic, [](const core::MagneticSample& s) { return s.stamp_ns; },
                          "magnetometer sample", error)) {
    return std::nullopt;
  }
  const int64_t max_gap_ns = static_cast<int64_t>(std::llround(options.max_interpolation_gap_s * 1e9));
  const int64_t max_bridge_ns = static_cast<int64_t>(std::llround(options.max_bridged_gap_s * 1e9));
  const OdometryPath odometry(trace.odometry.empty() && options.bridge_pdr ? PdrTrack(trace, *options.bridge_pdr)
                                                                          : trace.odometry);

  SessionFingerprints result;
  SessionFingerprintStats& stats = result.stats;
  std::vector<TrajectoryFrame>& trajectory = *sorted;
  stats.frames = trajectory.size();
  for (size_t i = 0; i < trajectory.size(); ++i) {
    TrajectoryFrame& f = trajectory[i];
    f.position_m = frame.ToFloor(f.centre_in_world);
    if (i == 0) continue;
    TrajectoryFrame& prev = trajectory[i - 1];
    const int64_t gap = f.stamp_ns - prev.stamp_ns;
    f.distance_m = prev.distance_m + (f.position_m - prev.position_m).norm();
    bool hole = gap > max_gap_ns;
    if (hole && gap <= max_bridge_ns && odometry.Covers(prev.stamp_ns, f.stamp_ns)) {
      // The similarity taking the odometry's chord onto the frames' (file comment, step 2).
      const Eigen::Vector2d from = odometry.PositionAt(prev.stamp_ns), to = odometry.PositionAt(f.stamp_ns);
      const Eigen::Vector2d odometry_chord = to - from, frame_chord = f.position_m - prev.position_m;
      const double ratio = frame_chord.norm() / std::max(odometry_chord.norm(), 1e-12);
      if (odometry_chord.norm() > 1e-3 && std::abs(ratio - 1.0) <= options.bridge_length_tolerance) {
        const double angle = std::atan2(frame_chord.y(), frame_chord.x()) - std::atan2(odometry_chord.y(), odometry_chord.x());
        prev.bridged = true;
        prev.bridge_scale = ratio;
        prev.bridge_rotation_scale = ratio * Eigen::Rotation2Dd(angle).toRotationMatrix();
        prev.bridge_origin = from;
        prev.bridge_length_origin = odometry.LengthAt(prev.stamp_ns);
        f.distance_m = prev.distance_m + ratio * (odometry.LengthAt(f.stamp_ns) - prev.bridge_length_origin);
        hole = false;
        ++stats.holes_bridged;
      }
    }
    stats.holes += hole ? 1 : 0;
    f.stretch = prev.stretch + (hole ? 1 : 0);
  }

  // --- WiFi: place, filter, attach. ---
  std::map<uint32_t, std::map<uint64_t, std::vector<double>>> rssi_of_node;  // node -> AP -> readings
  stats.scans = trace.wifi.size();
  for (const core::WifiScan& scan : trace.wifi) {
    const Placement p = Place(trajectory, scan.stamp_ns, max_gap_ns, odometry);
    if (p.kind == Placement::Kind::kOutsideSpan) {
      ++stats.scans_outside_span;
      continue;
    }
    if (p.kind == Placement::Kind::kInHole) {
      ++stats.scans_in_hole;
      continue;
    }
    ++stats.scans_placed;
    stats.scans_bridged += p.bridged ? 1 : 0;
    PlacedScan placed;
    placed.stamp_ns = scan.stamp_ns;
    placed.position_m = p.position_m;
    placed.distance_m = p.distance_m;
    // The kept readings, one per AP (the freshest; the first of equally fresh ones).
    std::map<uint64_t, const core::WifiObservation*> kept;
    for (const core::WifiObservation& o : scan.observations) {
      if (!std::isfinite(o.rssi_dbm) || o.rssi_dbm < options.wifi.min_rssi_dbm) {
        ++stats.readings_weak;
        continue;
      }
      if (o.last_seen_ns < scan.stamp_ns - options.wifi.max_staleness_ns) {
        ++stats.readings_stale;
        continue;
      }
      auto [it, inserted] = kept.emplace(o.bssid, &o);
      if (!inserted) {
        ++stats.readings_duplicate;
        if (o.last_seen_ns > it->second->last_seen_ns) it->second = &o;
      }
    }
    placed.readings = kept.size();
    if (kept.empty()) {
      ++stats.scans_no_reading;
      result.placed_scans.push_back(std::move(placed));
      continue;
    }
    size_t nearest = trajectory.size();
    double nearest_m = std::numeric_limits<double>::infinity();
    for (size_t i = 0; i < trajectory.size(); ++i) {
      const double d = (trajectory[i].position_m - p.position_m).norm();
      if (d <= options.attach_radius_m) placed.node_ids.push_back(trajectory[i].node_id);
      if (d < nearest_m) {
        nearest_m = d;
        nearest = i;
      }
    }
    if (placed.node_ids.empty() && nearest_m <= options.max_attach_distance_m) {
      placed.node_ids.push_back(trajectory[nearest].node_id);
    }
    if (placed.node_ids.empty()) {
      ++stats.scans_too_far;
    } else {
      ++stats.scans_attached;
      stats.readings_kept += kept.size();
      for (uint32_t node : placed.node_ids) {
        auto& aps = rssi_of_node[node];
        for (const auto& [bssid, o] : kept) aps[bssid].push_back(o->rssi_dbm);
      }
    }
    result.placed_scans.push_back(std::move(placed));
  }

  // --- Magnetic: |B| over distance per registered stretch, a segment at each node. ---
  std::vector<sidechannel::MagneticTrack> tracks(trajectory.back().stretch + 1);
  stats.magnetic_samples = trace.magnetic.size();
  for (const core::MagneticSample& s : trace.magnetic) {
    if (!s.field_ut.allFinite()) {
      ++stats.magnetic_not_finite;
      continue;
    }
    const Placement p = Place(trajectory, s.stamp_ns, max_gap_ns, odometry);
    if (p.kind == Placement::Kind::kOutsideSpan) {
      ++stats.magnetic_outside_span;
      continue;
    }
    if (p.kind == Placement::Kind::kInHole) {
      ++stats.magnetic_in_hole;
      continue;
    }
    ++stats.magnetic_placed;
    // Stamps increase and distance is non-decreasing in time within a stretch: the axis is sorted.
    tracks[p.stretch].axis.push_back(p.distance_m);
    tracks[p.stretch].magnitude_ut.push_back(static_cast<float>(s.field_ut.norm()));
  }

  std::map<uint32_t, core::Fingerprint> fingerprint_of_node;
  for (const TrajectoryFrame& f : trajectory) {
    core::Fingerprint fp;
    fp.owner = core::FingerprintOwner::kNode;
    fp.owner_id = f.node_id;
    if (const auto it = rssi_of_node.find(f.node_id); it != rssi_of_node.end()) {
      for (const auto& [bssid, values] : it->second) {
        double mean = 0.0;
        for (double v : values) mean += v;
        mean /= static_cast<double>(values.size());
        double var = 0.0;
        for (double v : values) var += (v - mean) * (v - mean);
        var /= static_cast<double>(values.size());
        fp.wifi.push_back({bssid, static_cast<float>(mean), static_cast<float>(std::sqrt(var)),
                           static_cast<uint32_t>(values.size())});
      }
    }
    std::vector<float> segment = sidechannel::ExtractMagneticSegment(tracks[f.stretch], f.distance_m, options.magnetic);
    if (!segment.empty()) {
      fp.magnetic.magnitudes_ut = std::move(segment);
      fp.magnetic.sample_spacing = options.magnetic.spacing / frame.metres_per_unit;
    }
    if (fp.wifi.empty() && fp.magnetic.magnitudes_ut.empty()) continue;
    stats.nodes_with_wifi += fp.wifi.empty() ? 0 : 1;
    stats.nodes_with_magnetic += fp.magnetic.magnitudes_ut.empty() ? 0 : 1;
    fingerprint_of_node.emplace(f.node_id, std::move(fp));
  }
  for (auto& [id, fp] : fingerprint_of_node) result.fingerprints.push_back(std::move(fp));
  return result;
}

}  // namespace emloc::mapping
