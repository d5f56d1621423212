// The EM-LOC particle filter on a SIMULATED floor (synthetic_floor.h): a 40 x 20 m corridor loop
// with a cross corridor, 40 simulated access points, noisy PDR-like steps.
#include "components/localizer/localizer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include <gtest/gtest.h>

#include "components/localizer/synthetic_floor.h"
#include "tests/testing/test_env.h"

namespace emloc::localizer {
namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

// Laps of the loop, counter-clockwise from (0, 0).
std::vector<Eigen::Vector2d> Loop(int laps, double w = 40, double h = 20) {
  std::vector<Eigen::Vector2d> wp = {{0, 0}};
  for (int i = 0; i < laps; ++i) {
    wp.insert(wp.end(), {{w, 0}, {w, h}, {0, h}, {0, 0}});
  }
  return wp;
}

struct ReplayResult {
  std::vector<double> errors_m;  // per step, after the update
  std::vector<LocalizerEstimate> estimates;
};

// Feeds the walk: every step a prediction, every third step a WiFi observation unless the step
// index lies in [outage_begin, outage_end).
ReplayResult Replay(Localizer* filter, const SyntheticFloor& floor, const std::vector<SyntheticStep>& walk,
           std::mt19937* rng, size_t outage_begin = 0, size_t outage_end = 0) {
  ReplayResult run;
  for (size_t i = 0; i < walk.size(); ++i) {
    filter->Predict(walk[i].increment);
    if (i % 3 == 0 && !(i >= outage_begin && i < outage_end)) {
      SideChannelObservation obs;
      obs.stamp_ns = walk[i].increment.stamp_ns;
      obs.wifi = floor.Observe(walk[i].position_m, rng);
      filter->Update(obs);
    }
    const LocalizerEstimate e = filter->Estimate(5);
    run.errors_m.push_back((e.position_m - walk[i].position_m).norm());
    run.estimates.push_back(e);
  }
  return run;
}

LocalizerOptions TestOptions() {
  LocalizerOptions o;
  o.num_particles = 1000;
  o.seed = testing::kRandomSeed;
  return o;
}

// The particles' nodes are scored one by one (a few occupied nodes) or read from the whole-map
// index (the recovery check, or a spread filter): both give the same weights.
TEST(LocalizerTest, IndexAndPerNodeWifiScoringAgree) {
  const SyntheticFloor floor = MakeSyntheticFloor({});
  const LocalizerMap map = floor.MakeMap();
  std::mt19937 rng(testing::kRandomSeed);
  SideChannelObservation obs;
  obs.wifi = floor.Observe({10.0, 0.0}, &rng);
  LocalizerOptions o = TestOptions();
  o.resample_fraction = 0.0;  // keep the particles where they are
  o.recovery.enabled = false;
  std::vector<double> prior(map.NumNodes(), 0.0);
  for (uint32_t i = 0; i < map.NumNodes(); i += 7) prior[i] = 1.0;  // few nodes: per-node scoring
  Localizer per_node(map, o);
  per_node.InitFromPrior(prior);
  o.recovery.enabled = true;
  o.recovery.collapse_gap = 1e9;  // the check runs (index scoring) but never re-injects
  Localizer indexed(map, o);
  indexed.InitFromPrior(prior);
  ASSERT_EQ(per_node.particles().size(), indexed.particles().size());
  per_node.Update(obs);
  indexed.Update(obs);
  EXPECT_EQ(indexed.stats().recoveries, 0u);
  double max_weight = 0.0;
  for (const Particle& p : per_node.particles()) max_weight = std::max(max_weight, p.weight);
  for (size_t i = 0; i < per_node.particles().size(); ++i) {
    ASSERT_EQ(per_node.particles()[i].node, indexed.particles()[i].node);
    EXPECT_NEAR(per_node.particles()[i].weight, indexed.particles()[i].weight, 1e-4 * max_weight) << i;
  }
}

TEST(LocalizerTest, ConvergesFromUniformInitialisation) {
  const SyntheticFloor floor = MakeSyntheticFloor({});
  const LocalizerMap map = floor.MakeMap();
  std::mt19937 rng(testing::kRandomSeed);
  const auto walk = MakeSyntheticWalk(Loop(1), 0.7, 0.05, 0.03, &rng);
  Localizer filter(map, TestOptions());
  filter.InitUniform();  // no heading either: yaw uniform
  const LocalizerEstimate before = filter.Estimate();
  EXPECT_NE(before.status, LocalizerStatus::kLocalised);
  const ReplayResult run = Replay(&filter, floor, walk, &rng);
  // After half a lap (~60 m) the filter has converged and stays within 3 m.
  double worst = 0.0;
  for (size_t i = walk.size() / 2; i < walk.size(); ++i) worst = std::max(worst, run.errors_m[i]);
  EXPECT_LT(worst, 3.0);
  EXPECT_EQ(run.estimates.back().status, LocalizerStatus::kLocalised);
  EXPECT_GT(filter.stats().resamplings, 0u);
  EXPECT_GT(filter.stats().handovers, 0u);
  // The belief's best node is near the truth.
  ASSERT_FALSE(run.estimates.back().top_nodes.empty());
  EXPECT_LT((map.Position(run.estimates.back().top_nodes[0].node) - walk.back().position_m).norm(), 3.0);
  EXPECT_FALSE(filter.Propose(5).empty());
}

// The policy reads the N_eff of the last side-channel update, before its resampling: a scan that
// only part of the particles explain is no reason to propose, although the resampling right
// after it leaves equal weights (N_eff = N).
TEST(LocalizerTest, PolicyReadsTheNeffOfTheUpdateNotOfTheResampledWeights) {
  const SyntheticFloor floor = MakeSyntheticFloor({});
  const LocalizerMap map = floor.MakeMap();
  std::mt19937 rng(testing::kRandomSeed);
  const LocalizerOptions options = TestOptions();
  const double threshold = options.tau_eff * options.num_particles;
  // Two hypotheses far apart (node 10 and the node farthest from it), equal weights.
  const uint32_t here = 10;
  uint32_t there = here;
  for (uint32_t n = 0; n < map.NumNodes(); ++n) {
    if ((map.Position(n) - map.Position(here)).norm() > (map.Position(there) - map.Position(here)).norm()) there = n;
  }
  ASSERT_GT((map.Position(there) - map.Position(here)).norm(), 30.0);
  std::vector<double> prior(map.NumNodes(), 0.0);
  prior[here] = prior[there] = 1.0;
  Localizer filter(map, options);
  filter.InitFromPrior(prior);
  // Equal weights but no observation yet: nothing to propose.
  EXPECT_NEAR(filter.NEff(), options.num_particles, 1e-6);
  EXPECT_DOUBLE_EQ(filter.update_n_eff(), 0.0);
  EXPECT_FALSE(filter.ShouldPropose());
  EXPECT_TRUE(filter.Propose(5).empty());
  // Scans at `here` rule out the other half. The update that needs a resampling (its N_eff below
  // resample_fraction N = tau_eff N) proposes nothing, although the resampling leaves N_eff = N.
  SideChannelObservation obs;
  bool resampled = false, proposed = false;
  for (int i = 1; i <= 30 && !proposed; ++i) {
    obs.stamp_ns = i;
    obs.wifi = floor.Observe(floor.node_positions_m[here], &rng);
    const size_t resamplings = filter.stats().resamplings;
    filter.Update(obs);
    EXPECT_EQ(filter.ShouldPropose(), filter.update_n_eff() > threshold) << "scan " << i;
    if (filter.stats().resamplings > resamplings) {
      resampled = true;
      EXPECT_LT(filter.update_n_eff(), threshold) << "scan " << i;
      EXPECT_GT(filter.NEff(), threshold) << "scan " << i;
      EXPECT_TRUE(filter.Propose(5).empty()) << "scan " << i;
    }
    // A proposal only once the other hypothesis is gone: after a resampling.
    proposed = resampled && filter.ShouldPropose();
  }
  ASSERT_TRUE(resampled);
  ASSERT_TRUE(proposed);
  const std::vector<NodeBelief> proposal = filter.Propose(1);
  ASSERT_EQ(proposal.size(), 1u);
  EXPECT_LT((map.Position(proposal[0].node) - floor.node_positions_m[here]).norm(), 3.0);
  // A new initialisation forgets the last update.
  filter.InitUniform();
  EXPECT_FALSE(filter.ShouldPropose());
}

TEST(LocalizerTest, HandsOverAlongEdgesAndKeepsThePose) {
  // A straight corridor of nodes 1 m apart; all particles start at node 0 heading +x.
  std::vector<Eigen::Vector2d> pos;
  std::vector<std::pair<uint32_t, uint32_t>> edges;
  for (int i = 0; i < 10; ++i) {
    pos.emplace_back(i, 0.0);
    if (i) edges.emplace_back(i - 1, i);
  }
  const LocalizerMap map(pos, edges, std::vector<sidechannel::WifiFingerprint>(10), std::vector<std::vector<float>>(10),
                         LocalizerMapOptions{0.0, 24});
  LocalizerOptions o = TestOptions();
  o.num_particles = 50;
  o.init_position_sigma_m = 0.0;
  o.init_yaw_sigma_rad = 0.0;
  o.attach_sigma_m = 0.0;
  Localizer filter(map, o);
  std::vector<double> prior(10, 0.0);
  prior[0] = 1.0;
  filter.InitFromPrior(prior, 0.0);
  odometry::MotionIncrement step;
  step.delta_position_m = {0.8, 0.0};
  step.covariance = Eigen::Vector3d(1e-4, 1e-4, 1e-6).asDiagonal();
  for (int i = 0; i < 5; ++i) filter.Predict(step);  // 4 m walked
  for (const Particle& p : filter.particles()) {
    EXPECT_EQ(p.node, 4u);
    EXPECT_NEAR(map.Position(p.node).x() + p.mean.x(), 4.0, 1e-9);
    EXPECT_LE(std::abs(p.mean.x()), 0.5);
  }
  EXPECT_EQ(filter.stats().handovers, 4u * 50u);
  EXPECT_NEAR(filter.Estimate().position_m.x(), 4.0, 1e-9);
  // The covariance grew along the walk (no measurement).
  EXPECT_GT(filter.particles()[0].covariance(0, 0), 1e-4);
}

TEST(LocalizerTest, ResamplesWhenNeffDropsAndEqualisesWeights) {
  const SyntheticFloor floor = MakeSyntheticFloor({});
  const LocalizerMap map = floor.MakeMap();
  LocalizerOptions o = TestOptions();
  o.temper = 1.0;
  Localizer filter(map, o);
  filter.InitUniform(0.0);
  EXPECT_NEAR(filter.NEff(), o.num_particles, 1e-6);
  std::mt19937 rng(testing::kRandomSeed);
  SideChannelObservation obs;
  obs.wifi = floor.Observe({10.0, 0.0}, &rng);
  filter.Update(obs);
  EXPECT_EQ(filter.stats().resamplings, 1u);
  for (const Particle& p : filter.particles()) EXPECT_DOUBLE_EQ(p.weight, 1.0 / o.num_particles);
  // Most particles are now near the scan's place.
  size_t near = 0;
  for (const Particle& p : filter.particles()) near += (map.Position(p.node) - Eigen::Vector2d(10, 0)).norm() < 5.0;
  // Uniformly spread, about 11 of the 160 nodes (7 %) lie within 5 m; now at least 3x as many.
  EXPECT_GT(near, filter.particles().size() / 5);
}

// Estimate sorts only the head of the node beliefs unless the greedy, separated picks reach past
// it: the picks must equal a greedy pass over a full sort, computed here from the particles.
TEST(LocalizerTest, TopNodesAreTheGreedyPicksOfAFullSort) {
  SyntheticFloorOptions fo;
  fo.grid_rows = 30;
  fo.grid_cols = 30;
  const SyntheticFloor floor = MakeSyntheticFloor(fo);
  const LocalizerMap map = floor.MakeMap();
  size_t deepest = 0;  // index in the full order of the deepest pick
  for (double separation : {0.0, 2.0, 7.0, 12.0}) {
    LocalizerOptions o = TestOptions();
    o.num_particles = 3000;
    o.resample_fraction = 1e-6;  // keep the spread particles: many nodes, unequal weights
    o.proposal_separation_m = separation;
    Localizer filter(map, o);
    filter.InitUniform();
    std::mt19937 rng(testing::kRandomSeed);
    SideChannelObservation obs;
    obs.wifi = floor.Observe({12.0, 9.0}, &rng);
    filter.Update(obs);  // unequal weights
    std::vector<double> own(map.NumNodes(), 0.0);
    std::vector<bool> occupied(map.NumNodes(), false);
    for (const Particle& p : filter.particles()) {
      own[p.node] += p.weight;
      occupied[p.node] = true;
    }
    std::vector<NodeBelief> all;
    for (uint32_t n = 0; n < map.NumNodes(); ++n) {
      if (!occupied[n]) continue;
      double mass = own[n];
      for (uint32_t m : map.Neighbours(n)) mass += own[m];
      all.push_back({n, mass});
    }
    std::sort(all.begin(), all.end(), [](const NodeBelief& a, const NodeBelief& b) {
      return a.probability > b.probability || (a.probability == b.probability && a.node < b.node);
    });
    for (size_t k : {size_t{1}, size_t{4}, size_t{10}}) {
      std::vector<NodeBelief> expected;
      for (size_t i = 0; i < all.size() && expected.size() < k; ++i) {
        bool clear = true;
        for (const NodeBelief& q : expected) {
          clear &= (map.Position(q.node) - map.Position(all[i].node)).norm() >= separation;
        }
        if (clear) {
          expected.push_back(all[i]);
          deepest = std::max(deepest, i);
        }
      }
      const std::vector<NodeBelief> got = filter.Estimate(k).top_nodes;
      ASSERT_EQ(got.size(), expected.size()) << "separation " << separation << " k " << k;
      for (size_t i = 0; i < got.size(); ++i) {
        EXPECT_EQ(got[i].node, expected[i].node) << "separation " << separation << " k " << k << " pick " << i;
        EXPECT_NEAR(got[i].probability, expected[i].probability, 1e-12);
      }
    }
  }
  // Some picks lie past the sorted head (max(64, 16 k) entries): the fallback was exercised.
  EXPECT_GT(deepest, 160u);
}

TEST(LocalizerTest, FixUpdatesAllParticlesOfTheNode) {
  const SyntheticFloor floor = MakeSyntheticFloor({});
  const LocalizerMap map = floor.MakeMap();
  LocalizerOptions o = TestOptions();
  o.init_position_sigma_m = 0.6;
  Localizer filter(map, o);
  std::vector<double> prior(map.NumNodes(), 0.0);
  prior[5] = 1.0;
  prior[30] = 1.0;
  filter.InitFromPrior(prior, 0.0);
  odometry::Pose2 fix;
  fix.position_m = {0.2, -0.1};
  fix.yaw_rad = 0.3;
  const Eigen::Matrix3d r = Eigen::Vector3d(0.01, 0.01, 0.001).asDiagonal();
  ASSERT_TRUE(filter.ApplyFix(5, fix, r));
  double node5_weight = 0.0;
  for (const Particle& p : filter.particles()) {
    if (p.node == 5) {
      EXPECT_NEAR(p.mean.x(), 0.2, 0.1);
      EXPECT_NEAR(p.mean.y(), -0.1, 0.1);
      EXPECT_NEAR(p.mean.z(), 0.3, 0.1);
      EXPECT_LT(p.covariance.trace(), 0.05);
      node5_weight += p.weight;
    } else if (p.node == 30) {
      EXPECT_GT(p.covariance(2, 2), 0.1);  // untouched
    }
  }
  EXPECT_GT(node5_weight, 0.3);
  EXPECT_EQ(filter.stats().fixes, 1u);
  EXPECT_FALSE(filter.ApplyFix(17, fix, r));  // no particle there
  // Bad fixes are rejected.
  EXPECT_THROW(filter.ApplyFix(static_cast<uint32_t>(map.NumNodes()), fix, r), std::invalid_argument);
  odometry::Pose2 bad = fix;
  bad.yaw_rad = kNan;
  EXPECT_THROW(filter.ApplyFix(5, bad, r), std::invalid_argument);
  EXPECT_THROW(filter.ApplyFix(5, fix, -r), std::invalid_argument);
}

TEST(LocalizerTest, ParticleWifiLikelihoodMatchesTheSidechannelDivergence) {
  // One particle per node (prior on a single node each time): the weight change of an update
  // must follow exp(-temper * WifiDivergence / scale) of the sidechannel module.
  const SyntheticFloor floor = MakeSyntheticFloor({});
  const LocalizerMap map = floor.MakeMap();
  LocalizerOptions o = TestOptions();
  o.num_particles = 2;
  o.resample_fraction = 0.0;
  o.recovery.enabled = false;
  Localizer filter(map, o);
  std::vector<double> prior(map.NumNodes(), 0.0);
  prior[3] = prior[60] = 1.0;
  filter.InitFromPrior(prior, 0.0);
  std::mt19937 rng(testing::kRandomSeed);
  SideChannelObservation obs;
  obs.wifi = floor.Observe(map.Position(3), &rng);
  filter.Update(obs);
  const auto& ps = filter.particles();
  if (ps[0].node == ps[1].node) GTEST_SKIP() << "both particles drew one node";
  const double d0 = sidechannel::WifiDivergence(*obs.wifi, map.Wifi(ps[0].node), o.wifi);
  const double d1 = sidechannel::WifiDivergence(*obs.wifi, map.Wifi(ps[1].node), o.wifi);
  EXPECT_NEAR(std::log(ps[0].weight / ps[1].weight), -o.temper * (d0 - d1) / o.wifi_scale, 1e-4);
}

TEST(LocalizerTest, RecoversAfterAKidnapping) {
  const SyntheticFloor floor = MakeSyntheticFloor({});
  const LocalizerMap map = floor.MakeMap();
  std::mt19937 rng(testing::kRandomSeed);
  Localizer filter(map, TestOptions());
  filter.InitUniform();
  const auto walk = MakeSyntheticWalk(Loop(1), 0.7, 0.05, 0.03, &rng);
  const ReplayResult converged = Replay(&filter, floor, walk, &rng);
  ASSERT_LT(converged.errors_m.back(), 3.0);
  // Kidnapped: the walker continues on the far side of the loop, heading the other way.
  const auto kidnapped = MakeSyntheticWalk({{40, 10}, {40, 20}, {0, 20}, {0, 0}}, 0.7, 0.05, 0.03, &rng);
  const size_t recoveries_before = filter.stats().recoveries;
  const ReplayResult after = Replay(&filter, floor, kidnapped, &rng);
  EXPECT_GT(after.errors_m.front(), 5.0);  // it really was kidnapped
  EXPECT_GT(filter.stats().recoveries, recoveries_before);
  // Recovered within 20 s of walking (36 steps at 1.8 Hz) and stays recovered.
  size_t first_good = after.errors_m.size();
  for (size_t i = 0; i < after.errors_m.size(); ++i) {
    bool stays = true;
    for (size_t j = i; j < std::min(after.errors_m.size(), i + 10); ++j) stays &= after.errors_m[j] < 3.0;
    if (stays) {
      first_good = i;
      break;
    }
  }
  EXPECT_LE(first_good, 36u);
  EXPECT_LT(after.errors_m.back(), 3.0);
}

TEST(LocalizerTest, WifiOutageOf30SecondsGrowsCovarianceAndRecovers) {
  const SyntheticFloor floor = MakeSyntheticFloor({});
  const LocalizerMap map = floor.MakeMap();
  std::mt19937 rng(testing::kRandomSeed);
  Localizer filter(map, TestOptions());
  filter.InitUniform();
  // Lap 1 converges; then 54 steps (30 s at 1.8 Hz) without WiFi, on heading noise 0.06 rad/step.
  const auto walk = MakeSyntheticWalk(Loop(2), 0.7, 0.05, 0.06, &rng);
  const size_t begin = 172, end = begin + 54;
  ASSERT_GT(walk.size(), end + 36);
  const ReplayResult run = Replay(&filter, floor, walk, &rng, begin, end);
  ASSERT_LT(run.errors_m[begin - 1], 3.0);
  const double cov_before = run.estimates[begin - 1].covariance.topLeftCorner<2, 2>().trace();
  const double cov_end = run.estimates[end - 1].covariance.topLeftCorner<2, 2>().trace();
  EXPECT_GT(cov_end, cov_before);
  // Back under 5 m within 20 s (36 steps) of WiFi returning, and at the end.
  bool back = false;
  for (size_t i = end; i < end + 36; ++i) back |= run.errors_m[i] < 5.0;
  EXPECT_TRUE(back);
  EXPECT_LT(run.errors_m.back(), 5.0);
}

TEST(LocalizerTest, RejectsBadInput) {
  const SyntheticFloor floor = MakeSyntheticFloor({});
  const LocalizerMap map = floor.MakeMap();
  Localizer filter(map, TestOptions());
  odometry::MotionIncrement step;
  step.delta_position_m = {kNan, 0.0};
  EXPECT_THROW(filter.Predict(step), std::invalid_argument);
  step.delta_position_m = {0.7, 0.0};
  step.covariance(0, 0) = kNan;
  EXPECT_THROW(filter.Predict(step), std::invalid_argument);
  SideChannelObservation obs;
  obs.wifi = floor.Observe({1, 0}, nullptr);
  obs.wifi->aps[0].mean_dbm = static_cast<float>(kNan);
  EXPECT_THROW(filter.Update(obs), std::invalid_argument);
  SideChannelObservation mag;
  mag.magnetic = {1.0f, static_cast<float>(kNan)};
  EXPECT_THROW(filter.Update(mag), std::invalid_argument);
  // An empty observation changes nothing.
  const auto before = filter.particles();
  filter.Update(SideChannelObservation{});
  filter.Update(SideChannelObservation{0, sidechannel::WifiFingerprint{}, {}});
  ASSERT_EQ(before.size(), filter.particles().size());
  for (size_t i = 0; i < before.size(); ++i) EXPECT_EQ(before[i].weight, filter.particles()[i].weight);
  EXPECT_EQ(filter.stats().updates, 0u);
  EXPECT_FALSE(filter.InitFromObservation(SideChannelObservation{}));
  EXPECT_THROW(filter.InitFromPrior(std::vector<double>(3, 1.0)), std::invalid_argument);
  EXPECT_THROW(filter.InitFromPrior(std::vector<double>(map.NumNodes(), 0.0)), std::invalid_argument);
  std::vector<double> nan_prior(map.NumNodes(), 1.0);
  nan_prior[2] = kNan;
  EXPECT_THROW(filter.InitFromPrior(nan_prior), std::invalid_argument);
  // Empty map, non-finite node, bad edge, bad options.
  const LocalizerMap empty({}, {}, {}, {});
  EXPECT_THROW(Localizer(empty, TestOptions()), std::invalid_argument);
  EXPECT_THROW(LocalizerMap({{kNan, 0}}, {}, {{}}, {{}}), std::invalid_argument);
  EXPECT_THROW(LocalizerMap({{0, 0}}, {{0, 3}}, {{}}, {{}}), std::invalid_argument);
  std::string error;
  LocalizerOptions o = TestOptions();
  o.temper = 1.5;
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("temper"), std::string::npos);
  EXPECT_THROW(Localizer(map, o), std::invalid_argument);
  o = TestOptions();
  o.num_particles = 0;
  EXPECT_FALSE(o.Check(&error));
  o = TestOptions();
  o.recovery.inject_fraction = 0.0;
  EXPECT_FALSE(o.Check(&error));
  EXPECT_TRUE(TestOptions().Check(&error));
}

}  // namespace
}  // namespace emloc::localizer
