// Simulated traces and map fingerprints: PDR recovers a simulated walk, the map's fingerprints
// agree with a simulated query walk over the same place, robots get drifting odometry.

#include <cmath>
#include <iostream>
#include <limits>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "emloc/odometry/motion.h"
#include "emloc/odometry/pdr.h"
#include "emloc/sidechannel/magnetic.h"
#include "emloc/sidechannel/wifi.h"
#include "emloc/simulation/simulate.h"
#include "emloc/simulation/test_maps.h"
#include "tests/testing/test_env.h"

namespace emloc::simulation {
namespace {

// A walk at the speed where odometry's default step-length model (l = 0.3 f + 0.2) matches the
// simulated steps, so PDR's distance is comparable.
double MatchedWalkSpeed(const SensorModel& model) {
  const odometry::StepLengthModel pdr_model;
  return model.step_frequency_hz * pdr_model.LengthM(model.step_frequency_hz);
}

TEST(SimulateTest, PdrRecoversDistanceAndHeadingOfASimulatedWalk) {
  const SensorModel model;
  const Trajectory walk = TrajectoryFromPoints({{0, 0}, {30, 0}, {30, 20}}, MatchedWalkSpeed(model));
  const core::SensorTrace trace = SimulateTrace(walk, model, testing::kRandomSeed, DeviceKind::kPerson);
  EXPECT_TRUE(trace.simulated);
  EXPECT_NE(trace.name.find("simulated"), std::string::npos);
  EXPECT_NEAR(trace.imu.size(), walk.DurationS() * model.imu_rate_hz, 2.0);
  EXPECT_EQ(trace.imu.size(), trace.magnetic.size());
  const std::vector<odometry::PdrStep> steps = odometry::RunPdr(trace, {});
  ASSERT_GT(steps.size(), 20u);
  double distance = 0.0;
  Eigen::Vector2d first_leg = Eigen::Vector2d::Zero(), second_leg = Eigen::Vector2d::Zero();
  const int64_t corner_ns = trace.imu.front().stamp_ns + static_cast<int64_t>(30.0 / MatchedWalkSpeed(model) * 1e9);
  for (const auto& s : steps) {
    distance += s.length_m;
    (s.event.stamp_ns < corner_ns ? first_leg : second_leg) += s.displacement_map_m;
  }
  std::cout << "PDR on the simulated walk: " << steps.size() << " steps, " << distance << " m of " << walk.LengthM()
            << " m\n";
  EXPECT_NEAR(distance, walk.LengthM(), 0.1 * walk.LengthM());
  EXPECT_NEAR(std::atan2(first_leg.y(), first_leg.x()), 0.0, 0.1);
  EXPECT_NEAR(std::atan2(second_leg.y(), second_leg.x()), M_PI / 2, 0.15);
}

TEST(SimulateTest, DeterministicPerSeedWithScansAndGroundTruth) {
  const SensorModel model;
  const Trajectory walk = TrajectoryFromPoints({{0, 0}, {20, 0}}, 1.2);
  const auto a = SimulateTrace(walk, model, 5, DeviceKind::kPerson);
  const auto b = SimulateTrace(walk, model, 5, DeviceKind::kPerson);
  const auto c = SimulateTrace(walk, model, 6, DeviceKind::kPerson);
  ASSERT_EQ(a.imu.size(), b.imu.size());
  EXPECT_EQ(a.imu[10].linear_acceleration_mps2, b.imu[10].linear_acceleration_mps2);
  EXPECT_NE(a.imu[10].linear_acceleration_mps2, c.imu[10].linear_acceleration_mps2);
  ASSERT_FALSE(a.wifi.empty());
  EXPECT_NEAR(a.wifi.size(), walk.DurationS() / model.scan_interval_s, 1.5);
  for (const auto& scan : a.wifi) EXPECT_FALSE(scan.observations.empty());
  ASSERT_GE(a.waypoints.size(), 2u);
  EXPECT_TRUE(a.waypoints.front().heading_rad.has_value());
  EXPECT_NEAR(a.waypoints.back().position_m.x(), 20.0, 1e-6);
  EXPECT_TRUE(a.odometry.empty());  // people have no wheel odometry
}

TEST(SimulateTest, RobotOdometryFollowsTheTrajectoryWithDrift) {
  SensorModel model;
  const Trajectory path = TrajectoryFromPoints({{0, 0}, {10, 0}, {10, 10}}, 0.8);
  const auto trace = SimulateTrace(path, model, 9, DeviceKind::kRobot);
  ASSERT_GT(trace.odometry.size(), 10u);
  EXPECT_NEAR(trace.odometry.size(), path.DurationS() * model.odometry_rate_hz, 2.0);
  // Odometry starts at the origin facing +x of its own frame; the true path turns left by 90
  // degrees after 10 m, so the odometry's end is near (10, 10) rotated into the start heading.
  const auto& end = trace.odometry.back();
  EXPECT_NEAR(end.position_m.x(), 10.0, 1.0);
  EXPECT_NEAR(end.position_m.y(), 10.0, 1.0);
  EXPECT_NEAR(odometry::WrapAngleRad(end.yaw_rad - M_PI / 2), 0.0, 0.2);
  // Not exact: the increments are noisy.
  EXPECT_GT((end.position_m - Eigen::Vector2d(10, 10)).norm(), 1e-4);
  // No steps: a robot's IMU has no bounce.
  EXPECT_LT(odometry::RunPdr(trace, {}).size(), 3u);
}

// Sum of the distances between consecutive odometry positions.
double OdometryPathLengthM(const std::vector<core::OdometrySample>& odometry) {
  double length = 0.0;
  for (size_t i = 1; i < odometry.size(); ++i) length += (odometry[i].position_m - odometry[i - 1].position_m).norm();
  return length;
}

// A wheel-radius error scales every translation the odometry reports and leaves its heading:
// without noise the odometry's end is exactly (1 + e) times the true one, with the default noise
// its path is (1 + e) times longer than the same seed's without the error.
TEST(SimulateTest, OdometryScaleErrorLengthensTheOdometryByItsFraction) {
  const Trajectory path = TrajectoryFromPoints({{0, 0}, {20, 0}, {20, 10}}, 0.8);
  SensorModel exact;
  exact.odometry_translation_sigma_per_m = 0.0;
  exact.odometry_rotation_sigma_per_rad = 0.0;
  exact.odometry_scale_error = 0.01;
  const core::SensorTrace clean = SimulateTrace(path, exact, 4, DeviceKind::kRobot);
  ASSERT_GT(clean.odometry.size(), 10u);
  EXPECT_NEAR(clean.odometry.back().position_m.x(), 20.2, 1e-6);
  EXPECT_NEAR(clean.odometry.back().position_m.y(), 10.1, 1e-6);
  EXPECT_NEAR(odometry::WrapAngleRad(clean.odometry.back().yaw_rad - M_PI / 2), 0.0, 1e-9);
  EXPECT_NEAR(OdometryPathLengthM(clean.odometry), 1.01 * path.LengthM(), 1e-6);

  SensorModel noisy;
  const double without = OdometryPathLengthM(SimulateTrace(path, noisy, 4, DeviceKind::kRobot).odometry);
  noisy.odometry_scale_error = 0.01;
  const double with = OdometryPathLengthM(SimulateTrace(path, noisy, 4, DeviceKind::kRobot).odometry);
  std::cout << "odometry path: " << without << " m without, " << with << " m with a 1 % scale error ("
            << path.LengthM() << " m driven)\n";
  EXPECT_NEAR(with / without, 1.01, 1e-3);
  // The default model has no scale error: its odometry path stays within its noise of the truth.
  EXPECT_NEAR(without / path.LengthM(), 1.0, 0.005);
}

template <typename Sample>
bool StrictlyIncreasing(const std::vector<Sample>& a, const std::vector<Sample>& b, const std::vector<Sample>& c) {
  int64_t last = std::numeric_limits<int64_t>::min();
  for (const std::vector<Sample>* lap : {&a, &b, &c}) {
    for (const Sample& s : *lap) {
      if (s.stamp_ns <= last) return false;
      last = s.stamp_ns;
    }
  }
  return true;
}

// A robot walking an L-shaped path (10 m along x, then 6 m along y) back and forth: every stream's
// stamps increase across laps, the reversed lap walks from the path's end to its start with the
// frames in reversed order and the camera's heading kept, and the odometry continues from the
// previous lap's last pose.
TEST(SimulateTest, BackAndForthWalkTurnsAroundWithoutAJump) {
  const Trajectory points = TrajectoryFromPoints({{0, 0}, {10, 0}, {10, 6}}, 0.8);
  std::vector<TrajectoryPose> poses = points.poses();
  for (size_t i = 0; i < poses.size(); ++i) poses[i].image_name = "frame" + std::to_string(i) + ".jpg";
  const Trajectory path(poses, points.frame(), "L path");
  const SensorModel model;
  const BackAndForthWalk walk(path, SimulatedWorld(model, 3), 3, DeviceKind::kRobot);
  const core::SensorTrace lap0 = walk.Lap(0, nullptr);
  const core::SensorTrace lap1 = walk.Lap(1, &lap0.odometry.back());
  const core::SensorTrace lap2 = walk.Lap(2, &lap1.odometry.back());

  // Lap 0 is the one-way trace.
  const core::SensorTrace once = SimulateTrace(path, model, 3, DeviceKind::kRobot);
  ASSERT_EQ(lap0.imu.size(), once.imu.size());
  EXPECT_EQ(lap0.imu.back().stamp_ns, once.imu.back().stamp_ns);
  EXPECT_EQ(lap0.odometry.back().position_m, once.odometry.back().position_m);

  EXPECT_TRUE(StrictlyIncreasing(lap0.imu, lap1.imu, lap2.imu));
  EXPECT_TRUE(StrictlyIncreasing(lap0.magnetic, lap1.magnetic, lap2.magnetic));
  EXPECT_TRUE(StrictlyIncreasing(lap0.wifi, lap1.wifi, lap2.wifi));
  EXPECT_TRUE(StrictlyIncreasing(lap0.odometry, lap1.odometry, lap2.odometry));
  EXPECT_TRUE(StrictlyIncreasing(lap0.waypoints, lap1.waypoints, lap2.waypoints));
  EXPECT_TRUE(StrictlyIncreasing(lap0.images, lap1.images, lap2.images));
  EXPECT_GT(lap1.imu.front().stamp_ns, lap0.waypoints.back().stamp_ns);

  // Ground truth: lap 1 starts where lap 0 ended, with its heading, and walks the path backwards
  // (progress along the L never increases) to the start.
  auto progress_m = [](const core::Waypoint& w) { return w.position_m.y() < 1e-9 ? w.position_m.x() : 10.0 + w.position_m.y(); };
  EXPECT_NEAR((lap0.waypoints.back().position_m - Eigen::Vector2d(10, 6)).norm(), 0.0, 1e-9);
  EXPECT_NEAR((lap1.waypoints.front().position_m - lap0.waypoints.back().position_m).norm(), 0.0, 1e-9);
  EXPECT_NEAR(*lap1.waypoints.front().heading_rad, *lap0.waypoints.back().heading_rad, 1e-9);
  EXPECT_NEAR(lap1.waypoints.back().position_m.norm(), 0.0, 1e-9);
  for (size_t i = 1; i < lap0.waypoints.size(); ++i) {
    ASSERT_GE(progress_m(lap0.waypoints[i]), progress_m(lap0.waypoints[i - 1]) - 1e-9) << i;
  }
  for (size_t i = 1; i < lap1.waypoints.size(); ++i) {
    ASSERT_LE(progress_m(lap1.waypoints[i]), progress_m(lap1.waypoints[i - 1]) + 1e-9) << i;
  }
  EXPECT_GT(progress_m(lap1.waypoints[lap1.waypoints.size() / 2]), 4.0);  // moving, not jumping
  EXPECT_LT(progress_m(lap1.waypoints[lap1.waypoints.size() / 2]), 12.0);

  // Frames: lap 1 shows them in reversed order; lap 2 is lap 0 again, a period later.
  ASSERT_EQ(lap1.images.size(), lap0.images.size());
  for (size_t i = 0; i < lap0.images.size(); ++i) EXPECT_EQ(lap1.images[i].path, lap0.images[lap0.images.size() - 1 - i].path);
  ASSERT_EQ(lap2.imu.size(), lap0.imu.size());
  EXPECT_EQ(lap2.imu[5].stamp_ns - lap0.imu[5].stamp_ns, 2 * walk.lap_period_ns());
  EXPECT_EQ(lap2.imu[5].linear_acceleration_mps2, lap0.imu[5].linear_acceleration_mps2);
  EXPECT_EQ(lap2.images.front().path, lap0.images.front().path);

  // Odometry continues: lap 1's first pose is lap 0's last, and driving back to the start brings
  // the odometry back near its origin (in its own frame, up to the increments' noise).
  EXPECT_EQ(lap1.odometry.front().position_m, lap0.odometry.back().position_m);
  EXPECT_NEAR(odometry::WrapAngleRad(lap1.odometry.front().yaw_rad - lap0.odometry.back().yaw_rad), 0.0, 1e-12);
  EXPECT_GT(lap0.odometry.back().position_m.norm(), 10.0);
  EXPECT_LT(lap1.odometry.back().position_m.norm(), 1.5);
}

TEST(SimulateTest, BadModelIsRejected) {
  SensorModel model;
  model.imu_rate_hz = -1.0;
  const Trajectory walk = TrajectoryFromPoints({{0, 0}, {2, 0}}, 1.0);
  EXPECT_THROW(SimulateTrace(walk, model, 1, DeviceKind::kPerson), std::invalid_argument);
  EXPECT_FALSE(DeviceKindFromName("drone"));
  EXPECT_EQ(DeviceKindFromName("robot"), DeviceKind::kRobot);
}

// A map whose nodes are every second pose of a walk (metres), cameras looking along the walk.
core::Map WalkMap(const Trajectory& walk) {
  std::vector<Eigen::Vector3d> centres;
  std::vector<double> headings;
  for (size_t i = 0; i < walk.poses().size(); i += 2) {
    centres.emplace_back(walk.poses()[i].position_m.x(), walk.poses()[i].position_m.y(), 1.4);
    headings.push_back(walk.poses()[i].heading_rad);
  }
  return testing_maps::CameraWalkMap(centres, headings, "m");
}

sidechannel::WifiFingerprint FromMap(const core::Fingerprint& fp) {
  sidechannel::WifiFingerprint out;
  for (const auto& m : fp.wifi) {
    out.aps.push_back({m.mac, m.mean_rssi_dbm, std::max(16.0f, m.std_rssi_dbm * m.std_rssi_dbm), m.count});
  }
  std::sort(out.aps.begin(), out.aps.end(), [](const auto& a, const auto& b) { return a.bssid < b.bssid; });
  return out;
}

TEST(SimulateTest, MapFingerprintsMatchAQueryWalkOverTheSamePlace) {
  const SensorModel model;
  const uint64_t seed = 77;
  const Trajectory walk = TrajectoryFromPoints({{0, 0}, {40, 0}, {40, 30}}, 1.2);
  core::Map map = WalkMap(walk);
  // The map's own floor frame, as a map built from these cameras would estimate it.
  TrajectoryOptions options;
  std::string error;
  const auto from_map = TrajectoryFromMap(map, options, &error);
  ASSERT_TRUE(from_map) << error;
  FingerprintStats stats;
  ASSERT_TRUE(AttachSimulatedFingerprints(&map, from_map->frame(), model, seed, &stats, &error)) << error;
  EXPECT_EQ(map.fingerprints.size(), map.nodes.size());
  EXPECT_GT(stats.mean_aps_per_node, 5u);
  EXPECT_GT(stats.magnetic_sequences, map.nodes.size() / 2);
  EXPECT_TRUE(map.Validate(&error)) << error;
  ASSERT_FALSE(map.metadata.provenance.source_traces.empty());
  EXPECT_NE(map.metadata.provenance.source_traces.back().find("SIMULATED"), std::string::npos);

  // A query walk along the same cameras (another device seed: other noise, same world).
  const core::SensorTrace query = SimulateTrace(*from_map, model, seed, DeviceKind::kPerson);
  std::vector<sidechannel::WifiFingerprint> nodes;
  std::vector<Eigen::Vector2d> node_xy;
  for (const auto& fp : map.fingerprints) {
    nodes.push_back(FromMap(fp));
    node_xy.push_back(from_map->frame().CameraPosition(map.nodes[fp.owner_id].world_from_camera));
  }
  const sidechannel::WifiLikelihoodOptions likelihood;
  const sidechannel::WifiFingerprintOptions fp_options;
  int wins = 0, trials = 0;
  for (const auto& scan : query.wifi) {
    const auto q = sidechannel::BuildWifiFingerprint({scan}, scan.stamp_ns, scan.stamp_ns, fp_options);
    const double t = (scan.stamp_ns - query.imu.front().stamp_ns) * 1e-9;
    const Eigen::Vector2d truth = from_map->At(t).position_m.head<2>();
    size_t nearest = 0;
    for (size_t i = 0; i < node_xy.size(); ++i) {
      if ((node_xy[i] - truth).norm() < (node_xy[nearest] - truth).norm()) nearest = i;
    }
    const double right = sidechannel::WifiLikelihood(q, nodes[nearest], likelihood);
    for (size_t i = 0; i < node_xy.size(); ++i) {
      if ((node_xy[i] - truth).norm() < 15.0) continue;  // "far" nodes only
      ++trials;
      if (right > sidechannel::WifiLikelihood(q, nodes[i], likelihood)) ++wins;
    }
  }
  std::cout << "WiFi: right node beats far nodes in " << wins << " of " << trials << " comparisons\n";
  ASSERT_GT(trials, 100);
  EXPECT_GT(static_cast<double>(wins) / trials, 0.95) << wins << "/" << trials;

  // Magnetic: the query's segment ending at a node's place is closer (DTW) to that node's
  // sequence than to sequences of nodes far along the walk.
  const sidechannel::MagneticTrack track = sidechannel::MagneticTrackOverDistance(query.magnetic, query.waypoints);
  const sidechannel::MagneticSegmentOptions seg;
  int mag_wins = 0, mag_trials = 0;
  for (size_t k = 10; k < map.nodes.size(); k += 5) {
    const auto& own = map.fingerprints[k].magnetic.magnitudes_ut;
    if (own.empty()) continue;
    const double s = from_map->DistanceOfPose(k);
    const std::vector<float> q = sidechannel::ExtractMagneticSegment(track, s, seg);
    if (q.empty()) continue;
    const double d_own = sidechannel::BandedDtw(q, own, 3);
    for (size_t j = 0; j < map.nodes.size(); ++j) {
      const auto& other = map.fingerprints[j].magnetic.magnitudes_ut;
      if (other.empty() || std::abs(from_map->DistanceOfPose(j) - s) < 15.0) continue;
      ++mag_trials;
      if (d_own < sidechannel::BandedDtw(q, other, 3)) ++mag_wins;
    }
  }
  std::cout << "magnetic: own node beats far nodes in " << mag_wins << " of " << mag_trials << " comparisons\n";
  ASSERT_GT(mag_trials, 50);
  EXPECT_GT(static_cast<double>(mag_wins) / mag_trials, 0.8) << mag_wins << "/" << mag_trials;
}

TEST(SimulateTest, AttachRejectsBadInputs) {
  std::string error;
  EXPECT_THROW(AttachSimulatedFingerprints(nullptr, {}, {}, 1, nullptr, &error), std::invalid_argument);
  core::Map empty;
  EXPECT_FALSE(AttachSimulatedFingerprints(&empty, {}, {}, 1, nullptr, &error));
  EXPECT_NE(error.find("no nodes"), std::string::npos);
  core::Map map = WalkMap(TrajectoryFromPoints({{0, 0}, {5, 0}}, 1.0));
  core::HorizontalFrame frame;
  frame.metres_per_unit = 0.0;
  EXPECT_FALSE(AttachSimulatedFingerprints(&map, frame, {}, 1, nullptr, &error));
  EXPECT_NE(error.find("metres_per_unit"), std::string::npos);
  map.nodes[1].world_from_camera.translation.x() = std::nan("");
  EXPECT_FALSE(AttachSimulatedFingerprints(&map, core::HorizontalFrame{}, {}, 1, nullptr, &error));
  EXPECT_NE(error.find("not finite"), std::string::npos);
}

}  // namespace
}  // namespace emloc::simulation
