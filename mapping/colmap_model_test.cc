#include "emloc/mapping/colmap_model.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <functional>
#include <fstream>
#include <sstream>

#include "tests/testing/test_env.h"

namespace emloc::mapping {
namespace {

constexpr char kReference[] = "corridor/floor1_reference";

std::string ReadBytes(const std::filesystem::path& path) {
  std::ifstream file(path, std::ios::binary);
  std::ostringstream s;
  s << file.rdbuf();
  return s.str();
}

template <typename T>
void Put(std::string* bytes, T value) {
  bytes->append(reinterpret_cast<const char*>(&value), sizeof(T));
}

// A two-image, one-point model, built byte by byte.
struct TinyModel {
  std::string cameras, images, points;
  TinyModel() {
    Put<uint64_t>(&cameras, 1);
    Put<uint32_t>(&cameras, 1);
    Put<int32_t>(&cameras, 0);  // SIMPLE_PINHOLE
    Put<uint64_t>(&cameras, 640);
    Put<uint64_t>(&cameras, 480);
    for (double p : {500.0, 320.0, 240.0}) Put<double>(&cameras, p);
    Put<uint64_t>(&images, 2);
    for (uint32_t id : {1u, 2u}) {
      Put<uint32_t>(&images, id);
      for (double q : {1.0, 0.0, 0.0, 0.0}) Put<double>(&images, q);
      for (double t : {0.0, 0.0, id == 1 ? 0.0 : -1.0}) Put<double>(&images, t);
      Put<uint32_t>(&images, 1);
      images += id == 1 ? "a.png" : "b.png";
      images.push_back('\0');
      Put<uint64_t>(&images, 1);
      Put<double>(&images, 320.0);
      Put<double>(&images, 240.0);
      Put<uint64_t>(&images, 7);
    }
    Put<uint64_t>(&points, 1);
    Put<uint64_t>(&points, 7);
    for (double x : {0.0, 0.0, 5.0}) Put<double>(&points, x);
    points += std::string("\x10\x20\x30", 3);
    Put<double>(&points, 0.5);
    Put<uint64_t>(&points, 2);
    for (uint32_t id : {1u, 2u}) {
      Put<uint32_t>(&points, id);
      Put<uint32_t>(&points, 0);
    }
  }
  std::optional<ColmapModel> Read(std::string* error) const {
    std::istringstream c(cameras), i(images), p(points);
    return ReadColmapModel(c, i, p, "tiny", error);
  }
};

TEST(ColmapModel, ReadsTinyModelAndConvertsPoses) {
  std::string error;
  const auto model = TinyModel().Read(&error);
  ASSERT_TRUE(model) << error;
  ASSERT_EQ(model->images.size(), 2u);
  // cam_from_world t = (0, 0, -1) with identity rotation: the camera centre is at z = +1.
  EXPECT_TRUE(model->images.at(2).world_from_camera.translation.isApprox(Eigen::Vector3d(0, 0, 1)));
  EXPECT_EQ(model->points3d.at(7).track.size(), 2u);
  EXPECT_EQ(model->points3d.at(7).rgb[2], 0x30);
}

TEST(ColmapModel, EveryTruncationIsACleanError) {
  const TinyModel tiny;
  for (int which = 0; which < 3; ++which) {
    const std::string& full = which == 0 ? tiny.cameras : which == 1 ? tiny.images : tiny.points;
    for (size_t cut = 0; cut < full.size(); ++cut) {
      TinyModel broken = tiny;
      std::string& bytes = which == 0 ? broken.cameras : which == 1 ? broken.images : broken.points;
      bytes = full.substr(0, cut);
      std::string error;
      EXPECT_FALSE(broken.Read(&error)) << "file " << which << " cut at " << cut;
      EXPECT_NE(error.find(".bin"), std::string::npos) << error;
    }
  }
}

TEST(ColmapModel, CorruptValuesAreNamed) {
  struct Case {
    std::function<void(TinyModel*)> corrupt;
    std::string expected;
  };
  const std::vector<Case> cases = {
      {[](TinyModel* m) { m->cameras[12] = 42; }, "unknown camera model id 42"},
      {[](TinyModel* m) { std::memset(&m->cameras[0], 0xFF, 8); }, "count"},
      {[](TinyModel* m) { std::memset(&m->images[0], 0xFF, 8); }, "count"},
      {[](TinyModel* m) { std::memset(&m->points[0], 0x7F, 8); }, "count"},
      {[](TinyModel* m) {
         const double two = 2.0;
         std::memcpy(&m->images[12], &two, 8);  // qw of image 1
       },
       "quaternion norm"},
      {[](TinyModel* m) {
         const double nan = std::nan("");
         std::memcpy(&m->points[8 + 8], &nan, 8);  // y of the point
       },
       "non-finite"},
      {[](TinyModel* m) { m->points[8 + 8 + 24 + 3 + 8] = 50; }, "track length"},  // huge track
      {[](TinyModel* m) { m->cameras += "x"; }, "trailing bytes"},
      {[](TinyModel* m) {
         // Image 2's observation points at a missing point3D.
         const uint64_t bad = 99;
         std::memcpy(&m->images[m->images.size() - 8], &bad, 8);
       },
       "missing point3D 99"},
      {[](TinyModel* m) {
         const uint32_t bad_image = 5;
         std::memcpy(&m->points[m->points.size() - 8], &bad_image, 4);
       },
       "missing image"},
      {[](TinyModel* m) {
         const uint32_t bad_index = 3;
         std::memcpy(&m->points[m->points.size() - 4], &bad_index, 4);
       },
       "out of range"},
      {[](TinyModel* m) {
         const uint32_t bad_camera = 9;
         std::memcpy(&m->images[8 + 4 + 56], &bad_camera, 4);
       },
       "missing camera 9"},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    TinyModel model;
    cases[i].corrupt(&model);
    std::string error;
    EXPECT_FALSE(model.Read(&error)) << "case " << i;
    EXPECT_NE(error.find(cases[i].expected), std::string::npos) << "case " << i << ": " << error;
  }
}

TEST(ColmapModel, ParamCountsOfAllModels) {
  const size_t expected[] = {3, 4, 4, 5, 8, 8, 12, 5, 4, 5, 12};
  for (int id = 0; id <= 10; ++id) EXPECT_EQ(ColmapCameraModelNumParams(id), expected[id]);
  EXPECT_FALSE(ColmapCameraModelNumParams(11));
  EXPECT_FALSE(ColmapCameraModelNumParams(-1));
}

TEST(ColmapModel, ReadsTheSharedReferenceModel) {
  EMLOC_REQUIRE_SHARED_DATA(kReference);
  const auto dir = testing::SharedDataDir() / kReference;
  std::string error;
  const auto models = ReadColmapModels(dir / "sparse", &error);
  ASSERT_TRUE(models) << error;
  ASSERT_EQ(models->size(), 1u);
  const ColmapModel& model = models->front();
  EXPECT_EQ(model.cameras.size(), 1u);
  EXPECT_EQ(model.cameras.begin()->second.model_id, 2);  // SIMPLE_RADIAL
  EXPECT_EQ(model.images.size(), 500u);
  EXPECT_EQ(model.points3d.size(), 16685u);

  // Every pose equals poses.txt (camera_from_world) and world_from_camera is its inverse.
  std::ifstream poses(dir / "poses.txt");
  std::map<std::string, core::Rigid3d> expected;
  std::string line;
  while (std::getline(poses, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream s(line);
    std::string name;
    double qw, qx, qy, qz, tx, ty, tz;
    s >> name >> qw >> qx >> qy >> qz >> tx >> ty >> tz;
    expected[name] = core::Rigid3d(Eigen::Quaterniond(qw, qx, qy, qz), Eigen::Vector3d(tx, ty, tz));
  }
  ASSERT_EQ(expected.size(), 500u);
  for (const auto& [id, image] : model.images) {
    ASSERT_TRUE(expected.count(image.name)) << image.name;
    EXPECT_TRUE(core::ApproxEqual(image.cam_from_world, expected.at(image.name), 1e-9, 1e-9))
        << image.name;
    const core::Rigid3d identity = image.world_from_camera * image.cam_from_world;
    EXPECT_LT(identity.translation.norm(), 1e-9);
  }
}

TEST(ColmapModel, WrittenModelReadsBackUnchanged) {
  EMLOC_REQUIRE_SHARED_DATA(kReference);
  std::string error;
  const auto models = ReadColmapModels(testing::SharedDataDir() / kReference / "sparse", &error);
  ASSERT_TRUE(models) << error;
  const ColmapModel& model = models->front();
  testing::TempDir dir;
  ASSERT_TRUE(WriteColmapModel(model, dir.path() / "m", &error)) << error;
  const auto back = ReadColmapModel(dir.path() / "m", &error);
  ASSERT_TRUE(back) << error;
  ASSERT_EQ(back->cameras.size(), model.cameras.size());
  for (const auto& [id, c] : model.cameras) {
    const ColmapCamera& b = back->cameras.at(id);
    EXPECT_EQ(b.model_id, c.model_id);
    EXPECT_EQ(b.width, c.width);
    EXPECT_EQ(b.height, c.height);
    EXPECT_EQ(b.params, c.params);
  }
  ASSERT_EQ(back->images.size(), model.images.size());
  for (const auto& [id, im] : model.images) {
    const ColmapImage& b = back->images.at(id);
    EXPECT_EQ(b.name, im.name);
    EXPECT_EQ(b.camera_id, im.camera_id);
    EXPECT_EQ(b.cam_from_world.rotation.coeffs(), im.cam_from_world.rotation.coeffs());
    EXPECT_EQ(b.cam_from_world.translation, im.cam_from_world.translation);
    ASSERT_EQ(b.points2d.size(), im.points2d.size());
    for (size_t k = 0; k < im.points2d.size(); ++k) {
      ASSERT_EQ(b.points2d[k].xy, im.points2d[k].xy) << im.name << " " << k;
      ASSERT_EQ(b.points2d[k].point3d_id, im.points2d[k].point3d_id) << im.name << " " << k;
    }
  }
  ASSERT_EQ(back->points3d.size(), model.points3d.size());
  for (const auto& [id, p] : model.points3d) {
    const ColmapPoint3D& b = back->points3d.at(id);
    ASSERT_EQ(b.xyz, p.xyz) << id;
    ASSERT_EQ(b.error, p.error) << id;
    ASSERT_TRUE(std::equal(std::begin(p.rgb), std::end(p.rgb), std::begin(b.rgb))) << id;
    ASSERT_EQ(b.track.size(), p.track.size()) << id;
    for (size_t k = 0; k < p.track.size(); ++k) {
      ASSERT_EQ(b.track[k].image_id, p.track[k].image_id);
      ASSERT_EQ(b.track[k].point2d_idx, p.track[k].point2d_idx);
    }
  }
  // No temporary file is left beside the model.
  size_t files = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir.path() / "m")) files += e.is_regular_file();
  EXPECT_EQ(files, 3u);
  // An unwritable place is an error, not a crash.
  EXPECT_FALSE(WriteColmapModel(model, "/proc/emloc_no_such_dir", &error));
  EXPECT_FALSE(error.empty());
}

TEST(ColmapModel, TruncatedReferenceFilesFailCleanly) {
  EMLOC_REQUIRE_SHARED_DATA(kReference);
  const auto dir = testing::SharedDataDir() / kReference / "sparse";
  const std::string cameras = ReadBytes(dir / "cameras.bin");
  const std::string images = ReadBytes(dir / "images.bin");
  const std::string points = ReadBytes(dir / "points3D.bin");
  // 12 cut positions spread over each file, plus the last byte.
  for (int which = 1; which < 3; ++which) {
    const std::string& full = which == 1 ? images : points;
    for (int k = 0; k <= 12; ++k) {
      const size_t cut = k == 12 ? full.size() - 1 : full.size() * k / 12;
      std::istringstream c(cameras), i(which == 1 ? full.substr(0, cut) : images),
          p(which == 2 ? full.substr(0, cut) : points);
      std::string error;
      EXPECT_FALSE(ReadColmapModel(c, i, p, "ref", &error)) << which << " " << cut;
      EXPECT_FALSE(error.empty());
    }
  }
}

TEST(ColmapModel, MissingFolderIsAnError) {
  testing::TempDir dir;
  std::string error;
  EXPECT_FALSE(ReadColmapModels(dir.path(), &error));
  EXPECT_NE(error.find("no COLMAP model"), std::string::npos) << error;
  EXPECT_FALSE(ReadColmapModel(dir.path() / "0", &error));
  EXPECT_NE(error.find("cannot open"), std::string::npos) << error;
}

}  // namespace
}  // namespace emloc::mapping
