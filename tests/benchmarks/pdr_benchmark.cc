// PDR cost per IMU sample (step detection + heading + step increments), on a
// synthetic 50 Hz walk (simulated data). Speed is reported, never asserted.
//   build/bin/emloc_pdr_benchmark

#include <benchmark/benchmark.h>

#include "emloc/odometry/pdr.h"
#include "emloc/odometry/synthetic_walk.h"

namespace {

using emloc::odometry::MakeSyntheticWalk;
using emloc::odometry::Pdr;
using emloc::odometry::PdrOptions;
using emloc::odometry::SyntheticWalkOptions;

void BM_PdrPerImuSample(benchmark::State& state) {
  SyntheticWalkOptions walk;
  walk.duration_s = 60.0;
  walk.with_rotation_vector = state.range(0) != 0;
  const auto trace = MakeSyntheticWalk(walk);
  int64_t steps = 0;
  for (auto _ : state) {
    Pdr pdr{PdrOptions{}};
    for (size_t i = 0; i < trace.imu.size(); ++i) {
      pdr.AddMagnetic(trace.magnetic[i]);
      if (auto s = pdr.AddImu(trace.imu[i])) {
        ++steps;
        benchmark::DoNotOptimize(s->increment.covariance);
      }
    }
  }
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(trace.imu.size()));
  state.counters["steps_per_walk"] = static_cast<double>(steps) / state.iterations();
}
// Arg 1: heading from the rotation vector; 0: gyro + magnetometer filter.
BENCHMARK(BM_PdrPerImuSample)->Arg(1)->Arg(0);

}  // namespace

BENCHMARK_MAIN();
