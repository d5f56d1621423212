#pragma once

// 64-bit FNV-1a: a fixed, portable hash (the same value from every compiler and machine), for
// content ids and keys that cross processes or files. Not cryptographic.

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <string>

namespace emloc::core {

inline constexpr uint64_t kFnv1a64Basis = 14695981039346656037ull;

// FNV-1a of `size` bytes, continuing from `h` (the basis for a new hash).
inline uint64_t Fnv1a64(const void* data, size_t size, uint64_t h = kFnv1a64Basis) {
  const auto* bytes = static_cast<const unsigned char*>(data);
  for (size_t i = 0; i < size; ++i) {
    h ^= bytes[i];
    h *= 1099511628211ull;
  }
  return h;
}

inline uint64_t Fnv1a64(const std::string& text, uint64_t h = kFnv1a64Basis) {
  return Fnv1a64(text.data(), text.size(), h);
}

// A 64-bit id as 16 hex digits, as logs show content ids (e.g. a map version).
inline std::string HexId(uint64_t id) {
  char text[20];
  std::snprintf(text, sizeof(text), "%016llx", static_cast<unsigned long long>(id));
  return text;
}

}  // namespace emloc::core
