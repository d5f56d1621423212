#pragma once

// Small helpers shared by the emloc_eval subcommands: usage errors in the
// tool's one-line format, JSON scalars, medians and atomic result files.

#include <chrono>
#include <filesystem>
#include <ostream>
#include <string>
#include <vector>

#include "components/core/file_util.h"
#include "components/core/statistics.h"

namespace emloc::eval {

// argv after the subcommand name, for the subcommands that still read it with their own loop.
using EvalArgs = std::vector<std::string>;

// Prints `emloc_eval: error: <command>: <what> (see emloc_eval <command> --help)`; returns 2.
int UsageError(std::ostream& err, const std::string& command, const std::string& what);

// The value after option args[*i] (advancing *i); false when it is missing.
bool NextValue(const EvalArgs& args, size_t* i, std::string* value);

// Parses all of `text` as a finite number (no trailing characters, no NaN / Inf).
bool ParseFiniteNumber(const std::string& text, double* value);

// A JSON number with 6 significant digits; "null" for NaN/Inf.
std::string JsonNumber(double v);
// A quoted JSON string; control characters become spaces.
std::string JsonString(const std::string& s);

using core::Median;    // components/core/statistics.h
using core::Quantile;  // components/core/statistics.h

// Parses all of `text` as a base-10 integer in [min, max].
bool ParseCount(const std::string& text, long min, long max, long* value);

// Milliseconds from `a` to `b`.
inline double Ms(std::chrono::steady_clock::time_point a, std::chrono::steady_clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

using core::WriteFileAtomically;  // components/core/file_util.h

}  // namespace emloc::eval
