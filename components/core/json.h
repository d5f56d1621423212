#pragma once

// JSON output (the tools' reports, the monitor's summary), on nlohmann-json. Objects keep their keys in insertion order
// (ordered_json), so a report reads in the order it is written. Numbers are rounded to the
// significant digits the reports have always printed (6), so a re-run compares equal, and an
// integral value prints as an integer.

#include <nlohmann/json.hpp>

#include <filesystem>
#include <string>

namespace emloc::core {

using Json = nlohmann::ordered_json;

// `value` rounded to `significant_digits` (as printf's %.Ng); null for NaN / Inf; an integer when
// the rounded value is integral.
Json Real(double value, int significant_digits = 6);

// `value` rounded to `decimals` digits after the point; null for NaN / Inf.
Json Fixed(double value, int decimals);

// The text a tool writes: `json` indented by 2, with a final newline.
std::string Dump(const Json& json);

// Writes Dump(json) to `path` atomically (a temporary file renamed into place); false and *error
// on failure, and then no file is left.
bool WriteJsonFile(const std::filesystem::path& path, const Json& json, std::string* error);

}  // namespace emloc::core
