#include "emloc/localizer/device_localizer.h"

#include <cmath>
#include <fstream>
#include <limits>
#include <random>

#include <gtest/gtest.h>

#include "emloc/core/map_io.h"
#include "emloc/core/synthetic_map.h"
#include "emloc/localizer/device_map_testing.h"
#include "emloc/odometry/pdr.h"
#include "emloc/sensing/ilc_reader.h"
#include "tests/testing/test_env.h"

namespace emloc::localizer {
namespace {

namespace fs = std::filesystem;
constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr int64_t kS = 1'000'000'000;
constexpr int64_t kT0 = 1'700'000'000LL * kS;

uint32_t LinearNearest(const LocalizerMap& map, const Eigen::Vector2d& q) {
  uint32_t best = 0;
  double best_d = std::numeric_limits<double>::infinity();
  for (uint32_t i = 0; i < map.NumNodes(); ++i) {
    const double d = (map.Position(i) - q).squaredNorm();
    if (d < best_d) {
      best_d = d;
      best = i;
    }
  }
  return best;
}

LocalizerMap PointsMap(std::vector<Eigen::Vector2d> positions) {
  const size_t n = positions.size();
  return LocalizerMap(std::move(positions), {}, std::vector<sidechannel::WifiFingerprint>(n),
                      std::vector<std::vector<float>>(n));
}

TEST(NearestNodeTest, GridAnswersAsTheLinearScanDoes) {
  std::mt19937 rng(testing::kRandomSeed);
  std::uniform_real_distribution<double> u(-50.0, 150.0);
  for (int trial = 0; trial < 6; ++trial) {
    std::vector<Eigen::Vector2d> positions;
    const int n = 1 + trial * trial * 40;
    for (int i = 0; i < n; ++i) {
      // Half of the maps on an integer lattice with repeated positions: ties go to the lowest index.
      positions.emplace_back(trial % 2 ? std::round(u(rng) / 10.0) : u(rng) / (trial + 1), trial % 2 ? std::round(u(rng) / 10.0) : u(rng));
    }
    const LocalizerMap map = PointsMap(positions);
    for (int q = 0; q < 400; ++q) {
      // Inside, beside and far outside the nodes, and exactly on nodes.
      Eigen::Vector2d query(u(rng) * (q % 4 == 0 ? 20.0 : 1.0), u(rng));
      if (q % 7 == 0) query = positions[q % positions.size()];
      if (q % 11 == 0) query = query.array().round();
      ASSERT_EQ(map.NearestNode(query), LinearNearest(map, query)) << "trial " << trial << " query " << query.transpose();
    }
  }
  // One node, a line of nodes (zero extent in y), and a non-finite query.
  EXPECT_EQ(PointsMap({{3.0, 4.0}}).NearestNode({100.0, -7.0}), 0u);
  const LocalizerMap line = PointsMap({{0, 0}, {1, 0}, {2, 0}, {3, 0}});
  EXPECT_EQ(line.NearestNode({2.2, 5.0}), 2u);
  EXPECT_EQ(line.NearestNode({1.5, 0.0}), 1u);  // a tie between 1 and 2
  EXPECT_EQ(line.NearestNode({kNan, 0.0}), 0u);
}

// A synthetic camera map (nodes 1 m apart along a corridor, WiFi fingerprints) written to a file.
struct MapFile {
  testing::TempDir dir;
  fs::path path;
  core::Map map;
  MapFile() {
    core::SyntheticMapOptions o;
    o.num_nodes = 40;
    o.num_points = 200;
    o.num_traces = 2;
    o.node_spacing_m = 1.0;
    o.seed = testing::kRandomSeed;
    map = core::MakeSyntheticMap(o);
    path = dir.path() / "corridor.emloc";
    std::string error;
    EXPECT_TRUE(core::WriteMap(map, path, &error)) << error;
  }
};

core::WifiScan ScanAt(const core::Map& map, uint32_t node_id, int64_t stamp_ns) {
  core::WifiScan scan;
  scan.stamp_ns = stamp_ns;
  for (const auto& f : map.fingerprints) {
    if (f.owner != core::FingerprintOwner::kNode || f.owner_id != node_id) continue;
    for (const auto& m : f.wifi) {
      core::WifiObservation o;
      o.bssid = m.mac;
      o.rssi_dbm = m.mean_rssi_dbm;
      o.last_seen_ns = stamp_ns;
      scan.observations.push_back(o);
    }
  }
  return scan;
}

TEST(LoadCameraMapTest, NodesHeightsAndId) {
  MapFile file;
  std::string error;
  const auto map = LoadCameraMap(file.path, 1.0, {}, &error);
  ASSERT_TRUE(map) << error;
  EXPECT_EQ(map->graph.NumNodes(), file.map.nodes.size());
  EXPECT_EQ(map->node_height_m.size(), file.map.nodes.size());
  EXPECT_EQ(map->map_id, "corridor");
  EXPECT_TRUE(map->neutral_missing_fingerprint);
  EXPECT_FALSE(map->wifi.has_value());
  // Every node's height is its camera's in the floor frame.
  for (uint32_t i = 0; i < map->graph.NumNodes(); ++i) {
    const core::Node* node = nullptr;
    for (const auto& n : file.map.nodes) {
      if (n.node_id == map->graph.MapNodeId(i)) node = &n;
    }
    ASSERT_NE(node, nullptr);
    EXPECT_NEAR(map->node_height_m[i], map->frame.ToFloor3(node->world_from_camera.translation).z(), 1e-9);
  }
  EXPECT_FALSE(LoadCameraMap(file.dir.path() / "absent.emloc", 1.0, {}, &error));
  EXPECT_NE(error.find("absent.emloc"), std::string::npos) << error;
}

TEST(MakeCameraMapTest, TheMapInMemoryGivesWhatItsFileGives) {
  MapFile file;
  std::string error;
  const auto loaded = LoadCameraMap(file.path, 2.0, {}, &error);
  ASSERT_TRUE(loaded) << error;
  const auto made = MakeCameraMap(file.map, 2.0, {}, "in_memory", &error);
  ASSERT_TRUE(made) << error;
  EXPECT_EQ(made->map_id, "in_memory");
  ASSERT_EQ(made->graph.NumNodes(), loaded->graph.NumNodes());
  for (uint32_t i = 0; i < made->graph.NumNodes(); ++i) {
    EXPECT_EQ(made->graph.MapNodeId(i), loaded->graph.MapNodeId(i));
    EXPECT_LT((made->graph.Position(i) - loaded->graph.Position(i)).norm(), 1e-9);
    EXPECT_EQ(made->graph.Neighbours(i), loaded->graph.Neighbours(i));
    EXPECT_NEAR(made->node_height_m[i], loaded->node_height_m[i], 1e-9);
  }
  EXPECT_DOUBLE_EQ(made->frame.metres_per_unit, 2.0);
  core::Map empty;
  EXPECT_FALSE(MakeCameraMap(empty, 1.0, {}, "empty", &error));
  EXPECT_NE(error.find("no nodes"), std::string::npos) << error;
}

// Field by field: two DeviceMaps of the same map.
// The bundled corridor map (REAL, COLMAP-built): LoadCameraMap, which reads the file chunk by
// chunk without the point blocks, gives what MakeCameraMap gives for the whole map in memory;
// with its point blocks damaged, ReadMap refuses the file and LoadCameraMap still gives the same
// map (it never reads them), while a damaged node chunk is refused with one line.
TEST(LoadCameraMapTest, BundledMapWithoutItsPointsGivesTheMapOfTheWholeFile) {
  const fs::path path = testing::SourceDir() / "data/sample/corridor_floor1/corridor_map.emloc";
  std::string error;
  const std::optional<core::Map> whole = core::ReadMap(path, &error);
  ASSERT_TRUE(whole) << error;
  ASSERT_GT(whole->points.size(), 1000u);
  const auto made = MakeCameraMap(*whole, 0.5, {}, "corridor_map", &error);
  ASSERT_TRUE(made) << error;
  const auto loaded = LoadCameraMap(path, 0.5, {}, &error);
  ASSERT_TRUE(loaded) << error;
  EXPECT_EQ(loaded->map_id, "corridor_map");
  ExpectSameDeviceMap(*made, *loaded);

  // This file: the header, one point block to ~50 %, node chunks to ~97 %, edges, index, footer.
  // Damage the point block's middle.
  std::string bytes = testing::ReadFile(path);
  ASSERT_FALSE(bytes.empty());
  testing::TempDir tmp;
  const auto write = [&](const std::string& name, const std::string& content) {
    const fs::path out = tmp.path() / name;
    std::ofstream(out, std::ios::binary).write(content.data(), static_cast<std::streamsize>(content.size()));
    return out;
  };
  std::string damaged = bytes;
  for (size_t i = damaged.size() / 4; i < damaged.size() / 2; i += 997) damaged[i] = static_cast<char>(damaged[i] ^ 0x3c);
  const fs::path damaged_path = write("corridor_map.emloc", damaged);
  EXPECT_FALSE(core::ReadMap(damaged_path, &error));
  EXPECT_NE(error.find("PointBlock"), std::string::npos) << error;
  const auto without_points = LoadCameraMap(damaged_path, 0.5, {}, &error);
  ASSERT_TRUE(without_points) << error;
  ExpectSameDeviceMap(*made, *without_points);

  // Damage node chunks (they follow the point blocks: ~50 % to ~97 % of this file).
  std::string nodes_damaged = bytes;
  for (size_t i = nodes_damaged.size() * 6 / 10; i < nodes_damaged.size() * 7 / 10; i += 4096) nodes_damaged[i] = static_cast<char>(nodes_damaged[i] ^ 0x3c);
  EXPECT_FALSE(LoadCameraMap(write("nodes_damaged.emloc", nodes_damaged), 0.5, {}, &error));
  EXPECT_NE(error.find("Node"), std::string::npos) << error;
  EXPECT_EQ(error.find('\n'), std::string::npos) << error;
}

TEST(LoadRadioFloorTest, BundledWalksGiveTheRadioGraph) {
  const fs::path dir = testing::SourceDir() / "data/sample/ilc/site1_F3_map";
  std::string error;
  const auto all = LoadRadioFloor(dir, {}, &error);
  ASSERT_TRUE(all) << error;
  EXPECT_EQ(all->map_id, "site1_F3_map");
  EXPECT_GT(all->graph.NumNodes(), 50u);
  EXPECT_TRUE(all->wifi.has_value());
  EXPECT_TRUE(all->node_height_m.empty());
  EXPECT_NE(all->description.find("8 mapping walks"), std::string::npos) << all->description;
  const auto fewer = LoadRadioFloor(dir, {"5ddba02ac5b77e0006b179f8.txt.gz"}, &error);
  ASSERT_TRUE(fewer) << error;
  EXPECT_LT(fewer->graph.NumNodes(), all->graph.NumNodes());
  EXPECT_NE(fewer->description.find("7 mapping walks"), std::string::npos) << fewer->description;
  EXPECT_FALSE(LoadRadioFloor(testing::SourceDir() / "data/sample/absent", {}, &error));
}

// emloc_map radio's file: the radio graph of the bundled walks written as a map of kind radio,
// read back by LoadDeviceMap (what a phone's localizer reads from the map_server), is the map
// LoadRadioFloor builds from the walks themselves; LoadCameraMap refuses it, and a camera map
// reads through LoadDeviceMap as through LoadCameraMap.
TEST(LoadDeviceMapTest, ARadioMapFileGivesTheRadioFloorsMap) {
  const fs::path dir = testing::SourceDir() / "data/sample/ilc/site1_F3_map";
  std::string error;
  size_t walks = 0;
  const auto graph = BuildFloorRadioGraph(dir, {}, &walks, &error);
  ASSERT_TRUE(graph) << error;
  EXPECT_EQ(walks, 8u);
  testing::TempDir tmp;
  const fs::path path = tmp.path() / "site1_F3_map.emloc";
  ASSERT_TRUE(core::WriteMap(sidechannel::ToCoreMap(*graph, {}), path, &error)) << error;
  const auto floor = LoadRadioFloor(dir, {}, &error);
  ASSERT_TRUE(floor) << error;
  const auto file = LoadDeviceMap(path, 1.0, {}, &error);
  ASSERT_TRUE(file) << error;
  EXPECT_EQ(file->kind, core::MapKind::kRadio);
  EXPECT_EQ(file->map_id, "site1_F3_map");
  EXPECT_FALSE(file->neutral_missing_fingerprint);
  ExpectSameDeviceMap(*floor, *file, 1e-12, 1e-6);
  EXPECT_NE(file->description.find("radio map"), std::string::npos) << file->description;

  EXPECT_FALSE(LoadCameraMap(path, 1.0, {}, &error));
  EXPECT_NE(error.find("a radio map"), std::string::npos) << error;
  EXPECT_FALSE(LoadDeviceMap(path, 5.0, {}, &error));
  EXPECT_NE(error.find("metres_per_unit must be 1"), std::string::npos) << error;

  const fs::path camera = testing::SourceDir() / "data/sample/corridor_floor1/corridor_map.emloc";
  const auto as_device = LoadDeviceMap(camera, 0.5, {}, &error);
  ASSERT_TRUE(as_device) << error;
  const auto as_camera = LoadCameraMap(camera, 0.5, {}, &error);
  ASSERT_TRUE(as_camera) << error;
  EXPECT_EQ(as_device->kind, core::MapKind::kCamera);
  ExpectSameDeviceMap(*as_camera, *as_device);
}

// A 1 m step east at kT0 + i s.
StepInput StepAt(int i) {
  StepInput step;
  step.stamp_ns = kT0 + i * kS;
  step.length_m = 1.0;
  step.heading_rad = 0.0;
  return step;
}

class DeviceLocalizerTest : public ::testing::Test {
 protected:
  DeviceLocalizerTest() {
    std::string error;
    map_ = LoadCameraMap(file_.path, 1.0, {}, &error);
    EXPECT_TRUE(map_) << error;
    options_.online.filter.num_particles = 500;
    options_.online.use_magnetic = false;
    options_.propose_k = 5;
  }
  MapFile file_;
  std::optional<DeviceMap> map_;
  DeviceLocalizerOptions options_;
};

TEST_F(DeviceLocalizerTest, BadInputsAreRefusedAndCounted) {
  DeviceLocalizer device(*map_, options_);
  std::string why;
  StepInput step;
  step.stamp_ns = kT0;
  step.length_m = kNan;
  EXPECT_FALSE(device.AddStep(step, &why));
  EXPECT_NE(why.find("length"), std::string::npos) << why;
  step.length_m = 7.0;  // no person steps 7 m
  EXPECT_FALSE(device.AddStep(step, &why));
  OdometryInput odom;
  odom.pose.stamp_ns = kT0;
  EXPECT_TRUE(device.AddOdometry(odom, &why));  // the reference
  odom.pose.stamp_ns = kT0 + kS;
  odom.pose.position_m.x() = kNan;
  EXPECT_FALSE(device.AddOdometry(odom, &why));
  EXPECT_EQ(device.stats().refused, 3u);
  core::WifiScan empty;
  empty.stamp_ns = kT0;
  EXPECT_FALSE(device.AddWifiScan(empty, &why));
  // No request before the start, and an answer nobody asked for.
  EXPECT_FALSE(device.PlanMatch(kT0, 0));
  EXPECT_EQ(device.AddMatchResult(7, true, core::Rigid3d(), core::Matrix6d::Identity(), &why),
            DeviceLocalizer::MatchOutcome::kRefused);
  EXPECT_NE(why.find("not outstanding"), std::string::npos) << why;
  EXPECT_FALSE(device.started());
  EXPECT_EQ(device.Status().message, "lost; filter not started");
  options_.propose_k = 0;
  EXPECT_THROW(DeviceLocalizer(*map_, options_), std::invalid_argument);
}

TEST_F(DeviceLocalizerTest, PoseBeliefAndStatusOfAWalk) {
  DeviceLocalizer device(*map_, options_);
  std::string why;
  EXPECT_FALSE(device.TakeNewEstimate());
  ASSERT_TRUE(device.AddWifiScan(ScanAt(file_.map, 10, kT0), &why)) << why;
  ASSERT_TRUE(device.started());
  EXPECT_TRUE(device.TakeNewEstimate());
  EXPECT_FALSE(device.TakeNewEstimate());  // once per new input
  for (int i = 1; i <= 4; ++i) ASSERT_TRUE(device.AddStep(StepAt(i), &why)) << why;
  ASSERT_TRUE(device.AddWifiScan(ScanAt(file_.map, 14, kT0 + 4 * kS), &why)) << why;
  const DevicePose pose = device.Pose();
  EXPECT_FALSE(pose.from_fix);
  EXPECT_TRUE(pose.position.allFinite());
  EXPECT_NEAR(pose.rotation.norm(), 1.0, 1e-12);
  // Unobserved axes carry the ROS "unknown" variance; the covariance is symmetric.
  EXPECT_TRUE(pose.covariance_ros.isApprox(pose.covariance_ros.transpose()));
  EXPECT_GT(pose.covariance_ros.trace(), 1e6);
  const DeviceBelief belief = device.Belief();
  ASSERT_FALSE(belief.nodes.empty());
  EXPECT_LE(belief.nodes.size(), 5u);
  double sum = 0.0;
  for (const auto& [id, p] : belief.nodes) sum += p;
  EXPECT_LE(sum, 1.0 + 1e-6);
  EXPECT_EQ(belief.particle_count, 500u);
  const DeviceStatusReport status = device.Status();
  EXPECT_EQ(status.status, DeviceStatus::kCoarse);
  EXPECT_EQ(status.message.rfind("coarse; filter ", 0), 0u) << status.message;
  EXPECT_EQ(status.stamp_ns, device.Now());
}

TEST_F(DeviceLocalizerTest, RequestsTimeOutAndFixesAttachToARequestedNode) {
  options_.online.filter.tau_eff = 0.0;  // always propose once started
  options_.match_timeout_s = 2.0;
  DeviceLocalizer device(*map_, options_);
  std::string why;
  ASSERT_TRUE(device.AddWifiScan(ScanAt(file_.map, 10, kT0), &why)) << why;
  EXPECT_FALSE(device.PlanMatch(kT0, 0));  // the policy waits for an update after the start
  StepInput step;
  step.stamp_ns = kT0 + kS / 2;
  step.length_m = 0.5;
  ASSERT_TRUE(device.AddStep(step, &why)) << why;
  ASSERT_TRUE(device.AddWifiScan(ScanAt(file_.map, 10, kT0 + kS / 2), &why)) << why;
  const std::optional<MatchRequestPlan> plan = device.PlanMatch(kT0, 0);
  ASSERT_TRUE(plan);
  EXPECT_EQ(plan->request_id, 1u);
  EXPECT_EQ(plan->map_node_ids.size(), 5u);
  EXPECT_EQ(plan->min_inliers, 8);
  // The same image again, or a newer one while the request is out: nothing.
  EXPECT_FALSE(device.PlanMatch(kT0, kS));
  EXPECT_FALSE(device.PlanMatch(kT0 + kS, kS));
  // After the timeout a newer image is sent, and the first answer is stale.
  const std::optional<MatchRequestPlan> second = device.PlanMatch(kT0 + kS, 3 * kS);
  ASSERT_TRUE(second);
  EXPECT_EQ(second->request_id, 2u);
  EXPECT_EQ(device.AddMatchResult(1, true, core::Rigid3d(), core::Matrix6d::Identity(), &why),
            DeviceLocalizer::MatchOutcome::kRefused);
  // The camera at the first proposed node: the fix is applied there, and the pose published for it
  // is the matcher's own, its covariance in ROS order.
  const core::Node* node = nullptr;
  for (const auto& n : file_.map.nodes) {
    if (n.node_id == second->map_node_ids.front()) node = &n;
  }
  ASSERT_NE(node, nullptr);
  core::Matrix6d cov = core::Matrix6d::Zero();
  cov.diagonal() << 1e-4, 2e-4, 3e-4, 0.01, 0.02, 0.03;  // rotation, then centre
  ASSERT_EQ(device.AddMatchResult(2, true, node->world_from_camera, cov, &why), DeviceLocalizer::MatchOutcome::kApplied)
      << why;
  ASSERT_TRUE(device.last_fix_pose());
  const DevicePose& fix = *device.last_fix_pose();
  EXPECT_TRUE(fix.from_fix);
  EXPECT_EQ(fix.stamp_ns, kT0 + kS);
  EXPECT_TRUE(fix.position.isApprox(node->world_from_camera.translation));
  EXPECT_DOUBLE_EQ(fix.covariance_ros(0, 0), 0.01);  // x of the centre first
  EXPECT_DOUBLE_EQ(fix.covariance_ros(5, 5), 3e-4);
  EXPECT_EQ(device.Status().status, DeviceStatus::kLocalized);
  EXPECT_EQ(device.Status().match_successes, 1u);
  EXPECT_EQ(device.online().stats().fixes_applied, 1u);
  // A failed answer is no refusal; a cancelled request frees the image.
  const std::optional<MatchRequestPlan> third = device.PlanMatch(kT0 + 2 * kS, 4 * kS);
  ASSERT_TRUE(third);
  device.CancelMatch(third->request_id);
  const std::optional<MatchRequestPlan> again = device.PlanMatch(kT0 + 2 * kS, 4 * kS);
  ASSERT_TRUE(again);
  EXPECT_EQ(device.AddMatchResult(again->request_id, false, core::Rigid3d(), core::Matrix6d::Zero(), &why),
            DeviceLocalizer::MatchOutcome::kNoPose);
  EXPECT_EQ(device.stats().requests, 3u);
}

// A walk of `seconds` from `t0` (device clock): a 0.5 m step every 0.5 s, a scan at node 10 every
// second, an image every second offered to PlanMatch.
void Walk(DeviceLocalizer& device, const core::Map& map, int64_t t0, int seconds, bool wifi = true,
          bool images = true) {
  std::string why;
  for (int i = 0; i < 2 * seconds; ++i) {
    const int64_t t = t0 + i * kS / 2;
    StepInput step;
    step.stamp_ns = t;
    step.length_m = 0.5;
    ASSERT_TRUE(device.AddStep(step, &why)) << why << " at step " << i;
    if (i % 2 == 0 && wifi) {
      ASSERT_TRUE(device.AddWifiScan(ScanAt(map, 10, t), &why)) << why << " at step " << i;
    }
    if (i % 2 == 0 && images) device.PlanMatch(t, t);
  }
}

TEST_F(DeviceLocalizerTest, OutOfOrderInputsAreCountedAndDropped) {
  DeviceLocalizer device(*map_, options_);
  Walk(device, file_.map, kT0, 5);
  ASSERT_TRUE(device.started());
  std::string why;
  // Older than the previous input of its own stream (but within the merge window of others).
  EXPECT_FALSE(device.AddWifiScan(ScanAt(file_.map, 10, kT0 + 3 * kS), &why));
  EXPECT_NE(why.find("out of order"), std::string::npos) << why;
  StepInput step;
  step.stamp_ns = kT0 + 4 * kS;
  step.length_m = 0.5;
  EXPECT_FALSE(device.AddStep(step, &why));
  core::MagneticSample mag;
  mag.stamp_ns = kT0 + 5 * kS;
  mag.field_ut = Eigen::Vector3d(20.0, 0.0, -40.0);
  ASSERT_TRUE(device.AddMagnetic(mag, &why)) << why;
  mag.stamp_ns = kT0 + 4 * kS;
  EXPECT_FALSE(device.AddMagnetic(mag, &why));
  EXPECT_FALSE(device.PlanMatch(kT0 + 2 * kS, kT0 + 6 * kS));  // an older image
  EXPECT_FALSE(device.PlanMatch(kT0 + 2 * kS, kT0 + 7 * kS));  // offered again: counted once
  EXPECT_EQ(device.stats().out_of_order, 4u);
  EXPECT_EQ(device.stats().clock_jumps, 0u);
  EXPECT_NE(device.Status().message.find("4 out-of-order inputs dropped"), std::string::npos) << device.Status().message;
  // In-order input goes on being used.
  step.stamp_ns = kT0 + 6 * kS;
  EXPECT_TRUE(device.AddStep(step, &why)) << why;
}

TEST_F(DeviceLocalizerTest, ABackwardsClockJumpIsRebasedAndLaterInputIsUsed) {
  DeviceLocalizer device(*map_, options_);
  Walk(device, file_.map, kT0, 20);
  std::string why;
  // One stale sample far behind (a straggler), then the walk goes on: no re-basing.
  StepInput stale;
  stale.stamp_ns = kT0 - 3600 * kS;
  stale.length_m = 0.5;
  EXPECT_FALSE(device.AddStep(stale, &why));
  EXPECT_NE(why.find("clock jump back? 1/3"), std::string::npos) << why;
  Walk(device, file_.map, kT0 + 20 * kS, 1);
  EXPECT_EQ(device.stats().clock_jumps, 0u);
  // The device clock jumps back an hour: three inputs confirm it, later ones are used again.
  const int64_t jumped = kT0 - 3600 * kS;
  const uint64_t motions = device.online().stats().motions;
  StepInput step;
  step.length_m = 0.5;
  for (int i = 0; i < 3; ++i) {
    step.stamp_ns = jumped + i * kS / 2;
    const bool used = device.AddStep(step, &why);
    EXPECT_EQ(used, i == 2) << i << ": " << why;
  }
  EXPECT_EQ(device.stats().clock_jumps, 1u);
  EXPECT_NEAR(static_cast<double>(device.stats().last_jump_ns) * 1e-9, 3600.0 + 21.0 - 0.5, 1.0);
  Walk(device, file_.map, jumped + 2 * kS, 10);
  EXPECT_EQ(device.online().stats().motions, motions + 1 + 20);
  EXPECT_EQ(device.stats().clock_jumps, 1u);
  // Outputs carry the device's (new) clock; the status says what happened.
  EXPECT_NEAR(static_cast<double>(device.Pose().stamp_ns - jumped) * 1e-9, 11.5, 3.1);
  const DeviceStatusReport status = device.Status();
  EXPECT_NE(status.message.find("device clock jumped back"), std::string::npos) << status.message;
  EXPECT_NE(status.message.find("re-based (1x)"), std::string::npos) << status.message;
  EXPECT_GT(status.stamp_ns, jumped);
  EXPECT_LT(status.stamp_ns, kT0);
}

TEST_F(DeviceLocalizerTest, StreamsThatStopAreNamedInTheStatus) {
  DeviceLocalizer device(*map_, options_);
  Walk(device, file_.map, kT0, 5);
  EXPECT_EQ(device.Status().message.find("; no "), std::string::npos) << device.Status().message;
  // WiFi off (and the camera), the steps go on: 15 s later the status names both.
  Walk(device, file_.map, kT0 + 5 * kS, 15, /*wifi=*/false, /*images=*/false);
  const std::string message = device.Status().message;
  EXPECT_NE(message.find("; no wifi for 15."), std::string::npos) << message;
  EXPECT_NE(message.find("; no images for 15."), std::string::npos) << message;
  EXPECT_EQ(message.find("no motion"), std::string::npos) << message;
  // Back on: no longer named.
  Walk(device, file_.map, kT0 + 20 * kS, 1);
  EXPECT_EQ(device.Status().message.find("; no "), std::string::npos) << device.Status().message;
}

// The same map without node `gone` (and its edges and fingerprint): the next version of a map.
core::Map WithoutNode(core::Map map, uint32_t gone) {
  EXPECT_EQ(core::RemoveNodes(&map, {gone}), 1u);
  std::string error;
  EXPECT_TRUE(map.Validate(&error)) << error;
  return map;
}

TEST_F(DeviceLocalizerTest, ParticlesAreCarriedToTheNextMapVersionByNodeId) {
  const uint32_t gone = file_.map.nodes[10].node_id;
  std::string error;
  const auto next = MakeCameraMap(WithoutNode(file_.map, gone), 1.0, {}, "corridor", &error);
  ASSERT_TRUE(next) << error;
  ASSERT_EQ(next->graph.NumNodes() + 1, map_->graph.NumNodes());
  auto index_of = [](const DeviceMap& m, uint32_t id) {
    for (uint32_t i = 0; i < m.graph.NumNodes(); ++i) {
      if (m.graph.MapNodeId(i) == id) return i;
    }
    return UINT32_MAX;
  };
  const uint32_t kept_id = file_.map.nodes[20].node_id;
  Particle kept;
  kept.node = index_of(*map_, kept_id);
  kept.mean = Eigen::Vector3d(0.3, -0.2, 0.7);
  kept.weight = 0.75;
  Particle lost;
  lost.node = index_of(*map_, gone);
  lost.mean = Eigen::Vector3d(0.1, 0.05, -1.0);
  lost.weight = 0.25;
  size_t moved = 0;
  const std::vector<Particle> carried = CarryParticles(*map_, {kept, lost}, *next, &moved);
  ASSERT_EQ(carried.size(), 2u);
  EXPECT_EQ(moved, 1u);
  // Each version estimates its floor frame from its own nodes: without node 10 it turns by a few
  // 1e-4 rad and its origin moves. Same node id, the offset and yaw turned with the frame (so
  // within 1e-3 of the old ones), the same weight.
  EXPECT_EQ(next->graph.MapNodeId(carried[0].node), kept_id);
  EXPECT_LT((carried[0].mean - kept.mean).norm(), 1e-3);
  EXPECT_EQ(carried[0].weight, 0.75);
  // The gone node's particle: at the remaining node nearest to it, at the same place in the world.
  EXPECT_NE(next->graph.MapNodeId(carried[1].node), gone);
  const Eigen::Vector2d old_floor = map_->graph.Position(lost.node) + lost.mean.head<2>();
  const Eigen::Vector3d world =
      map_->frame.ToWorld(Eigen::Vector3d(old_floor.x(), old_floor.y(), map_->node_height_m[lost.node]));
  const Eigen::Vector2d before = next->frame.ToFloor(world);
  const Eigen::Vector2d after = next->graph.Position(carried[1].node) + carried[1].mean.head<2>();
  EXPECT_LT((before - after).norm(), 1e-9);
  EXPECT_LT((before - old_floor).norm(), 1.0);  // the two floor frames nearly agree
  EXPECT_NEAR(carried[1].mean.z(), -1.0, 1e-3);
  for (uint32_t i = 0; i < next->graph.NumNodes(); ++i) {
    EXPECT_GE((next->graph.Position(i) - before).norm() + 1e-9,
              (next->graph.Position(carried[1].node) - before).norm());
  }
}

TEST_F(DeviceLocalizerTest, ALocaliserOnTheNextVersionGoesOnWhereTheOldOneWas) {
  DeviceLocalizer old(*map_, options_);
  std::string why;
  ASSERT_TRUE(old.AddWifiScan(ScanAt(file_.map, 10, kT0), &why)) << why;
  for (int i = 1; i <= 4; ++i) ASSERT_TRUE(old.AddStep(StepAt(i), &why)) << why;
  ASSERT_TRUE(old.AddWifiScan(ScanAt(file_.map, 14, kT0 + 4 * kS), &why)) << why;
  const DevicePose before = old.Pose();
  std::string error;
  const auto next = MakeCameraMap(WithoutNode(file_.map, file_.map.nodes[30].node_id), 1.0, {}, "corridor", &error);
  ASSERT_TRUE(next) << error;
  DeviceLocalizer carried(*next, options_);
  EXPECT_FALSE(carried.started());
  carried.CarryFrom(old);
  ASSERT_TRUE(carried.started());
  const DevicePose after = carried.Pose();
  EXPECT_LT((after.position - before.position).norm(), 1e-6);
  EXPECT_EQ(carried.Status().status, old.Status().status);
  EXPECT_EQ(carried.stats().requests, old.stats().requests);
  // The device clock goes on: an input older than what the old one had seen is out of order.
  EXPECT_FALSE(carried.AddStep(StepAt(2), &why));
  EXPECT_TRUE(carried.AddStep(StepAt(5), &why)) << why;
  // A localiser that had not started carries nothing.
  DeviceLocalizer idle(*map_, options_);
  DeviceLocalizer fresh(*next, options_);
  fresh.CarryFrom(idle);
  EXPECT_FALSE(fresh.started());
}

TEST(CovarianceOrderTest, RosAndEstimatorOrdersSwapHalves) {
  core::Matrix6d m;
  for (int i = 0; i < 36; ++i) m(i / 6, i % 6) = i;
  const core::Matrix6d ros = core::CovarianceToRosOrder(m);
  EXPECT_EQ(ros(0, 0), m(3, 3));
  EXPECT_EQ(ros(0, 3), m(3, 0));
  EXPECT_EQ(ros(3, 0), m(0, 3));
  EXPECT_EQ(ros(5, 5), m(2, 2));
  EXPECT_EQ(core::CovarianceFromRosOrder(ros), m);
}

}  // namespace
}  // namespace emloc::localizer
