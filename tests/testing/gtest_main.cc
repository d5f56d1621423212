// The shared test main: fixes the random seed and reports where the data is.

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cmath>
#include <random>

#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc::testing {
namespace fs = std::filesystem;

fs::path SharedDataDir() {
  if (const char* env = std::getenv("EMLOC_SHARED_DATA"); env != nullptr && *env != '\0') {
    std::error_code ec;
    if (fs::is_directory(env, ec)) return fs::canonical(env, ec);
    return {};
  }
  std::error_code ec;
  const fs::path guess = SourceDir() / ".." / "shared" / "data";
  if (fs::is_directory(guess, ec)) return fs::canonical(guess, ec);
  return {};
}

double JsonNumber(const std::string& json, const std::string& key) {
  const std::string needle = "\"" + key + "\":";
  const size_t at = json.find(needle);
  if (at == std::string::npos) return std::nan("");
  const char* begin = json.c_str() + at + needle.size();
  char* end = nullptr;
  const double v = std::strtod(begin, &end);  // skips leading white space
  return end == begin ? std::nan("") : v;
}

fs::path SourceDir() {
  if (const char* env = std::getenv("EMLOC_SOURCE_DIR"); env != nullptr && *env != '\0') {
    return env;
  }
  return fs::current_path();
}

fs::path BinDir() {
  if (const char* env = std::getenv("EMLOC_BIN_DIR"); env != nullptr && *env != '\0') {
    return env;
  }
  return SourceDir() / "build" / "bin";
}

CommandResult WriteDemoRobotMap(const fs::path& out) {
  return RunCommand((BinDir() / "emloc_map").string() + " simulate-sidechannels --map " +
                    (SourceDir() / "data/sample/corridor_floor1/corridor_map.emloc").string() + " --out " +
                    out.string() + " --metres-per-unit 5 --seed 7");
}

CommandResult WriteDemoPhoneMap(const fs::path& out) {
  return RunCommand((BinDir() / "emloc_map").string() + " radio --floor " +
                    (SourceDir() / "data/sample/ilc/site1_F3_map").string() + " --out " + out.string() + " 2>&1");
}

int ConnectLoopback(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return -1;
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  ::inet_pton(AF_INET, "127.0.0.1", &addr.sin_addr);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

TempDir::TempDir() {
  static std::atomic<int> counter{0};
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string name = info != nullptr ? std::string(info->test_suite_name()) + "." + info->name()
                                     : std::string("emloc");
  for (char& c : name) {
    if (c == '/') c = '_';
  }
  path_ = fs::temp_directory_path() /
          ("emloc_test_" + name + "_" + std::to_string(::getpid()) + "_" +
           std::to_string(counter++));
  fs::remove_all(path_);
  fs::create_directories(path_);
}

TempDir::~TempDir() {
  std::error_code ec;
  fs::remove_all(path_, ec);
}

}  // namespace emloc::testing

namespace {

// Reports skips in a form ctest and scripts/setup.sh read. gtest's own "[  SKIPPED ]" marker
// cannot serve as ctest's SKIP_REGULAR_EXPRESSION: ctest then reports the whole executable as
// skipped whatever its exit code, so one skipped case would hide a failing one. Instead:
// - every skipped case prints `EMLOC_SKIPPED <suite.case>: <reason>` (the summary collects them);
// - when every case that ran was skipped and none failed, the executable ends with
//   `EMLOC_ALL_SKIPPED`, which is the ctest marker (cmake/EmlocHelpers.cmake).
class SkipReporter : public ::testing::EmptyTestEventListener {
 public:
  void OnTestPartResult(const ::testing::TestPartResult& result) override {
    if (result.skipped()) reason_ = result.message();
  }
  void OnTestStart(const ::testing::TestInfo&) override { reason_.clear(); }
  void OnTestEnd(const ::testing::TestInfo& info) override {
    if (!info.result()->Skipped()) return;
    std::string reason = reason_.empty() ? "no reason given" : reason_;
    for (char& c : reason) {
      if (c == '\n' || c == '\r') c = ' ';
    }
    std::printf("EMLOC_SKIPPED %s.%s: %s\n", info.test_suite_name(), info.name(), reason.c_str());
  }
  void OnTestProgramEnd(const ::testing::UnitTest& unit) override {
    if (unit.skipped_test_count() > 0 && unit.successful_test_count() == 0 && unit.failed_test_count() == 0) {
      std::printf("EMLOC_ALL_SKIPPED (%d of %d cases)\n", unit.skipped_test_count(), unit.test_to_run_count());
    }
    std::fflush(stdout);
  }

 private:
  std::string reason_;
};

}  // namespace

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  std::srand(emloc::testing::kRandomSeed);
  ::testing::UnitTest::GetInstance()->listeners().Append(new SkipReporter);
  return RUN_ALL_TESTS();
}
