#pragma once

// Minimal line / scatter plots as PNG (OpenCV drawing; no plotting package needed), for the
// evaluation reports: axes with ticks, labelled series, a legend. Written atomically.

#include <array>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

namespace emloc::eval {

struct PlotSeries {
  std::string label;
  std::vector<double> x, y;  // same length; non-finite points are skipped
  std::array<uint8_t, 3> rgb = {31, 119, 180};
  bool lines = true;   // connect consecutive points
  bool markers = false;  // draw a dot per point
};

struct PlotOptions {
  std::string title;
  std::string x_label, y_label;
  // Axis ranges; NaN = from the data.
  double x_min = std::numeric_limits<double>::quiet_NaN(), x_max = std::numeric_limits<double>::quiet_NaN();
  double y_min = std::numeric_limits<double>::quiet_NaN(), y_max = std::numeric_limits<double>::quiet_NaN();
  int width = 900, height = 600;  // pixels
  bool equal_aspect = false;      // same metres per pixel on both axes (floor plans)
};

// Renders and writes `path` (PNG). False with `error` when there is nothing to plot or the
// file cannot be written.
bool WritePlotPng(const std::filesystem::path& path, const PlotOptions& options,
                  const std::vector<PlotSeries>& series, std::string* error);

// The empirical CDF of `values` as a series (x sorted, y = i / n).
PlotSeries CdfSeries(const std::string& label, std::vector<double> values, std::array<uint8_t, 3> rgb);

// Distinct colours for series 0, 1, 2, ...
std::array<uint8_t, 3> PlotColor(size_t index);

}  // namespace emloc::eval
