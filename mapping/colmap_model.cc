#include "emloc/mapping/colmap_model.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <functional>
#include <istream>
#include <set>
#include <sstream>

#include "emloc/core/file_util.h"

namespace emloc::mapping {
namespace {

// Quaternions written by COLMAP are normalised doubles; allow a little slack for tools that
// write them through float or text.
constexpr double kColmapQuaternionTolerance = 1e-6;
// Names longer than this are treated as corruption (COLMAP names are relative paths).
constexpr size_t kMaxImageNameLength = 4096;

// Little-endian reader over a seekable stream that knows how many bytes remain, so no count read
// from the file can make it allocate more than the file holds.
class ByteReader {
 public:
  ByteReader(std::istream& stream, std::string name) : stream_(stream), name_(std::move(name)) {
    const std::streampos start = stream_.tellg();
    stream_.seekg(0, std::ios::end);
    const std::streampos end = stream_.tellg();
    stream_.seekg(start);
    if (start < 0 || end < 0 || !stream_) {
      ok_ = false;
      error_ = name_ + ": stream is not readable or not seekable";
      return;
    }
    start_ = static_cast<uint64_t>(start);
    size_ = static_cast<uint64_t>(end - start);
  }

  bool ok() const { return ok_; }
  const std::string& error() const { return error_; }
  uint64_t offset() const { return offset_; }
  uint64_t remaining() const { return size_ - offset_; }

  // Records the first failure; `what` names the entity being read.
  bool Fail(const std::string& what, const std::string& reason) {
    if (ok_) {
      ok_ = false;
      error_ = name_ + ": " + what + " at byte " + std::to_string(offset_) + ": " + reason;
    }
    return false;
  }

  bool Bytes(void* out, uint64_t n, const std::string& what) {
    if (!ok_) return false;
    if (n > remaining()) {
      return Fail(what, "truncated (needs " + std::to_string(n) + " bytes, " +
                            std::to_string(remaining()) + " remain)");
    }
    stream_.read(static_cast<char*>(out), static_cast<std::streamsize>(n));
    if (!stream_) return Fail(what, "read error");
    offset_ += n;
    return true;
  }

  template <typename T>
  bool Value(T* out, const std::string& what) {
    // The project builds for little-endian hosts only (x86-64, aarch64), like COLMAP's files.
    return Bytes(out, sizeof(T), what);
  }

  // A count of records of at least `min_record_bytes` each: rejected when the rest of the file
  // could not hold them.
  bool Count(uint64_t* count, uint64_t min_record_bytes, const std::string& what) {
    if (!Value(count, what)) return false;
    if (min_record_bytes > 0 && *count > remaining() / min_record_bytes) {
      return Fail(what, "count " + std::to_string(*count) + " needs at least " +
                            std::to_string(min_record_bytes) + " bytes each, only " +
                            std::to_string(remaining()) + " bytes remain");
    }
    return true;
  }

  bool String(std::string* out, const std::string& what) {
    out->clear();
    while (true) {
      char c;
      if (!Bytes(&c, 1, what)) return false;
      if (c == '\0') return true;
      if (out->size() >= kMaxImageNameLength) return Fail(what, "name longer than 4096 bytes");
      out->push_back(c);
    }
  }

  bool AtEnd(const std::string& what) {
    if (!ok_) return false;
    if (remaining() != 0) {
      return Fail(what, std::to_string(remaining()) + " unexpected trailing bytes");
    }
    return true;
  }

 private:
  std::istream& stream_;
  std::string name_;
  bool ok_ = true;
  std::string error_;
  uint64_t start_ = 0;
  uint64_t size_ = 0;
  uint64_t offset_ = 0;
};

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

bool Finite(const double* v, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(v[i])) return false;
  }
  return true;
}

std::string Label(const char* kind, uint64_t id, uint64_t index) {
  return std::string(kind) + " " + std::to_string(id) + " (#" + std::to_string(index) + ")";
}

}  // namespace

std::optional<size_t> ColmapCameraModelNumParams(int model_id) {
  static constexpr size_t kNumParams[] = {3, 4, 4, 5, 8, 8, 12, 5, 4, 5, 12};
  if (model_id < 0 || model_id > 10) return std::nullopt;
  return kNumParams[model_id];
}

std::string ColmapCameraModelName(int model_id) {
  static const char* const kNames[] = {"SIMPLE_PINHOLE",        "PINHOLE",        "SIMPLE_RADIAL",
                                       "RADIAL",                "OPENCV",         "OPENCV_FISHEYE",
                                       "FULL_OPENCV",           "FOV",            "SIMPLE_RADIAL_FISHEYE",
                                       "RADIAL_FISHEYE",        "THIN_PRISM_FISHEYE"};
  if (model_id < 0 || model_id > 10) return "UNKNOWN";
  return kNames[model_id];
}

std::optional<std::map<uint32_t, ColmapCamera>> ReadColmapCamerasBinary(std::istream& stream,
                                                                       const std::string& name,
                                                                       std::string* error) {
  ByteReader in(stream, name);
  // Smallest camera record: id, model, width, height and 3 parameters.
  constexpr uint64_t kMinCameraBytes = 4 + 4 + 8 + 8 + 3 * 8;
  uint64_t count = 0;
  std::map<uint32_t, ColmapCamera> cameras;
  if (in.Count(&count, kMinCameraBytes, "camera count")) {
    for (uint64_t i = 0; i < count && in.ok(); ++i) {
      ColmapCamera camera;
      const std::string what = "camera #" + std::to_string(i);
      if (!in.Value(&camera.camera_id, what) || !in.Value(&camera.model_id, what) ||
          !in.Value(&camera.width, what) || !in.Value(&camera.height, what)) {
        break;
      }
      const std::string label = Label("camera", camera.camera_id, i);
      const std::optional<size_t> num_params = ColmapCameraModelNumParams(camera.model_id);
      if (!num_params) {
        in.Fail(label, "unknown camera model id " + std::to_string(camera.model_id));
        break;
      }
      if (camera.width == 0 || camera.height == 0 || camera.width > (1u << 20) ||
          camera.height > (1u << 20)) {
        in.Fail(label, "implausible image size " + std::to_string(camera.width) + "x" +
                           std::to_string(camera.height));
        break;
      }
      camera.params.resize(*num_params);
      if (!in.Bytes(camera.params.data(), camera.params.size() * sizeof(double), label)) break;
      if (!Finite(camera.params.data(), camera.params.size())) {
        in.Fail(label, "non-finite camera parameter");
        break;
      }
      // Every model starts with its focal length(s).
      if (!(camera.params[0] > 0.0)) {
        in.Fail(label, "non-positive focal length");
        break;
      }
      if (!cameras.emplace(camera.camera_id, std::move(camera)).second) {
        in.Fail(label, "duplicate camera id");
        break;
      }
    }
  }
  if (in.ok()) in.AtEnd("end of file");
  if (!in.ok()) {
    SetError(error, in.error());
    return std::nullopt;
  }
  return cameras;
}

std::optional<std::map<uint32_t, ColmapImage>> ReadColmapImagesBinary(std::istream& stream,
                                                                     const std::string& name,
                                                                     std::string* error) {
  ByteReader in(stream, name);
  // Smallest image record: id, pose, camera id, an empty name and the point count.
  constexpr uint64_t kMinImageBytes = 4 + 7 * 8 + 4 + 1 + 8;
  constexpr uint64_t kPoint2DBytes = 8 + 8 + 8;
  uint64_t count = 0;
  std::map<uint32_t, ColmapImage> images;
  std::set<std::string> names;
  if (in.Count(&count, kMinImageBytes, "image count")) {
    for (uint64_t i = 0; i < count && in.ok(); ++i) {
      ColmapImage image;
      std::string what = "image #" + std::to_string(i);
      double q[4], t[3];
      if (!in.Value(&image.image_id, what)) break;
      const std::string label = Label("image", image.image_id, i);
      if (!in.Bytes(q, sizeof(q), label) || !in.Bytes(t, sizeof(t), label) ||
          !in.Value(&image.camera_id, label) || !in.String(&image.name, label)) {
        break;
      }
      if (!Finite(q, 4) || !Finite(t, 3)) {
        in.Fail(label, "non-finite pose");
        break;
      }
      const Eigen::Quaterniond rotation(q[0], q[1], q[2], q[3]);
      if (!core::IsUnitQuaternion(rotation, kColmapQuaternionTolerance)) {
        in.Fail(label, "quaternion norm " + std::to_string(rotation.norm()) + " is not 1");
        break;
      }
      if (image.name.empty()) {
        in.Fail(label, "empty image name");
        break;
      }
      image.cam_from_world = core::Rigid3d(rotation.normalized(), Eigen::Vector3d(t[0], t[1], t[2]));
      image.world_from_camera = image.cam_from_world.Inverse();
      uint64_t num_points2d = 0;
      if (!in.Count(&num_points2d, kPoint2DBytes, label + " point2D count")) break;
      image.points2d.resize(num_points2d);
      // One read for all records (the count was checked against the remaining bytes).
      std::vector<char> block(num_points2d * kPoint2DBytes);
      if (!in.Bytes(block.data(), block.size(), label + " points2D")) break;
      for (uint64_t j = 0; j < num_points2d; ++j) {
        double xy[2];
        uint64_t id = 0;
        std::memcpy(xy, block.data() + j * kPoint2DBytes, sizeof(xy));
        std::memcpy(&id, block.data() + j * kPoint2DBytes + sizeof(xy), sizeof(id));
        if (!Finite(xy, 2)) {
          in.Fail(label, "point2D " + std::to_string(j) + " has a non-finite position");
          break;
        }
        image.points2d[j].xy = Eigen::Vector2d(xy[0], xy[1]);
        image.points2d[j].point3d_id = id;
      }
      if (!in.ok()) break;
      if (!names.insert(image.name).second) {
        in.Fail(label, "duplicate image name \"" + image.name + "\"");
        break;
      }
      const uint32_t id = image.image_id;
      if (!images.emplace(id, std::move(image)).second) {
        in.Fail(label, "duplicate image id");
        break;
      }
    }
  }
  if (in.ok()) in.AtEnd("end of file");
  if (!in.ok()) {
    SetError(error, in.error());
    return std::nullopt;
  }
  return images;
}

std::optional<std::map<uint64_t, ColmapPoint3D>> ReadColmapPoints3DBinary(
    std::istream& stream, const std::string& name, std::string* error) {
  ByteReader in(stream, name);
  // Smallest point record: id, xyz, rgb, error, track length (an empty track is rejected below).
  constexpr uint64_t kMinPointBytes = 8 + 3 * 8 + 3 + 8 + 8;
  constexpr uint64_t kTrackElementBytes = 4 + 4;
  uint64_t count = 0;
  std::map<uint64_t, ColmapPoint3D> points;
  if (in.Count(&count, kMinPointBytes, "point3D count")) {
    for (uint64_t i = 0; i < count && in.ok(); ++i) {
      ColmapPoint3D point;
      double xyz[3];
      if (!in.Value(&point.point3d_id, "point3D #" + std::to_string(i))) break;
      const std::string label = Label("point3D", point.point3d_id, i);
      uint64_t track_length = 0;
      if (!in.Bytes(xyz, sizeof(xyz), label) || !in.Bytes(point.rgb, 3, label) ||
          !in.Value(&point.error, label) ||
          !in.Count(&track_length, kTrackElementBytes, label + " track length")) {
        break;
      }
      if (point.point3d_id == kColmapInvalidPoint3dId) {
        in.Fail(label, "reserved (invalid) point3D id");
        break;
      }
      if (!Finite(xyz, 3) || !std::isfinite(point.error)) {
        in.Fail(label, "non-finite position or error");
        break;
      }
      if (track_length == 0) {
        in.Fail(label, "empty track");
        break;
      }
      point.xyz = Eigen::Vector3d(xyz[0], xyz[1], xyz[2]);
      point.track.resize(track_length);
      std::vector<char> block(track_length * kTrackElementBytes);
      if (!in.Bytes(block.data(), block.size(), label + " track")) break;
      for (uint64_t j = 0; j < track_length; ++j) {
        std::memcpy(&point.track[j].image_id, block.data() + j * kTrackElementBytes, 4);
        std::memcpy(&point.track[j].point2d_idx, block.data() + j * kTrackElementBytes + 4, 4);
      }
      const uint64_t id = point.point3d_id;
      if (!points.emplace(id, std::move(point)).second) {
        in.Fail(label, "duplicate point3D id");
        break;
      }
    }
  }
  if (in.ok()) in.AtEnd("end of file");
  if (!in.ok()) {
    SetError(error, in.error());
    return std::nullopt;
  }
  return points;
}

bool ValidateColmapModel(const ColmapModel& model, std::string* error) {
  const std::string& name = model.name;
  for (const auto& [id, image] : model.images) {
    if (!model.cameras.count(image.camera_id)) {
      return SetError(error, name + ": image " + std::to_string(id) + " (" + image.name +
                                 ") references missing camera " +
                                 std::to_string(image.camera_id));
    }
    for (size_t j = 0; j < image.points2d.size(); ++j) {
      const uint64_t point_id = image.points2d[j].point3d_id;
      if (point_id == kColmapInvalidPoint3dId) continue;
      const auto it = model.points3d.find(point_id);
      if (it == model.points3d.end()) {
        return SetError(error, name + ": image " + std::to_string(id) + " point2D " +
                                   std::to_string(j) + " references missing point3D " +
                                   std::to_string(point_id));
      }
    }
  }
  size_t num_observations = 0;
  for (const auto& [id, point] : model.points3d) {
    for (const ColmapTrackElement& element : point.track) {
      const auto it = model.images.find(element.image_id);
      const std::string where = name + ": point3D " + std::to_string(id) + " track element (" +
                                std::to_string(element.image_id) + ", " +
                                std::to_string(element.point2d_idx) + ")";
      if (it == model.images.end()) return SetError(error, where + ": missing image");
      if (element.point2d_idx >= it->second.points2d.size()) {
        return SetError(error, where + ": point2D index out of range (image has " +
                                   std::to_string(it->second.points2d.size()) + ")");
      }
      if (it->second.points2d[element.point2d_idx].point3d_id != id) {
        return SetError(error, where + ": the image's point2D does not point back to it");
      }
      ++num_observations;
    }
  }
  // Every triangulated point2D appears in its point's track (the back references above make the
  // track -> image direction exact; equal counts make it a bijection).
  size_t num_triangulated = 0;
  for (const auto& [id, image] : model.images) {
    for (const ColmapPoint2D& p : image.points2d) {
      if (p.point3d_id != kColmapInvalidPoint3dId) ++num_triangulated;
    }
  }
  if (num_triangulated != num_observations) {
    return SetError(error, name + ": " + std::to_string(num_triangulated) +
                               " triangulated point2Ds but " + std::to_string(num_observations) +
                               " track elements");
  }
  return true;
}

std::optional<ColmapModel> ReadColmapModel(std::istream& cameras, std::istream& images,
                                           std::istream& points3d, const std::string& name,
                                           std::string* error) {
  ColmapModel model;
  model.name = name;
  const std::string prefix = name.empty() ? "" : name + "/";
  auto c = ReadColmapCamerasBinary(cameras, prefix + "cameras.bin", error);
  if (!c) return std::nullopt;
  auto i = ReadColmapImagesBinary(images, prefix + "images.bin", error);
  if (!i) return std::nullopt;
  auto p = ReadColmapPoints3DBinary(points3d, prefix + "points3D.bin", error);
  if (!p) return std::nullopt;
  model.cameras = std::move(*c);
  model.images = std::move(*i);
  model.points3d = std::move(*p);
  if (!ValidateColmapModel(model, error)) return std::nullopt;
  return model;
}

std::optional<ColmapModel> ReadColmapModel(const std::filesystem::path& dir, std::string* error) {
  std::ifstream files[3];
  const char* const kNames[3] = {"cameras.bin", "images.bin", "points3D.bin"};
  for (int k = 0; k < 3; ++k) {
    const std::filesystem::path path = dir / kNames[k];
    files[k].open(path, std::ios::binary);
    if (!files[k]) {
      SetError(error, path.string() + ": cannot open");
      return std::nullopt;
    }
  }
  return ReadColmapModel(files[0], files[1], files[2], dir.string(), error);
}

std::optional<std::vector<std::filesystem::path>> ColmapModelFolders(const std::filesystem::path& sparse_dir,
                                                                     std::string* error) {
  std::vector<std::pair<uint64_t, std::filesystem::path>> dirs;
  std::error_code ec;
  for (std::filesystem::directory_iterator it(sparse_dir, ec), end; !ec && it != end;
       it.increment(ec)) {
    const std::string leaf = it->path().filename().string();
    if (!it->is_directory(ec) || leaf.empty() ||
        leaf.find_first_not_of("0123456789") != std::string::npos || leaf.size() > 9) {
      continue;
    }
    dirs.emplace_back(std::stoull(leaf), it->path());
  }
  if (ec) {
    SetError(error, sparse_dir.string() + ": cannot list: " + ec.message());
    return std::nullopt;
  }
  std::sort(dirs.begin(), dirs.end());
  std::vector<std::filesystem::path> out;
  for (const auto& [index, dir] : dirs) {
    if (std::filesystem::exists(dir / "images.bin", ec)) out.push_back(dir);
  }
  return out;
}

namespace {

template <typename T>
void Put(std::ostream& out, const T& v) {
  out.write(reinterpret_cast<const char*>(&v), sizeof(T));
}

// Writes one file from what `fill` streams, atomically (core::WriteFileAtomically).
bool WriteFile(const std::filesystem::path& path, const std::function<void(std::ostream&)>& fill, std::string* error) {
  std::ostringstream out(std::ios::binary);
  fill(out);
  return core::WriteFileAtomically(path, out.str(), error);
}

}  // namespace

bool WriteColmapModel(const ColmapModel& model, const std::filesystem::path& dir, std::string* error) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) return SetError(error, dir.string() + ": cannot create: " + ec.message());
  const bool cameras = WriteFile(dir / "cameras.bin", [&](std::ostream& out) {
    Put<uint64_t>(out, model.cameras.size());
    for (const auto& [id, c] : model.cameras) {
      Put<uint32_t>(out, c.camera_id);
      Put<int32_t>(out, c.model_id);
      Put<uint64_t>(out, c.width);
      Put<uint64_t>(out, c.height);
      for (double v : c.params) Put<double>(out, v);
    }
  }, error);
  if (!cameras) return false;
  const bool images = WriteFile(dir / "images.bin", [&](std::ostream& out) {
    Put<uint64_t>(out, model.images.size());
    for (const auto& [id, im] : model.images) {
      Put<uint32_t>(out, im.image_id);
      const Eigen::Quaterniond& q = im.cam_from_world.rotation;
      for (double v : {q.w(), q.x(), q.y(), q.z()}) Put<double>(out, v);
      for (int i = 0; i < 3; ++i) Put<double>(out, im.cam_from_world.translation[i]);
      Put<uint32_t>(out, im.camera_id);
      out.write(im.name.c_str(), static_cast<std::streamsize>(im.name.size() + 1));
      Put<uint64_t>(out, im.points2d.size());
      for (const ColmapPoint2D& p : im.points2d) {
        Put<double>(out, p.xy.x());
        Put<double>(out, p.xy.y());
        Put<uint64_t>(out, p.point3d_id);
      }
    }
  }, error);
  if (!images) return false;
  return WriteFile(dir / "points3D.bin", [&](std::ostream& out) {
    Put<uint64_t>(out, model.points3d.size());
    for (const auto& [id, p] : model.points3d) {
      Put<uint64_t>(out, p.point3d_id);
      for (int i = 0; i < 3; ++i) Put<double>(out, p.xyz[i]);
      for (uint8_t c : p.rgb) Put<uint8_t>(out, c);
      Put<double>(out, p.error);
      Put<uint64_t>(out, p.track.size());
      for (const ColmapTrackElement& e : p.track) {
        Put<uint32_t>(out, e.image_id);
        Put<uint32_t>(out, e.point2d_idx);
      }
    }
  }, error);
}

std::optional<std::vector<ColmapModel>> ReadColmapModels(const std::filesystem::path& sparse_dir,
                                                         std::string* error) {
  std::vector<ColmapModel> models;
  std::error_code ec;
  if (std::filesystem::exists(sparse_dir / "images.bin", ec)) {
    auto model = ReadColmapModel(sparse_dir, error);
    if (!model) return std::nullopt;
    models.push_back(std::move(*model));
    return models;
  }
  const auto dirs = ColmapModelFolders(sparse_dir, error);
  if (!dirs) return std::nullopt;
  for (const auto& dir : *dirs) {
    auto model = ReadColmapModel(dir, error);
    if (!model) return std::nullopt;
    models.push_back(std::move(*model));
  }
  if (models.empty()) {
    SetError(error, sparse_dir.string() + ": no COLMAP model (no images.bin in it or in a "
                                          "numbered sub-folder)");
    return std::nullopt;
  }
  return models;
}

}  // namespace emloc::mapping
