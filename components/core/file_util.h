#pragma once

// Small file helpers shared by the tools and components (no DDS).

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>

namespace emloc::core {

// Writes `<path>.tmp` and renames it over `path`, so a reader never sees a partial file and a
// failed write never replaces a good one. False with *error (naming the file) on failure; the
// temporary is removed.
bool WriteFileAtomically(const std::filesystem::path& path, const std::string& text, std::string* error);

// Which file a path or descriptor names, and in which state: device, inode, size, modification
// time. A path replaced (an atomic rename) or rewritten in place gives another identity, so a
// component that serves a file can tell when a new one is there.
struct FileIdentity {
  uint64_t device = 0, inode = 0, size = 0;
  int64_t modified_ns = 0;
  bool operator==(const FileIdentity& o) const {
    return device == o.device && inode == o.inode && size == o.size && modified_ns == o.modified_ns;
  }
  bool operator!=(const FileIdentity& o) const { return !(*this == o); }
  // nullopt when the path or descriptor cannot be stat'ed.
  static std::optional<FileIdentity> Of(const std::filesystem::path& path);
  static std::optional<FileIdentity> OfDescriptor(int fd);
};

}  // namespace emloc::core
