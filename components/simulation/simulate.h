#pragma once

// SIMULATED sensor traces along a trajectory, and SIMULATED side-channel fingerprints on a map's
// nodes, from one SimulatedWorld (sensor_model.h): the same (model, seed) gives the same APs and
// fields to both, so a simulated query walk agrees with the simulated map.
//
// Device (both kinds): held or mounted upright with its camera looking along the trajectory's
// heading (Android device frame: x right, y up, z out of the screen, so -z is forward), world =
// the floor frame taken as east-north-up. IMU and magnetometer at model.imu_rate_hz:
//   person: vertical specific force g + A sin(2 pi f t) while moving (one bounce per step at
//           f = step_frequency_hz, as odometry's step detector expects), gyro = heading rate,
//           rotation vector = the heading (+ noise), all with white noise;
//   robot:  no bounce; plus wheel odometry at odometry_rate_hz whose increments carry
//           translation noise ~ sigma_t |d| and rotation noise ~ sigma_r |dtheta| (+ a small
//           floor) and, when odometry_scale_error is set, translations scaled by (1 + it), as a
//           wrong wheel radius does, integrated into an odometry-frame pose that drifts like real
//           odometry.
// WiFi scans every scan_interval_s (first after a random phase), ground-truth waypoints (with
// heading) at ground_truth_rate_hz, and the trajectory's image names at their pose times.

#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "emloc/core/horizontal_frame.h"
#include "emloc/core/map.h"
#include "emloc/core/sensor_trace.h"
#include "emloc/simulation/sensor_model.h"
#include "emloc/simulation/trajectory.h"

namespace emloc::simulation {

enum class DeviceKind { kPerson, kRobot };

// "person" / "robot"; nullopt otherwise.
std::optional<DeviceKind> DeviceKindFromName(const std::string& name);

// Stamp of the trajectory's time 0 in simulated traces (2026-01-01T00:00:00Z).
constexpr int64_t kSimulationEpochNs = 1'767'225'600'000'000'000;

// The pose covariance sensor_sim states for a simulated robot's dead-reckoned odometry (ROS order,
// diagonal: 1 m^2 on x and y, unknown z / roll / pitch, 0.1 rad^2 on yaw).
Eigen::Matrix<double, 6, 6> SimulatedOdometryCovariance();

// Throws std::invalid_argument when model.Check() fails. trace.simulated is true; the name says
// "simulated".
core::SensorTrace SimulateTrace(const Trajectory& trajectory, const SensorModel& model, uint64_t seed,
                                   DeviceKind kind, int64_t start_ns = kSimulationEpochNs);

// The same with an existing world (e.g. shared with AttachSimulatedFingerprints).
core::SensorTrace SimulateTrace(const Trajectory& trajectory, const SimulatedWorld& world, uint64_t seed,
                                   DeviceKind kind, int64_t start_ns = kSimulationEpochNs);

// The trajectory walked from its last pose to its first: pose i of n becomes pose n-1-i at time
// DurationS() - t. Headings, images and cameras stay those of the forward poses: each real frame
// is only consistent with the heading it was taken at, so on the way back the device keeps its
// camera's orientation and moves backwards along the path.
Trajectory ReversedTrajectory(const Trajectory& trajectory);

// A device walking a trajectory back and forth for as long as it runs: lap 0 forward, lap 1 along
// ReversedTrajectory, lap 2 forward, ... Each direction is simulated once (SimulateTrace, the
// reversed one with its own noise seed); lap k is its direction's trace with every stamp shifted
// by k * lap_period_ns(), so memory stays that of two traces however many laps are walked.
//   - lap_period_ns() is the trajectory's duration plus one IMU period: a lap's first sample of
//     every stream comes after the previous lap's last (which is at most at the lap's end), so
//     stamps increase strictly across laps;
//   - a lap starts at the pose where the previous one ended, so position and heading never jump;
//   - robot odometry: each lap's dead-reckoned poses are composed onto the previous lap's last
//     odometry pose, so the odometry frame continues (and drifts) across laps instead of
//     resetting to the origin, which a localiser would read as a jump.
class BackAndForthWalk {
 public:
  // Throws like SimulateTrace.
  BackAndForthWalk(const Trajectory& trajectory, const SimulatedWorld& world, uint64_t seed, DeviceKind kind,
                   int64_t start_ns = kSimulationEpochNs);

  int64_t lap_period_ns() const { return lap_period_ns_; }

  // The samples of lap `lap` (0-based). `previous_odometry`: the last odometry sample of lap - 1
  // (nullptr for lap 0 or a person); the lap's odometry continues from its pose.
  core::SensorTrace Lap(size_t lap, const core::OdometrySample* previous_odometry) const;

 private:
  core::SensorTrace forward_, reversed_;
  int64_t lap_period_ns_ = 0;
};

struct FingerprintStats {
  size_t nodes = 0;             // nodes given a fingerprint
  size_t mean_aps_per_node = 0;
  size_t magnetic_sequences = 0;  // nodes with a magnetic sequence (enough walked distance before them)
};

// Per node: the WiFi fingerprint of model.fingerprint_scans simulated scans at its camera centre
// (mean / std per AP, as core::Fingerprint stores) and the magnetic magnitude sequence along the
// nodes' path (trace order) over the 10 m before the node, resampled every 0.5 m and
// mean-subtracted (sidechannel::ExtractMagneticSegment defaults, as a query's segment), spacing in
// map units. Existing node fingerprints keep their bag of words; their WiFi and magnetic parts
// are replaced. The map's provenance records that its side channels are simulated. Throws
// std::invalid_argument for a null map or a bad model; false with *error when the map has no
// nodes or a non-finite pose.
bool AttachSimulatedFingerprints(core::Map* map, const core::HorizontalFrame& frame, const SensorModel& model,
                                 uint64_t seed, FingerprintStats* stats, std::string* error);

// The same with each node's floor position (metres) given by `floor_position` instead of a
// floor frame, and `metres_per_unit` for the magnetic sequences' spacing: e.g. the simulated
// fingerprints a map's nodes would get where a robust alignment puts them in the world of a
// recorded simulated session. False with *error also for a non-finite position.
using NodeFloorPosition = std::function<Eigen::Vector2d(const core::Node&)>;
bool AttachSimulatedFingerprintsAt(core::Map* map, const NodeFloorPosition& floor_position, double metres_per_unit,
                                   const SensorModel& model, uint64_t seed, FingerprintStats* stats,
                                   std::string* error);

}  // namespace emloc::simulation
