#pragma once

// The demo's robot for tests (launch_configs/demo.yaml, robot1): the bundled corridor map
// (data/sample/corridor_floor1/corridor_map.emloc) with SIMULATED fingerprints (seed 7, ASSUMED
// 5 m per map unit), written to `dir`; its REAL even frames 2..40 as the camera and SIMULATED wheel
// odometry, WiFi and magnetometer along the reference walk at 0.8 m/s, as the sensor_sim component
// publishes them with the same parameters. Header-only: the tests that use it link emloc::replay
// and emloc::simulation.

#include <filesystem>
#include <optional>
#include <string>

#include "emloc/core/map_io.h"
#include "emloc/replay/replay.h"
#include "emloc/simulation/simulate.h"
#include "emloc/simulation/trajectory.h"
#include "tests/testing/test_env.h"

namespace emloc::testing {

struct CorridorRobot {
  static constexpr double kMetresPerUnit = 5.0;
  static constexpr double kWalkSpeedMps = 0.8;
  static constexpr uint64_t kSeed = 7;
  static constexpr int kImagesEvery = 2, kImageOffset = 1;

  std::filesystem::path sample;    // data/sample/corridor_floor1
  std::filesystem::path map_file;  // the map with SIMULATED fingerprints
  core::Map map;
  core::SensorTrace trace;         // SIMULATED robot trace (ground truth in trace.waypoints)
  replay::DeviceStreams streams;   // what the localizer component receives
};

// False with *error when the sample cannot be read.
inline bool MakeCorridorRobot(const std::filesystem::path& dir, CorridorRobot* robot, std::string* error) {
  robot->sample = SourceDir() / "data/sample/corridor_floor1";
  std::optional<core::Map> map = core::ReadMap(robot->sample / "corridor_map.emloc", error);
  if (!map) return false;
  simulation::TrajectoryOptions topts;
  topts.metres_per_unit = CorridorRobot::kMetresPerUnit;
  // As `emloc_map simulate-sidechannels --metres-per-unit 5 --seed 7`.
  const auto nodes_path = simulation::TrajectoryFromMap(*map, topts, error);
  if (!nodes_path) return false;
  simulation::FingerprintStats stats;
  if (!simulation::AttachSimulatedFingerprints(&*map, nodes_path->frame(), simulation::SensorModel{}, CorridorRobot::kSeed,
                                               &stats, error)) {
    return false;
  }
  robot->map_file = dir / "corridor_sim.emloc";
  if (!core::WriteMap(*map, robot->map_file, error)) return false;
  robot->map = std::move(*map);
  // As sensor_sim with colmap_model = the reference, align_to_map = the map, kind robot.
  topts.walk_speed_mps = CorridorRobot::kWalkSpeedMps;
  const auto walk = simulation::TrajectoryFromColmapModelInMap(robot->sample / "reference", robot->map, topts, error);
  if (!walk) return false;
  robot->trace = simulation::SimulateTrace(*walk, simulation::SensorModel{}, CorridorRobot::kSeed, simulation::DeviceKind::kRobot);
  robot->streams = replay::StreamsFromTrace(robot->trace, simulation::SimulatedOdometryCovariance());
  size_t frame = 0;
  for (const simulation::TrajectoryPose& pose : walk->poses()) {
    if (pose.image_name.empty()) continue;
    const core::ImageRef& ref = robot->trace.images[frame];
    if (static_cast<int>(frame++ % CorridorRobot::kImagesEvery) != CorridorRobot::kImageOffset) continue;
    replay::ReplayImage image;
    image.stamp_ns = ref.stamp_ns;
    image.path = robot->sample / pose.image_name;
    for (const core::Camera& c : walk->cameras()) {
      if (c.camera_id == pose.camera_id) image.camera = core::ToRosCamera(c);
    }
    robot->streams.images.push_back(image);
  }
  return true;
}

}  // namespace emloc::testing
