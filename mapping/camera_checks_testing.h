#pragma once

// Synthetic COLMAP models of a corridor walk for the camera-check and pipeline tests: cameras
// along a path looking along +x, points on the corridor's edges, observations from geometry, and
// the ways a real model goes wrong (a displaced camera, one with few observations).

#include <algorithm>
#include <cstdio>
#include <string>
#include <utility>
#include <vector>

#include "mapping/colmap_model.h"

namespace emloc::mapping::testing_walk {

inline constexpr double kStep = 0.064;  // the corridor walk's median step (map units)

// Cameras looking along +x (COLMAP camera: x right, y down, z forward).
inline core::Rigid3d LookingAlongX(const Eigen::Vector3d& centre) {
  Eigen::Matrix3d world_from_camera_rotation;
  world_from_camera_rotation.col(0) = Eigen::Vector3d(0, -1, 0);
  world_from_camera_rotation.col(1) = Eigen::Vector3d(0, 0, -1);
  world_from_camera_rotation.col(2) = Eigen::Vector3d(1, 0, 0);
  return core::Rigid3d(Eigen::Quaterniond(world_from_camera_rotation), centre);
}

// "walk/frame00056.jpg": COLMAP's name of frame i of the trace folder `folder`.
inline std::string FrameName(size_t i, const std::string& folder = "walk",
                             const std::string& extension = ".jpg") {
  char leaf[32];
  std::snprintf(leaf, sizeof(leaf), "frame%05zu", i);
  return folder + "/" + leaf + extension;
}

inline void SetPose(ColmapImage* image, const core::Rigid3d& world_from_camera) {
  image->world_from_camera = world_from_camera;
  image->cam_from_world = world_from_camera.Inverse();
}

// A walk along x through a corridor of points on its walls, floor and ceiling (every 0.05 units,
// corners at y, z = +-0.5); each camera observes the points 0.5 to 3 units ahead of it. Image id =
// position + 1, point ids from 1.
inline ColmapModel MakeWalk(const std::vector<Eigen::Vector3d>& centres,
                            const std::string& folder = "walk", const std::string& extension = ".jpg") {
  ColmapModel model;
  model.name = "sparse/0";
  ColmapCamera camera;
  camera.camera_id = 1;
  camera.model_id = 1;  // PINHOLE
  camera.width = 640;
  camera.height = 480;
  camera.params = {500, 500, 320, 240};
  model.cameras[1] = camera;
  double x_max = 0.0;
  for (const auto& c : centres) x_max = std::max(x_max, c.x());
  uint64_t next_point = 1;
  for (double x = 0.0; x < x_max + 3.5; x += 0.05) {
    for (const auto& [y, z] : {std::pair{-0.5, -0.5}, {-0.5, 0.5}, {0.5, -0.5}, {0.5, 0.5}}) {
      ColmapPoint3D p;
      p.point3d_id = next_point++;
      p.xyz = Eigen::Vector3d(x, y, z);
      model.points3d[p.point3d_id] = p;
    }
  }
  for (size_t i = 0; i < centres.size(); ++i) {
    ColmapImage image;
    image.image_id = static_cast<uint32_t>(i + 1);
    image.camera_id = 1;
    image.name = FrameName(i, folder, extension);
    SetPose(&image, LookingAlongX(centres[i]));
    model.images[image.image_id] = image;
  }
  for (auto& [id, image] : model.images) {
    for (auto& [pid, p] : model.points3d) {
      const double ahead = p.xyz.x() - image.world_from_camera.translation.x();
      if (ahead < 0.5 || ahead > 3.0) continue;
      ColmapPoint2D obs;
      obs.point3d_id = pid;
      const Eigen::Vector3d in_camera = image.cam_from_world * p.xyz;
      obs.xy = Eigen::Vector2d(500 * in_camera.x() / in_camera.z() + 320,
                               500 * in_camera.y() / in_camera.z() + 240);
      p.track.push_back({id, static_cast<uint32_t>(image.points2d.size())});
      image.points2d.push_back(obs);
    }
  }
  // Points seen by fewer than two cameras (beyond the walk's ends) are not part of an SfM model.
  for (auto it = model.points3d.begin(); it != model.points3d.end();) {
    if (it->second.track.size() >= 2) {
      ++it;
      continue;
    }
    for (const auto& e : it->second.track) {
      model.images[e.image_id].points2d[e.point2d_idx].point3d_id = kColmapInvalidPoint3dId;
    }
    it = model.points3d.erase(it);
  }
  return model;
}

inline std::vector<Eigen::Vector3d> StraightWalk(size_t n, double step) {
  std::vector<Eigen::Vector3d> centres;
  for (size_t i = 0; i < n; ++i) centres.emplace_back(step * static_cast<double>(i), 0.0, 0.0);
  return centres;
}

// Moves camera `index` (position in the walk) by `offset`, keeping its observations, as a
// mis-registered camera keeps its 2D-3D links.
inline void Displace(ColmapModel* model, size_t index, const Eigen::Vector3d& offset) {
  ColmapImage& image = model->images.at(static_cast<uint32_t>(index + 1));
  core::Rigid3d pose = image.world_from_camera;
  pose.translation += offset;
  SetPose(&image, pose);
}

// Leaves camera `index` with only its first `keep` observations (tracks updated).
inline void KeepObservations(ColmapModel* model, size_t index, size_t keep) {
  ColmapImage& image = model->images.at(static_cast<uint32_t>(index + 1));
  size_t kept = 0;
  for (uint32_t k = 0; k < image.points2d.size(); ++k) {
    ColmapPoint2D& obs = image.points2d[k];
    if (obs.point3d_id == kColmapInvalidPoint3dId || kept++ < keep) continue;
    auto& track = model->points3d.at(obs.point3d_id).track;
    track.erase(std::remove_if(track.begin(), track.end(),
                               [&](const ColmapTrackElement& e) {
                                 return e.image_id == image.image_id && e.point2d_idx == k;
                               }),
                track.end());
    obs.point3d_id = kColmapInvalidPoint3dId;
  }
}

}  // namespace emloc::mapping::testing_walk
