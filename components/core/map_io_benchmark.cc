// Map file throughput (Google Benchmark; speed is reported, never asserted). On synthetic maps:
// WriteMap and ReadMap through memory streams (serialisation + CRC + validation, no disk), and
// lazy node shard loads from a file (disk cache warm).
//   build/bin/emloc_map_io_benchmark --benchmark_counters_tabular=true

#include <benchmark/benchmark.h>

#include <sstream>

#include "emloc/core/map_io.h"
#include "emloc/core/synthetic_map.h"

namespace emloc::core {
namespace {

SyntheticMapOptions Options(int64_t num_points) {
  SyntheticMapOptions options;
  options.num_nodes = 200;
  options.num_points = static_cast<uint32_t>(num_points);
  options.max_visible_points_per_node = 2000;
  return options;
}

void BM_WriteMap(benchmark::State& state) {
  const Map map = MakeSyntheticMap(Options(state.range(0)));
  MapWriteOptions options;
  size_t bytes = 0;
  for (auto _ : state) {
    std::ostringstream out;
    std::string error;
    if (!WriteMap(map, out, &error, options)) state.SkipWithError(error.c_str());
    bytes = out.tellp();
    benchmark::DoNotOptimize(bytes);
  }
  state.SetBytesProcessed(static_cast<int64_t>(bytes) * state.iterations());
}
BENCHMARK(BM_WriteMap)->Arg(100000)->Arg(1000000)->Unit(benchmark::kMillisecond);

void BM_ReadMap(benchmark::State& state) {
  const Map map = MakeSyntheticMap(Options(state.range(0)));
  std::ostringstream out;
  std::string error;
  WriteMap(map, out, &error);
  const std::string bytes = out.str();
  for (auto _ : state) {
    std::istringstream in(bytes);
    const std::optional<Map> read = ReadMap(in, &error);
    if (!read) state.SkipWithError(error.c_str());
    benchmark::DoNotOptimize(read);
  }
  state.SetBytesProcessed(static_cast<int64_t>(bytes.size()) * state.iterations());
}
BENCHMARK(BM_ReadMap)->Arg(100000)->Arg(1000000)->Unit(benchmark::kMillisecond);

void BM_LoadNodeShard(benchmark::State& state) {
  const std::filesystem::path path =
      std::filesystem::temp_directory_path() / "emloc_map_io_benchmark.emloc";
  std::string error;
  const SyntheticMapOptions options = Options(state.range(0));
  if (!WriteSyntheticMap(options, path, &error)) {
    state.SkipWithError(error.c_str());
    return;
  }
  MapReader reader;
  if (!reader.Open(path, &error)) state.SkipWithError(error.c_str());
  uint32_t node = 0;
  size_t points = 0;
  for (auto _ : state) {
    const std::optional<NodeShard> shard = reader.LoadNodeShard(node, &error);
    if (!shard) state.SkipWithError(error.c_str());
    points += shard ? shard->points.size() : 0;
    node = (node + 37) % options.num_nodes;
  }
  state.counters["points_per_shard"] =
      static_cast<double>(points) / static_cast<double>(state.iterations());
  std::filesystem::remove(path);
}
BENCHMARK(BM_LoadNodeShard)->Arg(1000000)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace emloc::core

BENCHMARK_MAIN();
