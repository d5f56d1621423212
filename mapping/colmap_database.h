#pragma once

// Read-only access to COLMAP's database.db (sqlite3): image names and ids, keypoints and SIFT
// descriptors per image, and the per-point descriptor the map stores.
//
// Layout (COLMAP 3.x src/base/database.cc): images(image_id, name, camera_id, ...);
// keypoints(image_id, rows, cols, data) with rows x cols float32 (cols 2, 4 or 6: x, y, then
// scale/orientation or the affine shape); descriptors(image_id, rows, cols = 128, data) with
// rows x 128 uint8 (COLMAP's normalised SIFT, as stored). Keypoint row i is point2D i of the
// image in the sparse model.
//
// Failure model: methods return false/nullopt with an error naming the database and the reason
// (blob sizes are checked against rows x cols before any copy); nothing throws on file contents.

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "emloc/core/map.h"
#include "emloc/mapping/colmap_model.h"

namespace emloc::mapping {

struct ColmapDatabaseImage {
  uint32_t image_id = 0;
  uint32_t camera_id = 0;
  std::string name;
};

// Row-major rows x 128 descriptors of one image.
struct ColmapDescriptors {
  uint32_t rows = 0;
  std::vector<uint8_t> data;  // rows * 128 bytes
  const uint8_t* Row(uint32_t i) const { return data.data() + size_t{i} * core::kSiftDescriptorSize; }
};

struct ColmapKeypoints {
  uint32_t rows = 0;
  uint32_t cols = 0;        // 2, 4 or 6
  std::vector<float> data;  // rows * cols, x y first (pixels)
};

// Inlier matches of one image pair, image_id1 < image_id2: point2D indices into each image.
struct ColmapVerifiedMatches {
  uint32_t image_id1 = 0;
  uint32_t image_id2 = 0;
  std::vector<std::pair<uint32_t, uint32_t>> point2d_idx;
};

class ColmapDatabase {
 public:
  ColmapDatabase();
  ~ColmapDatabase();
  ColmapDatabase(const ColmapDatabase&) = delete;
  ColmapDatabase& operator=(const ColmapDatabase&) = delete;

  // Opens read-only; fails when the file is absent or is not a COLMAP database.
  bool Open(const std::filesystem::path& path, std::string* error);
  bool is_open() const;

  std::optional<std::vector<ColmapDatabaseImage>> ReadImages(std::string* error) const;
  // nullopt with *error when the image has no row or its blob is malformed.
  std::optional<ColmapKeypoints> ReadKeypoints(uint32_t image_id, std::string* error) const;
  std::optional<ColmapDescriptors> ReadDescriptors(uint32_t image_id, std::string* error) const;
  // Per image id, the number of other images it shares a geometrically verified match with
  // (two_view_geometries rows > 0; pair_id = id1 * 2147483647 + id2). Images without any are
  // absent from the map.
  std::optional<std::map<uint32_t, size_t>> ReadVerifiedPartnerCounts(std::string* error) const;

  // The geometrically verified matches (two_view_geometries.data: rows x 2 uint32 point2D
  // indices, the first column of the smaller image id) of every pair {id1 < id2} for which
  // want(id1, id2) is true. nullopt with *error for a malformed blob; pairs without inliers are
  // absent.
  std::optional<std::vector<ColmapVerifiedMatches>> ReadVerifiedMatches(
      const std::function<bool(uint32_t, uint32_t)>& want, std::string* error) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Index (into `descriptors`) of the medoid: the descriptor whose summed L2 distance to all others
// is smallest; ties (always the case with two) go to the byte-wise smaller descriptor, so the
// result does not depend on the order of the track. `descriptors` must not be empty. O(n^2) in the
// track length.
size_t MedoidIndex(const std::vector<const uint8_t*>& descriptors);

struct PointDescriptorStats {
  uint64_t points = 0;            // points given a descriptor
  uint64_t observations = 0;      // track elements used
};

// One descriptor per 3D point of `model`: the medoid of its track's descriptors. Image ids of the
// model and the database must agree (they do for COLMAP's own output; names are cross-checked).
// Fails when an image is absent, a name differs or a point2D index exceeds the descriptor rows.
std::optional<std::map<uint64_t, core::SiftDescriptor>> ComputePointDescriptors(
    const ColmapModel& model, const ColmapDatabase& database, std::string* error,
    PointDescriptorStats* stats = nullptr);

}  // namespace emloc::mapping
