#include "emloc/sidechannel/pose_graph.h"

#include <algorithm>
#include <cmath>
#include <iostream>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include "tests/testing/test_env.h"

namespace emloc::sidechannel {
namespace {

// 'b' in the frame of 'a'.
Pose2d Between(const Pose2d& a, const Pose2d& b) {
  const double c = std::cos(a.theta), s = std::sin(a.theta);
  const double dx = b.x - a.x, dy = b.y - a.y;
  return {c * dx + s * dy, -s * dx + c * dy, WrapAngle(b.theta - a.theta)};
}

// a composed with the relative pose d (d in a's frame).
Pose2d Compose(const Pose2d& a, const Pose2d& d) {
  const double c = std::cos(a.theta), s = std::sin(a.theta);
  return {a.x + c * d.x - s * d.y, a.y + s * d.x + c * d.y, WrapAngle(a.theta + d.theta)};
}

double RmsPositionError(const std::vector<Pose2d>& est, const std::vector<Pose2d>& truth) {
  double sum = 0.0;
  for (size_t i = 0; i < truth.size(); ++i)
    sum += std::pow(est[i].x - truth[i].x, 2) + std::pow(est[i].y - truth[i].y, 2);
  return std::sqrt(sum / truth.size());
}

Eigen::Matrix3d DiagInformation(double sigma_xy, double sigma_theta) {
  return Eigen::Vector3d(1 / (sigma_xy * sigma_xy), 1 / (sigma_xy * sigma_xy),
                         1 / (sigma_theta * sigma_theta))
      .asDiagonal();
}

// Two laps of a 5 m x 5 m square at 1 m steps (40 nodes, heading along the side), noisy and
// drifting odometry (a heading bias turns the square into a spiral), and co-location links
// between node i and i + 20 (the same place on the second lap, true relative pose identity).
struct Scenario {
  static constexpr int kLap = 20;
  static constexpr int kNodes = 2 * kLap;
  // True odometry noise, and the sigmas stated in its information (the heading one covers the
  // bias too, as a calibrated odometry model would).
  static constexpr double kOdomSigmaXy = 0.05, kOdomSigmaTheta = 0.02;
  static constexpr double kOdomStatedSigmaXy = 0.05, kOdomStatedSigmaTheta = 0.04;
  static constexpr double kLinkSigmaXy = 0.2, kLinkSigmaTheta = 0.1;

  std::vector<Pose2d> truth;
  std::vector<Pose2d> odometry;       // dead reckoning from node 0 (= truth[0])
  std::vector<PoseGraphEdge> odom_edges;
  std::vector<PoseGraphEdge> links;   // correct co-location links, switchable

  explicit Scenario(std::mt19937& rng) {
    const double corner[4][2] = {{0, 0}, {5, 0}, {5, 5}, {0, 5}};
    const double dir[4][2] = {{1, 0}, {0, 1}, {-1, 0}, {0, -1}};
    for (int i = 0; i < kNodes; ++i) {
      const int k = i % kLap, side = k / 5, t = k % 5;
      truth.push_back({corner[side][0] + t * dir[side][0], corner[side][1] + t * dir[side][1],
                       WrapAngle(side * M_PI / 2)});
    }
    std::normal_distribution<double> n01(0.0, 1.0);
    const double heading_bias = 0.012;  // rad per step: systematic drift
    odometry.push_back(truth[0]);
    for (int i = 0; i + 1 < kNodes; ++i) {
      Pose2d d = Between(truth[i], truth[i + 1]);
      d.x += kOdomSigmaXy * n01(rng);
      d.y += kOdomSigmaXy * n01(rng);
      d.theta = WrapAngle(d.theta + heading_bias + kOdomSigmaTheta * n01(rng));
      odometry.push_back(Compose(odometry.back(), d));
      odom_edges.push_back(
          {i, i + 1, d, DiagInformation(kOdomStatedSigmaXy, kOdomStatedSigmaTheta), false});
    }
    for (int i = 0; i < kLap; ++i) links.push_back(ColocationLink(i, i + kLap, rng));
  }

  // A link claiming nodes a and b are at the same place; its true noise is a quarter of the
  // stated sigma (a conservative co-location detector).
  PoseGraphEdge ColocationLink(int a, int b, std::mt19937& rng) const {
    std::normal_distribution<double> n01(0.0, 1.0);
    const Pose2d z{0.25 * kLinkSigmaXy * n01(rng), 0.25 * kLinkSigmaXy * n01(rng),
                   0.25 * kLinkSigmaTheta * n01(rng)};
    return {a, b, z, DiagInformation(kLinkSigmaXy, kLinkSigmaTheta), true};
  }

  std::vector<PoseGraphEdge> Edges(const std::vector<PoseGraphEdge>& l) const {
    std::vector<PoseGraphEdge> e = odom_edges;
    e.insert(e.end(), l.begin(), l.end());
    return e;
  }
};

struct Outlier {
  std::vector<PoseGraphEdge> links;  // same order as Scenario::links
  std::vector<bool> wrong;
};

// Replaces 30 % of the links by wrong ones between random node pairs > 3 m apart.
Outlier WithWrongLinks(const Scenario& sc, std::mt19937& rng) {
  Outlier o{sc.links, std::vector<bool>(sc.links.size(), false)};
  std::vector<int> idx(sc.links.size());
  for (size_t i = 0; i < idx.size(); ++i) idx[i] = static_cast<int>(i);
  std::shuffle(idx.begin(), idx.end(), rng);
  const int n_wrong = static_cast<int>(std::lround(0.3 * sc.links.size()));
  std::uniform_int_distribution<int> node(0, Scenario::kNodes - 1);
  for (int w = 0; w < n_wrong; ++w) {
    int a, b;
    do {
      a = node(rng);
      b = node(rng);
    } while (a == b || std::hypot(sc.truth[a].x - sc.truth[b].x,
                                  sc.truth[a].y - sc.truth[b].y) < 3.0);
    o.links[idx[w]] = sc.ColocationLink(a, b, rng);
    o.wrong[idx[w]] = true;
  }
  return o;
}

class PoseGraphTest : public ::testing::Test {
 protected:
  PoseGraphTest() : rng_(emloc::testing::kRandomSeed), sc_(rng_) {}
  std::mt19937 rng_;
  Scenario sc_;
  PoseGraphOptions options_;
};

TEST_F(PoseGraphTest, CorrectLinksReduceDrift) {
  const PoseGraphResult r = OptimizePoseGraph(sc_.odometry, sc_.Edges(sc_.links), options_);
  ASSERT_TRUE(r.usable) << r.message;
  ASSERT_EQ(r.poses.size(), sc_.truth.size());
  ASSERT_EQ(r.switches.size(), sc_.links.size());
  const double raw = RmsPositionError(sc_.odometry, sc_.truth);
  const double opt = RmsPositionError(r.poses, sc_.truth);
  double mean_s = 0;
  for (double s : r.switches) mean_s += s / r.switches.size();
  std::cout << "[pose_graph] RMS raw odometry = " << raw << " m, correct links = " << opt
            << " m (switch mean " << mean_s << ", " << r.iterations << " iterations)\n";
  EXPECT_LT(opt, raw / 2.0);
  EXPECT_GT(mean_s, 0.7);
  // The gauge: node 0 is held where it started.
  EXPECT_DOUBLE_EQ(r.poses[0].x, sc_.odometry[0].x);
  EXPECT_DOUBLE_EQ(r.poses[0].y, sc_.odometry[0].y);
  EXPECT_DOUBLE_EQ(r.poses[0].theta, sc_.odometry[0].theta);
}

// One outlier experiment on `sc`: 30 % of its links replaced by wrong ones (WithWrongLinks), then
// the graph solved with all correct links, with the remaining correct ones only (a perfect
// rejector), with the mixed links switchable, and with the mixed links all trusted (no switches).
struct OutlierTrial {
  bool usable = false;               // every solve usable
  size_t links = 0, wrong = 0;
  size_t switches = 0;               // switch count of the switchable solve
  size_t plain_switches = 0;         // of the solve without switchable edges (0)
  double rms = 0, all_correct_rms = 0, remaining_rms = 0, plain_rms = 0;  // against the truth
  double wrong_switch_mean = 0, right_switch_mean = 0;
};

OutlierTrial RunOutlierTrial(const Scenario& sc, std::mt19937& rng, const PoseGraphOptions& options) {
  OutlierTrial t;
  const Outlier o = WithWrongLinks(sc, rng);
  std::vector<PoseGraphEdge> kept;
  for (size_t i = 0; i < o.links.size(); ++i)
    if (!o.wrong[i]) kept.push_back(o.links[i]);
  std::vector<PoseGraphEdge> plain = o.links;
  for (PoseGraphEdge& e : plain) e.switchable = false;
  const PoseGraphResult all = OptimizePoseGraph(sc.odometry, sc.Edges(sc.links), options);
  const PoseGraphResult remaining = OptimizePoseGraph(sc.odometry, sc.Edges(kept), options);
  const PoseGraphResult r = OptimizePoseGraph(sc.odometry, sc.Edges(o.links), options);
  const PoseGraphResult p = OptimizePoseGraph(sc.odometry, sc.Edges(plain), options);
  t.usable = all.usable && remaining.usable && r.usable && p.usable;
  t.links = o.links.size();
  t.switches = r.switches.size();
  t.plain_switches = p.switches.size();
  if (!t.usable || t.switches != t.links) return t;
  t.rms = RmsPositionError(r.poses, sc.truth);
  t.all_correct_rms = RmsPositionError(all.poses, sc.truth);
  t.remaining_rms = RmsPositionError(remaining.poses, sc.truth);
  t.plain_rms = RmsPositionError(p.poses, sc.truth);
  for (size_t i = 0; i < o.links.size(); ++i) (o.wrong[i] ? t.wrong_switch_mean : t.right_switch_mean) += r.switches[i];
  t.wrong = static_cast<size_t>(std::count(o.wrong.begin(), o.wrong.end(), true));
  t.wrong_switch_mean /= static_cast<double>(t.wrong);
  t.right_switch_mean /= static_cast<double>(t.links - t.wrong);
  return t;
}

TEST_F(PoseGraphTest, SwitchesRejectWrongLinks) {
  const OutlierTrial t = RunOutlierTrial(sc_, rng_, options_);
  ASSERT_TRUE(t.usable);
  ASSERT_EQ(t.switches, t.links);
  EXPECT_EQ(t.plain_switches, 0u);
  std::cout << "[pose_graph] " << t.wrong << "/" << t.links << " wrong links: RMS with "
            << "switches = " << t.rms << " m (all-correct " << t.all_correct_rms << " m, remaining-correct-only "
            << t.remaining_rms << " m), without switches = " << t.plain_rms << " m; switch mean wrong = "
            << t.wrong_switch_mean << ", correct = " << t.right_switch_mean << "\n";
  // Against the oracle that drops exactly the wrong links (the 14 remaining correct ones): the
  // 6 replaced links are information lost, so the 20-link error is only printed, not a bound.
  EXPECT_LE(t.rms, 1.2 * t.remaining_rms);
  EXPECT_LT(t.wrong_switch_mean, 0.3);
  EXPECT_GT(t.right_switch_mean, 0.7);
  // The non-robust graph is bent by the wrong links: this is what the switches buy.
  EXPECT_GT(t.plain_rms, 3.0 * t.rms);
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// The same experiment over 25 independent scenarios (odometry noise, link noise and which links
// are replaced all drawn afresh): one lucky draw must not carry the bound. Ratios are of RMS
// position errors against the truth. Without the continuation (PoseGraphOptions) 5 of these 25
// ended 2-4.4x worse than the remaining correct links: the drift made correct links look like
// outliers, and they were switched off before they could pull the poses into place.
TEST(PoseGraph, SwitchesRejectWrongLinksOverManyScenarios) {
  std::mt19937 rng(emloc::testing::kRandomSeed + 1);
  const PoseGraphOptions options;
  std::vector<double> vs_remaining, vs_all_correct, wrong_switch;
  int plain_worse = 0;
  const int kTrials = 25;
  for (int i = 0; i < kTrials; ++i) {
    const Scenario sc(rng);
    const OutlierTrial t = RunOutlierTrial(sc, rng, options);
    ASSERT_TRUE(t.usable && t.switches == t.links) << "trial " << i;
    vs_remaining.push_back(t.rms / t.remaining_rms);
    vs_all_correct.push_back(t.rms / t.all_correct_rms);
    wrong_switch.push_back(t.wrong_switch_mean);
    if (t.plain_rms > 3.0 * t.rms) ++plain_worse;
  }
  const double worst_remaining = *std::max_element(vs_remaining.begin(), vs_remaining.end());
  const double worst_all = *std::max_element(vs_all_correct.begin(), vs_all_correct.end());
  std::cout << "[pose_graph] " << kTrials << " scenarios, 30 % wrong links: RMS with switches / "
            << "remaining correct links only: median " << Median(vs_remaining) << ", worst "
            << worst_remaining << "; / all 20 correct links: median " << Median(vs_all_correct)
            << ", worst " << worst_all << "; wrong-link switch mean median " << Median(wrong_switch)
            << "; non-robust > 3x worse in " << plain_worse << "/" << kTrials << "\n";
  // The bound is against the remaining correct links: the replaced links' information is gone
  // and no estimator can recover it, so the ratio to all 20 correct links depends on which links
  // were drawn (printed; its median is near 1.06 with the continuation, 1.20 without).
  EXPECT_LE(worst_remaining, 1.2);
  EXPECT_LT(Median(wrong_switch), 0.3);
  EXPECT_GE(plain_worse, kTrials * 4 / 5);
}

TEST_F(PoseGraphTest, BadInputThrows) {
  const std::vector<PoseGraphEdge> ok = sc_.Edges(sc_.links);
  auto expect_throw_naming = [&](std::vector<PoseGraphEdge> edges, size_t bad) {
    try {
      OptimizePoseGraph(sc_.odometry, edges, options_);
      ADD_FAILURE() << "no throw for edge " << bad;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("edge " + std::to_string(bad)), std::string::npos)
          << e.what();
    }
  };
  const size_t i = ok.size() - 1;
  auto e = ok;
  e[i].to = Scenario::kNodes;  // out of range
  expect_throw_naming(e, i);
  e = ok;
  e[3].from = -1;
  expect_throw_naming(e, 3);
  e = ok;
  e[5].to = e[5].from;
  expect_throw_naming(e, 5);
  e = ok;
  e[7].from_from_to.theta = std::numeric_limits<double>::quiet_NaN();
  expect_throw_naming(e, 7);
  e = ok;
  e[8].information(1, 1) = std::numeric_limits<double>::infinity();
  expect_throw_naming(e, 8);
  e = ok;
  e[9].information(2, 2) = -1.0;  // not positive definite
  expect_throw_naming(e, 9);
  e = ok;
  e[10].information(0, 1) = 5.0;  // not symmetric
  expect_throw_naming(e, 10);
  e = ok;
  e[11].information = Eigen::Matrix3d::Zero();  // singular
  expect_throw_naming(e, 11);

  auto bad_initial = sc_.odometry;
  bad_initial[2].x = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(OptimizePoseGraph(bad_initial, ok, options_), std::invalid_argument);
  PoseGraphOptions bad_options;
  bad_options.switch_prior_sigma = 0.0;
  std::string error;
  EXPECT_FALSE(bad_options.Check(&error));
  EXPECT_FALSE(error.empty());
  EXPECT_TRUE(options_.Check(nullptr));
  PoseGraphOptions no_stages;
  no_stages.continuation_stages = 0;
  EXPECT_FALSE(no_stages.Check(nullptr));
  PoseGraphOptions start_too_wide;
  start_too_wide.continuation_start_sigma = 2.0 * start_too_wide.switch_prior_sigma;
  EXPECT_FALSE(start_too_wide.Check(nullptr));
  start_too_wide.continuation_stages = 1;  // a single solve does not use the start sigma
  EXPECT_TRUE(start_too_wide.Check(nullptr));
  EXPECT_THROW(OptimizePoseGraph(sc_.odometry, ok, bad_options), std::invalid_argument);
}

TEST_F(PoseGraphTest, ConstantNodesHoldTheirPosesAndFixTheGauge) {
  // Nodes 0..19 (the first lap) held at the truth: the second lap is pulled onto it by the links.
  std::vector<Pose2d> initial = sc_.odometry;
  std::vector<bool> constant(initial.size(), false);
  for (int i = 0; i < Scenario::kLap; ++i) {
    initial[i] = sc_.truth[i];
    constant[i] = true;
  }
  const PoseGraphResult r = OptimizePoseGraph(initial, sc_.Edges(sc_.links), options_, &constant);
  ASSERT_TRUE(r.usable) << r.message;
  for (int i = 0; i < Scenario::kLap; ++i) {
    EXPECT_EQ(r.poses[i].x, sc_.truth[i].x);
    EXPECT_EQ(r.poses[i].y, sc_.truth[i].y);
  }
  std::vector<Pose2d> second(r.poses.begin() + Scenario::kLap, r.poses.end());
  std::vector<Pose2d> second_truth(sc_.truth.begin() + Scenario::kLap, sc_.truth.end());
  EXPECT_LT(RmsPositionError(second, second_truth), 0.2);
  std::vector<bool> wrong_size(3, true);
  EXPECT_THROW(OptimizePoseGraph(initial, sc_.Edges(sc_.links), options_, &wrong_size), std::invalid_argument);
}

TEST(PoseGraph, WrapAngle) {
  EXPECT_NEAR(WrapAngle(3 * M_PI / 2), -M_PI / 2, 1e-12);
  EXPECT_NEAR(WrapAngle(-3 * M_PI / 2), M_PI / 2, 1e-12);
  EXPECT_NEAR(WrapAngle(0.3 + 4 * M_PI), 0.3, 1e-12);
  EXPECT_NEAR(WrapAngle(M_PI), -M_PI, 1e-12);
}

}  // namespace
}  // namespace emloc::sidechannel
