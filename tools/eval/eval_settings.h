#pragma once

// `--set key=value` overrides of the evaluations that sweep expert knobs (ranking,
// sidechannel): each value a finite number, applied in the order given, and echoed in the
// report's "settings" object as the strings typed.

#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "tools/common/json.h"

namespace emloc::eval {

struct Setting {
  std::string key;
  std::string text;    // the value as given
  double value = 0.0;  // text as a number
};

// A CLI11 check that the text has the form key=value.
extern const CLI::Validator kKeyValue;

// Splits each "key=value" and parses its value; false with *error ("--set KEY: not a number",
// "--set needs key=value") on the first bad one.
bool ParseSettings(const std::vector<std::string>& texts, std::vector<Setting>* settings, std::string* error);

// {"key": "text", ...} in the order given (a key given twice keeps its first place, last text).
tools::Json SettingsJson(const std::vector<std::string>& texts);

}  // namespace emloc::eval
