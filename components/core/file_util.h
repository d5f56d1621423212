#pragma once

// Small file helpers shared by the tools and components (no DDS).

#include <filesystem>
#include <string>

namespace emloc::core {

// Writes `<path>.tmp` and renames it over `path`, so a reader never sees a partial file and a
// failed write never replaces a good one. False with *error (naming the file) on failure; the
// temporary is removed.
bool WriteFileAtomically(const std::filesystem::path& path, const std::string& text, std::string* error);

}  // namespace emloc::core
