#pragma once

// COLMAP's binary sparse model (cameras.bin, images.bin, points3D.bin, as written by COLMAP 3.x)
// read into project-owned structs, validated once, so nothing at localisation time parses COLMAP.
//
// Binary layout (little endian, COLMAP src/base/reconstruction.cc, Write*Binary):
//   cameras.bin:  u64 n; n x { u32 camera_id, i32 model_id, u64 width, u64 height,
//                              f64 params[NumParams(model_id)] }
//   images.bin:   u64 n; n x { u32 image_id, f64 qw qx qy qz, f64 tx ty tz (cam_from_world),
//                              u32 camera_id, char name[] '\0', u64 num_points2D,
//                              num_points2D x { f64 x, f64 y, u64 point3D_id (2^64-1: none) } }
//   points3D.bin: u64 n; n x { u64 point3D_id, f64 x y z, u8 r g b, f64 error, u64 track_length,
//                              track_length x { u32 image_id, u32 point2D_idx } }
//
// Frames: COLMAP stores cam_from_world; ColmapImage keeps both that and world_from_camera. Units are
// the model's (arbitrary for monocular SfM). Pixels follow COLMAP (top-left pixel centre (0.5, 0.5)).
//
// Failure model: readers never throw or crash on file contents. They return nullopt and an error
// "cameras.bin: camera 3 (#2) at byte 120: unknown model id 42", and never allocate more than the
// bytes that remain in the stream.

#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "emloc/core/geometry.h"

namespace emloc::mapping {

// COLMAP's point3D id for "this 2D point has no 3D point".
constexpr uint64_t kColmapInvalidPoint3dId = 0xFFFFFFFFFFFFFFFFull;

// Number of parameters of COLMAP camera model `model_id` (0..10: SIMPLE_PINHOLE, PINHOLE,
// SIMPLE_RADIAL, RADIAL, OPENCV, OPENCV_FISHEYE, FULL_OPENCV, FOV, SIMPLE_RADIAL_FISHEYE,
// RADIAL_FISHEYE, THIN_PRISM_FISHEYE); nullopt for an unknown id.
std::optional<size_t> ColmapCameraModelNumParams(int model_id);
// "SIMPLE_RADIAL", ...; "UNKNOWN" for an unknown id.
std::string ColmapCameraModelName(int model_id);

struct ColmapCamera {
  uint32_t camera_id = 0;
  int model_id = 0;
  uint64_t width = 0;   // pixels
  uint64_t height = 0;  // pixels
  std::vector<double> params;
};

struct ColmapPoint2D {
  Eigen::Vector2d xy = Eigen::Vector2d::Zero();      // pixels
  uint64_t point3d_id = kColmapInvalidPoint3dId;     // kColmapInvalidPoint3dId: not triangulated
};

struct ColmapImage {
  uint32_t image_id = 0;
  uint32_t camera_id = 0;
  std::string name;  // relative to COLMAP's --image_path, '/' separated
  core::Rigid3d cam_from_world;
  core::Rigid3d world_from_camera;  // cam_from_world.Inverse()
  std::vector<ColmapPoint2D> points2d;
};

struct ColmapTrackElement {
  uint32_t image_id = 0;
  uint32_t point2d_idx = 0;
};

struct ColmapPoint3D {
  uint64_t point3d_id = 0;
  Eigen::Vector3d xyz = Eigen::Vector3d::Zero();  // point_in_world, model units
  uint8_t rgb[3] = {0, 0, 0};
  double error = 0.0;  // mean reprojection error, pixels (COLMAP writes -1 when unknown)
  std::vector<ColmapTrackElement> track;
};

// One sub-model (COLMAP's sparse/<k>). Ordered maps keep iteration deterministic.
struct ColmapModel {
  std::string name;  // e.g. "sparse/0"
  std::map<uint32_t, ColmapCamera> cameras;
  std::map<uint32_t, ColmapImage> images;
  std::map<uint64_t, ColmapPoint3D> points3d;
};

// Single-file readers. `name` labels errors (e.g. "sparse/0/cameras.bin"). They check what the
// file alone can: counts against the remaining bytes, unique ids, known models, finite values,
// positive sizes, unit quaternions (tolerance 1e-6 after COLMAP's double round-trip), names.
std::optional<std::map<uint32_t, ColmapCamera>> ReadColmapCamerasBinary(std::istream& stream,
                                                                       const std::string& name,
                                                                       std::string* error);
std::optional<std::map<uint32_t, ColmapImage>> ReadColmapImagesBinary(std::istream& stream,
                                                                     const std::string& name,
                                                                     std::string* error);
std::optional<std::map<uint64_t, ColmapPoint3D>> ReadColmapPoints3DBinary(
    std::istream& stream, const std::string& name, std::string* error);

// Cross-file checks: every image's camera exists; every point2D's point3D exists and lists that
// observation in its track; every track element names an existing image and a point2D index
// within it that points back to this point3D; no empty track.
bool ValidateColmapModel(const ColmapModel& model, std::string* error);

// Reads and validates the model from three streams.
std::optional<ColmapModel> ReadColmapModel(std::istream& cameras, std::istream& images,
                                           std::istream& points3d, const std::string& name,
                                           std::string* error);
// Reads <dir>/{cameras,images,points3D}.bin; the model's name is `dir`'s path.
std::optional<ColmapModel> ReadColmapModel(const std::filesystem::path& dir, std::string* error);

// Writes `model` as cameras.bin, images.bin and points3D.bin into `dir` (created), in the layout
// above, so the colmap binary can work on a model this project changed (e.g. bundle_adjuster on
// merged sub-models). Each file goes to a temporary name first and is renamed into place. False
// with *error naming the file when writing fails.
bool WriteColmapModel(const ColmapModel& model, const std::filesystem::path& dir, std::string* error);

// The sub-model folders of a COLMAP mapper output folder: <sparse_dir>/0, /1, ... that hold an
// images.bin, in numeric order (empty when there is none). nullopt when sparse_dir cannot be
// listed (*error says why).
std::optional<std::vector<std::filesystem::path>> ColmapModelFolders(const std::filesystem::path& sparse_dir,
                                                                     std::string* error);

// Every sub-model under a COLMAP mapper output folder: <sparse_dir>/0, /1, ... in numeric order
// (or sparse_dir itself when it holds the .bin files). Fails on the first unreadable sub-model,
// or when there is none.
std::optional<std::vector<ColmapModel>> ReadColmapModels(const std::filesystem::path& sparse_dir,
                                                         std::string* error);

}  // namespace emloc::mapping
