#pragma once

// Test environment shared by every gtest executable: where the shared real data
// sets live, where the project sources and the built binaries are, and a fixed
// random seed (set by the shared test main, as COLMAP's util/gtest_main.cc does).

#include <cstdint>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>

namespace emloc::testing {

// The seed every test should use for its random generators.
constexpr uint32_t kRandomSeed = 20261213;

// How many times slower this test build runs EM-LOC's code than the default build: 3 under
// TSan (one match request took 1.5-2.2 s against about 0.3 s), 2 under ASan, 1 otherwise. Tests
// that race the wall clock slow their inputs down by it, never their checks.
#if defined(__SANITIZE_THREAD__)
constexpr double kSanitizerSlowdown = 3.0;
#elif defined(__SANITIZE_ADDRESS__)
constexpr double kSanitizerSlowdown = 2.0;
#else
constexpr double kSanitizerSlowdown = 1.0;
#endif

// ../shared/data (or $EMLOC_SHARED_DATA); empty path when it is absent.
std::filesystem::path SharedDataDir();

// The project's source root ($EMLOC_SOURCE_DIR, set by ctest).
std::filesystem::path SourceDir();

// build/bin ($EMLOC_BIN_DIR, set by ctest).
std::filesystem::path BinDir();

// The whole file as bytes; empty when it cannot be read.
std::string ReadFile(const std::filesystem::path& path);

// The number after the first `"key":` in a JSON text; NaN when absent or not a number (null).
double JsonNumber(const std::string& json, const std::string& key);

// Writes the demo's robot map to `out`: the bundled corridor map
// (data/sample/corridor_floor1/corridor_map.emloc) with SIMULATED fingerprints, seed 7, ASSUMED
// 5 m per map unit (`emloc_map simulate-sidechannels`, as launch_configs/demo.yaml's map is made).
// Returns the command's exit code and output (for the failure message).
struct CommandResult;
CommandResult WriteDemoRobotMap(const std::filesystem::path& out);
// Writes the demo's phone map to `out`: the radio map of the bundled eight real mapping walks
// (data/sample/ilc/site1_F3_map, `emloc_map radio`, as scripts/demo.sh makes it for demo.yaml and
// wearable.yaml).
CommandResult WriteDemoPhoneMap(const std::filesystem::path& out);

// A TCP connection to 127.0.0.1:port (blocking socket), or -1.
int ConnectLoopback(int port);

// A fresh, empty temporary directory unique to the running test; removed when
// the returned object goes out of scope.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

}  // namespace emloc::testing

// Skips the current test, naming the reason, when the shared data set (or the
// given sub-path of it) is absent, as on a user's fresh clone.
#define EMLOC_REQUIRE_SHARED_DATA(subpath)                                        \
  do {                                                                            \
    const auto emloc_dir__ = ::emloc::testing::SharedDataDir();                   \
    if (emloc_dir__.empty() ||                                                    \
        !std::filesystem::exists(emloc_dir__ / (subpath))) {                      \
      GTEST_SKIP() << "shared data set absent: ../shared/data/" << (subpath)      \
                   << " (tests on real data run where ../shared/data exists)";    \
    }                                                                             \
  } while (0)
