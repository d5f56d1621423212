// `emloc_map simulate-sidechannels`: a map with arbitrary units gets simulated fingerprints with
// an explicit scale, the provenance says so, and bad arguments fail with one line.

#include <cmath>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "emloc/core/map_io.h"
#include "emloc/simulation/test_maps.h"
#include "tools/map/map_cli.h"
#include "tests/testing/test_env.h"

namespace emloc::simulation {
namespace {

namespace fs = std::filesystem;

struct Result {
  int code;
  std::string out, err;
};

Result RunCli(std::vector<std::string> args) {
  args.insert(args.begin(), "emloc_map");
  std::vector<const char*> argv;
  for (const std::string& a : args) argv.push_back(a.c_str());
  std::ostringstream out, err;
  const int code = mapping::RunMapCli(static_cast<int>(argv.size()), argv.data(), out, err);
  return {code, out.str(), err.str()};
}

// 30 cameras 0.2 units apart along world +X, looking along the walk.
core::Map SfmMap() { return testing_maps::StraightWalkMap(30, 0.2, "unknown"); }

TEST(SimulateSidechannelsCliTest, AttachesSimulatedFingerprintsWithAGivenScale) {
  testing::TempDir dir;
  const fs::path in = dir.path() / "in.emap", out = dir.path() / "out.emap";
  std::string error;
  ASSERT_TRUE(core::WriteMap(SfmMap(), in, &error)) << error;
  // Arbitrary units without a scale: a runtime error naming the missing option.
  Result r = RunCli({"simulate-sidechannels", "--map", in.string(), "--out", out.string()});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("metres_per_unit is required"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));

  r = RunCli({"simulate-sidechannels", "--map", in.string(), "--out", out.string(), "--metres-per-unit", "5",
              "--seed", "9"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("SIMULATED side channels on 30 nodes"), std::string::npos) << r.out;
  EXPECT_NE(r.err.find("assumed 5 metres per map unit"), std::string::npos) << r.err;
  const std::optional<core::Map> map = core::ReadMap(out, &error);
  ASSERT_TRUE(map) << error;
  ASSERT_EQ(map->fingerprints.size(), 30u);
  EXPECT_FALSE(map->fingerprints[0].wifi.empty());
  // 30 m walked: nodes after the first few metres have a magnetic sequence, spacing in map units.
  EXPECT_FALSE(map->fingerprints[29].magnetic.magnitudes_ut.empty());
  EXPECT_NEAR(map->fingerprints[29].magnetic.sample_spacing, 0.5 / 5.0, 1e-9);
  ASSERT_FALSE(map->metadata.provenance.source_traces.empty());
  EXPECT_NE(map->metadata.provenance.source_traces.back().find("SIMULATED"), std::string::npos);
  EXPECT_NE(map->metadata.provenance.source_traces.back().find("seed 9"), std::string::npos);

  // Same seed, same fingerprints; another seed, others.
  const fs::path again = dir.path() / "again.emap", other = dir.path() / "other.emap";
  ASSERT_EQ(RunCli({"simulate-sidechannels", "--map", in.string(), "--out", again.string(), "--metres-per-unit", "5",
                    "--seed", "9"}).code, 0);
  ASSERT_EQ(RunCli({"simulate-sidechannels", "--map", in.string(), "--out", other.string(), "--metres-per-unit", "5",
                    "--seed", "10"}).code, 0);
  EXPECT_EQ(core::ReadMap(again, &error)->fingerprints, map->fingerprints);
  EXPECT_NE(core::ReadMap(other, &error)->fingerprints, map->fingerprints);
}

TEST(SimulateSidechannelsCliTest, HelpAndUsageErrors) {
  Result r = RunCli({"simulate-sidechannels", "--help"});
  EXPECT_EQ(r.code, 0);
  EXPECT_NE(r.out.find("SIMULATED"), std::string::npos);
  EXPECT_NE(RunCli({"--help"}).out.find("simulate-sidechannels"), std::string::npos);
  r = RunCli({"simulate-sidechannels", "--map", "a.emap"});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--out is required"), std::string::npos) << r.err;
  r = RunCli({"simulate-sidechannels", "--map", "a", "--out", "b", "--metres-per-unit", "0"});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--metres-per-unit: must be a number > 0"), std::string::npos) << r.err;
  r = RunCli({"simulate-sidechannels", "--map", "a", "--out", "b", "--metres-per-unit", "nan"});
  EXPECT_EQ(r.code, 2);
  r = RunCli({"simulate-sidechannels", "--map", "a", "--out", "b", "--seed", "-3"});
  EXPECT_EQ(r.code, 2);
  r = RunCli({"simulate-sidechannels", "--map", "a", "--out", "a"});
  EXPECT_EQ(r.code, 2);
  r = RunCli({"simulate-sidechannels", "--map", "/nonexistent.emap", "--out", "b"});
  EXPECT_EQ(r.code, 1);
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
}

}  // namespace
}  // namespace emloc::simulation
