#include "tools/eval/policy_scenario.h"

#include <cmath>
#include <stdexcept>

#include "components/core/camera.h"
#include "components/odometry/motion.h"

namespace emloc::eval {

replay::DeviceStreams BuildingWalkStreams(const std::vector<simulation::QueryFrame>& frames,
                                          const localizer::DeviceMap& device_map, const core::Camera& camera) {
  // World x-y heading -> the DeviceMap's floor heading (its floor z is world z: cameras upright).
  const Eigen::Matrix3d& r = device_map.frame.floor_from_world_rotation;
  const double world_to_floor_rad = std::atan2(r(1, 0), r(0, 0));
  const core::RosCamera ros_camera = core::ToRosCamera(camera);
  replay::DeviceStreams streams;
  for (const simulation::QueryFrame& f : frames) {
    localizer::StepInput step = f.step;
    step.heading_rad = odometry::WrapAngleRad(step.heading_rad + world_to_floor_rad);
    streams.steps.push_back(step);
    if (!f.wifi_scan.observations.empty()) streams.wifi.push_back(f.wifi_scan);
    streams.magnetic.insert(streams.magnetic.end(), f.magnetic.begin(), f.magnetic.end());
    replay::ReplayImage image;
    image.stamp_ns = f.stamp_ns;
    image.features = f.features;
    image.camera = ros_camera;
    streams.images.push_back(std::move(image));
  }
  return streams;
}

SyntheticPolicyScenario::SyntheticPolicyScenario(const simulation::SyntheticBuildingOptions& building,
                                                 const simulation::QueryWalkOptions& walk)
    : building_(building),
      map_(building_.MakeMap()),
      localizer_map_(building_.MakeLocalizerMap()),
      frames_(building_.MakeWalk(walk)) {
  std::string error;
  device_map_ = localizer::MakeCameraMap(map_, 1.0, sidechannel::WifiFingerprintOptions{}, "synthetic_building", &error);
  if (!device_map_) throw std::runtime_error("synthetic building: " + error);
  streams_ = BuildingWalkStreams(frames_, *device_map_, map_.cameras.front());
}

ScenarioFrame SyntheticPolicyScenario::Frame(size_t index) const {
  const simulation::QueryFrame& q = frames_.at(index);
  ScenarioFrame f;
  f.stamp_ns = q.stamp_ns;
  f.observation = q.observation;
  f.world_from_camera = q.world_from_camera;
  return f;
}

}  // namespace emloc::eval
