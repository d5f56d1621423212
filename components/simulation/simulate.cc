#include "emloc/simulation/simulate.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "emloc/odometry/motion.h"
#include "emloc/sidechannel/magnetic.h"

namespace emloc::simulation {

namespace {

constexpr double kGravityMps2 = 9.81;
constexpr double kMovingSpeedMps = 0.1;  // slower than this: standing (no steps)
constexpr const char* kSimulatedSsid = "emloc-simulated";

// Upright device, camera (-z) along `heading_rad`: world_from_device (world = floor ENU).
Eigen::Matrix3d WorldFromDevice(double heading_rad) {
  const double c = std::cos(heading_rad), s = std::sin(heading_rad);
  Eigen::Matrix3d r;
  r.col(0) = Eigen::Vector3d(s, -c, 0.0);   // device x: the walker's right
  r.col(1) = Eigen::Vector3d(0.0, 0.0, 1.0);  // device y: up
  r.col(2) = Eigen::Vector3d(-c, -s, 0.0);  // device z: backwards (camera looks along -z)
  return r;
}

int64_t StampAt(int64_t start_ns, double t_s) { return start_ns + static_cast<int64_t>(std::llround(t_s * 1e9)); }

}  // namespace

std::optional<DeviceKind> DeviceKindFromName(const std::string& name) {
  if (name == "person") return DeviceKind::kPerson;
  if (name == "robot") return DeviceKind::kRobot;
  return std::nullopt;
}

core::SensorTrace SimulateTrace(const Trajectory& trajectory, const SensorModel& model, uint64_t seed,
                                   DeviceKind kind, int64_t start_ns) {
  const SimulatedWorld world(model, seed);
  return SimulateTrace(trajectory, world, seed, kind, start_ns);
}

core::SensorTrace SimulateTrace(const Trajectory& trajectory, const SimulatedWorld& world, uint64_t seed,
                                   DeviceKind kind, int64_t start_ns) {
  const SensorModel& model = world.model();
  std::mt19937_64 rng(MixSeed(seed, 0x696d75));
  std::normal_distribution<double> unit(0.0, 1.0);
  auto noise3 = [&](double sigma) -> Eigen::Vector3d { return Eigen::Vector3d(unit(rng), unit(rng), unit(rng)) * sigma; };

  core::SensorTrace trace;
  trace.simulated = true;
  trace.name = std::string("simulated ") + (kind == DeviceKind::kPerson ? "person" : "robot") + " along " +
               trajectory.source();
  const double t0 = trajectory.poses().front().time_s;
  const double t1 = trajectory.poses().back().time_s;

  // IMU and magnetometer.
  const double dt = 1.0 / model.imu_rate_hz;
  const int64_t n = static_cast<int64_t>(std::floor((t1 - t0) / dt)) + 1;
  double phase = 0.0;
  trace.imu.reserve(n);
  trace.magnetic.reserve(n);
  for (int64_t i = 0; i < n; ++i) {
    const double t = t0 + i * dt;
    const TrajectoryPose pose = trajectory.At(t);
    const double yaw_rate =
        odometry::WrapAngleRad(trajectory.At(t + 0.5 * dt).heading_rad - trajectory.At(t - 0.5 * dt).heading_rad) / dt;
    const double speed = (trajectory.DistanceAt(t + 0.5 * dt) - trajectory.DistanceAt(t - 0.5 * dt)) / dt;
    double vertical = 0.0;
    if (kind == DeviceKind::kPerson && speed > kMovingSpeedMps) {
      vertical = model.vertical_amplitude_mps2 * std::sin(phase);
      phase += 2.0 * M_PI * model.step_frequency_hz * dt;
    }
    const Eigen::Matrix3d world_from_device = WorldFromDevice(pose.heading_rad);
    const Eigen::Matrix3d device_from_world = world_from_device.transpose();
    core::ImuSample s;
    s.stamp_ns = StampAt(start_ns, t);
    s.linear_acceleration_mps2 =
        device_from_world * Eigen::Vector3d(0.0, 0.0, kGravityMps2 + vertical) + noise3(model.accel_noise_mps2);
    s.angular_velocity_radps = device_from_world * Eigen::Vector3d(0.0, 0.0, yaw_rate) + noise3(model.gyro_noise_radps);
    s.has_angular_velocity = true;
    s.world_from_device =
        Eigen::Quaterniond(WorldFromDevice(pose.heading_rad + model.orientation_noise_rad * unit(rng))).normalized();
    trace.imu.push_back(s);
    trace.magnetic.push_back({s.stamp_ns, device_from_world * world.MagneticFieldWorldUt(pose.position_m.head<2>()) +
                                              noise3(model.magnetometer_noise_ut)});
  }

  // WiFi scans, the first after a random phase.
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const double first_scan = t0 + uniform(rng) * model.scan_interval_s;
  for (int64_t k = 0;; ++k) {
    const double t = first_scan + k * model.scan_interval_s;
    if (t > t1) break;
    core::WifiScan scan;
    scan.stamp_ns = StampAt(start_ns, t);
    for (const auto& [ap, rssi] : world.Scan(trajectory.At(t).position_m.head<2>(), MixSeed(seed, 0x77, k))) {
      core::WifiObservation o;
      o.bssid = ap->bssid;
      o.ssid = kSimulatedSsid;
      o.rssi_dbm = static_cast<float>(std::round(rssi));  // phones report whole dBm
      o.frequency_mhz = ap->frequency_mhz;
      o.last_seen_ns = scan.stamp_ns;
      scan.observations.push_back(std::move(o));
    }
    trace.wifi.push_back(std::move(scan));
  }

  // Ground truth.
  const double gt_dt = 1.0 / model.ground_truth_rate_hz;
  for (double t = t0;; t += gt_dt) {
    const double tc = std::min(t, t1);
    const TrajectoryPose pose = trajectory.At(tc);
    core::Waypoint w;
    w.stamp_ns = StampAt(start_ns, tc);
    w.position_m = pose.position_m.head<2>();
    w.heading_rad = pose.heading_rad;
    w.height_m = pose.position_m.z();
    trace.waypoints.push_back(w);
    if (tc >= t1) break;
  }

  // The trajectory's frames at their times.
  for (const TrajectoryPose& p : trajectory.poses()) {
    if (!p.image_name.empty()) trace.images.push_back({StampAt(start_ns, p.time_s), p.image_name});
  }

  // Robot wheel odometry: noisy increments integrated in the odometry frame.
  if (kind == DeviceKind::kRobot) {
    const double odt = 1.0 / model.odometry_rate_hz;
    TrajectoryPose prev = trajectory.At(t0);
    core::OdometrySample odom;
    odom.stamp_ns = StampAt(start_ns, t0);
    trace.odometry.push_back(odom);
    for (double t = t0 + odt;; t += odt) {
      const double tc = std::min(t, t1);
      const TrajectoryPose pose = trajectory.At(tc);
      const Eigen::Vector2d d_world = (pose.position_m - prev.position_m).head<2>();
      const double c = std::cos(prev.heading_rad), s = std::sin(prev.heading_rad);
      const Eigen::Vector2d d_body(c * d_world.x() + s * d_world.y(), -s * d_world.x() + c * d_world.y());
      const double dtheta = odometry::WrapAngleRad(pose.heading_rad - prev.heading_rad);
      const double sigma_t = model.odometry_translation_sigma_per_m * d_body.norm();
      const double sigma_r = model.odometry_rotation_sigma_per_rad * std::abs(dtheta) +
                             0.1 * model.odometry_rotation_sigma_per_rad * d_body.norm();
      const Eigen::Vector2d noisy_body =
          (1.0 + model.odometry_scale_error) * d_body + Eigen::Vector2d(unit(rng), unit(rng)) * sigma_t;
      const double noisy_dtheta = dtheta + unit(rng) * sigma_r;
      const double oc = std::cos(odom.yaw_rad), os = std::sin(odom.yaw_rad);
      odom.position_m += Eigen::Vector2d(oc * noisy_body.x() - os * noisy_body.y(), os * noisy_body.x() + oc * noisy_body.y());
      odom.yaw_rad = odometry::WrapAngleRad(odom.yaw_rad + noisy_dtheta);
      odom.stamp_ns = StampAt(start_ns, tc);
      trace.odometry.push_back(odom);
      prev = pose;
      if (tc >= t1) break;
    }
  }
  return trace;
}

Trajectory ReversedTrajectory(const Trajectory& trajectory) {
  const double end_s = trajectory.poses().back().time_s;
  std::vector<TrajectoryPose> poses(trajectory.poses().rbegin(), trajectory.poses().rend());
  for (TrajectoryPose& p : poses) p.time_s = end_s - p.time_s;
  return Trajectory(std::move(poses), trajectory.frame(), trajectory.source() + ", reversed", trajectory.scale_note(),
                    trajectory.cameras());
}

BackAndForthWalk::BackAndForthWalk(const Trajectory& trajectory, const SimulatedWorld& world, uint64_t seed,
                                   DeviceKind kind, int64_t start_ns)
    : forward_(SimulateTrace(trajectory, world, seed, kind, start_ns)),
      reversed_(SimulateTrace(ReversedTrajectory(trajectory), world, MixSeed(seed, 0x726576), kind, start_ns)),
      lap_period_ns_(static_cast<int64_t>(std::llround((trajectory.DurationS() + 1.0 / world.model().imu_rate_hz) * 1e9))) {}

core::SensorTrace BackAndForthWalk::Lap(size_t lap, const core::OdometrySample* previous_odometry) const {
  core::SensorTrace trace = lap % 2 == 0 ? forward_ : reversed_;
  const int64_t shift = static_cast<int64_t>(lap) * lap_period_ns_;
  trace.name += ", lap " + std::to_string(lap);
  for (core::ImuSample& s : trace.imu) s.stamp_ns += shift;
  for (core::MagneticSample& s : trace.magnetic) s.stamp_ns += shift;
  for (core::WifiScan& scan : trace.wifi) {
    scan.stamp_ns += shift;
    for (core::WifiObservation& o : scan.observations) o.last_seen_ns += shift;
  }
  for (core::Waypoint& w : trace.waypoints) w.stamp_ns += shift;
  for (core::ImageRef& image : trace.images) image.stamp_ns += shift;
  // previous_odometry (x) lap pose: the lap's origin is where the previous lap's odometry ended.
  const Eigen::Vector2d origin = previous_odometry ? previous_odometry->position_m : Eigen::Vector2d::Zero();
  const double origin_yaw = previous_odometry ? previous_odometry->yaw_rad : 0.0;
  const Eigen::Rotation2Dd rotation(origin_yaw);
  for (core::OdometrySample& s : trace.odometry) {
    s.stamp_ns += shift;
    s.position_m = origin + rotation * s.position_m;
    s.yaw_rad = odometry::WrapAngleRad(origin_yaw + s.yaw_rad);
  }
  return trace;
}

bool AttachSimulatedFingerprints(core::Map* map, const core::HorizontalFrame& frame, const SensorModel& model,
                                 uint64_t seed, FingerprintStats* stats, std::string* error) {
  return AttachSimulatedFingerprintsAt(
      map, [&frame](const core::Node& n) { return frame.CameraPosition(n.world_from_camera); }, frame.metres_per_unit,
      model, seed, stats, error);
}

bool AttachSimulatedFingerprintsAt(core::Map* map, const NodeFloorPosition& floor_position, double metres_per_unit,
                                   const SensorModel& model, uint64_t seed, FingerprintStats* stats,
                                   std::string* error) {
  if (map == nullptr) throw std::invalid_argument("AttachSimulatedFingerprints: null map");
  const SimulatedWorld world(model, seed);  // throws on a bad model
  if (map->nodes.empty()) {
    if (error) *error = "map has no nodes";
    return false;
  }
  if (!std::isfinite(metres_per_unit) || metres_per_unit <= 0.0) {
    if (error) *error = "floor frame: metres_per_unit must be > 0";
    return false;
  }
  // Nodes per trace in walking order.
  std::map<uint32_t, std::vector<const core::Node*>> walks;
  for (const core::Node& n : map->nodes) {
    if (!n.world_from_camera.translation.allFinite() || !n.world_from_camera.rotation.coeffs().allFinite()) {
      if (error) *error = "node " + std::to_string(n.node_id) + ": pose is not finite (NaN or Inf)";
      return false;
    }
    walks[n.trace_id].push_back(&n);
  }
  std::map<uint32_t, core::Fingerprint> result;  // node id -> fingerprint
  const sidechannel::MagneticSegmentOptions segment;  // the query's defaults
  std::mt19937_64 rng(MixSeed(seed, 0x6d6170));
  std::normal_distribution<double> unit(0.0, 1.0);
  size_t total_aps = 0, sequences = 0;
  for (auto& [trace_id, nodes] : walks) {
    std::stable_sort(nodes.begin(), nodes.end(),
                     [](const core::Node* a, const core::Node* b) { return a->frame_index < b->frame_index; });
    std::vector<Eigen::Vector2d> positions;
    std::vector<double> distance(nodes.size(), 0.0);
    for (size_t i = 0; i < nodes.size(); ++i) {
      positions.push_back(floor_position(*nodes[i]));
      if (!positions.back().allFinite()) {
        if (error) *error = "node " + std::to_string(nodes[i]->node_id) + ": floor position is not finite";
        return false;
      }
      if (i > 0) distance[i] = distance[i - 1] + (positions[i] - positions[i - 1]).norm();
    }
    // The magnitude along the walk every 0.1 m, with the magnetometer's noise on |B|.
    sidechannel::MagneticTrack track;
    const double total = distance.back();
    size_t seg = 0;
    for (double s = 0.0; s <= total + 1e-9; s += 0.1) {
      while (seg + 1 < distance.size() && distance[seg + 1] < s) ++seg;
      Eigen::Vector2d p = positions[seg];
      if (seg + 1 < distance.size() && distance[seg + 1] > distance[seg]) {
        const double u = (s - distance[seg]) / (distance[seg + 1] - distance[seg]);
        p = positions[seg] + std::clamp(u, 0.0, 1.0) * (positions[seg + 1] - positions[seg]);
      }
      track.axis.push_back(s);
      track.magnitude_ut.push_back(
          static_cast<float>(world.MagneticMagnitudeUt(p) + model.magnetometer_noise_ut * unit(rng)));
    }
    for (size_t i = 0; i < nodes.size(); ++i) {
      core::Fingerprint fp;
      fp.source = core::FingerprintSource::kSimulated;
      fp.owner = core::FingerprintOwner::kNode;
      fp.owner_id = nodes[i]->node_id;
      // WiFi: a few scans at the node.
      std::map<uint64_t, std::vector<double>> rssi;
      for (int k = 0; k < model.fingerprint_scans; ++k) {
        for (const auto& [ap, value] :
             world.Scan(positions[i], MixSeed(seed, 0x6670, static_cast<uint64_t>(nodes[i]->node_id) * 1024 + k))) {
          rssi[ap->bssid].push_back(std::round(value));
        }
      }
      for (const auto& [mac, values] : rssi) {
        double mean = 0.0, var = 0.0;
        for (double v : values) mean += v;
        mean /= values.size();
        for (double v : values) var += (v - mean) * (v - mean);
        var /= values.size();
        fp.wifi.push_back({mac, static_cast<float>(mean), static_cast<float>(std::sqrt(var)),
                           static_cast<uint32_t>(values.size())});
      }
      total_aps += fp.wifi.size();
      const std::vector<float> magnetic = sidechannel::ExtractMagneticSegment(track, distance[i], segment);
      if (!magnetic.empty()) {
        fp.magnetic.magnitudes_ut = magnetic;
        fp.magnetic.sample_spacing = segment.spacing / metres_per_unit;
        ++sequences;
      }
      result[fp.owner_id] = std::move(fp);
    }
  }
  // Replace the WiFi and magnetic parts of existing node fingerprints (keep their BoW).
  for (core::Fingerprint& existing : map->fingerprints) {
    if (existing.owner != core::FingerprintOwner::kNode) continue;
    auto it = result.find(existing.owner_id);
    if (it == result.end()) continue;
    existing.wifi = std::move(it->second.wifi);
    existing.magnetic = std::move(it->second.magnetic);
    existing.source = core::FingerprintSource::kSimulated;
    result.erase(it);
  }
  for (auto& [id, fp] : result) map->fingerprints.push_back(std::move(fp));
  for (core::Trace& t : map->traces) {
    t.has_wifi = true;
    t.has_magnetic = true;
  }
  map->metadata.provenance.source_traces.push_back(
      "SIMULATED side channels (WiFi, magnetic) by emloc::simulation, seed " + std::to_string(seed) +
      ", model calibrated on ILC site1/F3, " + std::to_string(metres_per_unit) + " metres per map unit");
  if (stats) {
    stats->nodes = map->nodes.size();
    stats->mean_aps_per_node = map->nodes.empty() ? 0 : total_aps / map->nodes.size();
    stats->magnetic_sequences = sequences;
  }
  return true;
}

Eigen::Matrix<double, 6, 6> SimulatedOdometryCovariance() {
  Eigen::Matrix<double, 6, 1> var;
  var << 1.0, 1.0, 1e6, 1e6, 1e6, 0.1;
  return var.asDiagonal();
}

}  // namespace emloc::simulation
