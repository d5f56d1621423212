#include "emloc/sidechannel/radio_graph.h"

#include <cmath>
#include <iostream>
#include <stdexcept>

#include "emloc/sensing/ilc_reader.h"
#include "emloc/sidechannel/ranking.h"
#include "tests/testing/test_env.h"

namespace emloc::sidechannel {
namespace {

namespace fs = std::filesystem;

// A straight walk along x at 1 m/s from x0 with |B| = 40 + x and one scan every 2 s whose AP
// RSSI falls with distance from x = 0.
core::SensorTrace SyntheticWalk(const std::string& name, double x0, double length_m) {
  core::SensorTrace t;
  t.name = name;
  const int64_t s = 1'000'000'000;
  t.waypoints.push_back({0, Eigen::Vector2d(x0, 0)});
  t.waypoints.push_back({static_cast<int64_t>(length_m) * s, Eigen::Vector2d(x0 + length_m, 0)});
  for (int64_t ms = 0; ms <= static_cast<int64_t>(length_m) * 1000; ms += 20) {
    const double x = x0 + ms * 1e-3;
    t.magnetic.push_back({ms * 1'000'000, Eigen::Vector3d(40 + std::sin(x), 0, 0)});
  }
  for (int64_t sec = 0; sec <= static_cast<int64_t>(length_m); sec += 2) {
    core::WifiScan scan;
    scan.stamp_ns = sec * s;
    const double x = x0 + sec;
    for (uint64_t ap = 0; ap < 3; ++ap) {
      core::WifiObservation o;
      o.bssid = ap + 1;
      o.rssi_dbm = static_cast<float>(-40 - std::fabs(x - 10.0 * ap));
      o.last_seen_ns = scan.stamp_ns;
      scan.observations.push_back(o);
    }
    t.wifi.push_back(scan);
  }
  return t;
}

TEST(RadioGraphTest, NodesEveryMetreWithEdgesAndFingerprints) {
  const std::vector<core::SensorTrace> traces = {SyntheticWalk("a", 0, 20),
                                                    SyntheticWalk("b", 5, 10),
                                                    core::SensorTrace{}};  // no waypoints
  RadioGraphOptions options;
  const RadioGraph graph = BuildRadioGraph(traces, options);
  ASSERT_EQ(graph.trace_names.size(), 3u);
  ASSERT_EQ(graph.nodes.size(), 21u + 11u);
  EXPECT_EQ(graph.edges.size(), 20u + 10u);  // none across traces
  EXPECT_NEAR(graph.nodes[7].position_m.x(), 7.0, 1e-9);
  EXPECT_EQ(graph.nodes[7].stamp_ns, 7'000'000'000);
  EXPECT_EQ(graph.nodes[21].trace_index, 1u);
  EXPECT_NEAR(graph.nodes[21].position_m.x(), 5.0, 1e-9);
  for (const RadioEdge& e : graph.edges) {
    EXPECT_EQ(graph.nodes[e.from_node].trace_index, graph.nodes[e.to_node].trace_index);
    EXPECT_EQ(e.to_node, e.from_node + 1);
  }
  EXPECT_FALSE(graph.nodes[7].wifi.Empty());
  EXPECT_EQ(graph.nodes[7].wifi.aps.size(), 3u);
  EXPECT_TRUE(graph.nodes[0].magnetic.empty());  // no history at the walk's start
  EXPECT_EQ(graph.nodes[15].magnetic.size(), 21u);  // the last 10 m every 0.5 m
  // The reversed look-ahead of node 5 (x = 5..15 walked backwards) ends at the node: it equals
  // the look-back segment of a walk from x = 15 to x = 5.
  ASSERT_EQ(graph.nodes[5].magnetic_reverse.size(), 21u);
  EXPECT_TRUE(graph.nodes[15].magnetic_reverse.empty());  // only 5 m left of walk "a"
  {
    const auto& rev = graph.nodes[5].magnetic_reverse;
    MagneticSegmentOptions plain = options.magnetic;
    plain.subtract_mean = false;
    core::SensorTrace t = SyntheticWalk("a", 0, 20);
    const auto forward = ExtractMagneticSegment(MagneticTrackOverDistance(t.magnetic, t.waypoints), 15.0, plain);
    ASSERT_EQ(forward.size(), 21u);
    double mean = 0;
    for (float v : forward) mean += v;
    mean /= 21;
    for (size_t i = 0; i < 21; ++i) EXPECT_NEAR(rev[i], forward[20 - i] - mean, 1e-4) << i;
  }

  const core::Map map = ToCoreMap(graph, options);
  std::string error;
  EXPECT_TRUE(map.Validate(&error)) << error;
  EXPECT_EQ(map.nodes.size(), graph.nodes.size());
  EXPECT_EQ(map.fingerprints[7].wifi.size(), 3u);
  EXPECT_EQ(map.metadata.kind, core::MapKind::kRadio);
  ASSERT_TRUE(map.metadata.fingerprint_settings.has_value());
  EXPECT_EQ(map.metadata.fingerprint_settings->wifi_min_variance_db2, options.wifi.min_variance_db2);
  EXPECT_EQ(map.metadata.fingerprint_settings->magnetic_spacing, options.magnetic.spacing);
  EXPECT_EQ(map.metadata.fingerprint_settings->magnetic_min_samples, options.magnetic.min_samples);
}

TEST(RadioGraphTest, TraceWithoutGroundTruthFollowsItsTrackUnsurveyed) {
  core::SensorTrace unsurveyed = SyntheticWalk("u", 0, 12);
  unsurveyed.waypoints.clear();
  // Its dead reckoning: along y, 10 % long, in its own frame.
  PositionTrack track;
  for (int64_t sec = 0; sec <= 12; ++sec) {
    track.stamp_ns.push_back(sec * 1'000'000'000);
    track.position_m.emplace_back(100.0, 1.1 * static_cast<double>(sec));
  }
  const std::vector<core::SensorTrace> traces = {SyntheticWalk("a", 0, 5), unsurveyed};
  std::vector<PositionTrack> tracks(2);
  tracks[1] = track;
  const RadioGraph graph = BuildRadioGraph(traces, RadioGraphOptions{}, &tracks);
  ASSERT_EQ(graph.nodes.size(), 6u + 14u);  // 13.2 m of track: nodes at 0..13 m
  EXPECT_TRUE(graph.nodes[0].surveyed);
  const RadioNode& n = graph.nodes[6 + 11];
  EXPECT_FALSE(n.surveyed);
  EXPECT_NEAR(n.position_m.x(), 100.0, 1e-9);
  EXPECT_NEAR(n.position_m.y(), 11.0, 1e-9);
  EXPECT_NEAR(static_cast<double>(n.stamp_ns), 10e9, 1.0);  // 11 m of track at 1.1 m/s
  EXPECT_FALSE(n.wifi.Empty());
  EXPECT_FALSE(n.magnetic.empty());
  EXPECT_EQ(graph.edges.size(), 5u + 13u);
  // Without tracks the trace adds no node, as before.
  EXPECT_EQ(BuildRadioGraph(traces, RadioGraphOptions{}).nodes.size(), 6u);

  // Bad tracks: wrong count, unsorted stamps, NaN, mismatched sizes.
  std::vector<PositionTrack> one(1);
  EXPECT_THROW(BuildRadioGraph(traces, RadioGraphOptions{}, &one), std::invalid_argument);
  auto bad = tracks;
  std::swap(bad[1].stamp_ns[3], bad[1].stamp_ns[4]);
  EXPECT_THROW(BuildRadioGraph(traces, RadioGraphOptions{}, &bad), std::invalid_argument);
  bad = tracks;
  bad[1].position_m[2].x() = std::nan("");
  EXPECT_THROW(BuildRadioGraph(traces, RadioGraphOptions{}, &bad), std::invalid_argument);
  bad = tracks;
  bad[1].stamp_ns.pop_back();
  EXPECT_THROW(BuildRadioGraph(traces, RadioGraphOptions{}, &bad), std::invalid_argument);
  // A one-sample track places nothing.
  bad = tracks;
  bad[1].stamp_ns.resize(1);
  bad[1].position_m.resize(1);
  EXPECT_EQ(BuildRadioGraph(traces, RadioGraphOptions{}, &bad).nodes.size(), 6u);
}

TEST(RadioGraphTest, RankingOnSyntheticWalkFindsTheRightPlace) {
  const std::vector<core::SensorTrace> map_traces = {SyntheticWalk("a", 0, 30)};
  const RadioGraph graph = BuildRadioGraph(map_traces, RadioGraphOptions{});
  const Coverage coverage({map_traces[0].waypoints}, 3.0);
  const RankingResult r =
      EvaluateRanking(graph, {SyntheticWalk("q", 0, 30)}, coverage, RankingOptions{});
  EXPECT_EQ(r.scans, 16u);
  EXPECT_EQ(r.covered, 16u);
  EXPECT_DOUBLE_EQ(r.HitRate(kWifi, 0), 1.0);
  EXPECT_DOUBLE_EQ(r.HitRate(kProduct, 0), 1.0);
  EXPECT_LT(r.MedianError(kWifi), 1.0);
}

// P(a random top-k holds one of the c good nodes among n) = 1 - C(n-c, k) / C(n, k).
double RandomHitProbability(size_t n, size_t c, size_t k) {
  if (c == 0) return 0.0;
  double miss = 1.0;
  for (size_t i = 0; i < k && i < n; ++i) miss *= double(n - c - i) / double(n - i);
  return 1.0 - std::max(0.0, miss);
}

// The records of `trace` with stamps in [begin_ns, end_ns].
core::SensorTrace Slice(const core::SensorTrace& trace, int64_t begin_ns, int64_t end_ns,
                           const std::string& name) {
  core::SensorTrace out;
  out.name = name;
  auto in = [&](int64_t t) { return t >= begin_ns && t <= end_ns; };
  for (const auto& m : trace.magnetic) if (in(m.stamp_ns)) out.magnetic.push_back(m);
  for (const auto& w : trace.wifi) if (in(w.stamp_ns)) out.wifi.push_back(w);
  for (const auto& w : trace.waypoints) if (in(w.stamp_ns)) out.waypoints.push_back(w);
  return out;
}

// The bundled sample's three walks do not overlap each other (site1/F3 x 123-149 y 145-170,
// x 195-200 y 130-154, x 200-211 y 48-52), so no query walk would be covered by the other two.
// The second walk goes out and back along the same corridor: the map is walks 1 and 3 plus the
// outward leg of walk 2, the query is its return leg (real radio data, same phone, minutes
// later).
TEST(RadioGraphTest, RealSampleWifiTop10BeatsRandom) {
  const fs::path dir = testing::SourceDir() / "data/sample/ilc/site1_F3";
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.path().extension() == ".gz") files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  ASSERT_EQ(files.size(), 3u);
  std::vector<core::SensorTrace> traces(3);
  for (size_t i = 0; i < 3; ++i) {
    std::string error;
    ASSERT_TRUE(sensing::ReadIlcPathFile(files[i], &traces[i], &error)) << error;
    traces[i].name = files[i].filename().string();
  }
  const core::SensorTrace& walk2 = traces[1];
  ASSERT_EQ(walk2.waypoints.size(), 8u);
  const int64_t turn_ns = walk2.waypoints[5].stamp_ns;  // the far end of the corridor
  const std::vector<core::SensorTrace> map_traces = {
      traces[0], traces[2], Slice(walk2, walk2.StartNs(), turn_ns, "walk2_out")};
  const core::SensorTrace query = Slice(walk2, turn_ns, walk2.EndNs(), "walk2_back");
  const RadioGraph graph = BuildRadioGraph(map_traces, RadioGraphOptions{});
  ASSERT_GT(graph.nodes.size(), 50u);
  std::vector<std::vector<core::Waypoint>> walks;
  for (const auto& t : map_traces) walks.push_back(t.waypoints);
  const Coverage coverage(walks, 3.0);
  const RankingResult r = EvaluateRanking(graph, {query}, coverage, RankingOptions{});
  ASSERT_GT(r.covered, 5u);
  // The random baseline over the same covered scans.
  double random = 0.0;
  for (const core::WifiScan& scan : query.wifi) {
    const auto truth = InterpolateGroundTruth(query.waypoints, scan.stamp_ns);
    if (!truth || !coverage.Covered(*truth)) continue;
    size_t good = 0;
    for (const RadioNode& n : graph.nodes) good += (n.position_m - *truth).norm() <= 3.0;
    random += RandomHitProbability(graph.nodes.size(), good, 10);
  }
  random /= double(r.covered);
  const size_t k10 = 2;  // RankingOptions::ks = {1, 5, 10}
  EXPECT_GT(r.HitRate(kWifi, k10), random + 0.2)
      << "random " << random << ", nodes " << graph.nodes.size() << ", covered " << r.covered;
  std::cerr << "sample: nodes " << graph.nodes.size() << " covered " << r.covered << " wifi@10 "
            << r.HitRate(kWifi, k10) << " random@10 " << random << " mag@10 "
            << r.HitRate(kMagnetic, k10) << " product@1 " << r.HitRate(kProduct, 0) << "\n";
}

}  // namespace
}  // namespace emloc::sidechannel
