// Tests of the synthetic building (scenario (b), SIMULATED), `emloc_eval policy` and
// `emloc_eval scale`.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <map>
#include <sstream>

#include "components/core/map_io.h"
#include "tools/common/json.h"
#include "tools/eval/eval_cli.h"
#include "components/simulation/synthetic_building.h"
#include "components/matcher/node_matcher.h"
#include "components/matcher/pose_estimator.h"
#include "components/odometry/motion.h"
#include "components/replay/replay.h"
#include "tools/eval/policy_scenario.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc::eval {
namespace {

namespace fs = std::filesystem;
namespace lc = emloc::localizer;
using tools::Json;

int RunEval(const std::string& command, const std::vector<std::string>& args, std::string* out, std::string* err) {
  return RunEvalCommand(command, args, out, err);
}

// Keypoints of `node`'s own points as its camera sees them (exact projections, no noise).
matcher::QueryFeatures ViewOf(const simulation::SyntheticBuilding& b, uint32_t node) {
  const core::Node n = b.MakeNode(node);
  const core::Camera camera = simulation::SyntheticBuilding::Camera();
  const core::Rigid3d camera_from_world = n.world_from_camera.Inverse();
  matcher::QueryFeatures q;
  q.image_width = 640;
  q.image_height = 480;
  q.descriptors = cv::Mat(int(n.visible_point_ids.size()), 128, CV_8U);
  for (size_t i = 0; i < n.visible_point_ids.size(); ++i) {
    const core::Point p = b.MakePoint(n.visible_point_ids[i]);
    q.keypoints.push_back(*camera.ImgFromCam(camera_from_world * p.point_in_world));
    std::copy(p.descriptor.begin(), p.descriptor.end(), q.descriptors.ptr<uint8_t>(int(i)));
  }
  return q;
}

// The keys of a JSON object, in order.
std::vector<std::string> Keys(const Json& object) {
  std::vector<std::string> keys;
  for (const auto& item : object.items()) keys.push_back(item.key());
  return keys;
}

Json ReadJson(const fs::path& path) { return Json::parse(testing::ReadFile(path)); }

// Each per-method table of the policy JSON holds emloc, A1, A2, A3 and exhaustive, in that order,
// each with k = 1, 5, 10 (numbers; A3 may be null when it could not be trained).
void ExpectMethodTables(const Json& j) {
  const std::vector<std::string> methods = {"emloc", "A1", "A2", "A3", "exhaustive"};
  const std::vector<std::string> ks = {"1", "5", "10"};
  for (const std::string key : {"efficiency", "ms_per_frame", "correct_rate", "attempts"}) {
    ASSERT_TRUE(j.contains(key)) << key << "\n" << j.dump(2);
    ASSERT_EQ(Keys(j[key]), methods) << key;
    for (const std::string& m : methods) {
      ASSERT_EQ(Keys(j[key][m]), ks) << key << " " << m;
      for (const std::string& k : ks) {
        // null: a rate without attempts, or A3 untrained; attempts are counts.
        const Json& v = j[key][m][k];
        EXPECT_TRUE(v.is_number() || (v.is_null() && (m == "A3" || key != "attempts")))
            << key << " " << m << " " << k << ": " << v;
      }
    }
    EXPECT_TRUE(j[key]["exhaustive"]["1"].is_number()) << key;
  }
}

// EM-LOC ran through the replay of the shipped loop: every attempt is one of its device's
// requests, every applied fix one of the successes; no input was refused.
void ExpectShippedLoop(const Json& j) {
  ASSERT_TRUE(j.contains("emloc_loop")) << j.dump(2);
  EXPECT_NE(j["emloc_loop"]["driver"].get<std::string>().find("DeviceLocalizer"), std::string::npos);
  EXPECT_NE(j["emloc_loop"]["latency"].get<std::string>().find("measured"), std::string::npos);
  for (const std::string k : {"1", "5", "10"}) {
    const Json& l = j["emloc_loop"]["by_k"][k];
    EXPECT_EQ(l["requests"].get<int>(), j["attempts"]["emloc"][k].get<int>()) << k;
    EXPECT_LE(l["fixes_applied"].get<int>(), j["successes"]["emloc"][k].get<int>()) << k;
    EXPECT_EQ(l["fixes_applied"].get<int>() + l["answers_without_pose"].get<int>() + l["answers_refused"].get<int>(),
              l["requests"].get<int>())
        << k;
    EXPECT_EQ(l["refused_inputs"].get<int>(), 0) << k;
  }
}

TEST(SyntheticBuildingTest, IsDeterministicPerSeed) {
  simulation::SyntheticBuildingOptions o;
  o.num_nodes = 300;
  const simulation::SyntheticBuilding a(o), b(o);
  o.seed = 2;
  const simulation::SyntheticBuilding c(o);
  EXPECT_EQ(a.MakePoint(1234), b.MakePoint(1234));
  EXPECT_EQ(a.MakeNode(77), b.MakeNode(77));
  EXPECT_EQ(a.MakeFingerprint(77), b.MakeFingerprint(77));
  EXPECT_NE(a.MakePoint(1234).descriptor, c.MakePoint(1234).descriptor);
  simulation::QueryWalkOptions w;
  w.num_frames = 20;
  const auto wa = a.MakeWalk(w), wb = b.MakeWalk(w);
  ASSERT_EQ(wa.size(), 20u);
  ASSERT_EQ(wb.size(), 20u);
  for (size_t f = 0; f < wa.size(); ++f) {
    EXPECT_EQ(wa[f].features.keypoints, wb[f].features.keypoints);
    EXPECT_EQ(cv::norm(wa[f].features.descriptors, wb[f].features.descriptors, cv::NORM_L1), 0.0);
    EXPECT_EQ(wa[f].world_from_camera, wb[f].world_from_camera);
  }
  // The streamed map equals the in-memory one.
  testing::TempDir tmp;
  std::string error;
  o.seed = 1;
  o.num_nodes = 60;
  const simulation::SyntheticBuilding small(o);
  ASSERT_TRUE(simulation::WriteBuildingMap(small, tmp.path() / "m.emloc", &error)) << error;
  const auto read = core::ReadMap(tmp.path() / "m.emloc", &error);
  ASSERT_TRUE(read) << error;
  EXPECT_TRUE(*read == small.MakeMap());
  std::string why;
  EXPECT_TRUE(read->Validate(&why)) << why;
}

// The walk's raw inputs, replayed through the shipped device loop (no matcher), assemble the
// observations the building computes for the walk: the same WiFi readings and, once the walk is
// longer than a segment, the same magnetic segments (the magnetometer samples are dense enough
// for the online loop's 0.5 m resampling). Steps: the PDR distance of each increment, and a
// smooth heading (its error changes by about heading_sigma_rad per step, not by the absolute
// error's 0.15 rad).
TEST(SyntheticBuildingTest, RawInputsAssembleToTheWalksObservations) {
  simulation::SyntheticBuildingOptions o;
  o.num_nodes = 300;
  simulation::QueryWalkOptions w;
  w.num_frames = 40;
  const SyntheticPolicyScenario scenario(o, w);
  const simulation::SyntheticBuilding& b = scenario.building();
  const auto frames = b.MakeWalk(w);
  ASSERT_EQ(frames.size(), 40u);
  const replay::DeviceStreams& streams = scenario.Streams();
  ASSERT_EQ(streams.steps.size(), frames.size());
  ASSERT_EQ(streams.images.size(), frames.size());
  ASSERT_EQ(streams.magnetic.size(), 1 + (frames.size() - 1) * w.magnetic_samples_per_step);
  double turn_error_sum = 0.0;
  for (size_t f = 0; f < frames.size(); ++f) {
    EXPECT_EQ(streams.images[f].stamp_ns, frames[f].stamp_ns);
    ASSERT_TRUE(streams.images[f].features);
    EXPECT_EQ(streams.images[f].features->keypoints, frames[f].features.keypoints);
    const Eigen::Vector3d forward = frames[f].world_from_camera.rotation * Eigen::Vector3d::UnitZ();
    const double yaw = std::atan2(forward.y(), forward.x());
    const double error = odometry::WrapAngleRad(frames[f].step.heading_rad - yaw);
    EXPECT_LT(std::abs(error), 0.75) << f;  // 5 sigma of the absolute error
    if (f == 0) continue;
    EXPECT_EQ(frames[f].step.length_m, frames[f].increment.delta_position_m.norm());
    const Eigen::Vector3d prev_forward = frames[f - 1].world_from_camera.rotation * Eigen::Vector3d::UnitZ();
    const double prev_error =
        odometry::WrapAngleRad(frames[f - 1].step.heading_rad - std::atan2(prev_forward.y(), prev_forward.x()));
    turn_error_sum += std::abs(odometry::WrapAngleRad(error - prev_error));
  }
  EXPECT_LT(turn_error_sum / (frames.size() - 1), 0.08);  // white 0.15 rad noise: about 0.17

  lc::DeviceLocalizer device(scenario.DeviceMap(), lc::DeviceLocalizerOptions{});
  std::map<int64_t, lc::SideChannelObservation> assembled;
  device.SetObservationHook(
      [&](const lc::SideChannelObservation& obs, const lc::Localizer&) { assembled.emplace(obs.stamp_ns, obs); });
  const replay::ReplayLog log = replay::Replay(streams, &device, nullptr, "", replay::ReplayOptions{});
  EXPECT_EQ(log.refused_inputs, 0u);
  ASSERT_EQ(assembled.size(), frames.size());
  size_t compared_segments = 0;
  for (size_t f = 0; f < frames.size(); ++f) {
    const auto it = assembled.find(frames[f].stamp_ns);
    ASSERT_NE(it, assembled.end()) << f;
    const lc::SideChannelObservation& got = it->second;
    const lc::SideChannelObservation& want = frames[f].observation;
    ASSERT_TRUE(got.wifi && want.wifi) << f;
    ASSERT_EQ(got.wifi->aps.size(), want.wifi->aps.size()) << f;
    for (size_t a = 0; a < got.wifi->aps.size(); ++a) {
      EXPECT_EQ(got.wifi->aps[a].bssid, want.wifi->aps[a].bssid);
      EXPECT_EQ(got.wifi->aps[a].mean_dbm, want.wifi->aps[a].mean_dbm);
    }
    // Segments that start after the walk's first sample (frame 0's sample sits before the
    // first step's distance in the online loop, so the first 10 m differ in that sample only).
    // The online loop applies a scan once the walk is half a spacing past it, so its last bin
    // also averages the samples just after the scan: the bins before it agree up to the
    // segment's mean, which the last bin moves.
    if (f * w.step_m < 11.0) continue;
    ASSERT_EQ(got.magnetic.size(), want.magnetic.size()) << f;
    ASSERT_EQ(got.magnetic.size(), 21u);  // 10 m every 0.5 m
    for (size_t i = 1; i + 1 < got.magnetic.size(); ++i) {
      EXPECT_NEAR(got.magnetic[i] - got.magnetic[0], want.magnetic[i] - want.magnetic[0], 1e-3) << f << " " << i;
    }
    ++compared_segments;
  }
  EXPECT_GE(compared_segments, 20u);
}

TEST(SyntheticBuildingTest, LookAlikeNodeMatchesWithManyInliersAtTheWrongPlace) {
  simulation::SyntheticBuildingOptions o;
  o.num_nodes = 2000;
  const simulation::SyntheticBuilding b(o);
  // Two corridor nodes of different sections with the same look and the same slot.
  uint32_t first = 0, twin = 0;
  for (uint32_t n = 0; n < b.NumNodes() && twin == 0; ++n) {
    if (b.LookOf(n) < 0 || n % 12 != 2) continue;
    for (uint32_t m = n + 12; m < b.NumNodes(); m += 12) {
      if (b.LookOf(m) == b.LookOf(n) && (b.PlanarPosition(m) - b.PlanarPosition(n)).norm() > 20.0) {
        first = n, twin = m;
        break;
      }
    }
  }
  ASSERT_GT(twin, 0u);
  const core::Map map = b.MakeMap();
  matcher::NodeMatcher matcher(map, matcher::NodeMatcherOptions{});
  const matcher::QueryFeatures query = ViewOf(b, first);
  const matcher::PoseEstimatorOptions pnp;
  const auto right = matcher::EstimatePose(matcher.Match(query, {first}), simulation::SyntheticBuilding::Camera(), pnp);
  const auto wrong = matcher::EstimatePose(matcher.Match(query, {twin}), simulation::SyntheticBuilding::Camera(), pnp);
  const Eigen::Vector3d truth = map.nodes[first].world_from_camera.translation;
  ASSERT_TRUE(right.success);
  EXPECT_LT((right.world_from_camera.translation - truth).norm(), 0.05);
  ASSERT_TRUE(wrong.success) << wrong.failure;
  EXPECT_GE(wrong.num_inliers, 30);  // most of the shared 75 % of 64 points
  EXPECT_GT((wrong.world_from_camera.translation - truth).norm(), 20.0);
  // The pose is the twin's place: the camera "is" at the look-alike node.
  EXPECT_LT((wrong.world_from_camera.translation - map.nodes[twin].world_from_camera.translation).norm(), 0.05);
  EXPECT_GT(right.num_inliers, wrong.num_inliers);  // the unique points only match at home
}

TEST(EvalPolicyTest, WritesJsonReportAndPlotsForATinyBuilding) {
  testing::TempDir tmp;
  const fs::path json = tmp.path() / "policy.json", out_dir = tmp.path() / "report";
  std::string out, err;
  ASSERT_EQ(RunEval("policy", {"--synthetic", "60", "--frames", "8", "--particles", "200", "--out", out_dir.string(),
                           "--json", json.string()},
                &out, &err),
            0)
      << err;
  EXPECT_NE(err.find("policy: exhaustive frame 8/8"), std::string::npos) << err;
  const Json j = ReadJson(json);
  EXPECT_EQ(j["simulated"], true);
  ExpectMethodTables(j);
  // Exhaustive sees the true node whenever the camera faces mapped walls (not on the way back out
  // of a room, nor at corners), so it succeeds on a good share of frames; EM-LOC never attempts
  // more often than once a frame.
  EXPECT_GT(j["efficiency"]["exhaustive"]["1"].get<double>(), 0.25);
  EXPECT_LE(j["attempts"]["emloc"]["1"].get<int>(), 8);
  ExpectShippedLoop(j);
  EXPECT_EQ(j["extraction"], "absent (projected keypoints)");
  const std::string report = testing::ReadFile(out_dir / "report.md");
  EXPECT_NE(report.find("| Method | k = 10 | k = 5 | k = 1 |"), std::string::npos);
  EXPECT_NE(report.find("SIMULATED"), std::string::npos);
  for (const std::string png : {"translation_cdf.png", "rotation_cdf.png", "timing.png", "successes.png"}) {
    ASSERT_TRUE(fs::exists(out_dir / png)) << png;
    EXPECT_GT(fs::file_size(out_dir / png), 2000u) << png;
    EXPECT_EQ(testing::ReadFile(out_dir / png).substr(1, 3), "PNG");
  }
}

TEST(EvalPolicyTest, BadArgumentsExitTwoWithOneLine) {
  testing::TempDir tmp;
  const std::string j = (tmp.path() / "x.json").string(), d = (tmp.path() / "d").string();
  const std::vector<std::vector<std::string>> bad = {
      {},
      {"--synthetic", "abc", "--out", d, "--json", j},
      {"--synthetic", "5", "--out", d, "--json", j},
      {"--synthetic", "100", "--json", j},
      {"--synthetic", "100", "--out", d},
      {"--synthetic", "100", "--out", d, "--json", j, "--frames", "0"},
      {"--synthetic", "100", "--out", d, "--json", j, "--bogus"},
      {"--images", "/nonexistent", "--out", d, "--json", j},
      {"--synthetic"},
  };
  for (const auto& args : bad) {
    std::string out, err;
    EXPECT_EQ(RunEval("policy", args, &out, &err), 2) << err;
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
    EXPECT_EQ(err.rfind("emloc_eval: error: policy: ", 0), 0u) << err;
  }
  const std::vector<std::vector<std::string>> bad_scale = {
      {},
      {"--nodes", "100,x", "--json", j},
      {"--nodes", "10", "--json", j},
      {"--nodes", "100"},
      {"--nodes", "100", "--json", j, "--frames", "1"},
      {"--child", "nope", "--nodes", "100"},
      {"--child", "emloc", "--nodes", "100"},
      {"--nodes", "100", "--json", j, "--methods", "emloc,bogus"},
      {"--nodes", "100", "--json", j, "--recovery-check-every", "0"},
  };
  for (const auto& args : bad_scale) {
    std::string out, err;
    EXPECT_EQ(RunEval("scale", args, &out, &err), 2) << err;
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
    EXPECT_EQ(err.rfind("emloc_eval: error: scale: ", 0), 0u) << err;
  }
  std::string out, err;
  EXPECT_EQ(RunEval("policy", {"--help"}, &out, &err), 0);
  EXPECT_NE(out.find("--synthetic NODES"), std::string::npos);
  EXPECT_EQ(RunEval("scale", {"--help"}, &out, &err), 0);
  EXPECT_NE(out.find("--nodes"), std::string::npos);
}

// Scenario (a) on the bundled real corridor sample: 40 real frames, the 250-node corridor map
// (built from the odd frames of the full folder) and a COLMAP reference of frames 1-40.
fs::path SampleDir() { return testing::SourceDir() / "data" / "sample" / "corridor_floor1"; }

TEST(EvalPolicyRealTest, RunsOnRealImagesWithSimulatedSideChannels) {
  testing::TempDir tmp;
  const fs::path json = tmp.path() / "policy.json", out_dir = tmp.path() / "report";
  std::string out, err;
  ASSERT_EQ(RunEval("policy", {"--images", SampleDir().string(), "--map", (SampleDir() / "corridor_map.emloc").string(),
                               "--reference", (SampleDir() / "reference").string(), "--max-frames", "6",
                               "--particles", "300", "--exhaustive-global", "--out", out_dir.string(), "--json",
                               json.string()},
                    &out, &err),
            0)
      << err;
  const Json j = ReadJson(json);
  EXPECT_EQ(j["scenario"], "real_images") << j.dump(2);
  EXPECT_EQ(j["simulated"], false);
  EXPECT_EQ(j["extraction"], "measured");
  EXPECT_NE(j["inputs_note"].get<std::string>().find("side channels SIMULATED"), std::string::npos) << j["inputs_note"];
  EXPECT_EQ(j["inputs"]["side_channels"], "SIMULATED");
  EXPECT_EQ(j["distance_unit"], "map units");
  ExpectMethodTables(j);
  const int frames = j["frames"].get<int>();
  EXPECT_GE(frames, 2);
  EXPECT_LE(frames, 6);
  // Exhaustive attempts at every frame, A1 too; EM-LOC at most once a frame.
  EXPECT_LE(j["attempts"]["emloc"]["1"].get<int>(), frames);
  EXPECT_EQ(j["attempts"]["exhaustive"]["1"].get<int>(), frames);
  EXPECT_EQ(j["attempts"]["A1"]["1"].get<int>(), frames);
  ExpectShippedLoop(j);
  // The device's requests ran the service's extraction on the JPEGs: EM-LOC fixes the robot.
  EXPECT_GT(j["attempts"]["emloc"]["1"].get<int>(), 0);
  EXPECT_GT(j["emloc_loop"]["by_k"]["1"]["fixes_applied"].get<int>(), 0);
  // Real SIFT was extracted from the JPEGs: a positive extraction median.
  ASSERT_TRUE(j["stage_ms"]["emloc"]["1"]["extraction"]["median"].is_number()) << j["stage_ms"].dump(2);
  EXPECT_GT(j["stage_ms"]["emloc"]["1"]["extraction"]["median"].get<double>(), 0.0);
  // Bound: 1 % of the reference walk's extent, in map units (frames 1-40 span a few tenths).
  const double bound = j["correct_bounds"]["translation_m"].get<double>();
  EXPECT_GT(bound, 0.0);
  EXPECT_LT(bound, 0.1);
  const std::string report = testing::ReadFile(out_dir / "report.md");
  EXPECT_NE(report.find("SIMULATED"), std::string::npos);
  EXPECT_NE(report.find("| Method | k = 10 | k = 5 | k = 1 |"), std::string::npos);
}

TEST(EvalPolicyRealTest, BadInputsExitWithOneLine) {
  testing::TempDir tmp;
  const std::string j = (tmp.path() / "x.json").string(), d = (tmp.path() / "d").string();
  const std::string images = SampleDir().string(), map = (SampleDir() / "corridor_map.emloc").string(),
                    reference = (SampleDir() / "reference").string();
  // A map whose image names the reference does not hold (< 3 shared images).
  std::string error;
  std::optional<core::Map> renamed = core::ReadMap(map, &error);
  ASSERT_TRUE(renamed) << error;
  for (core::Node& n : renamed->nodes) n.image_name = "other_" + n.image_name;
  const fs::path renamed_path = tmp.path() / "renamed.emloc";
  ASSERT_TRUE(core::WriteMap(*renamed, renamed_path, &error)) << error;
  const fs::path empty = tmp.path() / "empty";
  fs::create_directories(empty);
  struct Case {
    std::vector<std::string> args;
    int rc;
    std::string says;
  };
  const std::vector<Case> cases = {
      {{"--images", images, "--reference", reference, "--out", d, "--json", j}, 2, "emloc_map build --images " + images + " --every 2"},
      {{"--images", images, "--map", map, "--out", d, "--json", j}, 2, "--reference"},
      {{"--images", images, "--map", map, "--reference", reference, "--out", d, "--json", j, "--metres-per-unit", "-1"}, 2, "--metres-per-unit"},
      {{"--images", images, "--map", map, "--reference", reference, "--out", d, "--json", j, "--every", "0"}, 2, "--every"},
      {{"--images", images, "--synthetic", "100", "--map", map, "--reference", reference, "--out", d, "--json", j}, 2, "exclude"},
      {{"--images", images, "--map", renamed_path.string(), "--reference", reference, "--out", d, "--json", j}, 1, "in common"},
      {{"--images", empty.string(), "--map", map, "--reference", reference, "--out", d, "--json", j}, 1, "no images"},
      {{"--images", images, "--map", (tmp.path() / "missing.emloc").string(), "--reference", reference, "--out", d, "--json", j}, 1, "missing.emloc"},
  };
  for (const Case& c : cases) {
    std::string out, err;
    EXPECT_EQ(RunEval("policy", c.args, &out, &err), c.rc) << err;
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
    EXPECT_EQ(err.rfind("emloc_eval: error: policy: ", 0), 0u) << err;
    EXPECT_NE(err.find(c.says), std::string::npos) << err;
  }
}

// The real executable: children are re-run emloc_eval processes.
TEST(EvalScaleTest, MeasuresEachSizeInChildProcessesAndReusesMapFiles) {
  testing::TempDir tmp;
  const fs::path json = tmp.path() / "scale.json";
  const std::string command = (testing::BinDir() / "emloc_eval").string() + " scale --nodes 60,120 --frames 3 --exhaustive-frames 2 --work '" +
                              (tmp.path() / "work").string() + "' --json '" + json.string() + "'";
  auto r = testing::RunCommand(command);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("writing"), std::string::npos) << r.output;
  const Json j = ReadJson(json);
  // One record per size, in size order, each from its child process.
  ASSERT_EQ(Keys(j["emloc"]), (std::vector<std::string>{"60", "120"})) << j.dump(2);
  for (const std::string n : {"60", "120"}) {
    EXPECT_TRUE(j["emloc"][n]["ms_per_frame"].is_number()) << j.dump(2);
    EXPECT_GT(j["emloc"][n]["rss_mb"].get<double>(), 0.0);
    EXPECT_EQ(j["emloc"][n]["frames_timed"].get<int>(), 3);
    // The shipped loop over node shards: every attempt is a request, and the shards it read are
    // at most the requests' nodes (k = 1).
    const Json& e = j["emloc"][n];
    EXPECT_LE(e["attempts"].get<int>(), 3) << e.dump();
    EXPECT_LE(e["successes"].get<int>(), e["attempts"].get<int>());
    EXPECT_LE(e["shard_loads"].get<int>(), e["attempts"].get<int>()) << e.dump();
    EXPECT_EQ(e["shard_cache_nodes"].get<int>(), 256);
    EXPECT_TRUE(e["loop_ms_per_frame"].is_number()) << e.dump();
  }
  ASSERT_EQ(Keys(j["exhaustive"]), (std::vector<std::string>{"60", "120"}));
  EXPECT_TRUE(j["exhaustive"]["60"]["ms_per_frame"].is_number());
  EXPECT_EQ(j["exhaustive"]["60"]["frames_timed"].get<int>(), 1);  // the first of 2 builds the indices
  EXPECT_EQ(j["exhaustive_mode"]["60"], "every node");
  EXPECT_EQ(j["simulated"], true);
  r = testing::RunCommand(command);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("reusing"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace emloc::eval
