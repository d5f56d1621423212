// emloc_eval simcal: usage errors, and the calibration on real ILC site1/F3 paths against the
// values documented in components/simulation/README.md (the SensorModel defaults).

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "tools/eval/eval_cli.h"
#include "emloc/simulation/sensor_model.h"
#include "tests/testing/test_env.h"

namespace emloc::eval {
namespace {

namespace fs = std::filesystem;

int RunSimcal(const std::vector<std::string>& args, std::string* out, std::string* err) {
  return RunEvalCommand("simcal", args, out, err);
}

TEST(EvalSimcalTest, HelpAndUsageErrors) {
  std::string out, err;
  EXPECT_EQ(RunSimcal({"--help"}, &out, &err), 0);
  EXPECT_NE(out.find("Usage: emloc_eval simcal"), std::string::npos) << out;
  EXPECT_NE(out.find("--max-paths"), std::string::npos) << out;
  EXPECT_EQ(RunSimcal({"--json", "x.json"}, &out, &err), 2);
  EXPECT_NE(err.find("--floor is required"), std::string::npos) << err;
  EXPECT_EQ(RunSimcal({"--floor", "x"}, &out, &err), 2);
  EXPECT_NE(err.find("--json is required"), std::string::npos) << err;
  EXPECT_EQ(RunSimcal({"--floor", "x", "--json", "y", "--max-paths", "0"}, &out, &err), 2);
  EXPECT_NE(err.find("--max-paths: must be a number > 0, got '0'"), std::string::npos) << err;
  EXPECT_EQ(RunSimcal({"--floor", "x", "--json", "y", "--bogus"}, &out, &err), 2);
  EXPECT_NE(err.find("--bogus"), std::string::npos) << err;
}

TEST(EvalSimcalTest, MissingFloorIsARuntimeError) {
  emloc::testing::TempDir tmp;
  std::string out, err;
  EXPECT_EQ(RunSimcal({"--floor", (tmp.path() / "absent").string(), "--json", (tmp.path() / "o.json").string()},
                      &out, &err),
            1);
  EXPECT_NE(err.find("emloc_eval: error: simcal:"), std::string::npos) << err;
  EXPECT_FALSE(fs::exists(tmp.path() / "o.json"));
}

// The whole floor (97 paths, a few seconds): every value the documented SensorModel default
// (components/simulation/README.md), within rounding.
TEST(EvalSimcalTest, RealFloorMatchesTheDocumentedValues) {
  EMLOC_REQUIRE_SHARED_DATA("ilc/site1/F3/path_data_files");
  emloc::testing::TempDir tmp;
  const fs::path json_path = tmp.path() / "simcal.json";
  std::string out, err;
  ASSERT_EQ(RunSimcal({"--floor", (emloc::testing::SharedDataDir() / "ilc/site1/F3").string(), "--json",
                       json_path.string()},
                      &out, &err),
            0)
      << err;
  std::ifstream file(json_path);
  std::stringstream written;
  written << file.rdbuf();
  EXPECT_EQ(written.str(), out);
  const simulation::SensorModel documented;
  EXPECT_NE(out.find("\"data\": \"real (ILC)\""), std::string::npos);
  EXPECT_EQ(testing::JsonNumber(out, "paths"), 97.0);
  auto near = [&](const char* key, double expected, double relative) {
    EXPECT_NEAR(testing::JsonNumber(out, key), expected, relative * std::abs(expected)) << key;
  };
  near("scan_interval_s_median", documented.scan_interval_s, 0.02);
  near("scan_noise_sigma_db", documented.scan_noise_sigma_db, 0.02);
  near("path_loss_exponent", documented.path_loss_exponent, 0.02);
  near("shadowing_sigma_db", documented.shadowing_sigma_db, 0.02);
  near("tx_power_dbm_median", documented.tx_power_dbm, 0.02);
  near("tx_power_sigma_db", documented.tx_power_sigma_db, 0.02);
  near("max_range_m", documented.max_range_m, 0.02);
  near("ap_density_per_100m2", documented.ap_density_per_100m2, 0.02);
  near("magnetic_mean_ut", documented.magnetic_mean_ut, 0.02);
  near("magnetic_std_ut", documented.magnetic_std_ut, 0.02);
  near("magnetic_correlation_m", documented.magnetic_correlation_m, 0.02);
  near("step_frequency_hz_median", documented.step_frequency_hz, 0.02);
  EXPECT_EQ(testing::JsonNumber(out, "max_aps_per_scan"), documented.max_aps_per_scan);
  EXPECT_EQ(testing::JsonNumber(out, "aps_per_scan_median"), 142.0);
}

}  // namespace
}  // namespace emloc::eval
