#include "emloc/core/json.h"

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>

#include "emloc/core/file_util.h"

namespace emloc::core {

namespace {

Json Rounded(double value, const char* format, int digits) {
  if (!std::isfinite(value)) return nullptr;
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), format, digits, value);
  const double rounded = std::strtod(buffer, nullptr);
  // Integers stay integers (2^53 is where doubles stop holding every integer).
  if (std::abs(rounded) < 9007199254740992.0 && rounded == std::floor(rounded)) {
    return static_cast<int64_t>(rounded);
  }
  return rounded;
}

}  // namespace

Json Real(double value, int significant_digits) { return Rounded(value, "%.*g", significant_digits); }

Json Fixed(double value, int decimals) { return Rounded(value, "%.*f", decimals); }

std::string Dump(const Json& json) {
  // Invalid UTF-8 in a string (a file name, say) is replaced instead of throwing.
  return json.dump(2, ' ', false, Json::error_handler_t::replace) + "\n";
}

bool WriteJsonFile(const std::filesystem::path& path, const Json& json, std::string* error) {
  return WriteFileAtomically(path, Dump(json), error);
}

}  // namespace emloc::core
