// One EM-LOC filter update (issue 5: <= 2 ms): 2,000 particles on a 10,000-node graph (a SIMULATED
// 100 x 100 m lattice, synthetic_floor.h, 1,000 simulated APs of which ~60 are heard per node like
// ILC site1/F3 nodes, magnetic segments of 21 samples). "Update" = one PDR step (Predict, with
// hand-over and resampling checks) + one side-channel observation (Update: WiFi + magnetic
// likelihoods of the particles' nodes, resampling, the recovery check that scores the scan against
// all 10,000 nodes). BM_FilterUpdate re-spreads the particles uniformly before each timed update
// (worst case: ~2,000 distinct nodes), BM_FilterUpdateConverged within 10 m of one place; both
// outside the timing.
// Run: build/bin/emloc_localizer_benchmark --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <algorithm>
#include <random>

#include <benchmark/benchmark.h>

#include "emloc/localizer/localizer.h"
#include "emloc/localizer/online_localizer.h"
#include "emloc/localizer/synthetic_floor.h"

namespace emloc::localizer {
namespace {

struct Fixture {
  SyntheticFloor floor;
  LocalizerMap map;
  SideChannelObservation observation;
  static Fixture Make() {
    SyntheticFloorOptions o;
    o.grid_rows = 100;
    o.grid_cols = 100;
    o.num_aps = 1000;
    o.detect_dbm = -67.0;
    SyntheticFloor floor = MakeSyntheticFloor(o);
    std::mt19937 rng(20261213);
    std::normal_distribution<float> mag(0.0f, 3.0f);
    std::vector<sidechannel::WifiFingerprint> wifi;
    std::vector<std::vector<float>> magnetic;
    for (const auto& p : floor.node_positions_m) {
      wifi.push_back(floor.Observe(p, nullptr));
      std::vector<float> seg(21);
      for (float& v : seg) v = mag(rng);
      magnetic.push_back(seg);
    }
    LocalizerMap map(floor.node_positions_m, floor.edges, std::move(wifi), std::move(magnetic));
    SideChannelObservation obs;
    obs.wifi = floor.Observe({50.0, 50.0}, &rng);
    obs.magnetic.resize(21);
    for (float& v : obs.magnetic) v = mag(rng);
    return {std::move(floor), std::move(map), std::move(obs)};
  }
};

void BM_FilterUpdate(benchmark::State& state) {
  static const Fixture f = Fixture::Make();
  LocalizerOptions o;
  o.num_particles = 2000;
  o.recovery.enabled = state.range(0) != 0;
  Localizer filter(f.map, o);
  odometry::MotionIncrement step;
  step.delta_position_m = {0.7, 0.0};
  step.delta_heading_rad = 0.02;
  step.covariance = Eigen::Vector3d(0.02, 0.01, 0.01).asDiagonal();
  size_t heard = f.observation.wifi->aps.size();
  for (auto _ : state) {
    state.PauseTiming();
    filter.InitUniform();
    state.ResumeTiming();
    if (state.range(1) & 1) filter.Predict(step);
    if (state.range(1) & 2) filter.Update(f.observation);
    benchmark::DoNotOptimize(filter.particles().data());
  }
  state.counters["nodes"] = static_cast<double>(f.map.NumNodes());
  state.counters["particles"] = o.num_particles;
  state.counters["query_aps"] = static_cast<double>(heard);
}
// Args: recovery check on/off; parts timed (1 predict, 2 side-channel update, 3 both).
BENCHMARK(BM_FilterUpdate)->Args({1, 3})->Args({0, 3})->Args({0, 1})->Args({0, 2})
    ->ArgNames({"recovery", "parts"})->Unit(benchmark::kMillisecond);

// The same update once the filter has converged: particles start within 10 m of the scan's place
// (~300 nodes occupied), as on ILC paths after the first scans.
void BM_FilterUpdateConverged(benchmark::State& state) {
  static const Fixture f = Fixture::Make();
  LocalizerOptions o;
  o.num_particles = 2000;
  o.recovery.enabled = state.range(0) != 0;
  Localizer filter(f.map, o);
  std::vector<double> prior(f.map.NumNodes(), 0.0);
  for (uint32_t i = 0; i < f.map.NumNodes(); ++i) prior[i] = (f.map.Position(i) - Eigen::Vector2d(50, 50)).norm() < 10.0;
  odometry::MotionIncrement step;
  step.delta_position_m = {0.7, 0.0};
  step.delta_heading_rad = 0.02;
  step.covariance = Eigen::Vector3d(0.02, 0.01, 0.01).asDiagonal();
  for (auto _ : state) {
    state.PauseTiming();
    filter.InitFromPrior(prior);
    state.ResumeTiming();
    filter.Predict(step);
    filter.Update(f.observation);
    benchmark::DoNotOptimize(filter.particles().data());
  }
}
BENCHMARK(BM_FilterUpdateConverged)->Arg(1)->Arg(0)->ArgName("recovery")->Unit(benchmark::kMillisecond);

void BM_Estimate(benchmark::State& state) {
  static const Fixture f = Fixture::Make();
  LocalizerOptions o;
  o.num_particles = 2000;
  Localizer filter(f.map, o);
  for (auto _ : state) benchmark::DoNotOptimize(filter.Estimate(10));
}
BENCHMARK(BM_Estimate)->Unit(benchmark::kMillisecond);

// What the localizer component reads after each input (localizer_component.cc): the pose
// (Estimate(1)), the belief (Estimate(k)), the proposal (Propose(k)) and the status (twice
// Estimate(1)), k = 10, of a filter started from one scan and moved by one step per iteration
// (~100 occupied nodes). Arg 0: straight from the filter (5 estimates); arg 1: through
// OnlineLocalizer, whose estimate is computed once per filter revision.
void BM_ReadoutPerInput(benchmark::State& state) {
  static const Fixture f = Fixture::Make();
  OnlineLocalizerOptions o;
  o.filter.num_particles = 2000;
  o.filter.tau_eff = 0.0;  // always propose: the worst case
  o.use_magnetic = false;
  OnlineLocalizer online(f.map, o);
  core::WifiScan scan;
  scan.stamp_ns = 1'000'000'000;
  for (const auto& ap : f.observation.wifi->aps) {
    core::WifiObservation obs;
    obs.bssid = ap.bssid;
    obs.rssi_dbm = ap.mean_dbm;
    obs.last_seen_ns = scan.stamp_ns;
    scan.observations.push_back(obs);
  }
  std::string why;
  odometry::MotionIncrement step;
  step.stamp_ns = 2'000'000'000;
  step.prev_stamp_ns = 1'500'000'000;
  step.delta_position_m = {0.7, 0.0};
  step.covariance = Eigen::Vector3d(0.02, 0.01, 0.01).asDiagonal();
  if (!online.AddWifiScan(scan, &why) || !online.AddMotion(step, &why) || !online.started()) {
    state.SkipWithError(("the filter did not start: " + why).c_str());
    return;
  }
  const bool cached = state.range(0) != 0;
  const Localizer& filter = online.filter();
  for (auto _ : state) {
    state.PauseTiming();
    step.stamp_ns += 500'000'000;
    step.prev_stamp_ns += 500'000'000;
    online.AddMotion(step, &why);  // a new filter revision: the cache must recompute
    state.ResumeTiming();
    if (cached) {
      benchmark::DoNotOptimize(online.Estimate(1));
      benchmark::DoNotOptimize(online.Estimate(10));
      benchmark::DoNotOptimize(online.Propose(10));
      benchmark::DoNotOptimize(online.Status(step.stamp_ns));
      benchmark::DoNotOptimize(online.Estimate(1));
    } else {
      benchmark::DoNotOptimize(filter.Estimate(1));
      benchmark::DoNotOptimize(filter.Estimate(10));
      benchmark::DoNotOptimize(filter.Propose(10));
      benchmark::DoNotOptimize(filter.Estimate(1));
      benchmark::DoNotOptimize(filter.Estimate(1));
    }
  }
  state.counters["occupied_nodes"] = [&] {
    std::vector<uint32_t> nodes;
    for (const auto& p : filter.particles()) nodes.push_back(p.node);
    std::sort(nodes.begin(), nodes.end());
    return static_cast<double>(std::unique(nodes.begin(), nodes.end()) - nodes.begin());
  }();
}
BENCHMARK(BM_ReadoutPerInput)->Arg(0)->Arg(1)->ArgName("cached")->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace emloc::localizer

BENCHMARK_MAIN();
