// A map larger than 2 GiB (label `slow`): many point blocks, ~17 M points, streamed through
// MapWriter, then opened lazily to fetch one node shard. Prints write/read throughput.

#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <iostream>

#include "emloc/core/map_io.h"
#include "emloc/core/synthetic_map.h"
#include "tests/testing/test_env.h"

namespace emloc::core {
namespace {
namespace fs = std::filesystem;

double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

TEST(MapIoLarge, MapLargerThanTwoGibibytesLoadsOneShardLazily) {
  SyntheticMapOptions options;
  options.num_nodes = 64;
  options.num_points = 16900000;  // ~258 point blocks of 65536
  options.num_traces = 2;
  options.max_visible_points_per_node = 2000;
  options.with_rgb = false;
  testing::TempDir dir;
  const fs::path path = dir.path() / "large.emloc";
  // The file is ~2.7 GB: on a nearly full disk the test says so instead of failing.
  std::error_code space_error;
  const fs::space_info space = fs::space(dir.path(), space_error);
  if (!space_error && space.available < (uintmax_t{4} << 30)) {
    GTEST_SKIP() << "needs 4 GiB free in " << dir.path() << ", has " << (space.available >> 20) << " MiB";
  }

  std::string error;
  const auto write_start = std::chrono::steady_clock::now();
  ASSERT_TRUE(WriteSyntheticMap(options, path, &error)) << error;
  const double write_seconds = SecondsSince(write_start);
  const uintmax_t bytes = fs::file_size(path);
  EXPECT_GT(bytes, uintmax_t{1} << 31);  // beyond any 32-bit offset or protobuf message

  const auto open_start = std::chrono::steady_clock::now();
  MapReader reader;
  ASSERT_TRUE(reader.Open(path, &error)) << error;
  const double open_seconds = SecondsSince(open_start);
  const MapSummary summary = reader.Summary();
  EXPECT_EQ(summary.num_nodes, 64u);
  EXPECT_EQ(summary.num_points, 16900000u);
  EXPECT_EQ(summary.num_edges, 63u);
  EXPECT_EQ(summary.num_traces, 2u);
  EXPECT_EQ(summary.num_bytes, bytes);

  // The last node's points live in the last blocks, past the 2 GiB mark.
  const auto shard_start = std::chrono::steady_clock::now();
  const std::optional<NodeShard> shard = reader.LoadNodeShard(63, &error);
  const double shard_seconds = SecondsSince(shard_start);
  ASSERT_TRUE(shard.has_value()) << error;
  ASSERT_FALSE(shard->points.empty());
  EXPECT_GT(shard->points.front().point_id, 16000000u);
  for (size_t i = 0; i < shard->points.size(); i += 97) {
    EXPECT_TRUE(shard->points[i] == MakeSyntheticPoint(options, shard->node.visible_point_ids[i]));
  }

  // Throughput of a sequential pass over every point block (CRC + parse), for the report.
  const auto scan_start = std::chrono::steady_clock::now();
  std::vector<uint32_t> block_firsts;
  for (uint32_t id = 0; id < options.num_points; id += kMaxPointsPerBlock)
    block_firsts.push_back(id);
  const auto firsts = reader.LoadPoints(block_firsts, &error);
  const double scan_seconds = SecondsSince(scan_start);
  ASSERT_TRUE(firsts.has_value()) << error;
  EXPECT_TRUE(firsts->back() == MakeSyntheticPoint(options, block_firsts.back()));

  const double mb = static_cast<double>(bytes) / 1e6;
  std::printf(
      "[ large map ] %.1f MB, %u points: write %.1f s (%.0f MB/s incl. generation and "
      "fsync), open %.3f s, one shard (%zu points) %.3f s, all blocks CRC+parse %.1f s "
      "(%.0f MB/s)\n",
      mb, options.num_points, write_seconds, mb / write_seconds, open_seconds, shard->points.size(),
      shard_seconds, scan_seconds, mb / scan_seconds);
  fs::remove(path);
  EXPECT_FALSE(fs::exists(path));
}

}  // namespace
}  // namespace emloc::core
