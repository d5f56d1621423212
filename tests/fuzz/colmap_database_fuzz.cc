// Fuzz target: COLMAP's database.db reader (mapping/colmap_database.h).
//
// Input: the bytes of an SQLite file. They are written to a scratch folder, opened read-only with
// ColmapDatabase::Open, and every read the mapping pipeline makes is done: the images, each
// image's keypoints and descriptors, the verified partner counts and every verified match.
// Returned blobs must have the sizes their shapes claim.

#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "emloc/mapping/colmap_database.h"
#include "tests/fuzz/fuzz_support.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  // SQLite may add "-wal" / "-shm" / "-journal" files beside a WAL or hot-journal database:
  // a scratch folder takes them all.
  const emloc::fuzz::ScratchFolder folder;
  const std::filesystem::path path = folder.path() / "database.db";
  if (!emloc::fuzz::WriteFile(path, reinterpret_cast<const char*>(data), size)) return 0;
  emloc::mapping::ColmapDatabase database;
  std::string error;
  if (!database.Open(path, &error)) return 0;
  if (const auto images = database.ReadImages(&error)) {
    for (const emloc::mapping::ColmapDatabaseImage& image : *images) {
      if (const auto k = database.ReadKeypoints(image.image_id, &error)) {
        if (k->data.size() != size_t{k->rows} * k->cols) std::abort();
      }
      if (const auto d = database.ReadDescriptors(image.image_id, &error)) {
        if (d->data.size() != size_t{d->rows} * emloc::core::kSiftDescriptorSize) std::abort();
      }
    }
  }
  (void)database.ReadVerifiedPartnerCounts(&error);
  (void)database.ReadVerifiedMatches([](uint32_t, uint32_t) { return true; }, &error);
  return 0;
}
