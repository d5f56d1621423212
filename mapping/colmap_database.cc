#include "emloc/mapping/colmap_database.h"

#include <sqlite3.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <unordered_map>

namespace emloc::mapping {
namespace {

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

// The two image ids of a two_view_geometries pair_id (COLMAP: id1 * 2147483647 + id2, id1 <
// id2); false for ids outside (0, 2^32).
bool ImagesOfPair(int64_t pair_id, uint32_t* id1, uint32_t* id2) {
  constexpr int64_t kMaxImageId = 2147483647;
  const int64_t b = pair_id % kMaxImageId;
  const int64_t a = (pair_id - b) / kMaxImageId;
  if (a <= 0 || b <= 0 || a > UINT32_MAX || b > UINT32_MAX) return false;
  *id1 = static_cast<uint32_t>(a);
  *id2 = static_cast<uint32_t>(b);
  return true;
}

// Finalises a statement on scope exit.
struct Statement {
  sqlite3_stmt* stmt = nullptr;
  ~Statement() { sqlite3_finalize(stmt); }
};

}  // namespace

struct ColmapDatabase::Impl {
  sqlite3* db = nullptr;
  std::string name;
  ~Impl() { sqlite3_close(db); }

  bool Prepare(const char* sql, Statement* statement, std::string* error) const {
    if (sqlite3_prepare_v2(db, sql, -1, &statement->stmt, nullptr) != SQLITE_OK) {
      return SetError(error, name + ": " + sqlite3_errmsg(db) + " (in \"" + sql + "\")");
    }
    return true;
  }

  // rows, cols and the blob of the row with `image_id` from `table` (keypoints/descriptors).
  bool ReadBlob(const char* sql, uint32_t image_id, const char* table, int64_t* rows, int64_t* cols,
                std::vector<uint8_t>* bytes, std::string* error) const {
    Statement s;
    if (!Prepare(sql, &s, error)) return false;
    sqlite3_bind_int64(s.stmt, 1, image_id);
    const int rc = sqlite3_step(s.stmt);
    const std::string where = name + ": " + table + " of image " + std::to_string(image_id);
    if (rc == SQLITE_DONE) return SetError(error, where + ": no row");
    if (rc != SQLITE_ROW) return SetError(error, where + ": " + sqlite3_errmsg(db));
    *rows = sqlite3_column_int64(s.stmt, 0);
    *cols = sqlite3_column_int64(s.stmt, 1);
    const void* blob = sqlite3_column_blob(s.stmt, 2);
    const int size = sqlite3_column_bytes(s.stmt, 2);
    if (*rows < 0 || *cols < 0 || *rows > std::numeric_limits<uint32_t>::max() || *cols > 1024) {
      return SetError(error, where + ": bad shape " + std::to_string(*rows) + "x" +
                                 std::to_string(*cols));
    }
    bytes->assign(static_cast<const uint8_t*>(blob), static_cast<const uint8_t*>(blob) + size);
    return true;
  }
};

ColmapDatabase::ColmapDatabase() = default;
ColmapDatabase::~ColmapDatabase() = default;

bool ColmapDatabase::Open(const std::filesystem::path& path, std::string* error) {
  impl_.reset();
  auto impl = std::make_unique<Impl>();
  impl->name = path.string();
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    return SetError(error, impl->name + ": no such database file");
  }
  if (sqlite3_open_v2(impl->name.c_str(), &impl->db, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
    return SetError(error, impl->name + ": cannot open: " +
                               (impl->db ? sqlite3_errmsg(impl->db) : "out of memory"));
  }
  // A COLMAP database has these three tables; anything else is rejected up front.
  Statement s;
  if (!impl->Prepare("SELECT count(*) FROM sqlite_master WHERE type='table' AND name IN "
                     "('images','keypoints','descriptors')",
                     &s, error)) {
    return false;
  }
  if (sqlite3_step(s.stmt) != SQLITE_ROW || sqlite3_column_int(s.stmt, 0) != 3) {
    return SetError(error, impl->name + ": not a COLMAP database (tables images, keypoints, "
                                        "descriptors missing)");
  }
  impl_ = std::move(impl);
  return true;
}

bool ColmapDatabase::is_open() const { return impl_ != nullptr; }

std::optional<std::vector<ColmapDatabaseImage>> ColmapDatabase::ReadImages(
    std::string* error) const {
  if (!impl_) {
    SetError(error, "database not open");
    return std::nullopt;
  }
  Statement s;
  if (!impl_->Prepare("SELECT image_id, name, camera_id FROM images ORDER BY image_id", &s,
                      error)) {
    return std::nullopt;
  }
  std::vector<ColmapDatabaseImage> images;
  int rc;
  while ((rc = sqlite3_step(s.stmt)) == SQLITE_ROW) {
    ColmapDatabaseImage image;
    const int64_t id = sqlite3_column_int64(s.stmt, 0);
    const int64_t camera_id = sqlite3_column_int64(s.stmt, 2);
    const unsigned char* name = sqlite3_column_text(s.stmt, 1);
    if (id < 0 || id > std::numeric_limits<uint32_t>::max() || camera_id < 0 ||
        camera_id > std::numeric_limits<uint32_t>::max() || !name) {
      SetError(error, impl_->name + ": images: bad row (image_id " + std::to_string(id) + ")");
      return std::nullopt;
    }
    image.image_id = static_cast<uint32_t>(id);
    image.camera_id = static_cast<uint32_t>(camera_id);
    image.name = reinterpret_cast<const char*>(name);
    images.push_back(std::move(image));
  }
  if (rc != SQLITE_DONE) {
    SetError(error, impl_->name + ": images: " + sqlite3_errmsg(impl_->db));
    return std::nullopt;
  }
  return images;
}

std::optional<std::map<uint32_t, size_t>> ColmapDatabase::ReadVerifiedPartnerCounts(
    std::string* error) const {
  if (!impl_ || !impl_->db) {
    SetError(error, "database not open");
    return std::nullopt;
  }
  Statement s;
  if (!impl_->Prepare("SELECT pair_id FROM two_view_geometries WHERE rows > 0", &s, error)) {
    return std::nullopt;
  }
  std::map<uint32_t, size_t> counts;
  int rc;
  while ((rc = sqlite3_step(s.stmt)) == SQLITE_ROW) {
    uint32_t id1 = 0, id2 = 0;
    if (!ImagesOfPair(sqlite3_column_int64(s.stmt, 0), &id1, &id2)) continue;
    ++counts[id1];
    ++counts[id2];
  }
  if (rc != SQLITE_DONE) {
    SetError(error, impl_->name + ": two_view_geometries: " + sqlite3_errmsg(impl_->db));
    return std::nullopt;
  }
  return counts;
}

std::optional<std::vector<ColmapVerifiedMatches>> ColmapDatabase::ReadVerifiedMatches(
    const std::function<bool(uint32_t, uint32_t)>& want, std::string* error) const {
  if (!impl_ || !impl_->db) {
    SetError(error, "database not open");
    return std::nullopt;
  }
  Statement s;
  if (!impl_->Prepare("SELECT pair_id, rows, cols, data FROM two_view_geometries WHERE rows > 0", &s, error)) {
    return std::nullopt;
  }
  std::vector<ColmapVerifiedMatches> out;
  int rc;
  while ((rc = sqlite3_step(s.stmt)) == SQLITE_ROW) {
    uint32_t id1 = 0, id2 = 0;
    if (!ImagesOfPair(sqlite3_column_int64(s.stmt, 0), &id1, &id2) || !want(id1, id2)) continue;
    const int64_t rows = sqlite3_column_int64(s.stmt, 1);
    const int64_t cols = sqlite3_column_int64(s.stmt, 2);
    const void* blob = sqlite3_column_blob(s.stmt, 3);
    const int64_t size = sqlite3_column_bytes(s.stmt, 3);
    const std::string where = impl_->name + ": two_view_geometries of images " + std::to_string(id1) + " and " +
                              std::to_string(id2);
    if (cols != 2 || rows < 0 || rows > std::numeric_limits<uint32_t>::max()) {
      SetError(error, where + ": bad shape " + std::to_string(rows) + "x" + std::to_string(cols));
      return std::nullopt;
    }
    if (size != rows * 2 * static_cast<int64_t>(sizeof(uint32_t)) || (rows > 0 && blob == nullptr)) {
      SetError(error, where + ": " + std::to_string(size) + " bytes for " + std::to_string(rows) + " matches");
      return std::nullopt;
    }
    ColmapVerifiedMatches m;
    m.image_id1 = id1;
    m.image_id2 = id2;
    std::vector<uint32_t> raw(static_cast<size_t>(rows) * 2);
    if (rows > 0) std::memcpy(raw.data(), blob, static_cast<size_t>(size));
    m.point2d_idx.reserve(static_cast<size_t>(rows));
    for (size_t i = 0; i < static_cast<size_t>(rows); ++i) m.point2d_idx.emplace_back(raw[2 * i], raw[2 * i + 1]);
    out.push_back(std::move(m));
  }
  if (rc != SQLITE_DONE) {
    SetError(error, impl_->name + ": two_view_geometries: " + sqlite3_errmsg(impl_->db));
    return std::nullopt;
  }
  return out;
}

std::optional<ColmapKeypoints> ColmapDatabase::ReadKeypoints(uint32_t image_id,
                                                             std::string* error) const {
  if (!impl_) {
    SetError(error, "database not open");
    return std::nullopt;
  }
  int64_t rows = 0, cols = 0;
  std::vector<uint8_t> bytes;
  if (!impl_->ReadBlob("SELECT rows, cols, data FROM keypoints WHERE image_id = ?", image_id,
                       "keypoints", &rows, &cols, &bytes, error)) {
    return std::nullopt;
  }
  const std::string where = impl_->name + ": keypoints of image " + std::to_string(image_id);
  if (rows > 0 && cols != 2 && cols != 4 && cols != 6) {
    SetError(error, where + ": " + std::to_string(cols) + " columns (expected 2, 4 or 6)");
    return std::nullopt;
  }
  if (static_cast<uint64_t>(bytes.size()) != static_cast<uint64_t>(rows * cols) * sizeof(float)) {
    SetError(error, where + ": blob has " + std::to_string(bytes.size()) + " bytes, expected " +
                        std::to_string(rows * cols * 4));
    return std::nullopt;
  }
  ColmapKeypoints keypoints;
  keypoints.rows = static_cast<uint32_t>(rows);
  keypoints.cols = static_cast<uint32_t>(cols);
  keypoints.data.resize(static_cast<size_t>(rows * cols));
  if (!bytes.empty()) std::memcpy(keypoints.data.data(), bytes.data(), bytes.size());
  return keypoints;
}

std::optional<ColmapDescriptors> ColmapDatabase::ReadDescriptors(uint32_t image_id,
                                                                 std::string* error) const {
  if (!impl_) {
    SetError(error, "database not open");
    return std::nullopt;
  }
  int64_t rows = 0, cols = 0;
  ColmapDescriptors descriptors;
  if (!impl_->ReadBlob("SELECT rows, cols, data FROM descriptors WHERE image_id = ?", image_id,
                       "descriptors", &rows, &cols, &descriptors.data, error)) {
    return std::nullopt;
  }
  const std::string where = impl_->name + ": descriptors of image " + std::to_string(image_id);
  if (rows > 0 && cols != static_cast<int64_t>(core::kSiftDescriptorSize)) {
    SetError(error, where + ": " + std::to_string(cols) + " columns (expected 128)");
    return std::nullopt;
  }
  if (static_cast<uint64_t>(descriptors.data.size()) !=
      static_cast<uint64_t>(rows) * core::kSiftDescriptorSize) {
    SetError(error, where + ": blob has " + std::to_string(descriptors.data.size()) +
                        " bytes, expected " + std::to_string(rows * 128));
    return std::nullopt;
  }
  descriptors.rows = static_cast<uint32_t>(rows);
  return descriptors;
}

size_t MedoidIndex(const std::vector<const uint8_t*>& descriptors) {
  const size_t n = descriptors.size();
  if (n <= 1) return 0;
  // The distances are integer squared sums; their square roots are summed in index order, so the
  // same set in another order can differ in the last bits. Sums within this relative tolerance are
  // ties, broken by the byte-wise smaller descriptor: the choice never depends on the track order.
  constexpr double kTieTolerance = 1e-12;
  std::vector<double> sums(n, 0.0);
  for (size_t i = 0; i < n; ++i) {
    for (size_t j = i + 1; j < n; ++j) {
      int64_t d2 = 0;
      for (size_t k = 0; k < core::kSiftDescriptorSize; ++k) {
        const int diff = int{descriptors[i][k]} - int{descriptors[j][k]};
        d2 += diff * diff;
      }
      const double d = std::sqrt(static_cast<double>(d2));
      sums[i] += d;
      sums[j] += d;
    }
  }
  size_t best = 0;
  for (size_t i = 1; i < n; ++i) {
    const double tolerance = kTieTolerance * std::max(sums[i], sums[best]);
    if (sums[i] < sums[best] - tolerance) {
      best = i;
    } else if (sums[i] <= sums[best] + tolerance &&
               std::memcmp(descriptors[i], descriptors[best], core::kSiftDescriptorSize) < 0) {
      best = i;
    }
  }
  return best;
}

std::optional<std::map<uint64_t, core::SiftDescriptor>> ComputePointDescriptors(
    const ColmapModel& model, const ColmapDatabase& database, std::string* error,
    PointDescriptorStats* stats) {
  PointDescriptorStats local;
  const auto db_images = database.ReadImages(error);
  if (!db_images) return std::nullopt;
  std::unordered_map<uint32_t, std::string> db_names;
  for (const auto& image : *db_images) db_names.emplace(image.image_id, image.name);

  // Only the observed descriptors are kept (a few per point), never a whole image's rows, so
  // memory stays proportional to the number of observations.
  std::unordered_map<uint64_t, std::vector<core::SiftDescriptor>> observed;
  for (const auto& [image_id, image] : model.images) {
    const auto name = db_names.find(image_id);
    if (name == db_names.end() || name->second != image.name) {
      SetError(error, model.name + ": image " + std::to_string(image_id) + " (" + image.name +
                          ") is not in the database under that id");
      return std::nullopt;
    }
    const auto descriptors = database.ReadDescriptors(image_id, error);
    if (!descriptors) return std::nullopt;
    for (size_t j = 0; j < image.points2d.size(); ++j) {
      const uint64_t point_id = image.points2d[j].point3d_id;
      if (point_id == kColmapInvalidPoint3dId) continue;
      if (j >= descriptors->rows) {
        SetError(error, model.name + ": image " + std::to_string(image_id) + " point2D " +
                            std::to_string(j) + " has no descriptor (the database holds " +
                            std::to_string(descriptors->rows) + ")");
        return std::nullopt;
      }
      core::SiftDescriptor d;
      std::memcpy(d.data(), descriptors->Row(static_cast<uint32_t>(j)), d.size());
      observed[point_id].push_back(d);
      ++local.observations;
    }
  }
  std::map<uint64_t, core::SiftDescriptor> result;
  for (const auto& [point_id, point] : model.points3d) {
    const auto it = observed.find(point_id);
    if (it == observed.end() || it->second.empty()) {
      SetError(error, model.name + ": point3D " + std::to_string(point_id) +
                          " has no observed descriptor");
      return std::nullopt;
    }
    std::vector<const uint8_t*> rows;
    rows.reserve(it->second.size());
    for (const auto& d : it->second) rows.push_back(d.data());
    result.emplace(point_id, it->second[MedoidIndex(rows)]);
    ++local.points;
  }
  if (stats) *stats = local;
  return result;
}

}  // namespace emloc::mapping
