// emloc_eval session on a synthetic session and map (no COLMAP): a map 2 % too large reads as a
// -1.96 % scale error, with a displaced frame counted as the robust fit's outlier; the scans land
// where the ground truth says; a session without ground truth is refused with one line. And
// --localize on the bundled corridor sample (REAL frames, SIMULATED side channels): a query
// session localises through the shipped loop on the map with the mapping session's measured
// fingerprints and on the same map with simulated ones.

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iostream>
#include <set>
#include <vector>

#include <gtest/gtest.h>

#include "emloc/core/map_io.h"
#include "emloc/sensing/session_writer.h"
#include "emloc/simulation/simulate.h"
#include "emloc/simulation/test_maps.h"
#include "emloc/simulation/trajectory.h"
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

// Every sample of a simulated walk into a session folder, with the walk's frames of the given
// parity (frame k of the walk's images, k % 2 == parity) and their CameraInfo, as the recorder
// writes what sensor_sim publishes.
void WriteWalkSession(const fs::path& dir, const core::SensorTrace& trace, const simulation::Trajectory& walk,
                      const fs::path& image_dir, int parity) {
  std::string error;
  auto writer = sensing::SessionWriter::Create(dir, "robot1", {}, &error);
  ASSERT_TRUE(writer) << error;
  for (const auto& s : trace.imu) ASSERT_TRUE(writer->Add(s));
  for (const auto& s : trace.magnetic) ASSERT_TRUE(writer->Add(s));
  for (const auto& s : trace.wifi) ASSERT_TRUE(writer->Add(s));
  for (const auto& s : trace.odometry) ASSERT_TRUE(writer->Add(s));
  for (const auto& s : trace.waypoints) ASSERT_TRUE(writer->Add(s));
  size_t k = 0;
  for (const simulation::TrajectoryPose& pose : walk.poses()) {
    if (pose.image_name.empty()) continue;
    const int64_t stamp = trace.images[k].stamp_ns;
    if (static_cast<int>(k++ % 2) != parity) continue;
    core::CameraInfoSample info;
    info.stamp_ns = stamp;
    for (const core::Camera& c : walk.cameras()) {
      if (c.camera_id == pose.camera_id) info.camera = core::ToRosCamera(c);
    }
    ASSERT_TRUE(writer->Add(info));
    const std::string bytes = testing::ReadFile(image_dir / pose.image_name);
    ASSERT_FALSE(bytes.empty()) << pose.image_name;
    ASSERT_TRUE(writer->AddImage(stamp, reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), &error)) << error;
  }
  ASSERT_TRUE(writer->Finish({}, &error)) << error;
}

TEST(EvalSessionTest, AQuerySessionLocalisesOnMeasuredAndOnSimulatedFingerprints) {
  testing::TempDir tmp;
  std::string error;
  const fs::path sample = testing::SourceDir() / "data/sample/corridor_floor1";
  std::optional<core::Map> map = core::ReadMap(sample / "corridor_map.emloc", &error);
  ASSERT_TRUE(map) << error;
  // Metric at the demo's 5 m per unit, as a session's fitted scale makes a build.
  constexpr double kScale = 5.0;
  for (core::Node& n : map->nodes) n.world_from_camera.translation *= kScale;
  for (core::Point& p : map->points) p.point_in_world *= kScale;
  for (core::Edge& e : map->edges) e.from_from_to.translation *= kScale;
  map->metadata.units = "m";
  map->metadata.scale_source = core::ScaleSource::kOdometry;
  map->metadata.scale_factor = kScale;
  simulation::TrajectoryOptions topts;
  topts.metres_per_unit = 1.0;
  topts.walk_speed_mps = 0.8;
  const auto walk = simulation::TrajectoryFromColmapModelInMap(sample / "reference", *map, topts, &error);
  ASSERT_TRUE(walk) << error;
  // One world (seed 7); the mapping walk (sensor noise of seed 7) records the odd frames, which
  // the map holds, the query walk (noise seed 8) the even ones.
  const simulation::SimulatedWorld world(simulation::SensorModel{}, 7);
  const core::SensorTrace mapping = simulation::SimulateTrace(*walk, world, 7, simulation::DeviceKind::kRobot);
  const core::SensorTrace query = simulation::SimulateTrace(*walk, world, 8, simulation::DeviceKind::kRobot);
  ASSERT_NE(mapping.wifi.front().observations.front().rssi_dbm, query.wifi.front().observations.front().rssi_dbm);
  const fs::path mapping_dir = tmp.path() / "mapping", query_dir = tmp.path() / "query";
  WriteWalkSession(mapping_dir, mapping, *walk, sample, 0);
  WriteWalkSession(query_dir, query, *walk, sample, 1);
  if (HasFatalFailure()) return;
  // The map's nodes named by their frames' stamps, as a build from the mapping session names them.
  size_t k = 0, renamed = 0;
  for (const simulation::TrajectoryPose& pose : walk->poses()) {
    if (pose.image_name.empty()) continue;
    const int64_t stamp = mapping.images[k++].stamp_ns;
    for (core::Node& n : map->nodes) {
      if (n.image_name != pose.image_name) continue;
      n.image_name = std::to_string(stamp) + ".jpg";
      ++renamed;
    }
  }
  ASSERT_EQ(renamed, 20u);
  // Only the session's frames, as a build of it has (the bundled map holds the whole corridor).
  const auto erase_if = [](auto* items, const auto& drop) {
    items->erase(std::remove_if(items->begin(), items->end(), drop), items->end());
  };
  std::set<uint32_t> kept, kept_edges;
  erase_if(&map->nodes, [](const core::Node& n) { return n.image_name.rfind("frame", 0) == 0; });
  for (const core::Node& n : map->nodes) kept.insert(n.node_id);
  erase_if(&map->edges, [&](const core::Edge& e) { return !kept.count(e.from_node_id) || !kept.count(e.to_node_id); });
  for (const core::Edge& e : map->edges) kept_edges.insert(e.edge_id);
  erase_if(&map->fingerprints, [&](const core::Fingerprint& f) {
    return f.owner == core::FingerprintOwner::kNode ? !kept.count(f.owner_id) : !kept_edges.count(f.owner_id);
  });
  map->traces[0].name = "mapping";
  const fs::path map_path = tmp.path() / "map.emloc", json = tmp.path() / "r.json";
  ASSERT_TRUE(core::WriteMap(*map, map_path, &error)) << error;

  std::string out, err;
  ASSERT_EQ(RunEvalCommand("session",
                           {"--map", map_path.string(), "--session", mapping_dir.string(), "--localize",
                            query_dir.string(), "--world-seed", "7", "--json", json.string()},
                           &out, &err),
            0)
      << err;
  std::cout << out;  // the side-by-side figures (info)
  std::ifstream in(json);
  const auto report = nlohmann::json::parse(in);
  const auto& l = report["localization"];
  EXPECT_EQ(l["query_images"], 20) << out;
  EXPECT_GT(l["measured_fingerprint_nodes"].get<int>(), 10) << out;
  EXPECT_EQ(l["simulated_fingerprint_nodes"].get<int>(), 20) << out;
  for (const char* which : {"measured", "simulated"}) {
    const auto& m = l[which];
    EXPECT_GE(m["fixes_applied"].get<int>(), 3) << which << "\n" << out;
    EXPECT_GT(m["scored"].get<int>(), 50) << which;
    // The walk's frames are 0.2 m apart; a localised robot is within a few tens of centimetres.
    EXPECT_LT(m["median_localised_error_m"].get<double>(), 0.5) << which << "\n" << out;
    EXPECT_GT(m["localised_share"].get<double>(), 0.2) << which << "\n" << out;
  }
  EXPECT_NE(out.find("measured fingerprints : "), std::string::npos) << out;
  // Without the world's seed the simulated map cannot be made: one line, no crash.
  EXPECT_NE(RunEvalCommand("session",
                           {"--map", map_path.string(), "--session", mapping_dir.string(), "--localize", query_dir.string()},
                           &out, &err),
            0);
  EXPECT_NE(err.find("--world-seed"), std::string::npos) << err;
}

}  // namespace
}  // namespace emloc::eval
