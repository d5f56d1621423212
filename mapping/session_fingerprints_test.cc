// Session fingerprints: exact placement and attachment on synthetic straight walks (interpolation,
// a registration hole not bridged, stale and weak readings dropped as a query drops them, |B|
// along the walked distance, every bad input an error); then SIMULATED robot sessions along real
// corridor camera paths (the bundled map's 250 cameras; the shared 500-frame reference when
// present) with every 2nd frame registered: the placed scans against the simulator's ground truth
// (median <= 0.5 m, seeds 1-3), and the attached WiFi against the simulated fingerprints of the
// same nodes (reported).

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <random>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "emloc/core/map_io.h"
#include "emloc/core/statistics.h"
#include "emloc/mapping/colmap_model.h"
#include "emloc/mapping/session_fingerprints.h"
#include "emloc/sidechannel/wifi.h"
#include "emloc/simulation/simulate.h"
#include "emloc/simulation/trajectory.h"
#include "tests/testing/test_env.h"

namespace emloc::mapping {
namespace {

constexpr int64_t kEpochNs = 1'767'225'600'000'000'000;
constexpr uint32_t kFirstNodeId = 100;  // node ids differ from frame indices

int64_t Stamp(double t_s) { return kEpochNs + static_cast<int64_t>(std::llround(t_s * 1e9)); }

// The SfM model of a session: floor metres -> model units by 1 / metres_per_unit, a tilted
// rotation and an offset (a monocular model's arbitrary similarity); the floor frame inverts it.
struct ModelFrame {
  double metres_per_unit = 5.0;
  Eigen::Matrix3d model_from_floor =
      (Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()) * Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  Eigen::Vector3d offset = Eigen::Vector3d(3.0, -1.0, 7.0);
  Eigen::Vector3d ToModel(const Eigen::Vector3d& floor_m) const { return model_from_floor * floor_m / metres_per_unit + offset; }
  core::HorizontalFrame Floor() const {
    core::HorizontalFrame f;
    f.floor_from_world_rotation = model_from_floor.transpose();
    f.origin_in_world = offset;
    f.metres_per_unit = metres_per_unit;
    return f;
  }
};

// A session whose registered frames are at floor positions `at(t)` at the times `times_s`.
struct Session {
  core::Map map;
  core::HorizontalFrame frame;
  std::vector<NodeStamp> frames;
  core::SensorTrace trace;
};

template <typename At>
Session MakeSession(const std::vector<double>& times_s, At at) {
  const ModelFrame model;
  Session s;
  s.frame = model.Floor();
  for (size_t i = 0; i < times_s.size(); ++i) {
    core::Node n;
    n.node_id = kFirstNodeId + static_cast<uint32_t>(i);
    n.frame_index = static_cast<uint32_t>(i);
    const Eigen::Vector2d p = at(times_s[i]);
    n.world_from_camera.translation = model.ToModel(Eigen::Vector3d(p.x(), p.y(), 1.2));
    s.map.nodes.push_back(n);
    s.frames.push_back({n.node_id, Stamp(times_s[i])});
  }
  // Given in any order.
  std::mt19937 rng(testing::kRandomSeed);
  std::shuffle(s.frames.begin(), s.frames.end(), rng);
  return s;
}

std::vector<double> Times(double t0, double t1, double dt) {
  std::vector<double> t;
  for (double x = t0; x <= t1 + 1e-9; x += dt) t.push_back(x);
  return t;
}

// 1 m/s along the floor's x axis from the origin: floor position (t, 0).
Eigen::Vector2d AlongX(double t_s) { return {t_s, 0.0}; }

struct Reading {
  uint64_t bssid;
  float rssi_dbm;
  double age_s = 0.0;  // last_seen this long before the scan
};

core::WifiScan Scan(double t_s, const std::vector<Reading>& readings) {
  core::WifiScan scan;
  scan.stamp_ns = Stamp(t_s);
  for (const Reading& r : readings) {
    core::WifiObservation o;
    o.bssid = r.bssid;
    o.rssi_dbm = r.rssi_dbm;
    o.last_seen_ns = scan.stamp_ns - static_cast<int64_t>(std::llround(r.age_s * 1e9));
    scan.observations.push_back(o);
  }
  return scan;
}

const core::Fingerprint* FingerprintOf(const SessionFingerprints& result, uint32_t node_id) {
  for (const core::Fingerprint& f : result.fingerprints) {
    if (f.owner_id == node_id) return &f;
  }
  return nullptr;
}

const core::WifiMeasurement* Ap(const core::Fingerprint* fp, uint64_t bssid) {
  if (fp == nullptr) return nullptr;
  for (const core::WifiMeasurement& m : fp->wifi) {
    if (m.mac == bssid) return &m;
  }
  return nullptr;
}

void ExpectCountsAddUp(const SessionFingerprintStats& s) {
  EXPECT_EQ(s.scans, s.scans_placed + s.scans_outside_span + s.scans_in_hole);
  EXPECT_EQ(s.scans_placed, s.scans_attached + s.scans_too_far + s.scans_no_reading);
  EXPECT_EQ(s.magnetic_samples, s.magnetic_placed + s.magnetic_outside_span + s.magnetic_in_hole + s.magnetic_not_finite);
}

SessionFingerprints FromSession(const Session& s, const SessionFingerprintOptions& options = {}) {
  std::string error;
  const std::optional<SessionFingerprints> result =
      FingerprintsFromSession(s.map, s.frame, s.frames, s.trace, options, &error);
  EXPECT_TRUE(result) << error;
  if (!result) return {};
  ExpectCountsAddUp(result->stats);
  return *result;
}

TEST(SessionFingerprintsTest, PlacesScansExactlyBetweenTheBracketingFrames) {
  // Frames every 0.5 s at 1 m/s, but an L-shaped walk: 4 m along x, then along y.
  auto at = [](double t) -> Eigen::Vector2d { return t <= 4.0 ? Eigen::Vector2d(t, 0.0) : Eigen::Vector2d(4.0, t - 4.0); };
  Session s = MakeSession(Times(0.0, 8.0, 0.5), at);
  for (double t : {0.0, 0.25, 1.3, 4.0, 4.1, 6.8, 8.0}) s.trace.wifi.push_back(Scan(t, {{1, -60.0f}}));
  const SessionFingerprints r = FromSession(s);
  EXPECT_EQ(r.stats.frames, 17u);
  EXPECT_EQ(r.stats.holes, 0u);
  ASSERT_EQ(r.placed_scans.size(), 7u);
  EXPECT_EQ(r.stats.scans_attached, 7u);
  for (const PlacedScan& p : r.placed_scans) {
    const double t = static_cast<double>(p.stamp_ns - kEpochNs) * 1e-9;
    // The frames lie on the walk at every 0.5 s, so the interpolation between them is the walk.
    EXPECT_NEAR((p.position_m - at(t)).norm(), 0.0, 1e-9) << "t " << t;
    EXPECT_NEAR(p.distance_m, t, 1e-9) << "t " << t;
    EXPECT_EQ(p.readings, 1u);
  }
}

TEST(SessionFingerprintsTest, InterpolationCutsTheCornerBetweenSparseFrames) {
  // The walk turns at (4, 0) at 4 s; frames only at 0, 3 and 6 s, and the max gap allows 3 s.
  auto at = [](double t) -> Eigen::Vector2d { return t <= 4.0 ? Eigen::Vector2d(t, 0.0) : Eigen::Vector2d(4.0, t - 4.0); };
  Session s = MakeSession({0.0, 3.0, 6.0}, at);
  s.trace.wifi.push_back(Scan(1.5, {{1, -60.0f}}));
  s.trace.wifi.push_back(Scan(4.5, {{1, -60.0f}}));
  SessionFingerprintOptions options;
  options.max_interpolation_gap_s = 3.0;
  const SessionFingerprints r = FromSession(s, options);
  ASSERT_EQ(r.placed_scans.size(), 2u);
  EXPECT_NEAR((r.placed_scans[0].position_m - Eigen::Vector2d(1.5, 0.0)).norm(), 0.0, 1e-9);
  // Half way along the chord (3, 0) -> (4, 2), not at the walked (4, 0.5); the distance along
  // the walk is the chord's too.
  EXPECT_NEAR((r.placed_scans[1].position_m - Eigen::Vector2d(3.5, 1.0)).norm(), 0.0, 1e-9);
  EXPECT_NEAR(r.placed_scans[1].distance_m, 3.0 + 0.5 * std::sqrt(5.0), 1e-9);
}

TEST(SessionFingerprintsTest, AttachesToNodesWithinTheRadiusWithMeanStdAndCount) {
  Session s = MakeSession(Times(0.0, 5.0, 0.5), AlongX);  // nodes at x = 0, 0.5, ..., 5
  s.trace.wifi.push_back(Scan(2.0, {{1, -50.0f}, {2, -70.0f}}));
  s.trace.wifi.push_back(Scan(2.2, {{1, -60.0f}}));
  SessionFingerprintOptions options;
  options.attach_radius_m = 0.6;
  const SessionFingerprints r = FromSession(s, options);
  // Node at x: kFirstNodeId + 2 x.
  auto node = [](double x) { return kFirstNodeId + static_cast<uint32_t>(std::lround(2.0 * x)); };
  const core::WifiMeasurement* a = Ap(FingerprintOf(r, node(2.0)), 1);
  ASSERT_NE(a, nullptr);
  EXPECT_FLOAT_EQ(a->mean_rssi_dbm, -55.0f);
  EXPECT_FLOAT_EQ(a->std_rssi_dbm, 5.0f);
  EXPECT_EQ(a->count, 2u);
  const core::WifiMeasurement* b = Ap(FingerprintOf(r, node(2.0)), 2);
  ASSERT_NE(b, nullptr);
  EXPECT_FLOAT_EQ(b->mean_rssi_dbm, -70.0f);
  EXPECT_EQ(b->count, 1u);
  // x = 1.5: 0.5 m from the first scan, 0.7 m from the second.
  a = Ap(FingerprintOf(r, node(1.5)), 1);
  ASSERT_NE(a, nullptr);
  EXPECT_FLOAT_EQ(a->mean_rssi_dbm, -50.0f);
  EXPECT_FLOAT_EQ(a->std_rssi_dbm, 0.0f);
  EXPECT_EQ(a->count, 1u);
  // x = 2.5 hears both, x = 3.0 neither (0.8 m from the nearer).
  EXPECT_EQ(Ap(FingerprintOf(r, node(2.5)), 1)->count, 2u);
  EXPECT_EQ(FingerprintOf(r, node(3.0)), nullptr);
  EXPECT_EQ(FingerprintOf(r, node(1.0)), nullptr);
  EXPECT_EQ(r.stats.nodes_with_wifi, 3u);
  EXPECT_EQ(r.stats.nodes_with_magnetic, 0u);  // no magnetometer in this trace
  EXPECT_EQ(r.placed_scans[0].node_ids, (std::vector<uint32_t>{node(1.5), node(2.0), node(2.5)}));
  EXPECT_EQ(r.stats.readings_kept, 3u);
  // Fingerprints sorted by node id, owned by nodes.
  for (size_t i = 0; i < r.fingerprints.size(); ++i) {
    EXPECT_EQ(r.fingerprints[i].owner, core::FingerprintOwner::kNode);
    if (i > 0) {
      EXPECT_LT(r.fingerprints[i - 1].owner_id, r.fingerprints[i].owner_id);
    }
  }
}

TEST(SessionFingerprintsTest, FallsBackToTheNearestNodeWithinTheMaximumDistance) {
  // A fast stretch: frames 4 m apart in 0.5 s.
  Session s = MakeSession({0.0, 0.5, 1.0}, [](double t) -> Eigen::Vector2d { return {8.0 * t, 0.0}; });
  s.trace.wifi.push_back(Scan(0.2, {{1, -60.0f}}));   // x = 1.6: 1.6 m from node 0, 2.4 m from node 1
  s.trace.wifi.push_back(Scan(0.75, {{1, -60.0f}}));  // x = 6: 2 m from nodes 1 and 2
  SessionFingerprintOptions options;  // radius 1.5 m, nearest within 3 m
  SessionFingerprints r = FromSession(s, options);
  EXPECT_EQ(r.stats.scans_attached, 2u);
  EXPECT_EQ(r.placed_scans[0].node_ids, std::vector<uint32_t>{kFirstNodeId});
  ASSERT_EQ(r.placed_scans[1].node_ids.size(), 1u);  // one of the two equidistant nodes
  options.max_attach_distance_m = 1.9;
  r = FromSession(s, options);
  EXPECT_EQ(r.stats.scans_attached, 1u);
  EXPECT_EQ(r.stats.scans_too_far, 1u);
  EXPECT_TRUE(r.placed_scans[1].node_ids.empty());
  EXPECT_EQ(r.stats.nodes_with_wifi, 1u);
}

TEST(SessionFingerprintsTest, AHoleIsNotBridgedAndNoMagneticSegmentSpansIt) {
  // Registered 0-4 s and 6-10 s (SfM lost 2 s), 1 m/s along x.
  std::vector<double> times = Times(0.0, 4.0, 0.5);
  for (double t : Times(6.0, 10.0, 0.5)) times.push_back(t);
  Session s = MakeSession(times, AlongX);
  for (double t : {3.0, 4.0, 5.0, 6.0, 7.0}) s.trace.wifi.push_back(Scan(t, {{1, -60.0f}}));
  // |B| = 40 uT before the hole, 60 uT from its middle on, at 50 Hz.
  for (int k = 0; k <= 500; ++k) {
    const double t = k * 0.02;
    s.trace.magnetic.push_back({Stamp(t), Eigen::Vector3d(0.0, t < 5.0 ? 40.0 : 60.0, 0.0)});
  }
  SessionFingerprintOptions options;
  options.magnetic.subtract_mean = false;
  const SessionFingerprints r = FromSession(s, options);
  EXPECT_EQ(r.stats.holes, 1u);
  EXPECT_EQ(r.stats.scans_in_hole, 1u);
  EXPECT_EQ(r.stats.scans_placed, 4u);  // 4.0 and 6.0 are frames: at them, not in the hole
  EXPECT_EQ(r.stats.magnetic_in_hole, 99u);  // 4.02 ... 5.98 s
  EXPECT_EQ(r.stats.magnetic_placed, 402u);
  // The last node (x = 10): its 10 m segment would reach x = 0 across the hole; it stops at the
  // stretch's first frame (x = 6) and holds only the 60 uT after the hole.
  const core::Fingerprint* last = FingerprintOf(r, kFirstNodeId + static_cast<uint32_t>(times.size() - 1));
  ASSERT_NE(last, nullptr);
  ASSERT_EQ(last->magnetic.magnitudes_ut.size(), 9u);  // 6, 6.5, ..., 10
  for (float v : last->magnetic.magnitudes_ut) EXPECT_FLOAT_EQ(v, 60.0f);
  // Bridged when the gap is allowed: the scan at 5 s lies at x = 5.
  options.max_interpolation_gap_s = 2.5;
  const SessionFingerprints bridged = FromSession(s, options);
  EXPECT_EQ(bridged.stats.holes, 0u);
  EXPECT_EQ(bridged.stats.scans_placed, 5u);
  EXPECT_NEAR(bridged.placed_scans[2].position_m.x(), 5.0, 1e-9);
}

TEST(SessionFingerprintsTest, ScansAndSamplesOutsideTheRegisteredSpanAreNotPlaced) {
  Session s = MakeSession(Times(1.0, 3.0, 0.5), AlongX);
  for (double t : {0.5, 0.999, 1.0, 3.0, 3.001, 4.0}) s.trace.wifi.push_back(Scan(t, {{1, -60.0f}}));
  for (int k = 0; k <= 200; ++k) s.trace.magnetic.push_back({Stamp(k * 0.02), Eigen::Vector3d(40.0, 0.0, 0.0)});
  const SessionFingerprints r = FromSession(s);
  EXPECT_EQ(r.stats.scans_outside_span, 4u);
  EXPECT_EQ(r.stats.scans_placed, 2u);
  EXPECT_EQ(r.stats.magnetic_placed, 101u);  // 1.00 ... 3.00 s
  EXPECT_EQ(r.stats.magnetic_outside_span, 100u);
}

TEST(SessionFingerprintsTest, StaleWeakAndRepeatedReadingsAreDroppedAsAQueryDropsThem) {
  Session s = MakeSession(Times(0.0, 4.0, 0.5), AlongX);
  const sidechannel::WifiFingerprintOptions query;  // the staleness a device's scans get
  const double staleness_s = static_cast<double>(query.max_staleness_ns) * 1e-9;
  ASSERT_DOUBLE_EQ(staleness_s, 3.0);
  s.trace.wifi.push_back(Scan(2.0, {{1, -50.0f},
                                    {2, -60.0f, staleness_s},          // exactly at the limit: fresh
                                    {3, -61.0f, staleness_s + 0.001},  // cached
                                    {4, -101.0f},                      // below -100 dBm
                                    {5, std::numeric_limits<float>::quiet_NaN()},
                                    {1, -80.0f, 1.0}}));               // AP 1 again, older: dropped
  s.trace.wifi.push_back(Scan(3.0, {{6, -50.0f, 10.0}}));  // only a cached entry: nothing to attach
  SessionFingerprintOptions options;
  options.attach_radius_m = 0.1;
  const SessionFingerprints r = FromSession(s, options);
  const core::Fingerprint* fp = FingerprintOf(r, kFirstNodeId + 4);  // x = 2
  ASSERT_NE(fp, nullptr);
  ASSERT_EQ(fp->wifi.size(), 2u);
  EXPECT_FLOAT_EQ(Ap(fp, 1)->mean_rssi_dbm, -50.0f);
  EXPECT_FLOAT_EQ(Ap(fp, 2)->mean_rssi_dbm, -60.0f);
  EXPECT_EQ(r.stats.readings_kept, 2u);
  EXPECT_EQ(r.stats.readings_stale, 2u);
  EXPECT_EQ(r.stats.readings_weak, 2u);
  EXPECT_EQ(r.stats.readings_duplicate, 1u);
  EXPECT_EQ(r.stats.scans_no_reading, 1u);
  EXPECT_EQ(r.stats.scans_attached, 1u);
  EXPECT_EQ(r.placed_scans[1].readings, 0u);
  // The query side keeps the same APs of the first scan (it averages AP 1's repeat in, where a
  // node keeps the freshest reading of each scan).
  const sidechannel::WifiFingerprint q = sidechannel::BuildWifiFingerprint({s.trace.wifi[0]}, 0, Stamp(2.5), query);
  std::set<uint64_t> query_aps;
  for (const auto& ap : q.aps) query_aps.insert(ap.bssid);
  EXPECT_EQ(query_aps, (std::set<uint64_t>{1, 2}));
}

TEST(SessionFingerprintsTest, MagneticSequencesFollowTheWalkedDistance) {
  // |B| = 40 + x uT along the walk, the field turning in the device frame (only |B| is used).
  Session s = MakeSession(Times(0.0, 12.0, 0.5), AlongX);
  for (int k = 0; k <= 600; ++k) {
    const double t = k * 0.02;
    s.trace.magnetic.push_back({Stamp(t), Eigen::AngleAxisd(t, Eigen::Vector3d(1, 1, 0).normalized()) *
                                              Eigen::Vector3d(0.0, 0.0, 40.0 + t)});
  }
  s.trace.magnetic[300].field_ut.x() = std::numeric_limits<double>::quiet_NaN();
  SessionFingerprintOptions options;
  options.magnetic.subtract_mean = false;
  const SessionFingerprints r = FromSession(s, options);
  EXPECT_EQ(r.stats.magnetic_not_finite, 1u);
  EXPECT_EQ(r.stats.magnetic_placed, 600u);
  // 6 resampled points (min_samples) need 2.5 m of walk: the nodes at x >= 2.5 m.
  EXPECT_EQ(r.stats.nodes_with_magnetic, 20u);
  for (int i = 0; i <= 24; ++i) {
    const double x = 0.5 * i;
    const core::Fingerprint* fp = FingerprintOf(r, kFirstNodeId + static_cast<uint32_t>(i));
    if (x < 2.5) {
      EXPECT_EQ(fp, nullptr) << "x " << x;
      continue;
    }
    ASSERT_NE(fp, nullptr) << "x " << x;
    const std::vector<float>& m = fp->magnetic.magnitudes_ut;
    const size_t expected = static_cast<size_t>(std::floor(std::min(x, 10.0) / 0.5 + 1e-9)) + 1;
    ASSERT_EQ(m.size(), expected) << "x " << x;
    // The last sample is at the node, each one 0.5 m (= 0.1 map units at 5 m/unit) before the next.
    EXPECT_DOUBLE_EQ(fp->magnetic.sample_spacing, 0.5 / 5.0);
    for (size_t k = 0; k < m.size(); ++k) {
      const double at = x - 0.5 * static_cast<double>(m.size() - 1 - k);
      // A box average of +-0.25 m of a linear field is its centre, except at the track's start
      // (the box is cut at x = 0) and end (cut at the last sample); a sample on a box edge may
      // fall either side by rounding, which moves the mean of 25 by at most 0.25 / 25 uT.
      if (at > 0.25 && at < 12.0 - 0.25) {
        EXPECT_NEAR(m[k], 40.0 + at, 0.011) << "x " << x << " k " << k;
      }
    }
  }
}

TEST(SessionFingerprintsTest, CameraCentresAreSortedByStamp) {
  const Session s = MakeSession(Times(0.0, 2.0, 0.5), AlongX);
  std::string error;
  const auto centres = SessionCameraCentres(s.map, s.frames, &error);
  ASSERT_TRUE(centres) << error;
  ASSERT_EQ(centres->size(), 5u);
  for (size_t i = 0; i < centres->size(); ++i) {
    EXPECT_EQ((*centres)[i].stamp_ns, Stamp(0.5 * static_cast<double>(i)));
    EXPECT_EQ((*centres)[i].centre_in_model, s.map.nodes[i].world_from_camera.translation);
  }
}

TEST(SessionFingerprintsTest, StampsComeFromImageNames) {
  EXPECT_EQ(StampFromImageName("1767225600123456789.jpg"), 1767225600123456789);
  EXPECT_EQ(StampFromImageName("session_a/images/42.png"), 42);
  EXPECT_EQ(StampFromImageName("frame00001.jpg"), std::nullopt);
  EXPECT_EQ(StampFromImageName("12a.jpg"), std::nullopt);
  EXPECT_EQ(StampFromImageName("-5.jpg"), std::nullopt);
  EXPECT_EQ(StampFromImageName("0.jpg"), std::nullopt);
  EXPECT_EQ(StampFromImageName("99999999999999999999.jpg"), std::nullopt);  // beyond int64
  EXPECT_EQ(StampFromImageName(""), std::nullopt);
  std::vector<core::Node> nodes(2);
  nodes[0].node_id = 7;
  nodes[0].image_name = "s/1000.jpg";
  nodes[1].node_id = 8;
  nodes[1].image_name = "s/frame2.jpg";
  std::vector<NodeStamp> stamps;
  std::string error;
  EXPECT_FALSE(NodeStampsFromImageNames(nodes, &stamps, &error));
  EXPECT_NE(error.find("node 8"), std::string::npos) << error;
  nodes[1].image_name = "s/2000.jpg";
  ASSERT_TRUE(NodeStampsFromImageNames(nodes, &stamps, &error)) << error;
  ASSERT_EQ(stamps.size(), 2u);
  EXPECT_EQ(stamps[1].node_id, 8u);
  EXPECT_EQ(stamps[1].stamp_ns, 2000);
}

TEST(SessionFingerprintsTest, EveryBadInputIsAnError) {
  Session good = MakeSession(Times(0.0, 2.0, 0.5), AlongX);
  good.trace.wifi = {Scan(0.5, {{1, -60.0f}}), Scan(1.5, {{1, -60.0f}})};
  good.trace.magnetic = {{Stamp(0.1), Eigen::Vector3d(40, 0, 0)}, {Stamp(0.2), Eigen::Vector3d(40, 0, 0)}};
  auto expect_error = [](const Session& s, const std::string& what) {
    std::string error;
    const auto r = FingerprintsFromSession(s.map, s.frame, s.frames, s.trace, {}, &error);
    EXPECT_FALSE(r) << what;
    EXPECT_FALSE(error.empty()) << what;
    EXPECT_EQ(error.find('\n'), std::string::npos) << what << ": " << error;
  };
  std::string error;
  ASSERT_TRUE(FingerprintsFromSession(good.map, good.frame, good.frames, good.trace, {}, &error)) << error;
  Session s = good;
  s.frames.clear();
  expect_error(s, "no frames");
  s = good;
  s.frames[0].stamp_ns = 0;
  expect_error(s, "a frame without a stamp");
  s = good;
  s.frames[1].stamp_ns = s.frames[0].stamp_ns;
  expect_error(s, "two frames at one stamp");
  s = good;
  s.frames[1].node_id = s.frames[0].node_id;
  expect_error(s, "a node twice");
  s = good;
  s.frames[0].node_id = 9999;
  expect_error(s, "a node not in the map");
  s = good;
  s.map.nodes[2].world_from_camera.translation.y() = std::numeric_limits<double>::quiet_NaN();
  expect_error(s, "a NaN pose");
  s = good;
  s.frame.metres_per_unit = std::numeric_limits<double>::quiet_NaN();
  expect_error(s, "a NaN scale");
  s = good;
  s.frame.metres_per_unit = 0.0;
  expect_error(s, "a zero scale");
  s = good;
  s.frame.floor_from_world_rotation(0, 0) = std::numeric_limits<double>::infinity();
  expect_error(s, "an infinite floor rotation");
  s = good;
  std::swap(s.trace.wifi[0], s.trace.wifi[1]);
  expect_error(s, "unsorted scans");
  s = good;
  s.trace.wifi[1].stamp_ns = s.trace.wifi[0].stamp_ns;
  expect_error(s, "duplicate scan stamps");
  s = good;
  std::swap(s.trace.magnetic[0], s.trace.magnetic[1]);
  expect_error(s, "unsorted magnetometer samples");
  s = good;
  s.trace.magnetic[1].stamp_ns = s.trace.magnetic[0].stamp_ns;
  expect_error(s, "duplicate magnetometer stamps");
  EXPECT_FALSE(SessionCameraCentres(good.map, {}, &error));

  // Bad options are the caller's bug.
  auto throws = [&](const SessionFingerprintOptions& options) {
    EXPECT_THROW(FingerprintsFromSession(good.map, good.frame, good.frames, good.trace, options, &error),
                 std::invalid_argument);
  };
  SessionFingerprintOptions o;
  o.max_interpolation_gap_s = 0.0;
  throws(o);
  o = {};
  o.attach_radius_m = std::numeric_limits<double>::quiet_NaN();
  throws(o);
  o = {};
  o.max_attach_distance_m = 1.0;  // below the 1.5 m radius
  throws(o);
  o = {};
  o.wifi.max_staleness_ns = -1;
  throws(o);
  o = {};
  o.magnetic.spacing = 0.0;
  throws(o);
  EXPECT_TRUE(SessionFingerprintOptions{}.Check(&error)) << error;
}

TEST(SessionFingerprintsTest, SettingsAreTheQuerysDefaults) {
  const core::FingerprintSettings s = SessionFingerprintOptions{}.Settings();
  const sidechannel::WifiFingerprintOptions wifi;
  const sidechannel::MagneticSegmentOptions magnetic;
  EXPECT_EQ(s.wifi_max_staleness_ns, wifi.max_staleness_ns);
  EXPECT_EQ(s.wifi_min_rssi_dbm, wifi.min_rssi_dbm);
  EXPECT_EQ(s.wifi_min_variance_db2, wifi.min_variance_db2);
  EXPECT_EQ(s.magnetic_length, magnetic.length);
  EXPECT_EQ(s.magnetic_spacing, magnetic.spacing);
  EXPECT_EQ(s.magnetic_min_samples, magnetic.min_samples);
  EXPECT_EQ(s.magnetic_subtract_mean, magnetic.subtract_mean);
}

// --- SIMULATED sessions along real corridor camera paths ---

// The corridor's scale is unknown (monocular); the simulation ASSUMES 5 m per model unit, as
// session_scale_test does, and drives a robot at 0.8 m/s.
constexpr double kMetresPerUnit = 5.0;
constexpr double kRobotSpeedMps = 0.8;

// The walk's cameras in walking order (frame_index = position in it), node id = image id.
std::optional<std::vector<core::Node>> CorridorCameras(const std::string& which, std::string* error) {
  std::vector<core::Node> nodes;
  if (which == "bundled") {
    const auto map = core::ReadMap(testing::SourceDir() / "data/sample/corridor_floor1/corridor_map.emloc", error);
    if (!map) return std::nullopt;
    nodes = map->nodes;
    std::stable_sort(nodes.begin(), nodes.end(), [](const core::Node& a, const core::Node& b) {
      return a.trace_id != b.trace_id ? a.trace_id < b.trace_id : a.frame_index < b.frame_index;
    });
  } else {
    const auto model = ReadColmapModel(testing::SharedDataDir() / "corridor/floor1_reference/sparse", error);
    if (!model) return std::nullopt;
    for (const auto& [id, image] : model->images) {
      core::Node n;
      n.node_id = id;
      n.image_name = image.name;
      n.camera_id = image.camera_id;
      n.world_from_camera = image.world_from_camera;
      nodes.push_back(std::move(n));
    }
    std::sort(nodes.begin(), nodes.end(), [](const core::Node& a, const core::Node& b) { return a.image_name < b.image_name; });
  }
  for (size_t i = 0; i < nodes.size(); ++i) nodes[i].frame_index = static_cast<uint32_t>(i);
  return nodes;
}

// Ground truth at a stamp: the waypoints (10 Hz) interpolated linearly.
Eigen::Vector2d TruthAt(const std::vector<core::Waypoint>& waypoints, int64_t stamp_ns) {
  const auto it = std::upper_bound(waypoints.begin(), waypoints.end(), stamp_ns,
                                   [](int64_t t, const core::Waypoint& w) { return t < w.stamp_ns; });
  if (it == waypoints.begin()) return waypoints.front().position_m;
  if (it == waypoints.end()) return waypoints.back().position_m;
  const core::Waypoint& a = *(it - 1);
  const core::Waypoint& b = *it;
  const double u = static_cast<double>(stamp_ns - a.stamp_ns) / static_cast<double>(b.stamp_ns - a.stamp_ns);
  return a.position_m + u * (b.position_m - a.position_m);
}

sidechannel::WifiFingerprint ToSidechannel(const core::Fingerprint& fp) {
  const sidechannel::WifiFingerprintOptions query;
  sidechannel::WifiFingerprint out;
  for (const core::WifiMeasurement& m : fp.wifi) {
    out.aps.push_back({m.mac, m.mean_rssi_dbm,
                       static_cast<float>(std::max<double>(m.std_rssi_dbm * m.std_rssi_dbm, query.min_variance_db2)),
                       m.count});
  }
  std::sort(out.aps.begin(), out.aps.end(), [](const auto& a, const auto& b) { return a.bssid < b.bssid; });
  return out;
}

double Correlation(const std::vector<float>& a, const std::vector<float>& b) {
  double ma = 0.0, mb = 0.0;
  for (size_t i = 0; i < a.size(); ++i) {
    ma += a[i];
    mb += b[i];
  }
  ma /= static_cast<double>(a.size());
  mb /= static_cast<double>(b.size());
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    sab += (a[i] - ma) * (b[i] - mb);
    saa += (a[i] - ma) * (a[i] - ma);
    sbb += (b[i] - mb) * (b[i] - mb);
  }
  return sab / std::sqrt(saa * sbb);
}

void RunCorridorSessions(const std::string& which) {
  std::string error;
  const auto cameras = CorridorCameras(which, &error);
  ASSERT_TRUE(cameras) << error;
  core::HorizontalFrame frame;
  ASSERT_TRUE(core::EstimateHorizontalFrame(*cameras, kMetresPerUnit, &frame, &error)) << error;
  simulation::TrajectoryOptions walk_options;
  walk_options.metres_per_unit = kMetresPerUnit;
  walk_options.walk_speed_mps = kRobotSpeedMps;
  const auto walk =
      simulation::TrajectoryFromCameraPoses(*cameras, frame, walk_options, which, "assumed 5 m per unit", {}, &error);
  ASSERT_TRUE(walk) << error;
  // The SfM result: every 2nd frame of the walk registered (as a map from every 2nd image is;
  // on the bundled map, itself made from every 2nd image, that is every 4th), with the poses the
  // walk was simulated along. The floor frame is the simulator's own and the scale the true one,
  // so placed positions and ground truth are in one frame already: no alignment is needed (a
  // real session would first be aligned to its truth by a similarity keeping the fitted scale).
  core::Map registered;
  registered.metadata.units = "unknown";
  for (size_t i = 0; i < cameras->size(); i += 2) registered.nodes.push_back((*cameras)[i]);
  std::printf("%s corridor: %zu frames, %zu registered (every 2nd), %.1f m at %.1f m/unit, robot %.1f m/s, %.1f s\n",
              which.c_str(), cameras->size(), registered.nodes.size(), walk->LengthM(), kMetresPerUnit,
              kRobotSpeedMps, walk->DurationS());
  // How far apart the registered frames are (seed-independent: the walk's timing is fixed).
  std::vector<double> interval_s, interval_m;
  for (size_t i = 2; i < walk->poses().size(); i += 2) {
    interval_s.push_back(walk->poses()[i].time_s - walk->poses()[i - 2].time_s);
    interval_m.push_back(walk->DistanceOfPose(i) - walk->DistanceOfPose(i - 2));
  }
  std::printf("  registered frames apart: median %.2f s (%.2f m), p90 %.2f s, max %.2f s (%.2f m); %zu of %zu over the "
              "default max_interpolation_gap_s %.1f s\n",
              core::Median(interval_s), core::Median(interval_m), core::Quantile(interval_s, 0.9),
              *std::max_element(interval_s.begin(), interval_s.end()),
              *std::max_element(interval_m.begin(), interval_m.end()),
              static_cast<size_t>(std::count_if(interval_s.begin(), interval_s.end(), [](double t) {
                return t > SessionFingerprintOptions{}.max_interpolation_gap_s;
              })),
              interval_s.size(), SessionFingerprintOptions{}.max_interpolation_gap_s);
  std::printf("  seed  scans placed attached  median   p90     max   | nodes wifi mag | APs shared  |dRSSI| div own/far  "
              "mag corr\n");
  for (uint64_t seed = 1; seed <= 3; ++seed) {
    const simulation::SensorModel model;
    const core::SensorTrace trace = simulation::SimulateTrace(*walk, model, seed, simulation::DeviceKind::kRobot);
    std::map<std::string, int64_t> stamp_of_image;
    for (const core::ImageRef& image : trace.images) stamp_of_image[image.path] = image.stamp_ns;
    std::vector<NodeStamp> frames;
    for (const core::Node& n : registered.nodes) frames.push_back({n.node_id, stamp_of_image.at(n.image_name)});

    const auto result = FingerprintsFromSession(registered, frame, frames, trace, {}, &error);
    ASSERT_TRUE(result) << error;
    ExpectCountsAddUp(result->stats);
    std::vector<double> errors;
    for (const PlacedScan& p : result->placed_scans) errors.push_back((p.position_m - TruthAt(trace.waypoints, p.stamp_ns)).norm());
    ASSERT_FALSE(errors.empty());
    const double median = core::Median(errors);
    const double p90 = core::Quantile(errors, 0.9);
    const double max = *std::max_element(errors.begin(), errors.end());

    // The same nodes' SIMULATED fingerprints (same world: same model and seed).
    core::Map simulated = registered;
    simulation::FingerprintStats sim_stats;
    ASSERT_TRUE(simulation::AttachSimulatedFingerprints(&simulated, frame, model, seed, &sim_stats, &error)) << error;
    std::map<uint32_t, const core::Fingerprint*> sim_of_node;
    for (const core::Fingerprint& f : simulated.fingerprints) sim_of_node[f.owner_id] = &f;
    std::map<uint32_t, Eigen::Vector2d> position_of_node;
    for (const core::Node& n : registered.nodes) position_of_node[n.node_id] = frame.CameraPosition(n.world_from_camera);
    std::vector<double> shared_fraction, rssi_diff, own_divergence, far_divergence, magnetic_correlation;
    for (const core::Fingerprint& measured : result->fingerprints) {
      const core::Fingerprint& sim = *sim_of_node.at(measured.owner_id);
      if (!measured.wifi.empty()) {
        std::map<uint64_t, float> sim_mean;
        for (const auto& m : sim.wifi) sim_mean[m.mac] = m.mean_rssi_dbm;
        size_t shared = 0;
        for (const auto& m : measured.wifi) {
          const auto it = sim_mean.find(m.mac);
          if (it == sim_mean.end()) continue;
          ++shared;
          rssi_diff.push_back(std::abs(m.mean_rssi_dbm - it->second));
        }
        const size_t union_size = measured.wifi.size() + sim.wifi.size() - shared;
        shared_fraction.push_back(static_cast<double>(shared) / static_cast<double>(union_size));
        const sidechannel::WifiFingerprint q = ToSidechannel(measured);
        own_divergence.push_back(sidechannel::WifiDivergence(q, ToSidechannel(sim), {}));
        for (const auto& [id, other] : sim_of_node) {
          if ((position_of_node.at(id) - position_of_node.at(measured.owner_id)).norm() < 10.0) continue;
          far_divergence.push_back(sidechannel::WifiDivergence(q, ToSidechannel(*other), {}));
        }
      }
      const auto& a = measured.magnetic.magnitudes_ut;
      const auto& b = sim.magnetic.magnitudes_ut;
      if (!a.empty() && a.size() == b.size()) magnetic_correlation.push_back(Correlation(a, b));
    }
    const SessionFingerprintStats& st = result->stats;
    std::printf("  %4llu  %5zu %6zu %8zu  %.3f m %.3f m %.3f m | %4zu %4zu %3zu | %.2f (%zu) %.2f dB  %.2f / %.2f  %.2f (%zu)\n",
                static_cast<unsigned long long>(seed), st.scans, st.scans_placed, st.scans_attached, median, p90, max,
                registered.nodes.size(), st.nodes_with_wifi, st.nodes_with_magnetic, core::Median(shared_fraction),
                shared_fraction.size(), core::Median(rssi_diff), core::Median(own_divergence),
                core::Median(far_divergence), core::Median(magnetic_correlation), magnetic_correlation.size());
    std::printf("        not placed: %zu outside the registered span, %zu in holes (%zu holes); %zu too far\n",
                st.scans_outside_span, st.scans_in_hole, st.holes, st.scans_too_far);
    EXPECT_LE(median, 0.5) << "seed " << seed;
    EXPECT_GT(st.nodes_with_wifi, 0u);
    EXPECT_GT(st.nodes_with_magnetic, 0u);
    // Not a tuned number: a scan attached at its own place resembles that place's simulated
    // fingerprint more than those of nodes 10 m or more away.
    EXPECT_LT(core::Median(own_divergence), core::Median(far_divergence)) << "seed " << seed;
  }
}

TEST(SessionFingerprintsCorridorTest, BundledCorridorMapCameras) { RunCorridorSessions("bundled"); }

TEST(SessionFingerprintsCorridorTest, SharedCorridorReferenceCameras) {
  EMLOC_REQUIRE_SHARED_DATA("corridor/floor1_reference/sparse");
  RunCorridorSessions("shared floor1_reference");
}

// A 4 s hole across a right-angle corner (frames every 0.25 s along x to (4, 0), none while the
// robot turns, then along y from (4, 4)): with wheel odometry the scan in the hole is placed
// where the odometry says, at the corner, not on the chord; without, it is in the hole. The
// odometry's own frame is rotated, offset and 1 % long: the end fit takes all of that out.
TEST(SessionFingerprintsTest, AHoleIsBridgedAlongTheOdometry) {
  const auto walked = [](double t) -> Eigen::Vector2d {
    return t <= 4.0 ? Eigen::Vector2d(t, 0.0) : Eigen::Vector2d(4.0, t - 4.0);
  };
  std::vector<double> times = Times(0.0, 2.0, 0.25);
  for (double t : Times(6.0, 8.0, 0.25)) times.push_back(t);
  Session s = MakeSession(times, walked);
  const Eigen::Rotation2Dd odom_from_floor(0.6);
  for (double t : Times(0.0, 8.0, 0.05)) {
    core::OdometrySample o;
    o.stamp_ns = Stamp(t);
    o.position_m = Eigen::Vector2d(10.0, -3.0) + 1.01 * (odom_from_floor * walked(t));
    s.trace.odometry.push_back(o);
  }
  s.trace.wifi = {Scan(4.0, {{0x020000000001ull, -50.0f}})};  // at the corner
  std::string error;
  const auto bridged = FingerprintsFromSession(s.map, s.frame, s.frames, s.trace, {}, &error);
  ASSERT_TRUE(bridged) << error;
  EXPECT_EQ(bridged->stats.holes, 0u);
  EXPECT_EQ(bridged->stats.holes_bridged, 1u);
  EXPECT_EQ(bridged->stats.scans_bridged, 1u);
  ASSERT_EQ(bridged->placed_scans.size(), 1u);
  EXPECT_NEAR((bridged->placed_scans[0].position_m - Eigen::Vector2d(4.0, 0.0)).norm(), 0.0, 1e-6);
  // The distance along the walk is the walked one (2 m to the hole, 4 m round the corner).
  EXPECT_NEAR(bridged->placed_scans[0].distance_m, 4.0, 1e-6);
  ExpectCountsAddUp(bridged->stats);

  // No odometry, or bridging off: the hole stays one.
  SessionFingerprintOptions off;
  off.max_bridged_gap_s = 0.0;
  for (const auto& [trace_odometry, options] :
       {std::pair{true, off}, std::pair{false, SessionFingerprintOptions{}}}) {
    Session t = s;
    if (!trace_odometry) t.trace.odometry.clear();
    const auto r = FingerprintsFromSession(t.map, t.frame, t.frames, t.trace, options, &error);
    ASSERT_TRUE(r) << error;
    EXPECT_EQ(r->stats.holes, 1u);
    EXPECT_EQ(r->stats.holes_bridged, 0u);
    EXPECT_EQ(r->stats.scans_in_hole, 1u);
  }
  // An odometry that disagrees with the frames' chord by more than the tolerance (one of the two
  // frames is off): no bridge.
  Session wrong = s;
  for (core::OdometrySample& o : wrong.trace.odometry) o.position_m *= 1.5;
  const auto r = FingerprintsFromSession(wrong.map, wrong.frame, wrong.frames, wrong.trace, {}, &error);
  ASSERT_TRUE(r) << error;
  EXPECT_EQ(r->stats.holes_bridged, 0u);
  EXPECT_EQ(r->stats.scans_in_hole, 1u);
}

// A walker (no wheel odometry) along the bundled corridor cameras with a 4 s registration hole:
// with bridge_pdr the hole's scans are placed along its PDR track, close to where it walked;
// without, they are in the hole.
TEST(SessionFingerprintsTest, AWalkersHoleIsBridgedAlongItsPdrTrack) {
  std::string error;
  const auto cameras = CorridorCameras("bundled", &error);
  ASSERT_TRUE(cameras) << error;
  core::HorizontalFrame frame;
  ASSERT_TRUE(core::EstimateHorizontalFrame(*cameras, kMetresPerUnit, &frame, &error)) << error;
  simulation::TrajectoryOptions walk_options;
  walk_options.metres_per_unit = kMetresPerUnit;
  walk_options.walk_speed_mps = 1.2;
  walk_options.min_interval_s = 0.001;
  const auto walk = simulation::TrajectoryFromCameraPoses(*cameras, frame, walk_options, "bundled", "assumed", {}, &error);
  ASSERT_TRUE(walk) << error;
  const core::SensorTrace trace = simulation::SimulateTrace(*walk, simulation::SensorModel{}, 1, simulation::DeviceKind::kPerson);
  ASSERT_TRUE(trace.odometry.empty());
  std::map<std::string, int64_t> stamp_of_image;
  for (const core::ImageRef& image : trace.images) stamp_of_image[image.path] = image.stamp_ns;
  // Every 2nd frame registered, except those between 20 s and 24 s of the walk.
  core::Map registered;
  std::vector<NodeStamp> frames;
  const int64_t hole_from = trace.images.front().stamp_ns + 20'000'000'000, hole_to = hole_from + 4'000'000'000;
  for (size_t i = 0; i < cameras->size(); i += 2) {
    const int64_t stamp = stamp_of_image.at((*cameras)[i].image_name);
    if (stamp > hole_from && stamp < hole_to) continue;
    registered.nodes.push_back((*cameras)[i]);
    frames.push_back({(*cameras)[i].node_id, stamp});
  }
  SessionFingerprintOptions options;
  options.bridge_pdr = odometry::PdrOptions{};
  const auto bridged = FingerprintsFromSession(registered, frame, frames, trace, options, &error);
  ASSERT_TRUE(bridged) << error;
  const auto unbridged = FingerprintsFromSession(registered, frame, frames, trace, {}, &error);
  ASSERT_TRUE(unbridged) << error;
  EXPECT_GE(bridged->stats.holes_bridged, 1u);
  EXPECT_GE(bridged->stats.scans_bridged, 1u);
  EXPECT_EQ(bridged->stats.scans_in_hole + bridged->stats.scans_bridged, unbridged->stats.scans_in_hole);
  EXPECT_GT(unbridged->stats.scans_in_hole, 0u);
  ExpectCountsAddUp(bridged->stats);
  std::printf("walker hole: %zu of %zu holes bridged, %zu scans placed on them\n", bridged->stats.holes_bridged,
              bridged->stats.holes_bridged + bridged->stats.holes, bridged->stats.scans_bridged);
  for (const PlacedScan& p : bridged->placed_scans) {
    if (p.stamp_ns <= hole_from || p.stamp_ns >= hole_to) continue;
    std::printf("  bridged scan %.2f m from the truth\n", (p.position_m - TruthAt(trace.waypoints, p.stamp_ns)).norm());
    // Steps of ~0.7 m, the track interpolated between their peaks: within a step of the truth.
    EXPECT_LT((p.position_m - TruthAt(trace.waypoints, p.stamp_ns)).norm(), 0.7) << p.stamp_ns;
  }
}

}  // namespace
}  // namespace emloc::mapping
