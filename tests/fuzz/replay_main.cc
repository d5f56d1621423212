// Replays fuzz inputs through a target's LLVMFuzzerTestOneInput without libFuzzer, so the default
// (GCC, sanitizer-free) build runs every seed and regression input as a ctest test.
//
//   fuzz_<name>_replay PATH...   files, or folders whose regular files are replayed (dotfiles
//                                such as .gitkeep skipped), in sorted order
//
// Prints how many inputs ran. Exit status 0 when every input returned; a crash or an exception
// escaping the target ends the process with a non-zero status after printing the input's path
// (a reader must reject bad bytes with an error, never crash or throw); 2 when a path is missing
// or unreadable.

#include <unistd.h>

#include <algorithm>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);

namespace {

namespace fs = std::filesystem;

// The input being replayed, for the crash message (read by the signal handler).
const char* g_current = nullptr;

void OnFatalSignal(int signal_number) {
  // Only async-signal-safe calls here.
  const char prefix[] = "replay: fatal signal while running ";
  (void)!write(STDERR_FILENO, prefix, sizeof(prefix) - 1);
  if (g_current != nullptr) (void)!write(STDERR_FILENO, g_current, std::strlen(g_current));
  (void)!write(STDERR_FILENO, "\n", 1);
  std::signal(signal_number, SIG_DFL);
  std::raise(signal_number);
}

bool ReadFile(const fs::path& path, std::vector<uint8_t>* bytes) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  bytes->assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  return !in.bad();
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s PATH... (input files or folders of inputs)\n", argv[0]);
    return 2;
  }
  std::vector<fs::path> inputs;
  for (int i = 1; i < argc; ++i) {
    const fs::path path = argv[i];
    std::error_code ec;
    if (fs::is_directory(path, ec)) {
      std::vector<fs::path> files;
      for (const fs::directory_entry& entry : fs::directory_iterator(path, ec)) {
        if (entry.is_regular_file() && entry.path().filename().string()[0] != '.') {
          files.push_back(entry.path());
        }
      }
      if (ec) {
        std::fprintf(stderr, "replay: %s: cannot list: %s\n", argv[i], ec.message().c_str());
        return 2;
      }
      std::sort(files.begin(), files.end());
      inputs.insert(inputs.end(), files.begin(), files.end());
    } else if (fs::is_regular_file(path, ec)) {
      inputs.push_back(path);
    } else {
      std::fprintf(stderr, "replay: %s: no such file or folder\n", argv[i]);
      return 2;
    }
  }
  for (int s : {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT}) std::signal(s, OnFatalSignal);

  size_t bytes_total = 0;
  for (const fs::path& path : inputs) {
    std::vector<uint8_t> bytes;
    if (!ReadFile(path, &bytes)) {
      std::fprintf(stderr, "replay: %s: cannot read\n", path.c_str());
      return 2;
    }
    const std::string name = path.string();
    g_current = name.c_str();
    try {
      LLVMFuzzerTestOneInput(bytes.data(), bytes.size());
    } catch (const std::exception& e) {
      std::fprintf(stderr, "replay: %s: exception escaped the target: %s\n", g_current, e.what());
      return 1;
    } catch (...) {
      std::fprintf(stderr, "replay: %s: unknown exception escaped the target\n", g_current);
      return 1;
    }
    g_current = nullptr;
    bytes_total += bytes.size();
  }
  std::printf("replayed %zu inputs (%zu bytes) without a crash\n", inputs.size(), bytes_total);
  return 0;
}
