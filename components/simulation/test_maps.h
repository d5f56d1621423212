#pragma once

// Test maps of the simulation tests: cameras walking a path, upright, looking along their
// heading (COLMAP cameras: x right, y down, z forward), one pinhole camera, one trace.

#include <cmath>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "emloc/core/map.h"

namespace emloc::simulation::testing_maps {

// world_from_camera rotation of an upright camera looking along `heading_rad` (world z up).
inline Eigen::Quaterniond CameraLookingAlong(double heading_rad) {
  const double c = std::cos(heading_rad), s = std::sin(heading_rad);
  Eigen::Matrix3d r;
  r.col(0) = Eigen::Vector3d(s, -c, 0);
  r.col(1) = Eigen::Vector3d(0, 0, -1);
  r.col(2) = Eigen::Vector3d(c, s, 0);
  return Eigen::Quaterniond(r);
}

// One node per centre (world units), named frame%05d.jpg from 1, in walking order.
inline core::Map CameraWalkMap(const std::vector<Eigen::Vector3d>& centres, const std::vector<double>& headings_rad,
                               const std::string& units) {
  core::Map map;
  map.metadata.units = units;
  if (units == "m") map.metadata.scale_source = core::ScaleSource::kGroundTruth;
  map.cameras.push_back(core::Camera::Create(1, core::CameraModelId::kPinhole, 500.0, 640, 480));
  map.traces.push_back({});
  map.models.push_back({});
  for (size_t i = 0; i < centres.size(); ++i) {
    core::Node n;
    n.node_id = static_cast<uint32_t>(i);
    n.frame_index = static_cast<uint32_t>(i);
    n.camera_id = 1;
    char name[32];
    std::snprintf(name, sizeof(name), "frame%05zu.jpg", i + 1);
    n.image_name = name;
    n.world_from_camera.rotation = CameraLookingAlong(headings_rad[i]);
    n.world_from_camera.translation = centres[i];
    map.nodes.push_back(n);
  }
  return map;
}

// `count` cameras `spacing` apart along world +X, looking along +X, with a small sideways wobble.
inline core::Map StraightWalkMap(int count, double spacing, const std::string& units, double height = 1.5) {
  std::vector<Eigen::Vector3d> centres;
  for (int i = 0; i < count; ++i) centres.emplace_back(i * spacing, 0.01 * std::sin(i), height);
  return CameraWalkMap(centres, std::vector<double>(count, 0.0), units);
}

// 40 cameras 0.4 m apart along a corridor (metres), named like the bundled corridor frames
// (data/sample/corridor_floor1/frame00001.jpg ...), with one SIMPLE_RADIAL camera of their size.
inline core::Map BundledCorridorFramesMap() {
  core::Map map = StraightWalkMap(40, 0.4, "m", 1.2);
  core::Camera& camera = map.cameras[0];
  camera.model = core::CameraModelId::kSimpleRadial;
  camera.width = 960;
  camera.height = 540;
  camera.params = {700.0, 480.0, 270.0, 0.01};
  return map;
}

}  // namespace emloc::simulation::testing_maps
