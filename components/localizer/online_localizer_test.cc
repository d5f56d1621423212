// LocalizerMap::FromMap, the 6-DoF fix conversion and OnlineLocalizer, on SIMULATED maps
// (core/synthetic_map.h: a corridor walk with WiFi / magnetic fingerprints, world z up, metres).
#include "emloc/localizer/online_localizer.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "emloc/core/synthetic_map.h"
#include "tests/testing/test_env.h"

namespace emloc::localizer {
namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr int64_t kS = 1'000'000'000;
constexpr int64_t kT0 = 1'700'000'000LL * kS;

core::Map SyntheticMap(uint32_t nodes = 40) {
  core::SyntheticMapOptions o;
  o.num_nodes = nodes;
  o.num_points = 200;
  o.num_traces = 2;
  o.node_spacing_m = 1.0;
  o.seed = testing::kRandomSeed;
  return core::MakeSyntheticMap(o);
}

core::HorizontalFrame Frame(const core::Map& map, double metres_per_unit = 1.0) {
  core::HorizontalFrame frame;
  std::string error;
  EXPECT_TRUE(core::EstimateHorizontalFrame(map.nodes, metres_per_unit, &frame, &error)) << error;
  return frame;
}

// The WiFi fingerprint of map node `node` as one phone scan (RSSI = the node's means).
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

odometry::MotionIncrement Step(int64_t stamp_ns, double length_m, double heading_rad) {
  odometry::MotionIncrement inc;
  inc.stamp_ns = stamp_ns;
  inc.prev_stamp_ns = stamp_ns - kS / 2;
  inc.delta_position_m = Eigen::Vector2d(length_m, 0.0);
  inc.covariance = Eigen::Vector3d(0.01, 0.01, 0.001).asDiagonal();
  inc.heading_map_rad = heading_rad;
  inc.heading_variance_rad2 = 0.01;
  return inc;
}

TEST(LocalizerMapFromMapTest, NodesAreCameraCentresWithEdgesAndFingerprints) {
  const core::Map map = SyntheticMap();
  const core::HorizontalFrame frame = Frame(map);
  const LocalizerMap lm = LocalizerMap::FromMap(map, frame);
  ASSERT_EQ(lm.NumNodes(), map.nodes.size());
  for (uint32_t i = 0; i < lm.NumNodes(); ++i) {
    EXPECT_EQ(lm.MapNodeId(i), map.nodes[i].node_id);
    EXPECT_EQ(lm.NodeOfMapId(map.nodes[i].node_id), i);
    EXPECT_LT((lm.Position(i) - frame.CameraPosition(map.nodes[i].world_from_camera)).norm(), 1e-9);
    EXPECT_FALSE(lm.Wifi(i).Empty()) << i;
    EXPECT_FALSE(lm.Magnetic(i).empty()) << i;
  }
  // Consecutive nodes 1 m apart: the floor frame keeps metres.
  EXPECT_NEAR((lm.Position(1) - lm.Position(0)).norm(), 1.0, 0.05);
  // Every map edge is a neighbour relation both ways.
  ASSERT_FALSE(map.edges.empty());
  for (const auto& e : map.edges) {
    const uint32_t a = *lm.NodeOfMapId(e.from_node_id), b = *lm.NodeOfMapId(e.to_node_id);
    const auto& na = lm.Neighbours(a);
    const auto& nb = lm.Neighbours(b);
    EXPECT_NE(std::find(na.begin(), na.end(), b), na.end());
    EXPECT_NE(std::find(nb.begin(), nb.end(), a), nb.end());
  }
  EXPECT_FALSE(lm.NodeOfMapId(1'000'000).has_value());
}

TEST(LocalizerMapFromMapTest, MissingEdgesFallBackToTheRadius) {
  core::Map map = SyntheticMap();
  map.edges.clear();
  LocalizerMapOptions o;
  o.neighbour_radius_m = 1.5;
  const LocalizerMap lm = LocalizerMap::FromMap(map, Frame(map), o);
  const auto& n = lm.Neighbours(10);
  EXPECT_NE(std::find(n.begin(), n.end(), 9u), n.end());
  EXPECT_NE(std::find(n.begin(), n.end(), 11u), n.end());
  EXPECT_EQ(std::find(n.begin(), n.end(), 14u), n.end());
}

TEST(LocalizerMapFromMapTest, NodesWithoutFingerprintsGetANeutralLikelihood) {
  core::Map map = SyntheticMap();
  // Drop the fingerprints of nodes 20..29.
  std::vector<core::Fingerprint> kept;
  for (const auto& f : map.fingerprints) {
    if (f.owner == core::FingerprintOwner::kNode && f.owner_id >= 20 && f.owner_id < 30) continue;
    kept.push_back(f);
  }
  map.fingerprints = kept;
  const LocalizerMap lm = LocalizerMap::FromMap(map, Frame(map));
  EXPECT_TRUE(lm.Wifi(25).Empty());
  EXPECT_TRUE(lm.Magnetic(25).empty());
  auto weight_range = [&](bool neutral) {
    LocalizerOptions o;
    o.num_particles = 400;
    o.neutral_missing_fingerprint = neutral;
    o.resample_fraction = 0.0;  // keep the particles where they are
    o.recovery.enabled = false;
    Localizer filter(lm, o);
    filter.InitUniform(0.0);
    SideChannelObservation obs;
    obs.stamp_ns = kT0;
    obs.wifi = sidechannel::BuildWifiFingerprint({ScanAt(map, 5, kT0)}, kT0, kT0, {});
    filter.Update(obs);
    double missing = 0.0, lo = 1e9, hi = 0.0;
    size_t n_missing = 0;
    for (const auto& p : filter.particles()) {
      if (p.node >= 20 && p.node < 30) {
        missing += p.weight;
        ++n_missing;
      } else {
        lo = std::min(lo, p.weight);
        hi = std::max(hi, p.weight);
      }
    }
    EXPECT_GT(n_missing, 0u);
    return std::make_tuple(missing / std::max<size_t>(1, n_missing), lo, hi);
  };
  const auto [neutral_w, lo, hi] = weight_range(true);
  EXPECT_GT(neutral_w, lo * 1.5);  // clearly above the worst fingerprinted node
  EXPECT_LT(neutral_w, hi);        // and below the best
  const auto [worst_w, lo2, hi2] = weight_range(false);
  EXPECT_LT(worst_w, neutral_w);
  (void)lo2;
  (void)hi2;
}

TEST(LocalizerMapFromMapTest, EmptyMapThrows) {
  core::Map map;
  EXPECT_THROW(LocalizerMap::FromMap(map, core::HorizontalFrame{}), std::invalid_argument);
}

TEST(FixInNodeFrameTest, OffsetYawAndCovarianceThroughTheFrame) {
  const core::Map map = SyntheticMap();
  const double mpu = 2.0;  // one map unit = 2 m
  const core::HorizontalFrame frame = Frame(map, mpu);
  const LocalizerMap lm = LocalizerMap::FromMap(map, frame);
  const core::Node& node = map.nodes[3];
  // The device 0.4 m along floor x and 0.2 m against floor y of node 3, looking like node 3.
  const Eigen::Vector3d floor = frame.ToFloor3(node.world_from_camera.translation) + Eigen::Vector3d(0.4, -0.2, 0.0);
  const core::Rigid3d pose(node.world_from_camera.rotation, frame.ToWorld(floor));
  core::Matrix6d cov = core::Matrix6d::Zero();
  cov.topLeftCorner<3, 3>() = Eigen::Matrix3d::Identity() * 0.01;      // rotation, rad^2
  cov.bottomRightCorner<3, 3>() = Eigen::Matrix3d::Identity() * 0.04;  // centre, units^2
  PlanarFix fix;
  std::string error;
  ASSERT_TRUE(FixInNodeFrame(frame, lm.Position(3), pose, cov, &fix, &error)) << error;
  EXPECT_NEAR(fix.node_from_device.position_m.x(), 0.4, 1e-9);
  EXPECT_NEAR(fix.node_from_device.position_m.y(), -0.2, 1e-9);
  EXPECT_NEAR(fix.node_from_device.yaw_rad, frame.CameraHeading(node.world_from_camera), 1e-9);
  EXPECT_NEAR(fix.covariance(0, 0), 0.04 * mpu * mpu, 1e-9);
  EXPECT_NEAR(fix.covariance(1, 1), 0.04 * mpu * mpu, 1e-9);
  EXPECT_NEAR(fix.covariance(2, 2), 0.01, 1e-9);
  // An unknown (zero) covariance gets the floors.
  ASSERT_TRUE(FixInNodeFrame(frame, lm.Position(3), pose, core::Matrix6d::Zero(), &fix, &error));
  EXPECT_GT(fix.covariance.diagonal().minCoeff(), 0.0);
  // Bad poses and covariances are refused.
  core::Rigid3d bad = pose;
  bad.translation.x() = kNan;
  EXPECT_FALSE(FixInNodeFrame(frame, lm.Position(3), bad, cov, &fix, &error));
  EXPECT_NE(error.find("6-DoF fix"), std::string::npos);
  core::Matrix6d negative = cov;
  negative(4, 4) = -1.0;
  EXPECT_FALSE(FixInNodeFrame(frame, lm.Position(3), pose, negative, &fix, &error));
}

class OnlineLocalizerTest : public ::testing::Test {
 protected:
  OnlineLocalizerTest() : map_(SyntheticMap()), frame_(Frame(map_)), lm_(LocalizerMap::FromMap(map_, frame_)) {
    options_.filter.num_particles = 500;
    options_.filter.neutral_missing_fingerprint = true;
  }
  core::Map map_;
  core::HorizontalFrame frame_;
  LocalizerMap lm_;
  OnlineLocalizerOptions options_;
};

TEST_F(OnlineLocalizerTest, MalformedInputsAreRefusedNotFatal) {
  OnlineLocalizer online(lm_, options_);
  std::string why;
  core::WifiScan empty;
  empty.stamp_ns = kT0;
  EXPECT_FALSE(online.AddWifiScan(empty, &why));
  EXPECT_NE(why.find("without readings"), std::string::npos) << why;
  core::WifiScan huge = ScanAt(map_, 3, kT0);
  huge.observations.resize(options_.max_scan_readings + 1, huge.observations.front());
  EXPECT_FALSE(online.AddWifiScan(huge, &why));
  core::WifiScan nan_rssi = ScanAt(map_, 3, kT0);
  nan_rssi.observations[0].rssi_dbm = static_cast<float>(kNan);
  EXPECT_FALSE(online.AddWifiScan(nan_rssi, &why));
  odometry::MotionIncrement nan_step = Step(kT0, 0.7, 0.0);
  nan_step.delta_position_m.x() = kNan;
  EXPECT_FALSE(online.AddMotion(nan_step, &why));
  core::MagneticSample nan_mag;
  nan_mag.stamp_ns = kT0;
  nan_mag.field_ut = Eigen::Vector3d(kNan, 0, 0);
  EXPECT_FALSE(online.AddMagnetic(nan_mag, &why));
  EXPECT_FALSE(online.AddFix(kT0, 3, PlanarFix{}, &why));  // before the start
  EXPECT_FALSE(online.AddFix(kT0, 100000, PlanarFix{}, &why));
  // A good input, then one far older than it.
  EXPECT_TRUE(online.AddMotion(Step(kT0 + 10 * kS, 0.7, 0.0), &why)) << why;
  EXPECT_FALSE(online.AddWifiScan(ScanAt(map_, 3, kT0), &why));
  EXPECT_NE(why.find("older"), std::string::npos) << why;
  EXPECT_EQ(online.stats().rejected, 8u);
  EXPECT_EQ(online.stats().motions, 1u);
  EXPECT_FALSE(online.started());
}

TEST_F(OnlineLocalizerTest, ScanWaitsUntilTheWalkPassesIt) {
  OnlineLocalizer online(lm_, options_);
  std::string why;
  size_t seen = 0;
  online.SetObservationHook([&](const SideChannelObservation&, const Localizer&) { ++seen; });
  // Magnetometer at 50 Hz, steps every 0.5 s along floor +x, a scan at 2.2 s.
  int64_t t = kT0;
  for (int i = 1; i <= 4; ++i) ASSERT_TRUE(online.AddMotion(Step(kT0 + i * kS / 2, 0.7, 0.0), &why)) << why;
  for (; t <= kT0 + 2 * kS + kS / 5; t += kS / 50) {
    core::MagneticSample m;
    m.stamp_ns = t;
    m.field_ut = Eigen::Vector3d(20.0 + std::sin(double(t - kT0) / kS), 5.0, 40.0);
    ASSERT_TRUE(online.AddMagnetic(m, &why)) << why;
  }
  ASSERT_TRUE(online.AddWifiScan(ScanAt(map_, 2, kT0 + 2 * kS + kS / 5), &why)) << why;
  EXPECT_EQ(seen, 0u);  // the motion has not passed the scan yet
  EXPECT_TRUE(online.AddMotion(Step(kT0 + 5 * kS / 2, 0.7, 0.0), &why)) << why;
  EXPECT_EQ(seen, 1u);
  EXPECT_TRUE(online.started());
  // Standing still: the next scan goes in once an input is max_scan_wait_s newer.
  ASSERT_TRUE(online.AddWifiScan(ScanAt(map_, 3, kT0 + 3 * kS), &why));
  EXPECT_EQ(seen, 1u);
  core::MagneticSample late;
  late.stamp_ns = kT0 + 3 * kS + static_cast<int64_t>(options_.max_scan_wait_s * kS) + kS / 10;
  late.field_ut = Eigen::Vector3d(20, 5, 40);
  ASSERT_TRUE(online.AddMagnetic(late, &why));
  EXPECT_EQ(seen, 2u);
  online.Flush();
  EXPECT_EQ(online.stats().observations, 2u);
}

TEST_F(OnlineLocalizerTest, StatusFollowsFixesAndTheirValidity) {
  options_.use_magnetic = false;
  options_.fix_valid_s = 2.0;
  OnlineLocalizer online(lm_, options_);
  std::string why;
  EXPECT_EQ(online.Status(kT0), DeviceStatus::kLost);
  ASSERT_TRUE(online.AddWifiScan(ScanAt(map_, 10, kT0), &why));
  ASSERT_TRUE(online.started());
  EXPECT_EQ(online.Status(kT0), DeviceStatus::kCoarse);
  EXPECT_TRUE(online.Propose(5).size() <= 5u);
  // A fix at the node holding the most particles, 0.3 m beside it.
  const uint32_t node = online.Estimate(1).top_nodes.at(0).node;
  PlanarFix fix;
  fix.node_from_device.position_m = Eigen::Vector2d(0.3, 0.0);
  fix.covariance = Eigen::Vector3d(0.01, 0.01, 0.001).asDiagonal();
  // Without a valid fix the published covariance is the mixture's plus the floor on x and y.
  const LocalizerEstimate coarse = online.Estimate(1);
  const double floor2 = options_.coarse_sigma_floor_m * options_.coarse_sigma_floor_m;
  ASSERT_GT(floor2, 0.0);
  Eigen::Matrix3d expected = coarse.covariance;
  expected(0, 0) += floor2;
  expected(1, 1) += floor2;
  EXPECT_TRUE(online.PositionCovariance(coarse, kT0).isApprox(expected)) << online.PositionCovariance(coarse, kT0);
  ASSERT_TRUE(online.AddFix(kT0 + kS, node, fix, &why)) << why;
  EXPECT_EQ(online.Status(kT0 + kS), DeviceStatus::kLocalized);
  EXPECT_EQ(online.Status(kT0 + 2 * kS), DeviceStatus::kLocalized);
  EXPECT_EQ(online.Status(kT0 + 4 * kS), DeviceStatus::kCoarse);
  // While the fix is valid, the mixture's covariance alone; after it, the floor again.
  const LocalizerEstimate fixed = online.Estimate(1);
  EXPECT_EQ(online.PositionCovariance(fixed, kT0 + 2 * kS), fixed.covariance);
  EXPECT_NEAR(online.PositionCovariance(fixed, kT0 + 4 * kS)(1, 1), fixed.covariance(1, 1) + floor2, 1e-12);
  EXPECT_EQ(online.stats().fixes_applied, 1u);
  // The fix pulled the particles of that node to it.
  double near = 0.0;
  for (const auto& p : online.filter().particles()) {
    if (p.node == node) near += p.weight;
  }
  EXPECT_GT(near, 0.0);
  const Eigen::Vector2d target = lm_.Position(node) + fix.node_from_device.position_m;
  for (const auto& p : online.filter().particles()) {
    if (p.node == node) {
      EXPECT_LT((lm_.Position(p.node) + p.mean.head<2>() - target).norm(), 0.6);
    }
  }
}

// The matcher answers late: the fix of an image taken at node 10 arrives after two more 1 m steps
// along the chain. It must land where the device is now (node 12), not where the image was.
TEST_F(OnlineLocalizerTest, DelayedFixIsCarriedOverTheMotionSinceItsImage) {
  options_.use_magnetic = false;
  const Eigen::Vector2d along = (lm_.Position(11) - lm_.Position(10)).normalized();
  const double heading = std::atan2(along.y(), along.x());
  ASSERT_NEAR((lm_.Position(12) - lm_.Position(10)).norm(), 2.0, 0.2);
  auto run = [&](int64_t image_stamp_ns, OnlineLocalizer* online) {
    std::string why;
    EXPECT_TRUE(online->AddWifiScan(ScanAt(map_, map_.nodes[10].node_id, kT0), &why)) << why;
    EXPECT_TRUE(online->started());
    EXPECT_TRUE(online->AddMotion(Step(kT0 + kS, 1.0, heading), &why)) << why;
    EXPECT_TRUE(online->AddMotion(Step(kT0 + 3 * kS / 2, 1.0, heading), &why)) << why;
    PlanarFix fix;  // the device exactly at node 10 when the image was taken (kT0 + kS / 2)
    fix.node_from_device.position_m = Eigen::Vector2d::Zero();
    fix.node_from_device.yaw_rad = heading;
    fix.covariance = Eigen::Vector3d(0.01, 0.01, 0.001).asDiagonal();
    return online->AddFix(image_stamp_ns, 10, fix, &why);
  };
  OnlineLocalizer online(lm_, options_);
  ASSERT_TRUE(run(kT0 + kS / 2, &online));
  // Step(t) spans [t - 0.5 s, t]: both steps come after the image.
  EXPECT_EQ(online.stats().fix_motions_carried, 2u);
  const uint32_t node = online.stats().last_fix_node;
  const Eigen::Vector2d now = lm_.Position(10) + 2.0 * along;
  EXPECT_LT((lm_.Position(node) - now).norm(), 0.7) << node;
  // The fixed particles take the fix's sharp likelihood: the heaviest particle is one of them.
  auto heaviest = [&](const OnlineLocalizer& o) {
    const auto& ps = o.filter().particles();
    const auto it = std::max_element(ps.begin(), ps.end(), [](const Particle& a, const Particle& b) { return a.weight < b.weight; });
    return Eigen::Vector2d(lm_.Position(it->node) + it->mean.head<2>());
  };
  EXPECT_LT((heaviest(online) - now).norm(), 0.3) << heaviest(online).transpose();
  // An image taken in the middle of the second step: that step is carried pro rata (half).
  OnlineLocalizer half(lm_, options_);
  ASSERT_TRUE(run(kT0 + 5 * kS / 4, &half));
  EXPECT_EQ(half.stats().fix_motions_carried, 1u);
  EXPECT_LT((heaviest(half) - (lm_.Position(10) + 0.5 * along)).norm(), 0.3) << heaviest(half).transpose();
  // A fix at the newest input's stamp is carried over nothing.
  OnlineLocalizer fresh(lm_, options_);
  ASSERT_TRUE(run(kT0 + 3 * kS / 2, &fresh));
  EXPECT_EQ(fresh.stats().fix_motions_carried, 0u);
  EXPECT_LT((heaviest(fresh) - lm_.Position(10)).norm(), 0.3) << heaviest(fresh).transpose();
  // A fix older than max_fix_delay_s is refused, not applied to a state it no longer describes.
  std::string why;
  ASSERT_TRUE(online.AddMotion(Step(kT0 + 30 * kS, 1.0, heading), &why)) << why;
  PlanarFix stale;
  stale.covariance = Eigen::Matrix3d::Identity() * 0.01;
  EXPECT_FALSE(online.AddFix(kT0 + kS, 10, stale, &why));
  EXPECT_NE(why.find("older than the newest applied input"), std::string::npos) << why;
}

TEST_F(OnlineLocalizerTest, WalkAlongTheCorridorIsTracked) {
  // Steps of 1 m along the node chain with a scan of the node reached every second step.
  options_.use_magnetic = false;
  OnlineLocalizer online(lm_, options_);
  std::string why;
  std::vector<double> errors;
  for (uint32_t i = 0; i + 1 < 30; ++i) {
    const Eigen::Vector2d d = lm_.Position(i + 1) - lm_.Position(i);
    odometry::MotionIncrement inc = Step(kT0 + (i + 1) * kS, d.norm(), std::atan2(d.y(), d.x()));
    if (i > 0) {
      const Eigen::Vector2d prev = lm_.Position(i) - lm_.Position(i - 1);
      const double turn = odometry::WrapAngleRad(std::atan2(d.y(), d.x()) - std::atan2(prev.y(), prev.x()));
      inc.delta_position_m = d.norm() * Eigen::Vector2d(std::cos(turn), std::sin(turn));
      inc.delta_heading_rad = turn;
    }
    ASSERT_TRUE(online.AddMotion(inc, &why)) << why;
    if (i % 2 == 1) {
      ASSERT_TRUE(online.AddWifiScan(ScanAt(map_, map_.nodes[i + 1].node_id, kT0 + (i + 1) * kS + 1), &why));
    }
    if (online.started() && i > 10) errors.push_back((online.Estimate(1).position_m - lm_.Position(i + 1)).norm());
  }
  ASSERT_FALSE(errors.empty());
  std::sort(errors.begin(), errors.end());
  EXPECT_LT(errors[errors.size() / 2], 2.0);
}

// The cached Estimate must equal a fresh filter().Estimate after every kind of change (motion,
// scan, fix), and for any k.
void ExpectSameEstimate(const LocalizerEstimate& a, const LocalizerEstimate& b, const std::string& where) {
  EXPECT_EQ(a.position_m, b.position_m) << where;
  EXPECT_EQ(a.covariance, b.covariance) << where;
  EXPECT_EQ(a.yaw_rad, b.yaw_rad) << where;
  EXPECT_EQ(a.n_eff, b.n_eff) << where;
  EXPECT_EQ(a.status, b.status) << where;
  ASSERT_EQ(a.top_nodes.size(), b.top_nodes.size()) << where;
  for (size_t i = 0; i < a.top_nodes.size(); ++i) {
    EXPECT_EQ(a.top_nodes[i].node, b.top_nodes[i].node) << where << " pick " << i;
    EXPECT_EQ(a.top_nodes[i].probability, b.top_nodes[i].probability) << where << " pick " << i;
  }
}

TEST_F(OnlineLocalizerTest, CachedEstimateEqualsAFreshOneAfterEveryChange) {
  options_.use_magnetic = false;
  OnlineLocalizer online(lm_, options_);
  std::string why;
  auto check = [&](const std::string& where) {
    for (size_t k : {1u, 3u, 20u, 5u, 1u}) ExpectSameEstimate(online.Estimate(k), online.filter().Estimate(k), where);
    EXPECT_EQ(online.Propose(5).size(), online.filter().Propose(5).size()) << where;
  };
  for (uint32_t i = 0; i < 12; ++i) {
    ASSERT_TRUE(online.AddMotion(Step(kT0 + (i + 1) * kS, 1.0, 0.0), &why)) << why;
    if (online.started()) check("motion " + std::to_string(i));
    ASSERT_TRUE(online.AddWifiScan(ScanAt(map_, map_.nodes[i + 1].node_id, kT0 + (i + 1) * kS + 1), &why));
    ASSERT_TRUE(online.AddMotion(Step(kT0 + (i + 1) * kS + kS / 2, 0.0, 0.0), &why)) << why;  // passes the scan
    if (online.started()) check("scan " + std::to_string(i));
  }
  ASSERT_TRUE(online.started());
  PlanarFix fix;
  fix.node_from_device.position_m = Eigen::Vector2d(0.4, 0.1);
  fix.covariance = Eigen::Vector3d(0.01, 0.01, 0.001).asDiagonal();
  const LocalizerEstimate before = online.Estimate(1);
  ASSERT_TRUE(online.AddFix(kT0 + 20 * kS, before.top_nodes.at(0).node, fix, &why)) << why;
  check("fix");
  EXPECT_NE(online.Estimate(1).position_m, before.position_m);  // the fix moved it: not a stale copy
}

// A long walk back and forth along the node chain: PDR steps at 2 Hz, |B| at 50 Hz, a scan every
// 2 s. With trim_history the localiser holds a bounded history and feeds the filter the very same
// observations (magnetic segments included) and estimates as with the whole history.
TEST_F(OnlineLocalizerTest, TrimmedHistoryIsBoundedAndChangesNoResult) {
  constexpr int64_t kSteps = 2400;  // 20 min
  auto run = [&](bool trim, std::vector<SideChannelObservation>* observations,
                 std::vector<LocalizerEstimate>* estimates, size_t* max_history) {
    OnlineLocalizerOptions options = options_;
    options.trim_history = trim;
    OnlineLocalizer online(lm_, options);
    online.SetObservationHook([&](const SideChannelObservation& obs, const Localizer&) { observations->push_back(obs); });
    std::string why;
    const uint32_t n = static_cast<uint32_t>(lm_.NumNodes());
    for (int64_t i = 1; i <= kSteps; ++i) {
      const int64_t stamp = kT0 + i * kS / 2;
      for (int64_t m = 0; m < 25; ++m) {  // the |B| samples of the half second before the step
        core::MagneticSample sample;
        sample.stamp_ns = stamp - kS / 2 + m * (kS / 50);
        sample.field_ut = Eigen::Vector3d(20.0 + 5.0 * std::sin(0.01 * double(i * 25 + m)), 0.0, 40.0);
        ASSERT_TRUE(online.AddMagnetic(sample, &why)) << why;
      }
      const int64_t leg = (i / (2 * (n - 1))) % 2;  // 0.5 m steps: out along the chain, then back
      ASSERT_TRUE(online.AddMotion(Step(stamp, 0.5, leg == 0 ? 0.0 : M_PI), &why)) << why;
      if (i % 4 == 0) {
        const auto at = static_cast<uint32_t>(std::min<int64_t>(n - 1, (i / 2) % (n - 1)));
        ASSERT_TRUE(online.AddWifiScan(ScanAt(map_, map_.nodes[at].node_id, stamp + 1), &why)) << why;
        if (online.started()) estimates->push_back(online.Estimate(3));
      }
      *max_history = std::max(*max_history, online.history_size());
    }
  };
  std::vector<SideChannelObservation> all_obs, trimmed_obs;
  std::vector<LocalizerEstimate> all_est, trimmed_est;
  size_t all_history = 0, trimmed_history = 0;
  run(false, &all_obs, &all_est, &all_history);
  run(true, &trimmed_obs, &trimmed_est, &trimmed_history);
  EXPECT_GE(all_history, size_t(kSteps * 26));  // every step and sample kept
  EXPECT_LT(trimmed_history, size_t(5000));       // minutes at most, not the whole walk
  ASSERT_EQ(all_obs.size(), trimmed_obs.size());
  ASSERT_GT(all_obs.size(), size_t(500));
  size_t with_magnetic = 0;
  for (size_t i = 0; i < all_obs.size(); ++i) {
    EXPECT_EQ(all_obs[i].stamp_ns, trimmed_obs[i].stamp_ns) << i;
    EXPECT_EQ(all_obs[i].magnetic, trimmed_obs[i].magnetic) << i;
    with_magnetic += !all_obs[i].magnetic.empty();
  }
  EXPECT_GT(with_magnetic, all_obs.size() / 2);
  ASSERT_EQ(all_est.size(), trimmed_est.size());
  for (size_t i = 0; i < all_est.size(); ++i) ExpectSameEstimate(all_est[i], trimmed_est[i], "scan " + std::to_string(i));
}

TEST(OnlineLocalizerOptionsTest, CheckNamesTheBadField) {
  OnlineLocalizerOptions o;
  std::string error;
  EXPECT_TRUE(o.Check(&error));
  o.max_scan_wait_s = -1;
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("max_scan_wait_s"), std::string::npos);
  o = {};
  o.max_fix_delay_s = kNan;
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("max_fix_delay_s"), std::string::npos);
  o = {};
  o.coarse_sigma_floor_m = -1.0;
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("coarse_sigma_floor_m"), std::string::npos);
  o = {};
  o.filter.temper = 2.0;
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("temper"), std::string::npos);
}

}  // namespace
}  // namespace emloc::localizer
