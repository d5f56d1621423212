// The metric scale of a session: exact on noiseless synthetic sessions, an outlier window
// rejected, a standard error that covers the truth as often as it says, every bad input an error;
// then SIMULATED robot and walking sessions along real corridor camera paths (the bundled map's
// 250 cameras; the shared 500-frame reference when present): scale error <= 3 % (robot, odometry
// with noise and a 1 % wheel-radius error) and <= 5 % (walking, PDR with the ILC-calibrated step
// length) for seeds 1-3.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "emloc/core/map_io.h"
#include "emloc/mapping/session_scale.h"
#include "emloc/odometry/pdr.h"
#include "emloc/sensing/ilc_reader.h"
#include "emloc/simulation/simulate.h"
#include "emloc/simulation/trajectory.h"
#include "tests/testing/test_env.h"

namespace emloc::mapping {
namespace {

constexpr int64_t kEpochNs = 1'767'225'600'000'000'000;

int64_t Stamp(double t_s) { return kEpochNs + static_cast<int64_t>(std::llround(t_s * 1e9)); }

// A floor route through corner points walked at constant speed (metres, seconds).
class Route {
 public:
  Route(std::vector<Eigen::Vector2d> corners, double speed_mps) : corners_(std::move(corners)), speed_(speed_mps) {
    cumulative_.push_back(0.0);
    for (size_t i = 1; i < corners_.size(); ++i) cumulative_.push_back(cumulative_.back() + (corners_[i] - corners_[i - 1]).norm());
  }
  double DurationS() const { return cumulative_.back() / speed_; }
  double speed() const { return speed_; }
  Eigen::Vector2d At(double t_s) const {
    const double d = std::clamp(t_s * speed_, 0.0, cumulative_.back());
    size_t j = 1;
    while (j + 1 < cumulative_.size() && cumulative_[j] < d) ++j;
    const double u = (d - cumulative_[j - 1]) / (cumulative_[j] - cumulative_[j - 1]);
    return corners_[j - 1] + u * (corners_[j] - corners_[j - 1]);
  }

 private:
  std::vector<Eigen::Vector2d> corners_;
  double speed_;
  std::vector<double> cumulative_;
};

// The SfM model of a session: floor metres (x, y, height) -> model units by 1 / metres_per_unit,
// a tilted rotation and an offset (a monocular model's arbitrary similarity).
struct ModelFrame {
  double metres_per_unit = 5.0;
  Eigen::Matrix3d model_from_floor =
      (Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()) * Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  Eigen::Vector3d offset = Eigen::Vector3d(3.0, -1.0, 7.0);
  Eigen::Vector3d ToModel(const Eigen::Vector3d& floor_m) const { return model_from_floor * floor_m / metres_per_unit + offset; }
  Eigen::Vector3d up_in_model() const { return model_from_floor.col(2); }
};

// Frames every 0.1 s (camera 1.2 m above the floor), in a shuffled order.
std::vector<StampedCameraCentre> Cameras(const Route& route, const ModelFrame& model) {
  std::vector<StampedCameraCentre> cameras;
  for (double t = 0.0; t <= route.DurationS() + 1e-9; t += 0.1) {
    const Eigen::Vector2d p = route.At(t);
    cameras.push_back({Stamp(t), model.ToModel(Eigen::Vector3d(p.x(), p.y(), 1.2))});
  }
  std::mt19937 rng(testing::kRandomSeed);
  std::shuffle(cameras.begin(), cameras.end(), rng);
  return cameras;
}

// Exact odometry at 20 Hz in an odometry frame rotated and shifted from the floor's.
std::vector<core::OdometrySample> Odometry(const Route& route, double t0_s = -1.0, double t1_s = -1.0) {
  if (t1_s < 0.0) t1_s = route.DurationS() + 1.0;
  const Eigen::Rotation2Dd odom_from_floor(-0.4);
  std::vector<core::OdometrySample> odometry;
  for (double t = t0_s; t <= t1_s + 1e-9; t += 0.05) {
    core::OdometrySample o;
    o.stamp_ns = Stamp(t);
    o.position_m = odom_from_floor * route.At(t) + Eigen::Vector2d(10.0, 4.0);
    odometry.push_back(o);
  }
  return odometry;
}

// Steps of exactly the walked length at `cadence_hz`, from t = 0 (one walk).
std::vector<odometry::PdrStep> Steps(const Route& route, double cadence_hz = 2.0) {
  std::vector<odometry::PdrStep> steps;
  const double period = 1.0 / cadence_hz;
  for (int k = 1; k * period <= route.DurationS() + 1e-9; ++k) {
    odometry::PdrStep s;
    s.event.stamp_ns = Stamp(k * period);
    s.event.prev_stamp_ns = k == 1 ? 0 : Stamp((k - 1) * period);
    s.event.first_of_walk = k == 1;
    s.event.frequency_hz = cadence_hz;
    s.event.index = k - 1;
    s.length_m = route.speed() * period;
    steps.push_back(s);
  }
  return steps;
}

const Route kRectangle({{0, 0}, {20, 0}, {20, 10}, {0, 10}, {0, 0}}, 1.0);  // 60 m
const Route kStraight({{0, 0}, {40, 0}}, 1.25);

TEST(SessionScaleTest, RecoversTheExactScaleFromNoiselessOdometry) {
  const ModelFrame model;
  std::string error;
  const auto fit = FitScaleToOdometry(Cameras(kRectangle, model), Odometry(kRectangle), {}, &error);
  ASSERT_TRUE(fit) << error;
  EXPECT_NEAR(fit->metres_per_unit, 5.0, 1e-9);
  EXPECT_NEAR(fit->sigma, 0.0, 1e-9);
  EXPECT_EQ(fit->source, "wheel_odometry");
  EXPECT_GE(fit->windows_total, 54u);  // 60 m in odometry windows of 1 m (1.0 or 1.1 m at 0.1 m per frame)
  EXPECT_LE(fit->windows_total, 60u);
  EXPECT_EQ(fit->windows_used, fit->windows_total);
  EXPECT_EQ(fit->frames, 601u);
  EXPECT_EQ(fit->frames_outside_reference, 0u);
  EXPECT_NEAR(fit->inlier_spread, 0.0, 1e-9);
  for (const ScaleWindow& w : fit->windows) {
    EXPECT_TRUE(w.inlier);
    EXPECT_GE(w.reference_distance_m, 0.9);  // 1 m windows: chords through 0.5 m knots, corners cut alike
    EXPECT_LT(w.start_ns, w.end_ns);
  }
}

TEST(SessionScaleTest, RecoversTheExactScaleFromNoiselessSteps) {
  const ModelFrame model;
  std::string error;
  const auto fit = FitScaleToSteps(Cameras(kStraight, model), Steps(kStraight), {}, &error);
  ASSERT_TRUE(fit) << error;
  EXPECT_NEAR(fit->metres_per_unit, 5.0, 1e-9);
  EXPECT_EQ(fit->source, "pdr_steps");
  EXPECT_EQ(fit->windows_used, fit->windows_total);
  EXPECT_GE(fit->windows_total, 19u);
  // The first step's interval starts one period before its peak: frames before it are outside.
  EXPECT_EQ(fit->frames_outside_reference, 0u);
}

TEST(SessionScaleTest, ThePersonStandingBetweenWalksIsNoMotion) {
  // Walk 20 m, stand 30 s (SfM jitter only), walk 20 m: the pause adds no distance to either side.
  const ModelFrame model;
  const Route first({{0, 0}, {20, 0}}, 1.0);
  const Route second({{20, 0}, {40, 0}}, 1.0);
  std::vector<StampedCameraCentre> cameras;
  std::vector<odometry::PdrStep> steps = Steps(first);
  std::mt19937 rng(testing::kRandomSeed);
  std::normal_distribution<double> jitter(0.0, 0.002);  // model units: 1 cm
  for (double t = 0.0; t <= 70.0 + 1e-9; t += 0.1) {
    const Eigen::Vector2d p = t < 20.0 ? first.At(t) : t < 50.0 ? Eigen::Vector2d(20, 0) : second.At(t - 50.0);
    Eigen::Vector3d c = model.ToModel(Eigen::Vector3d(p.x(), p.y(), 1.2));
    if (t > 20.5 && t < 49.5) c += Eigen::Vector3d(jitter(rng), jitter(rng), jitter(rng));
    cameras.push_back({Stamp(t), c});
  }
  for (odometry::PdrStep s : Steps(second)) {
    s.event.stamp_ns += Stamp(50.0) - kEpochNs;
    if (s.event.prev_stamp_ns != 0) s.event.prev_stamp_ns += Stamp(50.0) - kEpochNs;
    steps.push_back(s);
  }
  std::string error;
  const auto fit = FitScaleToSteps(cameras, steps, {}, &error);
  ASSERT_TRUE(fit) << error;
  // No knot falls in the pause (the steps' distance does not grow), so its jitter never enters.
  EXPECT_NEAR(fit->metres_per_unit, 5.0, 1e-9);
  EXPECT_GE(fit->windows_total, 18u);
  EXPECT_LE(fit->windows_total, 20u);
  for (const ScaleWindow& w : fit->windows) EXPECT_LT(w.reference_distance_m, 2.2);
}

TEST(SessionScaleTest, AnOutlierWindowIsRejected) {
  // The wheels slip 0.6 m over 12-13 s (the odometry runs ahead of the robot), then the odometry
  // is right again: the windows over the slip read long, the others exactly 5 m per unit.
  const ModelFrame model;
  std::vector<core::OdometrySample> odometry = Odometry(kStraight);
  for (core::OdometrySample& o : odometry) {
    const double t = (o.stamp_ns - kEpochNs) * 1e-9;
    const double slip = 0.6 * std::clamp(t - 12.0, 0.0, 1.0);
    o.position_m += slip * (Eigen::Rotation2Dd(-0.4) * Eigen::Vector2d::UnitX());
  }
  std::string error;
  const auto fit = FitScaleToOdometry(Cameras(kStraight, model), odometry, {}, &error);
  ASSERT_TRUE(fit) << error;
  EXPECT_NEAR(fit->metres_per_unit, 5.0, 1e-9);
  ASSERT_LT(fit->windows_used, fit->windows_total);
  EXPECT_GE(fit->windows_used, fit->windows_total - 2);
  for (const ScaleWindow& w : fit->windows) {
    const bool over_slip = w.start_ns < Stamp(13.0) && w.end_ns > Stamp(12.0);
    EXPECT_EQ(w.inlier, !over_slip) << "window " << w.start_ns << "-" << w.end_ns << ": " << w.metres_per_unit;
  }
  // Without rejection the slip biases the fit.
  SessionScaleOptions keep_all;
  keep_all.outlier_sigmas = std::numeric_limits<double>::infinity();
  const auto biased = FitScaleToOdometry(Cameras(kStraight, model), odometry, keep_all, &error);
  ASSERT_TRUE(biased) << error;
  EXPECT_EQ(biased->windows_used, biased->windows_total);
  EXPECT_GT(biased->metres_per_unit, 5.0 * 1.01);
}

TEST(SessionScaleTest, UpInModelMeasuresHorizontalDistance) {
  // The camera's height swings by 0.4 m (a ramp up and down): 3D distance is longer than the
  // planar odometry's, the horizontal one is not.
  const ModelFrame model;
  std::vector<StampedCameraCentre> cameras;
  for (double t = 0.0; t <= kStraight.DurationS() + 1e-9; t += 0.1) {
    const Eigen::Vector2d p = kStraight.At(t);
    cameras.push_back({Stamp(t), model.ToModel(Eigen::Vector3d(p.x(), p.y(), 1.2 + 0.2 * std::sin(t)))});
  }
  std::string error;
  const auto three_d = FitScaleToOdometry(cameras, Odometry(kStraight), {}, &error);
  ASSERT_TRUE(three_d) << error;
  EXPECT_LT(three_d->metres_per_unit, 5.0 * 0.999);
  SessionScaleOptions horizontal;
  horizontal.up_in_model = 3.0 * model.up_in_model();  // any length
  const auto planar = FitScaleToOdometry(cameras, Odometry(kStraight), horizontal, &error);
  ASSERT_TRUE(planar) << error;
  EXPECT_NEAR(planar->metres_per_unit, 5.0, 1e-9);
}

TEST(SessionScaleTest, FramesOutsideTheOdometryAndGapsAreDroppedAndCounted) {
  const ModelFrame model;
  // Odometry only from 10 s on; no frame registered between 20.5 and 23.5 s (3.75 m), inside a
  // window (they close every 1.6 s from 10 s).
  std::vector<StampedCameraCentre> cameras;
  for (const StampedCameraCentre& c : Cameras(kStraight, model)) {
    const double t = (c.stamp_ns - kEpochNs) * 1e-9;
    if (t > 20.5 && t < 23.5) continue;
    cameras.push_back(c);
  }
  std::string error;
  const auto fit = FitScaleToOdometry(cameras, Odometry(kStraight, 10.0), {}, &error);
  ASSERT_TRUE(fit) << error;
  EXPECT_NEAR(fit->metres_per_unit, 5.0, 1e-9);
  EXPECT_EQ(fit->frames_outside_reference, 100u);  // 0.0 .. 9.9 s
  EXPECT_EQ(fit->windows_broken, 1u);
  for (const ScaleWindow& w : fit->windows) EXPECT_FALSE(w.start_ns < Stamp(23.5) && w.end_ns > Stamp(20.5));
}

// Odometry with the simulator's increment noise (2 % of each translation per axis) and SfM centres
// with 2 mm of jitter: over many sessions the truth lies within one sigma about 68 % of the time.
TEST(SessionScaleTest, SigmaCoversTheTruthAsOftenAsItSays) {
  const ModelFrame model;
  std::mt19937_64 rng(testing::kRandomSeed);
  std::normal_distribution<double> unit(0.0, 1.0);
  const int sessions = 300;
  int within_one = 0, within_two = 0;
  double mean_sigma = 0.0;
  for (int k = 0; k < sessions; ++k) {
    const std::vector<core::OdometrySample> truth = Odometry(kRectangle);
    std::vector<core::OdometrySample> odometry = truth;
    Eigen::Vector2d drift = Eigen::Vector2d::Zero();
    for (size_t i = 1; i < odometry.size(); ++i) {
      drift += Eigen::Vector2d(unit(rng), unit(rng)) * 0.02 * (truth[i].position_m - truth[i - 1].position_m).norm();
      odometry[i].position_m += drift;
    }
    std::vector<StampedCameraCentre> cameras = Cameras(kRectangle, model);
    for (StampedCameraCentre& c : cameras) c.centre_in_model += Eigen::Vector3d(unit(rng), unit(rng), unit(rng)) * 0.0004;
    std::string error;
    const auto fit = FitScaleToOdometry(cameras, odometry, {}, &error);
    ASSERT_TRUE(fit) << error;
    const double e = std::abs(fit->metres_per_unit - 5.0);
    within_one += e <= fit->sigma;
    within_two += e <= 2.0 * fit->sigma;
    mean_sigma += fit->sigma / sessions;
  }
  std::cout << "truth within 1 sigma in " << within_one << " and within 2 sigma in " << within_two << " of "
            << sessions << " sessions (mean sigma " << mean_sigma / 5.0 * 100.0 << " %)\n";
  EXPECT_GT(within_one, 0.58 * sessions);
  EXPECT_LT(within_one, 0.85 * sessions);
  EXPECT_GT(within_two, 0.90 * sessions);
}

TEST(SessionScaleTest, EveryBadInputIsAnError) {
  const ModelFrame model;
  const std::vector<StampedCameraCentre> cameras = Cameras(kStraight, model);
  const std::vector<core::OdometrySample> odometry = Odometry(kStraight);
  const std::vector<odometry::PdrStep> steps = Steps(kStraight);
  std::string error;
  auto expect_error = [&](const std::optional<SessionScale>& fit, const std::string& says) {
    EXPECT_FALSE(fit);
    EXPECT_NE(error.find(says), std::string::npos) << "error: '" << error << "', expected '" << says << "'";
  };

  expect_error(FitScaleToOdometry({cameras.front()}, odometry, {}, &error), "at least 2 registered frames");
  std::vector<StampedCameraCentre> bad = cameras;
  bad[7].centre_in_model.y() = std::nan("");
  expect_error(FitScaleToOdometry(bad, odometry, {}, &error), "not finite");
  bad = cameras;
  bad[3].centre_in_model.x() = std::numeric_limits<double>::infinity();
  expect_error(FitScaleToSteps(bad, steps, {}, &error), "not finite");
  bad = cameras;
  bad[5].stamp_ns = bad[9].stamp_ns;
  expect_error(FitScaleToOdometry(bad, odometry, {}, &error), "share the stamp");

  std::vector<core::OdometrySample> odom = odometry;
  std::swap(odom[40], odom[41]);
  expect_error(FitScaleToOdometry(cameras, odom, {}, &error), "time order");
  odom = odometry;
  odom[41].stamp_ns = odom[40].stamp_ns;
  expect_error(FitScaleToOdometry(cameras, odom, {}, &error), "duplicate stamps");
  odom = odometry;
  odom[12].position_m.x() = std::nan("");
  expect_error(FitScaleToOdometry(cameras, odom, {}, &error), "odometry sample 12: position is not finite");
  expect_error(FitScaleToOdometry(cameras, {odometry.front()}, {}, &error), "at least 2 odometry samples");

  // Frames on another clock: none in the odometry's span.
  bad = cameras;
  for (StampedCameraCentre& c : bad) c.stamp_ns -= 3'600'000'000'000;
  expect_error(FitScaleToOdometry(bad, odometry, {}, &error), "0 of 321 registered frames lie in the odometry's time span");

  // The robot stands still (odometry does not move): no window.
  odom = odometry;
  for (core::OdometrySample& o : odom) o.position_m = odometry.front().position_m;
  expect_error(FitScaleToOdometry(cameras, odom, {}, &error), "travelled 0 m");
  // The odometry moves, the cameras do not (SfM put every frame at one place).
  bad = cameras;
  for (StampedCameraCentre& c : bad) c.centre_in_model = cameras.front().centre_in_model;
  expect_error(FitScaleToOdometry(bad, odometry, {}, &error), "0 windows of 1 m with camera motion");
  // Too short a session: 4 m gives 3 odometry windows of 1 m (and 7 m 3 of the steps' 2 m).
  const Route short_walk({{0, 0}, {4, 0}}, 1.0);
  expect_error(FitScaleToOdometry(Cameras(short_walk, model), Odometry(short_walk), {}, &error),
               "3 windows of 1 m with camera motion (3 complete");
  const Route seven_metres({{0, 0}, {7, 0}}, 1.0);
  SessionScaleOptions two_metres;
  two_metres.odometry_window_length_m = 2.0;
  expect_error(FitScaleToOdometry(Cameras(seven_metres, model), Odometry(seven_metres), two_metres, &error),
               "3 windows of 2 m with camera motion (3 complete");

  std::vector<odometry::PdrStep> st = steps;
  std::swap(st[4], st[5]);
  expect_error(FitScaleToSteps(cameras, st, {}, &error), "step 5: stamp");
  st = steps;
  st[6].event.stamp_ns = st[5].event.stamp_ns;
  expect_error(FitScaleToSteps(cameras, st, {}, &error), "time order without duplicate stamps");
  st = steps;
  st[2].length_m = -0.1;
  expect_error(FitScaleToSteps(cameras, st, {}, &error), "step 2: length");
  st = steps;
  st[2].length_m = std::nan("");
  expect_error(FitScaleToSteps(cameras, st, {}, &error), "step 2: length");
  st = steps;
  st[0].event.frequency_hz = 0.0;
  expect_error(FitScaleToSteps(cameras, st, {}, &error), "frequency");
  expect_error(FitScaleToSteps(cameras, {}, {}, &error), "no steps");

  // Bad options are the caller's bug: they throw, naming the field.
  SessionScaleOptions options;
  options.knot_spacing_m = 3.0;
  EXPECT_FALSE(options.Check(&error));
  EXPECT_NE(error.find("knot_spacing_m"), std::string::npos);
  EXPECT_THROW(FitScaleToOdometry(cameras, odometry, options, &error), std::invalid_argument);
  options = {};
  options.up_in_model = Eigen::Vector3d::Zero();
  EXPECT_THROW(FitScaleToSteps(cameras, steps, options, &error), std::invalid_argument);
  options = {};
  options.min_windows = 2;
  EXPECT_FALSE(options.Check(&error));
  options = {};
  options.window_length_m = std::nan("");
  EXPECT_FALSE(options.Check(&error));
  EXPECT_TRUE(SessionScaleOptions{}.Check(&error)) << error;
}

// ---- SIMULATED sessions along real corridor camera paths ----

// ASSUMED metres per model unit of the corridor reconstruction (the demo's: the 500-frame
// reference spans 12.8 units, a 64 m walk); the simulated sensors measure this world.
constexpr double kTrueMetresPerUnit = 5.0;
// The demo robot's speed along the corridor (tests/testing/corridor_robot.h).
constexpr double kRobotSpeedMps = 0.8;
// The walker's least time between poses (CorridorWalk).
constexpr double kWalkerMinIntervalS = 0.001;

// The PDR as the demo's pdr component runs it: the step-length model and heading offset
// calibrated (odometry::CalibratePdr) on the three REAL ILC site1/F3 mapping walks its launch
// configs list (launch_configs/demo.yaml, wearable.yaml); nothing is fitted to the simulation.
const odometry::PdrOptions& IlcCalibratedPdr() {
  static const odometry::PdrOptions options = [] {
    std::vector<core::SensorTrace> walks;
    for (const char* name : {"5ddba02ac5b77e0006b179f8", "5dda74a19191710006b574de", "5dda749d9191710006b574dc"}) {
      core::SensorTrace trace;
      std::string error;
      const auto path = testing::SourceDir() / "data/sample/ilc/site1_F3_map" / (std::string(name) + ".txt.gz");
      if (!sensing::ReadIlcPathFile(path, &trace, &error)) throw std::runtime_error(error);
      walks.push_back(std::move(trace));
    }
    const odometry::PdrCalibration c = odometry::CalibratePdr(walks, odometry::PdrOptions{});
    if (!c.step_length_calibrated) throw std::runtime_error("step-length calibration on the ILC walks failed");
    return c.options;
  }();
  return options;
}

// A walker whose steps the calibrated model describes: at the simulator's cadence f, the walk
// speed is f * l(f), as simulate_test's MatchedWalkSpeed does for the default model.
double MatchedWalkSpeedMps() {
  const double f = simulation::SensorModel{}.step_frequency_hz;
  return f * IlcCalibratedPdr().step_length.LengthM(f);
}

struct SimulatedSession {
  std::vector<StampedCameraCentre> cameras;  // the trajectory's frames, model units, SIMULATED stamps
  core::SensorTrace trace;
  Eigen::Vector3d up_in_model = Eigen::Vector3d::UnitZ();
};

// The real cameras (model units) walked at `speed_mps` with kTrueMetresPerUnit, in the floor frame
// the simulator estimates from them. `min_interval_s`: the least time between two poses; the
// simulator's default (0.05 s, for a standing camera) slows a walker down wherever frames lie
// closer than speed * 0.05 s, and its steps keep their cadence, so each step is shorter than the
// model says: on the 500-frame reference, whose consecutive frames alternate near-duplicates and
// full steps (half its intervals are shorter than 6.75 cm), the walk takes 50.2 s instead of
// 47.6 s and the PDR reads 5.4 % long. The person therefore walks with a floor of 1 ms (constant
// speed); the robot keeps the default (its odometry measures whatever it drives).
std::optional<simulation::Trajectory> CorridorWalk(const std::string& which, double speed_mps, double min_interval_s,
                                                   std::string* error) {
  simulation::TrajectoryOptions options;
  options.metres_per_unit = kTrueMetresPerUnit;
  options.walk_speed_mps = speed_mps;
  options.min_interval_s = min_interval_s;
  if (which == "bundled") {
    const auto map = core::ReadMap(testing::SourceDir() / "data/sample/corridor_floor1/corridor_map.emloc", error);
    if (!map) return std::nullopt;
    return simulation::TrajectoryFromMap(*map, options, error);
  }
  return simulation::TrajectoryFromColmapModel(testing::SharedDataDir() / "corridor/floor1_reference/sparse", options,
                                               error);
}

SimulatedSession Simulate(const simulation::Trajectory& walk, simulation::DeviceKind kind, uint64_t seed,
                          const simulation::SensorModel& model) {
  SimulatedSession s;
  s.trace = simulation::SimulateTrace(walk, model, seed, kind);
  // The camera centres back in model units (the frame's inverse), at the trace's frame stamps.
  size_t image = 0;
  for (const simulation::TrajectoryPose& pose : walk.poses()) {
    if (pose.image_name.empty()) continue;
    s.cameras.push_back({s.trace.images.at(image++).stamp_ns, walk.frame().ToWorld(pose.position_m)});
  }
  // The simulator's floor is horizontal in its frame: distances in that plane are what its
  // odometry and steps measure.
  s.up_in_model = walk.frame().up_in_world();
  return s;
}

void Report(const char* what, uint64_t seed, const SessionScale& fit) {
  const double error_pct = (fit.metres_per_unit / kTrueMetresPerUnit - 1.0) * 100.0;
  std::printf("%-28s seed %llu: %.4f +- %.4f m/unit (true %.1f), error %+.2f %%, windows %zu/%zu, spread %.2f %%\n",
              what, static_cast<unsigned long long>(seed), fit.metres_per_unit, fit.sigma, kTrueMetresPerUnit,
              error_pct, fit.windows_used, fit.windows_total, fit.inlier_spread * 100.0);
}

void RunCorridorSessions(const std::string& which) {
  std::string error;
  const auto robot_walk = CorridorWalk(which, kRobotSpeedMps, simulation::TrajectoryOptions{}.min_interval_s, &error);
  ASSERT_TRUE(robot_walk) << error;
  const auto person_walk = CorridorWalk(which, MatchedWalkSpeedMps(), kWalkerMinIntervalS, &error);
  ASSERT_TRUE(person_walk) << error;
  std::printf("%s corridor: %zu frames, %.1f m at %.1f m/unit; PDR alpha %.3f m/Hz, b %.3f m (ILC site1/F3), "
              "walker %.2f m/s\n",
              which.c_str(), robot_walk->poses().size(), robot_walk->LengthM(), kTrueMetresPerUnit,
              IlcCalibratedPdr().step_length.alpha_m_per_hz, IlcCalibratedPdr().step_length.b_m, MatchedWalkSpeedMps());
  simulation::SensorModel robot_model;
  robot_model.odometry_scale_error = 0.01;  // the wheel radius 1 % off, on top of the noise
  for (uint64_t seed = 1; seed <= 3; ++seed) {
    SessionScaleOptions options;
    const SimulatedSession robot = Simulate(*robot_walk, simulation::DeviceKind::kRobot, seed, robot_model);
    options.up_in_model = robot.up_in_model;
    const auto odometry_fit = FitScaleToOdometry(robot.cameras, robot.trace.odometry, options, &error);
    ASSERT_TRUE(odometry_fit) << error;
    Report("robot (odometry, +1 % wheel)", seed, *odometry_fit);
    EXPECT_LE(std::abs(odometry_fit->metres_per_unit / kTrueMetresPerUnit - 1.0), 0.03) << "seed " << seed;

    const SimulatedSession person = Simulate(*person_walk, simulation::DeviceKind::kPerson, seed, {});
    options.up_in_model = person.up_in_model;
    const std::vector<odometry::PdrStep> steps = odometry::RunPdr(person.trace, IlcCalibratedPdr());
    const auto steps_fit = FitScaleToSteps(person.cameras, steps, options, &error);
    ASSERT_TRUE(steps_fit) << error << " (" << steps.size() << " steps)";
    Report("walking (PDR steps)", seed, *steps_fit);
    EXPECT_LE(std::abs(steps_fit->metres_per_unit / kTrueMetresPerUnit - 1.0), 0.05) << "seed " << seed;
  }
  // Not asserted, to show what the fit cannot see: sensor_sim's default person (1.2 m/s at
  // 1.92 Hz: 0.625 m steps) is a walker the ILC model (0.70 m at 1.92 Hz) does not describe, and
  // that bias goes into the scale whole.
  const auto default_walk = CorridorWalk(which, simulation::TrajectoryOptions{}.walk_speed_mps, kWalkerMinIntervalS, &error);
  ASSERT_TRUE(default_walk) << error;
  const SimulatedSession person = Simulate(*default_walk, simulation::DeviceKind::kPerson, 1, {});
  SessionScaleOptions options;
  options.up_in_model = person.up_in_model;
  const auto fit = FitScaleToSteps(person.cameras, odometry::RunPdr(person.trace, IlcCalibratedPdr()), options, &error);
  ASSERT_TRUE(fit) << error;
  Report("walking at 1.2 m/s (info)", 1, *fit);
}

TEST(SessionScaleCorridorTest, BundledCorridorMapCameras) { RunCorridorSessions("bundled"); }

TEST(SessionScaleCorridorTest, SharedCorridorReferenceCameras) {
  EMLOC_REQUIRE_SHARED_DATA("corridor/floor1_reference/sparse");
  RunCorridorSessions("shared floor1_reference");
}

}  // namespace
}  // namespace emloc::mapping
