#pragma once

// Small summary statistics shared by the libraries and the evaluation tool.

#include <vector>

namespace emloc::core {

// Median (mean of the two middle values for even sizes); NaN when empty.
double Median(std::vector<double> values);

}  // namespace emloc::core
