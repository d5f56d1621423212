// Fuzz target: COLMAP's binary sparse model readers (mapping/colmap_model.h).
//
// Input: byte 0 selects what the rest is (modulo 4):
//   0 cameras.bin, 1 images.bin, 2 points3D.bin (one reader, from a stream),
//   3 a whole model: u32 little-endian size of cameras.bin, u32 size of images.bin, then the
//     three files back to back (points3D.bin takes the rest). The three are written into a
//     scratch folder and read with ReadColmapModel(dir), which adds the cross-file checks.

#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <string>

#include "emloc/mapping/colmap_model.h"
#include "tests/fuzz/fuzz_support.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const std::string rest(reinterpret_cast<const char*>(data) + 1, size - 1);
  std::string error;
  switch (data[0] % 4) {
    case 0: {
      std::istringstream in(rest);
      (void)emloc::mapping::ReadColmapCamerasBinary(in, "cameras.bin", &error);
      break;
    }
    case 1: {
      std::istringstream in(rest);
      (void)emloc::mapping::ReadColmapImagesBinary(in, "images.bin", &error);
      break;
    }
    case 2: {
      std::istringstream in(rest);
      (void)emloc::mapping::ReadColmapPoints3DBinary(in, "points3D.bin", &error);
      break;
    }
    default: {
      if (rest.size() < 8) return 0;
      uint32_t cameras_size = 0, images_size = 0;
      std::memcpy(&cameras_size, rest.data(), 4);
      std::memcpy(&images_size, rest.data() + 4, 4);
      const size_t body = rest.size() - 8;
      if (cameras_size > body || images_size > body - cameras_size) return 0;
      const emloc::fuzz::ScratchFolder folder;
      const char* p = rest.data() + 8;
      if (!emloc::fuzz::WriteFile(folder.path() / "cameras.bin", p, cameras_size) ||
          !emloc::fuzz::WriteFile(folder.path() / "images.bin", p + cameras_size, images_size) ||
          !emloc::fuzz::WriteFile(folder.path() / "points3D.bin", p + cameras_size + images_size,
                     body - cameras_size - images_size)) {
        return 0;
      }
      const std::optional<emloc::mapping::ColmapModel> model =
          emloc::mapping::ReadColmapModel(folder.path(), &error);
      // A model that reads must pass the cross-file checks on its own.
      if (model && !emloc::mapping::ValidateColmapModel(*model, &error)) std::abort();
      break;
    }
  }
  return 0;
}
