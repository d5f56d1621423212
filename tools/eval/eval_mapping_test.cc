// emloc_eval mapping on a map whose poses are a known similarity of synthetic Middlebury-style
// ground truth (no COLMAP run here; the real templeRing run is a measured command in the report).

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <fstream>
#include <sstream>

#include "emloc/core/map_io.h"
#include "tools/eval/eval_cli.h"
#include "tests/testing/test_env.h"

namespace emloc::eval {
namespace {

namespace fs = std::filesystem;

int RunMapping(const std::vector<std::string>& args, std::string* out, std::string* err) {
  return RunEvalCommand("mapping", args, out, err);
}

double NumberAfter(const std::string& text, const std::string& key) {
  const size_t at = text.find("\"" + key + "\":");
  if (at == std::string::npos) return -1e300;
  return std::stod(text.substr(at + key.size() + 3));
}

std::string ViewName(int i) { return "view" + std::to_string(10 + i) + ".png"; }

// Nine ground-truth views on a ring looking at the origin; the map holds views 0..7 through a
// similarity (scale 3), view 3 with its rotation off by 5 degrees.
struct Fixture {
  testing::TempDir dir;
  fs::path images, par, map;
};

void MakeFixture(Fixture* f) {
  f->images = f->dir.path() / "images";
  fs::create_directories(f->images);
  f->par = f->dir.path() / "par.txt";
  f->map = f->dir.path() / "map.emloc";
  std::ofstream par(f->par);
  par << "9\n";
  core::Map map;
  map.cameras.push_back(core::Camera::Create(0, core::CameraModelId::kPinhole, 500, 640, 480));
  map.traces.push_back({0, "images", true, false, false, false});
  map.models.push_back({0, "sparse/0"});
  const Eigen::Quaterniond map_from_gt_rotation(Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()));
  const double map_from_gt_scale = 3.0;
  const Eigen::Vector3d map_from_gt_translation(1.0, -2.0, 0.5);
  for (int i = 0; i < 9; ++i) {
    const double angle = 0.35 * i;
    const Eigen::Vector3d centre(0.5 * std::cos(angle), 0.5 * std::sin(angle), 0.1);
    // Camera z towards the origin, x along the ring's tangent.
    const Eigen::Vector3d z = (-centre).normalized();
    const Eigen::Vector3d x = Eigen::Vector3d(-std::sin(angle), std::cos(angle), 0).normalized();
    const Eigen::Vector3d y = z.cross(x);
    Eigen::Matrix3d world_from_camera;
    world_from_camera << x, y, z;
    const Eigen::Matrix3d r = world_from_camera.transpose();  // camera_from_world
    const Eigen::Vector3d t = -r * centre;
    par << ViewName(i) << " 500 0 320 0 500 240 0 0 1";
    for (int a = 0; a < 3; ++a) {
      for (int b = 0; b < 3; ++b) par << " " << r(a, b);
    }
    par << " " << t.x() << " " << t.y() << " " << t.z() << "\n";
    std::ofstream(f->images / ViewName(i)) << "x";
    if (i == 8) continue;  // listed and present, but not registered
    core::Node node;
    node.node_id = static_cast<uint32_t>(i);
    node.frame_index = static_cast<uint32_t>(i);
    node.image_name = ViewName(i);
    Eigen::Quaterniond rotation(map_from_gt_rotation * Eigen::Quaterniond(world_from_camera));
    if (i == 3) rotation = rotation * Eigen::Quaterniond(Eigen::AngleAxisd(5.0 * M_PI / 180.0, Eigen::Vector3d::UnitX()));
    node.world_from_camera.rotation = rotation.normalized();
    node.world_from_camera.translation =
        map_from_gt_scale * (map_from_gt_rotation * centre) + map_from_gt_translation;
    map.nodes.push_back(node);
  }
  std::ofstream(f->images / "unlisted.png") << "x";
  std::string error;
  ASSERT_TRUE(core::WriteMap(map, f->map, &error)) << error;
}

TEST(EvalMapping, RecoversKnownSimilarity) {
  Fixture f;
  MakeFixture(&f);
  const fs::path json = f.dir.path() / "out.json";
  std::string out, err;
  ASSERT_EQ(RunMapping({"--images", f.images.string(), "--gt-middlebury", f.par.string(), "--json",
                        json.string(), "--map", f.map.string()},
                       &out, &err),
            0)
      << err;
  const std::string text = testing::ReadFile(json);
  EXPECT_EQ(NumberAfter(text, "views"), 9.0) << text;
  EXPECT_EQ(NumberAfter(text, "registered"), 8.0) << text;
  EXPECT_LT(NumberAfter(text, "median_center_error_rel"), 1e-6) << text;
  EXPECT_LT(NumberAfter(text, "median_rotation_error_deg"), 1e-3) << text;
  EXPECT_NEAR(NumberAfter(text, "max_rotation_error_deg"), 5.0, 1e-3) << text;
  EXPECT_NEAR(NumberAfter(text, "similarity_scale"), 1.0 / 3.0, 1e-6) << text;
  EXPECT_NE(out.find("8/9 views registered"), std::string::npos) << out;
}

TEST(EvalMapping, BadInputIsOneLine) {
  Fixture f;
  MakeFixture(&f);
  std::string out, err;
  EXPECT_EQ(RunMapping({"--help"}, &out, &err), 0);
  EXPECT_NE(out.find("--gt-middlebury"), std::string::npos);
  EXPECT_EQ(RunMapping({"--images", f.images.string(), "--gt-middlebury", f.par.string()}, &out, &err), 2);
  EXPECT_NE(err.find("--json is required"), std::string::npos) << err;
  EXPECT_EQ(RunMapping({"--bogus"}, &out, &err), 2);

  const fs::path bad_par = f.dir.path() / "bad_par.txt";
  std::ofstream(bad_par) << "2\nview10.png 1 2 3\n";
  EXPECT_EQ(RunMapping({"--images", f.images.string(), "--gt-middlebury", bad_par.string(), "--json",
                        (f.dir.path() / "o.json").string(), "--map", f.map.string()},
                       &out, &err),
            1);
  EXPECT_NE(err.find("bad_par.txt:2: expected name and 21 numbers"), std::string::npos) << err;
  EXPECT_FALSE(fs::exists(f.dir.path() / "o.json"));

  const fs::path empty = f.dir.path() / "empty";
  fs::create_directories(empty);
  EXPECT_EQ(RunMapping({"--images", empty.string(), "--gt-middlebury", f.par.string(), "--json",
                        (f.dir.path() / "o.json").string(), "--map", f.map.string()},
                       &out, &err),
            1);
  EXPECT_NE(err.find("0 image(s) listed"), std::string::npos) << err;
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
}

}  // namespace
}  // namespace emloc::eval
