#pragma once

// Helpers shared by the fuzz targets (header-only, no libFuzzer dependency, so the same target
// source builds into the libFuzzer binary and into the replay test). Targets make their scratch
// files per input: libFuzzer ends a run without static destructors, which would leave them.

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <stdexcept>
#include <string>

namespace emloc::fuzz {

// $TMPDIR; else /dev/shm (memory, where thousands of rewrites a second cost no disk I/O); else
// /tmp.
inline std::string TempDir() {
  const char* tmp = std::getenv("TMPDIR");
  if (tmp != nullptr && tmp[0] != '\0') return tmp;
  std::error_code ec;
  if (std::filesystem::is_directory("/dev/shm", ec) && ::access("/dev/shm", W_OK) == 0) {
    return "/dev/shm";
  }
  return "/tmp";
}

// Writes a whole file; false on failure. The old file is unlinked first: truncating and
// rewriting a file makes ext4 flush it on close (auto_da_alloc), a few ms per input.
inline bool WriteFile(const std::filesystem::path& path, const char* data, size_t size) {
  std::error_code ec;
  std::filesystem::remove(path, ec);
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) return false;
  const bool ok = (size == 0 || std::fwrite(data, 1, size, f) == size);
  return std::fclose(f) == 0 && ok;
}

// A file in TempDir() owned by this process, for readers that only take a path. The
// name keeps `suffix` (e.g. ".db") and the file is removed when the object is destroyed.
class ScratchFile {
 public:
  explicit ScratchFile(const std::string& suffix = "") {
    std::string pattern = TempDir() + "/emloc_fuzz_XXXXXX" + suffix;
    const int fd = ::mkstemps(pattern.data(), static_cast<int>(suffix.size()));
    if (fd < 0) throw std::runtime_error("ScratchFile: mkstemps failed for " + pattern);
    ::close(fd);
    path_ = pattern;
  }
  ~ScratchFile() {
    std::error_code ec;
    std::filesystem::remove(path_, ec);
  }
  ScratchFile(const ScratchFile&) = delete;
  ScratchFile& operator=(const ScratchFile&) = delete;

  // Replaces the file's contents; false when the write fails (the target then skips the input).
  bool Write(const uint8_t* data, size_t size) const {
    return WriteFile(path_, reinterpret_cast<const char*>(data), size);
  }

  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

// A folder in TempDir() owned by this process (readers that take a folder), removed with its
// contents when the object is destroyed.
class ScratchFolder {
 public:
  ScratchFolder() {
    std::string pattern = TempDir() + "/emloc_fuzz_XXXXXX";
    if (::mkdtemp(pattern.data()) == nullptr) {
      throw std::runtime_error("ScratchFolder: mkdtemp failed for " + pattern);
    }
    path_ = pattern;
  }
  ~ScratchFolder() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  ScratchFolder(const ScratchFolder&) = delete;
  ScratchFolder& operator=(const ScratchFolder&) = delete;

  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

}  // namespace emloc::fuzz
