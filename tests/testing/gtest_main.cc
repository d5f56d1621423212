// The shared test main: fixes the random seed and reports where the data is.

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <cmath>
#include <fstream>
#include <sstream>
#include <random>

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

std::string ReadFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream bytes;
  bytes << in.rdbuf();
  return bytes.str();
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

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  std::srand(emloc::testing::kRandomSeed);
  return RUN_ALL_TESTS();
}
