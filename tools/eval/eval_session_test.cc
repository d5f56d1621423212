// emloc_eval session on a synthetic session and map (no COLMAP): a map 2 % too large reads as a
// -1.96 % scale error, with a displaced frame counted as the robust fit's outlier; the scans land
// where the ground truth says; a session without ground truth is refused with one line.

#include <cmath>
#include <fstream>
#include <vector>

#include <gtest/gtest.h>

#include "emloc/core/map_io.h"
#include "emloc/sensing/session_writer.h"
#include "emloc/simulation/test_maps.h"
#include "tests/testing/test_env.h"
#include "tools/eval/eval_cli.h"

namespace emloc::eval {
namespace {

namespace fs = std::filesystem;

constexpr int64_t kT0 = 1'767'225'600'000'000'000;

int64_t Stamp(double t_s) { return kT0 + static_cast<int64_t>(std::llround(t_s * 1e9)); }
// The walk: along x at 1 m/s, then up y (an L, so the fit is well posed).
Eigen::Vector2d At(double t_s) { return t_s <= 10.0 ? Eigen::Vector2d(t_s, 0.0) : Eigen::Vector2d(10.0, t_s - 10.0); }

// A session of 20 s with frames every 0.5 s, ground truth every 0.1 s and a scan every 2 s; and a
// map of its frames `map_scale` times the truth, frame 7 moved 3 m off the walk.
void Write(const fs::path& session, const fs::path& map_path, double map_scale, bool with_truth) {
  std::string error;
  auto writer = sensing::SessionWriter::Create(session, "robot1", {}, &error);
  ASSERT_TRUE(writer) << error;
  std::vector<Eigen::Vector3d> centres;
  std::vector<double> headings;
  std::vector<int64_t> stamps;
  const std::vector<uint8_t> jpeg = {0xff, 0xd8, 0xff, 0xe0, 1, 2, 3};
  for (int i = 0; i <= 40; ++i) {
    const double t = 0.5 * i;
    ASSERT_TRUE(writer->AddImage(Stamp(t), jpeg.data(), jpeg.size(), &error)) << error;
    Eigen::Vector2d p = At(t) * map_scale;
    if (i == 7) p.y() += 3.0;
    centres.emplace_back(p.x(), p.y(), 1.2);
    headings.push_back(t <= 10.0 ? 0.0 : M_PI / 2);
    stamps.push_back(Stamp(t));
  }
  for (int i = 0; with_truth && i <= 200; ++i) ASSERT_TRUE(writer->Add(core::Waypoint(Stamp(0.1 * i), At(0.1 * i))));
  for (int i = 0; i < 10; ++i) {
    core::WifiScan scan;
    scan.stamp_ns = Stamp(1.0 + 2.0 * i);
    scan.observations.push_back({0x020000000001ull, "ap", -50.0f, 2412, scan.stamp_ns});
    ASSERT_TRUE(writer->Add(scan));
  }
  ASSERT_TRUE(writer->Finish({}, &error)) << error;
  core::Map map = simulation::testing_maps::CameraWalkMap(centres, headings, "m");
  map.traces[0].name = "robot1";
  for (size_t i = 0; i < map.nodes.size(); ++i) map.nodes[i].image_name = std::to_string(stamps[i]) + ".jpg";
  ASSERT_TRUE(core::WriteMap(map, map_path, &error)) << error;
}

TEST(EvalSessionTest, ScaleErrorAndFingerprintPlacementAgainstTheSessionsTruth) {
  testing::TempDir tmp;
  const fs::path session = tmp.path() / "robot1", map = tmp.path() / "map.emloc", json = tmp.path() / "r.json";
  Write(session, map, 1.02, true);
  if (HasFatalFailure()) return;
  std::string out, err;
  ASSERT_EQ(RunEvalCommand("session", {"--map", map.string(), "--session", session.string(), "--json", json.string()},
                           &out, &err),
            0)
      << err;
  std::ifstream in(json);
  const auto report = nlohmann::json::parse(in);
  EXPECT_EQ(report["frames"], 41);
  EXPECT_NEAR(report["scale"]["truth_metres_per_map_metre"].get<double>(), 1.0 / 1.02, 1e-4) << out;
  EXPECT_NEAR(report["scale"]["scale_error_rel"].get<double>(), 0.02, 1e-4);
  EXPECT_EQ(report["scale"]["inliers"], 40);  // frame 7 is the outlier
  // Rigid with the map's 2 % too large a scale: each placed scan is off by 2 % of its distance
  // from the walk's centre of rotation, at most about 0.2 m here.
  EXPECT_EQ(report["fingerprints"]["scored"], 10);
  EXPECT_LT(report["fingerprints"]["max_error_m"].get<double>(), 0.5);
  EXPECT_NE(out.find("fingerprints: 10 placed scans scored"), std::string::npos) << out;
}

TEST(EvalSessionTest, ASessionWithoutGroundTruthIsRefused) {
  testing::TempDir tmp;
  const fs::path session = tmp.path() / "robot1", map = tmp.path() / "map.emloc";
  Write(session, map, 1.0, false);
  if (HasFatalFailure()) return;
  std::string out, err;
  EXPECT_NE(RunEvalCommand("session", {"--map", map.string(), "--session", session.string()}, &out, &err), 0);
  EXPECT_NE(err.find("no ground truth"), std::string::npos) << err;
}

}  // namespace
}  // namespace emloc::eval
